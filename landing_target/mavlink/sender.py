"""The public object the daemon and replay use: pose results in, LANDING_TARGET out.

``TargetSender(config, clock)`` owns the link and the MAVLink component. Call
:meth:`TargetSender.submit` once per frame result and :meth:`TargetSender.poll` often (at
least 10 Hz, also when no frames come: it sends the heartbeats and answers TIMESYNC).

Timing rules, applied in :meth:`~TargetSender.submit` (each drop counted by reason and its first
occurrence logged):

* ``rejected`` / ``no_target``: no pose, never a message (PX4 treats any LANDING_TARGET as "target
  visible").
* ``stale``: the frame is older than ``max_frame_age_ms`` (default 250 ms) when submitted.
* ``non_increasing_time``: ``time_usec`` must strictly increase (ArduPilot takes a repeat for a
  duplicate); a frame stamped at or before the last one sent is dropped.
* ``no_autopilot``: the dialect is not known yet (autopilot = "auto" and no heartbeat heard).
* what the dialect's encoder skips (:meth:`~.dialect.Dialect.encode`): ``no_time_sync`` /
  ``no_vehicle_state`` (PX4): the vehicle's state at the capture instant is unknown - no
  message rather than a wrong one; ``bad_range``, ``target_not_below``, ``bad_state``.
* ``link_down`` / ``write_failed``: the bytes could not be written.

``time_usec`` is the capture time on ``clock``'s time base (us). For PX4 that is the clock our
TIMESYNC answers use, which PX4 maps into its own (see :mod:`.encode_px4`); ArduPilot only needs
it monotonic. So frames must be stamped on the same clock the sender is given (a live camera's
monotonic clock; replay must re-stamp recorded frames onto the replay's clock).
"""

from __future__ import annotations

import logging
import statistics
import time
from collections import Counter, deque
from dataclasses import dataclass

from landing_target.clock import Clock, SystemClock
from landing_target.config.model import MavlinkConfig
from landing_target.errors import ConfigError
from landing_target.frame_time import frame_age_ns, too_old
from landing_target.mavlink.component import ComponentStats, MavlinkComponent
from landing_target.mavlink.fields import LandingTargetFields, Skip
from landing_target.mavlink.params import Expectations
from landing_target.mavlink.transport import Link, Transport
from landing_target.model.autopilots import AUTOPILOT_CHOICES
from landing_target.model.link_url import UrlError, parse_url
from landing_target.types import FrameResult

log = logging.getLogger(__name__)

_ROUTINE_DROPS = frozenset({"no_target", "rejected", "no_autopilot"})

DROP_REASONS = (
    "rejected",
    "no_target",
    "stale",
    "non_increasing_time",
    "no_autopilot",
    "no_time_sync",
    "no_vehicle_state",
    "target_not_below",
    "bad_range",
    "bad_state",
    "link_down",
    "write_failed",
)
_LATENCY_SAMPLES_FOR_LAG_CHECK = 60
_SUMMARY_PERIOD_NS = 10_000_000_000


@dataclass(frozen=True)
class SenderStats:
    submitted: int
    sent: int
    dropped: tuple[tuple[str, int], ...]  # (reason, count), reasons with count > 0
    encoder: str | None
    added_latency_median_ns: int | None  # submit() entry -> bytes written
    capture_to_send_median_ns: int | None
    component: ComponentStats

    def dropped_count(self, reason: str) -> int:
        return dict(self.dropped).get(reason, 0)


class TargetSender:
    def __init__(
        self,
        config: MavlinkConfig,
        clock: Clock | None = None,
        url: str | None = None,
        transport: Transport | None = None,
        camera_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        latency_window: int = 1000,
    ) -> None:
        the_url = url or config.url
        if the_url is None:
            raise ConfigError("[mavlink]", "url", "no MAVLink url: set [mavlink] url in the config or pass one")
        try:
            parse_url(the_url)
        except UrlError as exc:
            raise ConfigError("[mavlink]", "url", str(exc)) from exc
        self.config = config
        self.clock: Clock = clock if clock is not None else SystemClock()
        self._expect = Expectations(camera_offset_frd_m, None, config.max_frame_age_ms / 1e3)
        self.link = Link(the_url, transport)
        self.component = MavlinkComponent(config, self.link, self.clock, self._expect)
        self._last_time_usec = -1
        self._dropped: Counter[str] = Counter()
        self.submitted = 0
        self.sent = 0
        self._added_ns: deque[int] = deque(maxlen=latency_window)
        self._age_ns: deque[int] = deque(maxlen=latency_window)
        self._lag_checked = False
        self.last_fields: LandingTargetFields | None = None
        self._summary_at_ns: int | None = None
        self._summarised: Counter[str] = Counter()
        self._summarised_sent = 0

    # -- the two calls of the main loop ----------------------------------------------------------
    def poll(self, now_ns: int | None = None) -> None:
        """Service the link: read, answer, heartbeat, retry. Never raises for link trouble."""
        now = self.clock.monotonic_ns() if now_ns is None else now_ns
        self.component.poll(now)
        self._maybe_summarise(now)
        if (
            not self._lag_checked
            and len(self._age_ns) >= _LATENCY_SAMPLES_FOR_LAG_CHECK
            and self.component.params_done
        ):
            self._lag_checked = True
            latency_s = statistics.median(self._age_ns) / 1e9
            e = self._expect
            self._expect = Expectations(e.camera_offset_frd_m, latency_s, e.max_frame_age_s)
            self.component.recheck_params(self._expect)

    def submit(self, result: FrameResult, now_ns: int | None = None) -> bool:
        """Send the LANDING_TARGET for this frame result if the timing rules allow; True if sent."""
        t0 = time.perf_counter_ns()
        now = self.clock.monotonic_ns() if now_ns is None else now_ns
        self.submitted += 1
        target = result.target
        if target is None:
            return self._drop("rejected" if result.rejected_reason else "no_target")
        age = frame_age_ns(result.t_capture_ns, now)
        if too_old(result.t_capture_ns, now, self.config.max_frame_age_ms):
            return self._drop("stale", f"{age / 1e6:.0f} ms old > {self.config.max_frame_age_ms:g} ms")
        time_usec = result.t_capture_ns // 1000
        if time_usec <= self._last_time_usec:
            return self._drop("non_increasing_time", f"time_usec {time_usec} <= {self._last_time_usec}")
        dialect = self.component.dialect
        if dialect is None:
            return self._drop("no_autopilot")
        fields = dialect.encode(
            target, time_usec=time_usec, t_capture_ns=result.t_capture_ns, vehicle=self.component, config=self.config
        )
        if isinstance(fields, Skip):
            return self._drop(fields.reason)
        if not self.link.is_up and not self.link.ensure_open(now):
            return self._drop("link_down")
        data = self.component.pack(self.component.landing_target_message(fields))
        if not self.link.write(data, now):
            return self._drop("write_failed")
        self._last_time_usec = time_usec
        self.sent += 1
        self.last_fields = fields
        self._added_ns.append(time.perf_counter_ns() - t0)
        self._age_ns.append(age)
        return True

    def _maybe_summarise(self, now: int) -> None:
        """Every 10 s, one line with what was dropped since the last line (if anything was)."""
        if self._summary_at_ns is None:
            self._summary_at_ns = now + _SUMMARY_PERIOD_NS
            return
        if now < self._summary_at_ns:
            return
        self._summary_at_ns = now + _SUMMARY_PERIOD_NS
        new = self._dropped - self._summarised
        if new:
            self._summarised = Counter(self._dropped)
            log.info(
                "LANDING_TARGET in the last 10 s: %d sent, dropped %s",
                self.sent - self._summarised_sent,
                ", ".join(f"{r}={n}" for r, n in sorted(new.items())),
            )
        self._summarised_sent = self.sent

    def _drop(self, reason: str, detail: str = "") -> bool:
        self._dropped[reason] += 1
        if self._dropped[reason] == 1:
            tail = f": {detail}" if detail else ""
            # No target in view (or no autopilot yet) is the normal state between landings, not
            # a fault worth a warning; stale frames, bad state or write failures are.
            level = logging.INFO if reason in _ROUTINE_DROPS else logging.WARNING
            log.log(level, "LANDING_TARGET not sent (%s)%s; counted from now on", reason, tail)
        return False

    # -- reporting ------------------------------------------------------------------------------
    def stats(self) -> SenderStats:
        return SenderStats(
            submitted=self.submitted,
            sent=self.sent,
            dropped=tuple((r, self._dropped[r]) for r in DROP_REASONS if self._dropped[r]),
            encoder=self.component.encoder_kind,
            added_latency_median_ns=int(statistics.median(self._added_ns)) if self._added_ns else None,
            capture_to_send_median_ns=int(statistics.median(self._age_ns)) if self._age_ns else None,
            component=self.component.stats(),
        )

    def close(self) -> None:
        s = self.stats()
        log.info(
            "MAVLink sender closing: %d of %d frames sent, dropped %s",
            s.sent,
            s.submitted,
            ", ".join(f"{r}={n}" for r, n in s.dropped) or "none",
        )
        self.component.close()

    def __enter__(self) -> TargetSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def restamped(result: FrameResult, t_capture_ns: int) -> FrameResult:
    """The same result as if its frame had been captured at ``t_capture_ns``.

    For replay: recorded frames carry the recording machine's clock, but LANDING_TARGET's
    ``time_usec`` must be on the clock the sender answers TIMESYNC with (and the staleness
    rule compares against it). Shift each frame by (replay start - first recorded capture).
    The result's capture time is the only one it carries (its target has none of its own).
    """
    from dataclasses import replace

    return replace(result, t_capture_ns=t_capture_ns)


def open_sender(
    config: MavlinkConfig,
    url: str | None = None,
    autopilot: str | None = None,
    clock: Clock | None = None,
    camera_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> TargetSender:
    """A sender for ``url`` (else ``config.url``), the encoder forced by ``autopilot`` unless None.

    This is the call ``landing-target replay --mavlink URL --autopilot ...`` makes. Bad ``url`` or
    ``autopilot`` raise :class:`~landing_target.errors.ConfigError` naming the argument.
    """
    from dataclasses import replace

    if autopilot is not None and autopilot not in AUTOPILOT_CHOICES:
        raise ConfigError("--autopilot", "", f"{autopilot!r} is not one of {', '.join(AUTOPILOT_CHOICES)}")
    the_url = url or config.url
    if the_url is None:
        raise ConfigError("--mavlink", "", "no MAVLink url given and [mavlink] url is not set")
    try:
        parse_url(the_url)
    except UrlError as exc:
        raise ConfigError("--mavlink", "", str(exc)) from exc
    cfg = replace(config, url=the_url)
    if autopilot is not None:
        cfg = replace(cfg, autopilot=autopilot)
    return TargetSender(cfg, clock, camera_offset_frd_m=camera_offset_frd_m)
