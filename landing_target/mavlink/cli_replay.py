"""Replay into a MAVLink link: what ``landing-target replay --mavlink URL`` does per frame.

Recorded frames carry the recording's clock, which means nothing to the autopilot (and would
make every frame "stale"). Each result is re-stamped onto the live monotonic clock before it is
submitted:

* ``--realtime``: frame i is "captured" at ``start + (t_i - t_0)`` and submitted once its
  pipeline time (decode + detect + pose) has passed after that, so rate and latency are the
  flight's; when this machine's pipeline cannot keep up, the schedule slips (logged once) rather
  than sending a backlog of stale frames;
* otherwise as fast as the pipeline runs, each frame "captured" its pipeline time before now.

Before the first frame it waits (up to ``wait_s``) for the autopilot to be detected (and, for
PX4, for its vehicle state), so the start of a short recording is not lost to ``no_autopilot``.
"""

from __future__ import annotations

import logging
import time

from landing_target.clock import SystemClock
from landing_target.config.model import Config
from landing_target.errors import LinkError
from landing_target.mavlink.sender import TargetSender, open_sender, restamped
from landing_target.types import FrameResult

log = logging.getLogger(__name__)


class ReplayLink:
    def __init__(self, sender: TargetSender, realtime: bool) -> None:
        self.sender = sender
        self.realtime = realtime
        self._clock = sender.clock
        self._t0_rec: int | None = None
        self._t0_live = 0
        self._last_ns = 0
        self._behind_logged = False

    @classmethod
    def open(
        cls, config: Config, url: str, autopilot: str | None, realtime: bool, wait_s: float = 10.0
    ) -> ReplayLink:
        sender = open_sender(
            config.mavlink, url, autopilot, SystemClock(), camera_offset_frd_m=config.camera.mount.offset_frd_m
        )
        link = cls(sender, realtime)
        deadline = time.monotonic() + wait_s
        while not link.ready():
            if time.monotonic() > deadline:
                sender.close()
                raise LinkError(f"no autopilot heartbeat on {url} within {wait_s:g} s (or give --autopilot)")
            sender.poll()
            time.sleep(0.01)
        return link

    def ready(self) -> bool:
        """The dialect is known and (if it encodes with it: PX4) the vehicle state and time offset have arrived."""
        comp = self.sender.component
        dialect = comp.dialect
        if dialect is None:
            return False
        return not dialect.needs_vehicle_state or (len(comp.history) > 0 and comp.time_offset_ns is not None)

    def _wait_until(self, t_ns: int) -> None:
        while (now := self._clock.monotonic_ns()) < t_ns:
            self.sender.poll(now)
            time.sleep(min(0.005, (t_ns - now) / 1e9))

    def send(self, result: FrameResult) -> bool:
        times = result.times
        proc_ns = times.decode_ns + times.detect_ns + times.pose_ns
        now = self._clock.monotonic_ns()
        if self._t0_rec is None:
            self._t0_rec, self._t0_live = result.t_capture_ns, now
        if self.realtime:
            t_capture = self._t0_live + (result.t_capture_ns - self._t0_rec)
            if t_capture < now - proc_ns:
                # Behind the recording: this machine's pipeline is slower than the flight's. A live
                # camera would hand over a fresh frame, not a backlog: carry on from here.
                if not self._behind_logged:
                    self._behind_logged = True
                    log.warning(
                        "replay is slower than real time (%.0f ms behind); frames go out as they come",
                        (now - proc_ns - t_capture) / 1e6,
                    )
                self._t0_live += now - proc_ns - t_capture
                t_capture = now - proc_ns
            self._wait_until(t_capture + proc_ns)
        else:
            t_capture = now - proc_ns
        t_capture = max(t_capture, self._last_ns + 1000)  # time_usec must strictly increase
        self._last_ns = t_capture
        now = self._clock.monotonic_ns()
        self.sender.poll(now)
        return self.sender.submit(restamped(result, t_capture), now)

    def close(self) -> list[str]:
        """Let the last bytes go, close, and return the summary lines for the user."""
        end = self._clock.monotonic_ns() + 100_000_000
        self._wait_until(end)
        s = self.sender.stats()
        self.sender.close()
        dropped = ", ".join(f"{r}={n}" for r, n in s.dropped) or "none"
        return [
            f"mavlink: {s.sent} LANDING_TARGET sent to {self.sender.link.url} ({s.encoder}), "
            f"{s.submitted} frames, dropped: {dropped}"
        ]
