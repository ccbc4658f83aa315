"""Several landing pads in one config, and which one to land on.

A config may describe more than one pad (``[board]`` plus ``[[landing.pads]]``), each a board of
its own with its own landing point, all printed from one dictionary with ids that no two pads
share. The detector looks for every pad's markers (so a pad in view that is not the chosen one
is recognised as such, not mistaken for noise), and the pose is fitted to the chosen pad's
markers alone: the markers of the other pads are ignored and counted (``other_pad_ids``).

The choice can change while the daemon runs (:class:`PadSelector`, written by the
:class:`PadFileWatcher` or any other thread, read by the pipeline once per frame).

Pure data and a small, thread-safe holder; no I/O here except the watcher's one small file read.
"""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

from landing_target.model.pads import NamedPad, PadSet

log = logging.getLogger(__name__)

# A pad file holds one name; anything much longer is not one (and is not read whole).
MAX_PAD_FILE_BYTES = 256


class PadSelector:
    """The pad to land on now; safe to change from any thread.

    ``select`` returns whether the name was taken (an unknown name is refused and logged, the
    choice stays); the pipeline reads :attr:`current` once per frame."""

    def __init__(self, pads: PadSet) -> None:
        self.pads = pads
        self._lock = threading.Lock()
        self._current = pads.initial
        self.switches = 0
        self.refused = 0

    @property
    def current(self) -> NamedPad:
        with self._lock:
            name = self._current
        pad = self.pads.pad(name)
        assert pad is not None
        return pad

    def select(self, name: str, source: str = "") -> bool:
        where = f" (from {source})" if source else ""
        if self.pads.pad(name) is None:
            with self._lock:
                self.refused += 1
            log.warning("pad %r%s is not one of this config's pads (%s): keeping %r",
                        name, where, ", ".join(self.pads.names), self._current)
            return False
        with self._lock:
            if name == self._current:
                return True
            old, self._current = self._current, name
            self.switches += 1
        log.warning("landing pad switched from %r to %r%s", old, name, where)  # an operator event: always shown
        return True


class PadFileWatcher:
    """Switches the pad when a small text file changes (``[landing] pad_file``).

    The file holds one pad name (surrounding white space ignored). It is looked at no more often
    than every ``interval_s``, and read only when its modification time, size or inode changed
    (an editor's atomic rename is a new inode). A missing file keeps the current choice (it is
    no error: the mission writes it when it wants a pad); an unreadable, over-long or unknown
    name is one warning per change, and the choice stays."""

    def __init__(self, path: Path, selector: PadSelector, interval_s: float = 0.2) -> None:
        self.path = path
        self.selector = selector
        self.interval_s = interval_s
        self._next_s = float("-inf")
        self._stamp: tuple[int, int, int] | None = None

    def poll(self, now_s: float) -> None:
        if now_s < self._next_s:
            return
        self._next_s = now_s + self.interval_s
        try:
            st = os.stat(self.path)
        except OSError:
            self._stamp = None
            return
        stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
        if stamp == self._stamp:
            return
        self._stamp = stamp
        try:
            with open(self.path, "rb") as f:
                raw = f.read(MAX_PAD_FILE_BYTES + 1)
        except OSError as exc:
            log.warning("%s: cannot read the pad file (%s): keeping pad %r",
                        self.path, exc.strerror, self.selector.current.name)
            return
        if len(raw) > MAX_PAD_FILE_BYTES:
            log.warning("%s: longer than %d bytes, not a pad name: keeping pad %r",
                        self.path, MAX_PAD_FILE_BYTES, self.selector.current.name)
            return
        try:
            name = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            log.warning("%s: not UTF-8 text: keeping pad %r", self.path, self.selector.current.name)
            return
        if not name:
            return  # an empty file (being written, or cleared): nothing asked
        self.selector.select(name, source=str(self.path))
