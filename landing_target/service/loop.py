"""The processing thread: newest frame -> pipeline -> sink, with latency, state and watchdog.

Per frame it measures, on the monotonic clock: capture -> start of processing (waiting),
detection + pose, the sink's submit (encode and bytes written), and capture -> bytes written.
Percentiles are logged every ``stats_interval_s``. State changes (target found/lost, camera
lost/back, link up/down, autopilot seen/lost, active/idle) are logged once per change; camera
changes also go to the autopilot as a STATUSTEXT.

The watchdog is fed from here, so a hung pipeline stops it as surely as a hung camera: only
while frames flow, or while a lost camera is being retried for less than
``camera_lost_restart_s``.
"""

from __future__ import annotations

import collections
import itertools
import logging
import statistics
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from landing_target.clock import Clock
from landing_target.config.model import Config
from landing_target.errors import InputError
from landing_target.frame_time import too_old
from landing_target.pipeline import Pipeline
from landing_target.service.capture import CaptureStats, CaptureThread
from landing_target.service.modes import is_active_mode, mode_name
from landing_target.service.notify import Notifier
from landing_target.service.recorder import Recorder
from landing_target.service.sink import MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING, LinkState, TargetSink
from landing_target.types import Frame, FrameResult
from landing_target.vision.pads import PadFileWatcher

log = logging.getLogger(__name__)

FRAME_FLOW_TIMEOUT_NS = 1_000_000_000
# Every frame failing this long (and at least this many frames) stops the watchdog: systemd
# restarts a service that only counts errors instead of reporting it healthy.
ALL_FAILING_NS = 1_000_000_000
ALL_FAILING_FRAMES = 3
STAGES = ("wait", "detect_pose", "send", "total")


@dataclass(frozen=True)
class FrameTiming:
    """One frame's latencies, ns. ``total_ns`` is capture -> bytes written (or -> done, when
    nothing was sent)."""

    wait_ns: int
    detect_pose_ns: int
    send_ns: int
    total_ns: int


def percentiles_ms(values: list[int], qs: tuple[float, ...] = (50.0, 90.0, 99.0)) -> tuple[float, ...]:
    """The given percentiles and the maximum, in ms (NaN when there are no values)."""
    if not values:
        return (*(float("nan") for _ in qs), float("nan"))
    arr = np.asarray(values, dtype=np.float64) / 1e6
    return (*(float(v) for v in np.percentile(arr, qs)), float(arr.max()))


@dataclass
class LoopCounters:
    frames_in: int = 0
    processed: int = 0
    idle: int = 0
    stale_dropped: int = 0
    late_not_sent: int = 0
    sent: int = 0
    with_pose: int = 0
    errors: int = 0
    latency_total_ns: collections.deque[int] = field(default_factory=lambda: collections.deque(maxlen=10000))


@dataclass(frozen=True)
class LoopSnapshot:
    fps: float
    latency_p50_ms: float
    target: str
    camera: str
    link: str
    mode: str | None
    active: bool
    ready: bool
    sent: int
    with_pose: int
    stale_dropped: int
    late_not_sent: int
    processed: int
    errors: int


DebugHook = Callable[[Frame, FrameResult | None, FrameTiming | None], None]


class ProcessingLoop(threading.Thread):
    def __init__(
        self,
        config: Config,
        capture: CaptureThread,
        pipeline: Pipeline,
        sink: TargetSink,
        recorder: Recorder | None,
        notifier: Notifier,
        clock: Clock,
        debug_hook: DebugHook | None = None,
        tick_hook: Callable[[], None] | None = None,
    ) -> None:
        super().__init__(name="processing", daemon=True)
        self._cfg = config
        self._svc = config.service
        self._capture = capture
        self._pipeline = pipeline
        self._sink = sink
        self._recorder = recorder
        self._notifier = notifier
        self._clock = clock
        self._debug_hook = debug_hook
        # Called on this thread between frames (the field page's snapshot; it rate-limits itself).
        self._tick_hook = tick_hook
        self._stop_event = threading.Event()
        self._lock = threading.Lock()
        self._events: collections.deque[CaptureStats] = collections.deque(maxlen=64)
        self.counters = LoopCounters()
        self._window: dict[str, list[int]] = {s: [] for s in STAGES}
        self._window_start_ns = clock.monotonic_ns()
        self._window_frames = 0
        self._fps = 0.0
        self._fps_frames = 0
        self._fps_start_ns = self._window_start_ns
        self._target_state = "none"
        self._link = LinkState(False, detail="starting")
        self._mode: str | None = None
        self._active = config.service.activation == "always"
        self._ready = False
        self._last_status_ns = 0
        self._last_error = ""
        self.ready_at_ns: int | None = None
        self._fail_streak = 0
        self._failing_since_ns: int | None = None
        self.all_failing = False
        # [landing] pad_file: the pad to land on, switched while flying (read after the frame).
        landing = config.landing
        self._pad_watcher = (
            PadFileWatcher(landing.pad_file, pipeline.pads) if landing is not None and landing.pad_file else None
        )

    # -- called from other threads ------------------------------------------------------------
    def on_camera_state(self, stats: CaptureStats) -> None:
        """Capture-thread callback; the change is handled on this thread (the sink is ours)."""
        self._events.append(stats)

    def stop(self) -> None:
        self._stop_event.set()

    def snapshot(self) -> LoopSnapshot:
        with self._lock:
            # The last 300 without copying all 10000, and their median without numpy: this runs
            # under the lock every frame takes (twice a second with the field page on).
            lat = list(itertools.islice(reversed(self.counters.latency_total_ns), 300))
            c = self.counters
            return LoopSnapshot(
                self._fps,
                statistics.median(lat) / 1e6 if lat else float("nan"),
                self._target_state,
                self._capture.stats().state,
                self._link_word(),
                self._mode,
                self._active,
                self._ready,
                c.sent,
                c.with_pose,
                c.stale_dropped,
                c.late_not_sent,
                c.processed,
                c.errors,
            )

    @property
    def link(self) -> LinkState:
        """The link's last state (replaced whole on this thread; read it from a tick hook)."""
        return self._link

    # -- this thread --------------------------------------------------------------------------
    def _link_word(self) -> str:
        if not self._link.connected:
            return "down"
        return "up" if self._link.autopilot_seen else "no-autopilot"

    def _status_line(self) -> str:
        lat = list(self.counters.latency_total_ns)[-300:]
        p50, p90, _p99, _mx = percentiles_ms(lat)
        mode = self._mode or "?"
        word = "active" if self._active else "idle"
        latency = f"latency_p50={p50:.1f}ms p90={p90:.1f}ms" if lat else "latency=-"
        return (
            f"{word} fps={self._fps:.1f} {latency} "
            f"target={self._target_state} camera={self._capture.stats().state} link={self._link_word()} "
            f"mode={mode} sent={self.counters.sent}"
            + (f" errors={self.counters.errors}" if self.counters.errors else "")
        )

    def _handle_camera_events(self) -> None:
        while self._events:
            stats = self._events.popleft()
            if stats.state == "lost":
                log.warning("camera lost: %s (retrying)", stats.detail)
                self._sink.statustext("LT: camera lost", MAV_SEVERITY_WARNING)
                if self._target_state == "found":
                    log.warning("target lost (camera lost)")
                self._target_state = "lost"
            elif stats.state == "streaming":
                if stats.losses:
                    log.warning("camera back: %s", stats.detail)
                    self._sink.statustext("LT: camera back", MAV_SEVERITY_INFO)
                else:
                    log.info("camera streaming: %s", stats.detail)
            elif stats.state == "ended":
                log.warning("camera source ended: %s", stats.detail)
                self._sink.statustext("LT: camera ended", MAV_SEVERITY_WARNING)

    def _update_link(self, now_ns: int) -> None:
        try:
            link = self._sink.poll(now_ns)
        except Exception:  # the sink promises not to raise; if it does, the loop must live on
            log.exception("link poll failed")
            return
        old = self._link
        if link.connected != old.connected:
            if link.connected:
                log.warning("link up: %s", link.detail)
            else:
                log.warning("link lost: %s", link.detail)
        if link.autopilot_seen != old.autopilot_seen:
            log.warning("autopilot %s", "seen" if link.autopilot_seen else "lost (no heartbeat)")
        self._link = link
        mode = None
        if link.autopilot_seen and link.autopilot is not None and link.custom_mode is not None:
            mode = mode_name(link.autopilot, link.mav_type or 0, link.custom_mode)
        if mode != self._mode:
            log.info("flight mode: %s", mode or "unknown")
            self._mode = mode
        active = self._svc.activation == "always" or is_active_mode(mode, self._svc.active_modes)
        if active != self._active:
            log.warning("%s (flight mode %s)", "active" if active else "idle", mode or "unknown")
            self._active = active
        if self._recorder is not None:
            self._recorder.set_active(active)

    def _set_target_state(self, result: FrameResult) -> None:
        state = "found" if result.target is not None else "lost"
        if state != self._target_state:
            if state == "found":
                log.warning("target found (markers %s)", list(result.board_marker_ids))
            elif self._target_state == "found":
                log.warning("target lost%s", f" ({result.rejected_reason})" if result.rejected_reason else "")
            self._target_state = state

    def _feed_watchdog(self, now_ns: int) -> None:
        cs = self._capture.stats()
        flowing = cs.last_frame_ns is not None and now_ns - cs.last_frame_ns < FRAME_FLOW_TIMEOUT_NS
        retrying = (
            cs.state == "lost"
            and cs.lost_since_ns is not None
            and now_ns - cs.lost_since_ns < self._svc.camera_lost_restart_s * 1e9
        )
        if (flowing or retrying) and not self.all_failing:
            self._notifier.watchdog(now_ns)

    def _frame_outcome(self, ok: bool, now_ns: int, error: str = "") -> None:
        """Track whether every frame fails; the change is logged once, each way."""
        if ok:
            self._fail_streak, self._failing_since_ns = 0, None
            if self.all_failing:
                self.all_failing = False
                log.warning("frames are processed again: feeding the watchdog again")
            return
        self._fail_streak += 1
        if self._failing_since_ns is None:
            self._failing_since_ns = now_ns
        if (
            not self.all_failing
            and self._fail_streak >= ALL_FAILING_FRAMES
            and now_ns - self._failing_since_ns >= ALL_FAILING_NS
        ):
            self.all_failing = True
            log.error(
                "every frame fails (%d in a row, last: %s): no longer feeding the watchdog",
                self._fail_streak, error,
            )  # fmt: skip

    def _tick(self, now_ns: int) -> None:
        if self._pad_watcher is not None:
            self._pad_watcher.poll(now_ns / 1e9)
        if not self._ready and self._link.connected and self._capture.stats().frames > 0:
            self._ready = True
            self.ready_at_ns = now_ns
            self._notifier.ready(self._status_line())
            log.warning("ready: %s", self._status_line())
        self._feed_watchdog(now_ns)
        if now_ns - self._fps_start_ns >= 1_000_000_000:
            with self._lock:
                self._fps = self._fps_frames * 1e9 / (now_ns - self._fps_start_ns)
            self._fps_frames, self._fps_start_ns = 0, now_ns
        if now_ns - self._last_status_ns >= self._svc.status_interval_s * 1e9:
            self._last_status_ns = now_ns
            if self._ready:
                self._notifier.status(self._status_line())
            else:  # systemctl status shows what the start is waiting for
                cs = self._capture.stats()
                self._notifier.status(
                    f"starting: camera={cs.state} link={self._link_word()} {cs.detail}"[:200]
                )
        if now_ns - self._window_start_ns >= self._svc.stats_interval_s * 1e9:
            self._log_window(now_ns)
        if self._tick_hook is not None:
            self._tick_hook()

    def _log_window(self, now_ns: int) -> None:
        parts = []
        for stage in STAGES:
            p50, p90, p99, mx = percentiles_ms(self._window[stage])
            parts.append(f"{stage} p50={p50:.2f} p90={p90:.2f} p99={p99:.2f} max={mx:.2f}")
        c = self.counters
        cs = self._capture.stats()
        log.info(
            "latency ms over %d frames: %s | sent=%d stale=%d late=%d capture_stale=%d corrupt=%d errors=%d",
            self._window_frames, "; ".join(parts), c.sent, c.stale_dropped, c.late_not_sent,
            cs.stale_dropped, cs.corrupt, c.errors,
        )  # fmt: skip
        self._window = {s: [] for s in STAGES}
        self._window_frames = 0
        self._window_start_ns = now_ns

    def _process(self, frame: Frame, t_start: int) -> None:
        max_age_ms = self._cfg.mavlink.max_frame_age_ms
        c = self.counters
        if too_old(frame.t_capture_ns, t_start, max_age_ms):
            with self._lock:
                c.stale_dropped += 1
            return
        if not self._active:
            with self._lock:
                c.idle += 1
            if self._recorder is not None:
                self._recorder.add_frame(frame, None, False)
            return
        # The pipeline resets itself after a gap in the frames it is given (or a clock step
        # back), the same rule as replay's: a recording replays to exactly the poses found live.
        try:
            result = self._pipeline.process(frame)
        except InputError as exc:  # a frame of the wrong size, for one
            with self._lock:
                c.errors += 1
            if str(exc) != self._last_error:
                log.error("frame %d skipped: %s", frame.seq, exc)
                self._last_error = str(exc)
            self._frame_outcome(False, self._clock.monotonic_ns(), str(exc))
            return
        self._frame_outcome(True, self._clock.monotonic_ns())
        t_detected = self._clock.monotonic_ns()
        sent = False
        t_sent = t_detected
        if result.target is not None:
            if too_old(frame.t_capture_ns, t_detected, max_age_ms):
                with self._lock:
                    c.late_not_sent += 1
            else:
                sent = self._sink.submit(result, t_detected)
                t_sent = self._clock.monotonic_ns()
        timing = FrameTiming(t_start - frame.t_capture_ns, t_detected - t_start, t_sent - t_detected,
                             t_sent - frame.t_capture_ns)  # fmt: skip
        with self._lock:
            c.processed += 1
            c.with_pose += int(result.target is not None)
            c.sent += int(sent)
            if sent:
                c.latency_total_ns.append(timing.total_ns)
        self._window["wait"].append(timing.wait_ns)
        self._window["detect_pose"].append(timing.detect_pose_ns)
        if sent:
            self._window["send"].append(timing.send_ns)
            self._window["total"].append(timing.total_ns)
        self._window_frames += 1
        self._set_target_state(result)
        if self._recorder is not None:
            self._recorder.add_frame(frame, result, sent, timing.total_ns if sent else None)
        if self._debug_hook is not None:
            self._debug_hook(frame, result, timing)

    def run(self) -> None:
        try:
            while not self._stop_event.is_set():
                frame = self._capture.slot.take(0.05)
                if frame is not None:
                    # The frame first: servicing the link (reading, heartbeats) waits until the
                    # LANDING_TARGET is out, so it never adds to the latency.
                    with self._lock:
                        self.counters.frames_in += 1
                    self._fps_frames += 1
                    try:
                        self._process(frame, self._clock.monotonic_ns())
                    except Exception as exc:  # one bad frame must not end the flight's service
                        with self._lock:
                            self.counters.errors += 1
                        text = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
                        if text != self._last_error:  # the traceback once per distinct error
                            log.exception("frame %d failed", frame.seq)
                            self._last_error = text
                        self._frame_outcome(False, self._clock.monotonic_ns(), text)
                self._handle_camera_events()
                self._update_link(self._clock.monotonic_ns())
                self._tick(self._clock.monotonic_ns())
        finally:
            self._log_window(self._clock.monotonic_ns())
