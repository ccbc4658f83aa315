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

The two clocks need not run at the same rate: a PX4 SITL in lockstep keeps simulation time,
which falls behind the wall clock when the machine is busy (0.94x measured with the SIH
quadcopter on a loaded 2-core machine, so a 16 s old round trip was 0.7 s off). Once the good
round trips (short ones) span ``min_rate_span_ns``, the offset is a least-squares line through
them, offset(t) = a + b t, and :meth:`to_remote_ns` follows it; before that it is constant.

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
    t_local_ns: int  # midpoint of the round trip on our clock


class TimeSyncEstimator:
    def __init__(
        self,
        window: int = 16,
        max_rtt_ns: int = 100_000_000,
        jump_ns: int = 1_000_000_000,
        one_way_window: int = 200,
        min_rate_span_ns: int = 2_000_000_000,
        max_rate_error: float = 0.2,
        rate_trips: int = 6,
        recent_bounds: int = 20,
    ) -> None:
        self.min_rate_span_ns = min_rate_span_ns
        self.rate_trips = rate_trips
        self.recent_bounds = recent_bounds
        self.max_rate_error = max_rate_error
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
        mid = (t_sent_local_ns + t_recv_local_ns) // 2
        offset = t_remote_ns - mid
        current = self.offset_at(mid)
        trip = _RoundTrip(rtt, offset, mid)
        if current is not None and abs(offset - current) > self.jump_ns:
            self.reset()
            self._trips.append(trip)
            return True
        self._trips.append(trip)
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
        """The offset at the newest round trip (or the one-way bound before any)."""
        return self.offset_at(self._trips[-1].t_local_ns if self._trips else 0)

    def offset_at(self, t_local_ns: int) -> int | None:
        """remote - local at our time ``t_local_ns`` (None before any evidence)."""
        if not self._trips:
            return max(self._bounds) if self._bounds else None
        best = min(self._trips, key=lambda s: s.rtt_ns)
        line = self._rate_line(best.rtt_ns)
        if line is None:
            est = best.offset_ns
        else:
            t_ref, a, b = line
            est = round(a + b * (t_local_ns - t_ref))
        # The newest one-way stamps are a hard lower bound: an estimate below them is wrong
        # (the rate changed since the round trips); only the newest few, as the offset drifts.
        recent = list(self._bounds)[-self.recent_bounds :]
        return max(est, max(recent)) if recent else est

    def _rate_line(self, best_rtt_ns: int) -> tuple[int, float, float] | None:
        """(t_ref, a, b): least-squares offset = a + b (t - t_ref) through the round trips no
        longer than twice the best one (+1 ms); None while they span less than
        ``min_rate_span_ns`` or the rate difference is implausible (> ``max_rate_error``)."""
        good = [s for s in self._trips if s.rtt_ns <= 2 * best_rtt_ns + 1_000_000][-self.rate_trips :]
        if len(good) < 3:
            return None
        t_ref = good[-1].t_local_ns
        ts = [(s.t_local_ns - t_ref) * 1e-9 for s in good]
        if max(ts) - min(ts) < self.min_rate_span_ns * 1e-9:
            return None
        os_ = [float(s.offset_ns - good[-1].offset_ns) for s in good]
        tm, om = sum(ts) / len(ts), sum(os_) / len(os_)
        sxx = sum((t - tm) ** 2 for t in ts)
        b_ns_per_s = sum((t - tm) * (o - om) for t, o in zip(ts, os_, strict=True)) / sxx
        if abs(b_ns_per_s) > self.max_rate_error * 1e9:
            return None
        a = good[-1].offset_ns + om - b_ns_per_s * tm
        return t_ref, a, b_ns_per_s * 1e-9

    @property
    def uncertainty_ns(self) -> int | None:
        """Half the best round trip (None without round trips: one-way stamps bound only one side)."""
        if not self._trips:
            return None
        return min(s.rtt_ns for s in self._trips) // 2

    def to_remote_ns(self, t_local_ns: int) -> int | None:
        off = self.offset_at(t_local_ns)
        return None if off is None else t_local_ns + off
