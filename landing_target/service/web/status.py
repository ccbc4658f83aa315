"""What the field page shows, as immutable snapshots the processing thread publishes.

:class:`StatusBoard` is called on the processing thread (its frame hook on every frame: one
attribute store; its tick hook at most every ``period_s``, and only while a reader asked in the
last ``linger_s``: builds one :class:`LiveStatus`). The web threads read it through
:meth:`StatusBoard.read`: an immutable object swapped in whole, so no lock is shared with the
pipeline, and with no page open the pipeline builds nothing. Times are on the monotonic clock unless named ``_utc``.
"""

from __future__ import annotations

import collections
import functools
import itertools
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from landing_target.service.capture import CaptureThread
from landing_target.service.doctor import Verdict
from landing_target.service.loop import FrameTiming, LoopSnapshot, ProcessingLoop
from landing_target.service.sink import TargetSink
from landing_target.types import Frame, FrameResult

log = logging.getLogger(__name__)

# Latency percentiles are over the last this many LANDING_TARGET sent.
LATENCY_WINDOW = 300


@dataclass(frozen=True)
class TargetFacts:
    """The newest processed frame's outcome. Angles as sent (see README "Conventions")."""

    frame_seq: int
    t_capture_ns: int
    width_px: int
    height_px: int
    found: bool
    distance_m: float | None
    angle_x_deg: float | None
    angle_y_deg: float | None
    marker_ids: tuple[int, ...]
    foreign_ids: tuple[int, ...]
    rejected: str | None
    detect_pose_ms: float | None  # this frame's detection + pose


@dataclass(frozen=True)
class LinkFacts:
    """The MAVLink side as the component knows it (empty when the sink is not MAVLink)."""

    autopilot: str | None  # e.g. "ardupilot QUADROTOR (system 1, component 1)"
    kind: str | None  # "ardupilot" / "px4": which parameters and advice apply
    verified: bool
    choice: str
    params: tuple[tuple[str, float], ...]
    params_done: bool
    advice: tuple[str, ...]  # the component's own advice lines (what the log says)
    signing: tuple[Verdict, str] | None  # (verdict, detail) of the doctor's signing check


def quantiles_ms(values: tuple[int, ...], qs: tuple[float, ...] = (50.0, 90.0, 99.0)) -> tuple[float, ...]:
    """Percentiles (numpy's linear interpolation) and the maximum of ns values, in ms; NaN when
    empty. Plain Python: a few microseconds for 300 values, where numpy's call costs far more."""
    if not values:
        return (*(float("nan") for _ in qs), float("nan"))
    v = sorted(values)
    out = []
    for q in qs:
        pos = (len(v) - 1) * q / 100.0
        lo = int(pos)
        hi = min(lo + 1, len(v) - 1)
        out.append((v[lo] + (v[hi] - v[lo]) * (pos - lo)) / 1e6)
    return (*out, v[-1] / 1e6)


@dataclass(frozen=True)
class LiveStatus:
    """One snapshot. The processing thread fills it with copies only; what takes arithmetic
    (percentiles) is computed when a reader first asks, on the reader's thread."""

    t_ns: int
    loop: LoopSnapshot
    link_detail: str
    latency_tail_ns: tuple[int, ...]  # capture -> bytes written of the last LATENCY_WINDOW sent
    detect_tail_ns: tuple[int, ...]  # detection + pose of the last LATENCY_WINDOW frames
    message_rate_hz: float
    camera_frames: int
    camera_fps_expected: float | None
    camera_detail: str
    target: TargetFacts | None
    link: LinkFacts

    @functools.cached_property
    def latency_ms(self) -> tuple[float, float, float, float]:
        """p50, p90, p99 and max, ms."""
        p50, p90, p99, mx = quantiles_ms(self.latency_tail_ns)
        return p50, p90, p99, mx

    @property
    def latency_samples(self) -> int:
        return len(self.latency_tail_ns)

    @functools.cached_property
    def detect_pose_p50_ms(self) -> float:
        return quantiles_ms(self.detect_tail_ns, (50.0,))[0]


def target_facts(frame: Frame, result: FrameResult | None, timing: FrameTiming | None) -> TargetFacts:
    t = result.target if result is not None else None
    return TargetFacts(
        frame.seq,
        frame.t_capture_ns,
        frame.width_px,
        frame.height_px,
        t is not None,
        float(t.distance_m) if t is not None else None,
        float(np.degrees(t.angle_x_rad)) if t is not None else None,
        float(np.degrees(t.angle_y_rad)) if t is not None else None,
        tuple(result.board_marker_ids) if result is not None else (),
        tuple(result.foreign_ids) if result is not None else (),
        result.rejected_reason if result is not None else None,
        timing.detect_pose_ns / 1e6 if timing is not None else None,
    )


def link_facts(sink: TargetSink) -> LinkFacts:
    """Read on the processing thread, the one that owns the component."""
    comp: Any = getattr(getattr(sink, "sender", None), "component", None)
    if comp is None:
        return LinkFacts(None, None, False, "", (), False, (), None)
    from landing_target.service.doctor import signing_check

    ap = comp.autopilot
    try:
        check = signing_check(comp)
        signing: tuple[Verdict, str] | None = (check.verdict, check.detail)
    except Exception as exc:  # a report the page cannot show must not cost the loop
        signing = ("SKIP", f"signing state unavailable: {exc}")
    return LinkFacts(
        ap.describe() if ap is not None else None,
        comp.encoder_kind,
        bool(comp.verified),
        str(comp.choice or ""),
        tuple(sorted((str(k), float(v)) for k, v in comp.params.items())),
        bool(comp.params_done),
        tuple(a.line() for a in comp.advice),
        signing,
    )


class StatusBoard:
    """Collects on the processing thread; :attr:`latest` is read by anyone."""

    def __init__(self, period_s: float = 0.5, fps_expected: float | None = None, linger_s: float = 5.0) -> None:
        self._period_ns = int(period_s * 1e9)
        self._linger_ns = int(linger_s * 1e9)
        self._asked_ns = 0
        self._built = threading.Event()
        self._fps_expected = fps_expected
        self._loop: ProcessingLoop | None = None
        self._capture: CaptureThread | None = None
        self._sink: TargetSink | None = None
        self._last_frame: tuple[Frame, FrameResult | None, FrameTiming | None] | None = None
        self._detect_ns: collections.deque[int] = collections.deque(maxlen=LATENCY_WINDOW)
        self._last_tick_ns = 0
        self._last_sent: tuple[int, int] | None = None
        self._rate_hz = 0.0
        self.latest: LiveStatus | None = None
        self.started_ns = time.monotonic_ns()
        self.build_ns_max = 0  # the longest a tick took (the cost on the processing thread)
        self.build_ns: collections.deque[int] = collections.deque(maxlen=100)  # the last ticks
        self.builds = 0

    def attach(self, loop: ProcessingLoop, capture: CaptureThread, sink: TargetSink) -> None:
        self._loop, self._capture, self._sink = loop, capture, sink

    def on_frame(self, frame: Frame, result: FrameResult | None, timing: FrameTiming | None) -> None:
        """Processing thread, every frame: keep a reference (the facts are drawn at the tick)."""
        self._last_frame = (frame, result, timing)
        if timing is not None:
            self._detect_ns.append(timing.detect_pose_ns)

    def read(self) -> LiveStatus | None:
        """Any thread: the newest snapshot (None: the loop is not attached, or has not ticked).
        Keeps the snapshots coming for ``linger_s``. When the newest is older than two periods
        (nobody asked lately, or the loop is stuck), waits up to two periods for a fresh one."""
        self._asked_ns = time.monotonic_ns()
        if self._loop is None or self._fresh():
            return self.latest
        self._built.clear()
        if not self._fresh():  # built between the first look and the clear
            self._built.wait(2 * self._period_ns / 1e9)
        return self.latest

    def _fresh(self) -> bool:
        latest = self.latest
        return latest is not None and time.monotonic_ns() - latest.t_ns <= 2 * self._period_ns

    def on_tick(self) -> None:
        """Processing thread, between frames: at most once per ``period_s`` build a snapshot,
        while someone reads them."""
        now = time.monotonic_ns()
        if now - self._last_tick_ns < self._period_ns or self._loop is None or now - self._asked_ns > self._linger_ns:
            return
        self._last_tick_ns = now
        try:
            self.latest = self._build(now)
        except Exception:  # the page is never worth the loop: log once per kind, carry on
            log.exception("field page status not updated")
        self._built.set()
        took = time.monotonic_ns() - now
        self.build_ns_max = max(self.build_ns_max, took)
        self.build_ns.append(took)
        self.builds += 1

    def _build(self, now: int) -> LiveStatus:
        assert self._loop is not None and self._capture is not None and self._sink is not None
        loop = self._loop
        snap = loop.snapshot()
        lat = tuple(itertools.islice(reversed(loop.counters.latency_total_ns), LATENCY_WINDOW))
        if self._last_sent is not None and now > self._last_sent[1]:
            self._rate_hz = (snap.sent - self._last_sent[0]) * 1e9 / (now - self._last_sent[1])
        self._last_sent = (snap.sent, now)
        cs = self._capture.stats()
        last = self._last_frame
        return LiveStatus(
            now,
            snap,
            loop.link.detail,
            lat,
            tuple(self._detect_ns),
            self._rate_hz,
            cs.frames,
            self._fps_expected,
            cs.detail,
            target_facts(*last) if last is not None else None,
            link_facts(self._sink),
        )
