"""The flight recordings the page lists and serves, and nothing else.

A download is named by a folder the listing found (a recorder folder holding the recorder's
marker file directly under the recordings directory); the request's name is looked up in that
listing, never joined onto a path, so ``..``, slashes, symlinks out and encoded tricks name
nothing. The folder is streamed as an uncompressed tar (frames are JPEG or PNG already),
regular files only (the folder's and its sub-folders'), without following links.
"""

from __future__ import annotations

import datetime as dt
import io
import os
import stat
import tarfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from landing_target.service.recorder import MARKER_NAME


@dataclass(frozen=True)
class RecordingEntry:
    name: str
    size_bytes: int
    files: int
    modified_utc: str


def _regular_files(folder: Path, depth: int = 1) -> list[tuple[str, os.stat_result]]:
    """(path relative to ``folder``, stat) of its regular files and, ``depth`` levels down, its
    sub-folders' (a recording's ``frames/``); links are neither followed nor listed."""
    out: list[tuple[str, os.stat_result]] = []
    try:
        with os.scandir(folder) as it:
            entries = list(it)
    except OSError:
        return []
    for e in entries:
        try:
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode):
            out.append((e.name, st))
        elif stat.S_ISDIR(st.st_mode) and depth > 0:
            out += [(f"{e.name}/{name}", sub) for name, sub in _regular_files(folder / e.name, depth - 1)]
    return sorted(out)


# Folder sizes, keyed by the folder's and its sub-folders' mtimes: a closed recording is summed
# once, not on every poll of every page (a 60 s segment holds some 1800 frames).
_sizes: dict[str, tuple[tuple[int, ...], int, int, float]] = {}
_sizes_lock = threading.Lock()


def _dir_key(folder: Path) -> tuple[int, ...] | None:
    try:
        key = [os.stat(folder, follow_symlinks=False).st_mtime_ns]
        with os.scandir(folder) as it:
            key += sorted(e.stat(follow_symlinks=False).st_mtime_ns for e in it if e.is_dir(follow_symlinks=False))
    except OSError:
        return None
    return tuple(key)


def _summary(folder: Path) -> tuple[int, int, float] | None:
    """(bytes, files, newest mtime) of a recorder folder, or None when it is not one."""
    key = _dir_key(folder)
    if key is None:
        return None
    with _sizes_lock:
        hit = _sizes.get(str(folder))
    if hit is not None and hit[0] == key:
        return hit[1], hit[2], hit[3]
    files = _regular_files(folder)
    if not any(name == MARKER_NAME for name, _ in files):
        return None
    size = sum(st.st_size for _, st in files)
    mtime = max((st.st_mtime for _, st in files), default=0.0)
    with _sizes_lock:
        _sizes[str(folder)] = (key, size, len(files), mtime)
    return size, len(files), mtime


def list_recordings(directory: Path) -> list[RecordingEntry]:
    """The recorder's folders under ``directory``, newest first."""
    entries = []
    try:
        with os.scandir(directory) as it:
            candidates = [e for e in it if e.is_dir(follow_symlinks=False)]
    except OSError:
        return []
    for e in candidates:
        got = _summary(Path(e.path))
        if got is None:
            continue
        size, files, mtime = got
        entries.append(
            RecordingEntry(e.name, size, files, dt.datetime.fromtimestamp(mtime, dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        )
    with _sizes_lock:  # forget folders the budget deleted
        alive = {str(directory / r.name) for r in entries}
        for k in [k for k in _sizes if Path(k).parent == directory and k not in alive]:
            del _sizes[k]
    return sorted(entries, key=lambda r: (r.modified_utc, r.name), reverse=True)


def find_recording(directory: Path, name: str) -> Path | None:
    """The folder the listing calls ``name``, or None."""
    for entry in list_recordings(directory):
        if entry.name == name:
            return directory / entry.name
    return None


def write_tar(folder: Path, out: IO[bytes] | io.BufferedIOBase) -> int:
    """Stream ``folder``'s regular files (and its ``frames/``) as ``<name>/<path>`` in a tar; the
    bytes of files read."""
    total = 0
    with tarfile.open(fileobj=out, mode="w|", format=tarfile.PAX_FORMAT) as tar:
        for name, _st in _regular_files(folder):
            path = folder / name
            try:
                fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
            except OSError:
                continue  # deleted by the disk budget meanwhile
            with os.fdopen(fd, "rb") as fh:
                st = os.fstat(fh.fileno())
                info = tarfile.TarInfo(f"{folder.name}/{name}")
                info.size, info.mtime, info.mode = st.st_size, int(st.st_mtime), 0o644
                tar.addfile(info, fh)  # the size read at open: a file still growing is cut there
                total += st.st_size
    return total
