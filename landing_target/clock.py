"""The clock behind a small interface, so simulation and replay can run on their own time."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def monotonic_ns(self) -> int: ...


class SystemClock:
    """The machine's monotonic clock (what frames are stamped with on a live camera)."""

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()


class ManualClock:
    """A clock that only moves when told to (simulation and tests)."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now_ns = start_ns

    def monotonic_ns(self) -> int:
        return self._now_ns

    def advance(self, dt_ns: int) -> None:
        if dt_ns < 0:
            raise ValueError("a monotonic clock cannot go back")
        self._now_ns += dt_ns

    def set(self, t_ns: int) -> None:
        if t_ns < self._now_ns:
            raise ValueError("a monotonic clock cannot go back")
        self._now_ns = t_ns
