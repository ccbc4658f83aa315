"""The flight recordings the page lists and serves, and nothing else.

A download is named by a folder the listing found (a recorder folder holding the recorder's
marker file directly under the recordings directory); the request's name is looked up in that
listing, never joined onto a path, so ``..``, slashes, symlinks out and encoded tricks name
nothing. The folder is streamed as an uncompressed tar (frames are JPEG or PNG already),
regular files only, without following links.
"""

from __future__ import annotations

import datetime as dt
import io
import os
import stat
import tarfile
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


def _regular_files(folder: Path) -> list[tuple[str, os.stat_result]]:
    out = []
    try:
        with os.scandir(folder) as it:
            for e in it:
                try:
                    st = e.stat(follow_symlinks=False)
                except OSError:
                    continue
                if stat.S_ISREG(st.st_mode):
                    out.append((e.name, st))
    except OSError:
        return []
    return sorted(out)


def list_recordings(directory: Path) -> list[RecordingEntry]:
    """The recorder's folders under ``directory``, newest first."""
    entries = []
    try:
        with os.scandir(directory) as it:
            candidates = [e for e in it if e.is_dir(follow_symlinks=False)]
    except OSError:
        return []
    for e in candidates:
        folder = Path(e.path)
        files = _regular_files(folder)
        if not any(name == MARKER_NAME for name, _ in files):
            continue
        mtime = max((st.st_mtime for _, st in files), default=0.0)
        entries.append(
            RecordingEntry(
                e.name,
                sum(st.st_size for _, st in files),
                len(files),
                dt.datetime.fromtimestamp(mtime, dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            )
        )
    return sorted(entries, key=lambda r: (r.modified_utc, r.name), reverse=True)


def find_recording(directory: Path, name: str) -> Path | None:
    """The folder the listing calls ``name``, or None."""
    for entry in list_recordings(directory):
        if entry.name == name:
            return directory / entry.name
    return None


def write_tar(folder: Path, out: IO[bytes] | io.BufferedIOBase) -> int:
    """Stream ``folder``'s regular files as ``<name>/<file>`` in a tar; the bytes of files read."""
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
