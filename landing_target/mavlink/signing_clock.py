"""The outgoing signing timestamp: never backwards, across wall-clock jumps, restarts and power cuts.

The timestamp sent is ``max(wall clock, last sent + 1, newest verified from the link)``. A block
ahead of it is reserved on disk (``signing_timestamp`` in the state directory: systemd's
``$STATE_DIRECTORY``, else the config file's folder, as for recordings): the file always holds a
value above every timestamp used, written atomically (temporary file, fsync, rename, fsync of the
folder) before any timestamp in the new block goes out. After a restart or a power cut the
clock starts at the stored value, so it is ahead of everything already sent even if the wall
clock is behind (a Pi has no RTC: after a power cut it may boot in the past). One write per
``block_s`` seconds of timestamps (60 s by default), not one per message.

If the file cannot be written the timestamps still increase in this run; that is logged once
(a later restart with a wall clock behind could then reuse timestamps the autopilot rejects).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

from landing_target.mavlink.signing import TIMESTAMP_UNITS_PER_S, timestamp_from_unix_ns

log = logging.getLogger(__name__)

FILE_NAME = "signing_timestamp"


class SigningClock:
    def __init__(
        self,
        path: Path | None,
        wall_ns: Callable[[], int] = time.time_ns,
        block_s: float = 60.0,
    ) -> None:
        self.path = path
        self._wall_ns = wall_ns
        self._block = int(block_s * TIMESTAMP_UNITS_PER_S)
        self._last = 0
        self._reserved = 0
        self.writes = 0
        self._write_failed = False
        if path is not None:
            self._reserved = self._last = self._read(path)

    @staticmethod
    def _read(path: Path) -> int:
        try:
            text = path.read_text(encoding="ascii").strip()
        except FileNotFoundError:
            return 0
        except (OSError, UnicodeDecodeError) as exc:
            log.warning("signing timestamp file %s unreadable (%s): starting from the wall clock", path, exc)
            return 0
        try:
            value = int(text)
        except ValueError:
            log.warning("signing timestamp file %s is not a number: starting from the wall clock", path)
            return 0
        return max(value, 0)

    def observe(self, timestamp: int) -> None:
        """A verified timestamp from the link: ours must not fall behind it."""
        if timestamp > self._last:
            self._last = timestamp

    def peek(self) -> int:
        """The next timestamp, without using it."""
        return max(timestamp_from_unix_ns(self._wall_ns()), self._last + 1)

    def next(self) -> int:
        ts = self.peek()
        if ts >= self._reserved:
            self._reserve(ts + self._block)
        self._last = ts
        return ts

    def _reserve(self, value: int) -> None:
        self._reserved = value
        if self.path is None:
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, f"{value}\n".encode("ascii"))
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, self.path)
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
            self.writes += 1
            if self._write_failed:
                self._write_failed = False
                log.info("signing timestamp saved to %s again", self.path)
        except OSError as exc:
            if not self._write_failed:
                self._write_failed = True
                log.warning(
                    "cannot save the signing timestamp to %s (%s): timestamps still increase in this run, "
                    "but after a restart with the clock behind the autopilot may reject them",
                    self.path, exc.strerror,
                )
