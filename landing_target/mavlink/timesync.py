"""The autopilot's clock offset from TIMESYNC (pure, no I/O).

``offset_ns = remote - local``: an autopilot time is ``local + offset_ns``.

Two kinds of evidence:

* **Round trips** (preferred): we send TIMESYNC(tc1 = 0, ts1 = our time); the autopilot answers
  tc1 = its time, ts1 echoed (ArduPilot GCS_MAVLINK::handle_timesync, PX4 Timesync::handle).
  ``offset = tc1 - (sent + received) / 2``, uncertain by half the round trip; of the recent
  samples the one with the shortest round trip wins (the NTP "minimum filter").
* **One-way stamps** (fallback, before any round trip): a message stamped ``time_boot_ms`` by the
  autopilot arrives after it was sent, so ``stamp - arrival`` is a lower bound on the offset;
  the largest recent bound is the tightest.

A new round-trip offset more than ``jump_ns`` away from the current estimate means the
autopilot's clock restarted (a reboot); :meth:`add_round_trip` reports it and starts over.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class _RoundTrip:
    rtt_ns: int
    offset_ns: int


class TimeSyncEstimator:
    def __init__(
        self,
        window: int = 16,
        max_rtt_ns: int = 100_000_000,
        jump_ns: int = 1_000_000_000,
        one_way_window: int = 200,
    ) -> None:
        self.max_rtt_ns = max_rtt_ns
        self.jump_ns = jump_ns
        self._trips: deque[_RoundTrip] = deque(maxlen=window)
        self._bounds: deque[int] = deque(maxlen=one_way_window)
        self.round_trips = 0
        self.rejected_round_trips = 0

    def reset(self) -> None:
        self._trips.clear()
        self._bounds.clear()

    def add_round_trip(self, t_sent_local_ns: int, t_remote_ns: int, t_recv_local_ns: int) -> bool:
        """Add one TIMESYNC round trip; returns True when it shows a clock jump (then reset)."""
        rtt = t_recv_local_ns - t_sent_local_ns
        if rtt < 0 or rtt > self.max_rtt_ns:
            self.rejected_round_trips += 1
            return False
        offset = t_remote_ns - (t_sent_local_ns + t_recv_local_ns) // 2
        current = self.offset_ns
        if current is not None and abs(offset - current) > self.jump_ns:
            self.reset()
            self._trips.append(_RoundTrip(rtt, offset))
            return True
        self._trips.append(_RoundTrip(rtt, offset))
        self.round_trips += 1
        return False

    def add_one_way(self, t_remote_ns: int, t_recv_local_ns: int) -> None:
        """A remote timestamp and when it arrived here (a lower bound on the offset)."""
        self._bounds.append(t_remote_ns - t_recv_local_ns)

    @property
    def has_round_trip(self) -> bool:
        return bool(self._trips)

    @property
    def offset_ns(self) -> int | None:
        if self._trips:
            return min(self._trips, key=lambda s: s.rtt_ns).offset_ns
        if self._bounds:
            return max(self._bounds)
        return None

    @property
    def uncertainty_ns(self) -> int | None:
        """Half the best round trip (None without round trips: one-way stamps bound only one side)."""
        if not self._trips:
            return None
        return min(s.rtt_ns for s in self._trips) // 2

    def to_remote_ns(self, t_local_ns: int) -> int | None:
        off = self.offset_ns
        return None if off is None else t_local_ns + off
