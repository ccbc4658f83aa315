"""Bounded reads of the files a user names (configs, calibrations, dictionaries, frames, recordings).

A path can name ``/dev/zero`` (endless), a FIFO (blocks forever on open or read), a directory or
a huge file. :func:`read_regular_file` reads only regular files, never blocks on opening, and
reads at most ``max_bytes``; everything else is an :class:`OSError` whose ``strerror`` says why,
so callers keep their one ``except OSError`` and their one-line message.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

MB = 1024 * 1024


def read_regular_file(path: str | Path, max_bytes: int) -> bytes:
    """The whole content of a regular file of at most ``max_bytes`` bytes."""
    name = os.fspath(path)
    if "\0" in name:
        raise OSError(errno.EINVAL, "the path holds a NUL byte", name)
    # O_NONBLOCK: opening a FIFO with no writer would otherwise wait forever.
    fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise OSError(errno.EISDIR, "a directory, not a file", name)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file (a device, FIFO or socket)", name)
        if st.st_size > max_bytes:
            raise OSError(errno.EFBIG, f"larger than {_size(max_bytes)} ({_size(st.st_size)})", name)
        chunks = []
        total = 0
        while True:
            chunk = os.read(fd, min(MB, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:  # grew while being read
                raise OSError(errno.EFBIG, f"larger than {_size(max_bytes)}", name)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _size(n: int) -> str:
    return f"{n / MB:.3g} MB" if n >= MB else f"{n} bytes"


def read_private_file(path: str | Path, max_bytes: int, uid: int | None = None) -> bytes:
    """The content of a secret file (a signing key, a token): a regular file, not a symlink,
    owned by ``uid`` (default: this process's) and closed to group and others, of at most
    ``max_bytes``. Anything else is an :class:`OSError` whose ``strerror`` says what to do
    (``chown``, ``chmod 600``); the content itself never appears in a message."""
    name = os.fspath(path)
    want_uid = os.geteuid() if uid is None else uid
    # O_NOFOLLOW: a symlink could point the check at one file and a later read at another.
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise
    except OSError as exc:
        why = "a symbolic link, expected the file itself" if exc.errno == errno.ELOOP else exc.strerror
        raise OSError(exc.errno, f"cannot open: {why}", name) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "expected a regular file", name)
        if st.st_uid != want_uid:
            raise OSError(
                errno.EPERM, f"owned by uid {st.st_uid}, expected the service user (uid {want_uid}): chown it", name
            )
        if st.st_mode & 0o077:
            raise OSError(
                errno.EPERM,
                f"mode {stat.S_IMODE(st.st_mode):04o} lets group or others in, expected 0600 or 0400: chmod 600 it",
                name,
            )
        data = os.read(fd, max_bytes + 1)
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise OSError(errno.EFBIG, f"longer than {max_bytes} bytes", name)
    return data
