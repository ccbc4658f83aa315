"""The capture thread: reads the camera as fast as it delivers and keeps only the newest frame.

There is no queue to grow. A frame the processing thread did not take before the next one
arrived is dropped and counted as stale. A lost camera is reopened with exponential back-off
capped at ``retry_max_s``, so a camera that comes back is streaming again within that time.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

from landing_target.camera.live import CameraLost, CorruptFrame, LiveSource, SourceEnded
from landing_target.clock import Clock
from landing_target.types import Frame

log = logging.getLogger(__name__)

CameraState = Literal["starting", "streaming", "lost", "ended", "stopped"]

Opener = Callable[[threading.Event], LiveSource]


class LatestFrame:
    """A one-frame mailbox: ``put`` replaces, ``take`` waits for a frame not taken yet."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._frame: Frame | None = None

    def put(self, frame: Frame) -> bool:
        """Store the frame; True when it replaced one nobody took (a stale drop)."""
        with self._cond:
            replaced = self._frame is not None
            self._frame = frame
            self._cond.notify()
        return replaced

    def take(self, timeout_s: float) -> Frame | None:
        with self._cond:
            if self._frame is None:
                self._cond.wait(timeout_s)
            frame, self._frame = self._frame, None
        return frame

    def pending(self) -> int:
        with self._cond:
            return 0 if self._frame is None else 1


@dataclass(frozen=True)
class CaptureStats:
    state: CameraState
    frames: int
    stale_dropped: int
    corrupt: int
    losses: int
    open_attempts: int
    last_frame_ns: int | None
    lost_since_ns: int | None
    detail: str


class CaptureThread(threading.Thread):
    """Owns the camera. Frames get a run-wide increasing ``seq`` (a reopened camera restarts
    its own count); ``on_state(stats)`` is called once per state change."""

    def __init__(
        self,
        opener: Opener,
        clock: Clock,
        retry_max_s: float = 1.0,
        on_state: Callable[[CaptureStats], None] | None = None,
    ) -> None:
        super().__init__(name="capture", daemon=True)
        self.slot = LatestFrame()
        self._opener = opener
        self._clock = clock
        self._retry_max_s = retry_max_s
        self._on_state = on_state
        self._stop_event = threading.Event()
        self._lock = threading.Lock()
        self._state: CameraState = "starting"
        self._detail = ""
        self._frames = 0
        self._stale = 0
        self._corrupt = 0
        self._losses = 0
        self._attempts = 0
        self._last_frame_ns: int | None = None
        self._lost_since_ns: int | None = None
        self._source: LiveSource | None = None

    def stats(self) -> CaptureStats:
        with self._lock:
            return CaptureStats(
                self._state,
                self._frames,
                self._stale,
                self._corrupt,
                self._losses,
                self._attempts,
                self._last_frame_ns,
                self._lost_since_ns,
                self._detail,
            )

    def stop(self) -> None:
        self._stop_event.set()

    def _set_state(self, state: CameraState, detail: str) -> None:
        with self._lock:
            if state == self._state:
                self._detail = detail
                return
            if state == "lost":
                self._losses += 1
                self._lost_since_ns = self._clock.monotonic_ns()
            elif state == "streaming":
                self._lost_since_ns = None
            self._state, self._detail = state, detail
        if self._on_state is not None:
            self._on_state(self.stats())

    def _close_source(self) -> None:
        if self._source is not None:
            try:
                self._source.close()
            except Exception as exc:  # closing a dead device may fail; it is gone either way
                log.debug("closing camera: %s", exc)
            self._source = None

    def run(self) -> None:
        backoff_s = 0.05
        seq = 0
        try:
            while not self._stop_event.is_set():
                if self._source is None:
                    with self._lock:
                        self._attempts += 1
                    try:
                        self._source = self._opener(self._stop_event)
                    except CameraLost as exc:
                        self._set_state("lost", str(exc))
                        self._stop_event.wait(backoff_s)
                        backoff_s = min(backoff_s * 2, self._retry_max_s)
                        continue
                try:
                    frame = self._source.read()
                except CorruptFrame as exc:
                    with self._lock:
                        self._corrupt += 1
                    log.debug("corrupt frame skipped: %s", exc)
                    continue
                except SourceEnded as exc:
                    self._set_state("ended", str(exc))
                    break
                except CameraLost as exc:
                    self._close_source()
                    self._set_state("lost", str(exc))
                    continue
                except Exception as exc:  # a driver error we do not know: treat as a lost camera
                    log.exception("camera read failed")
                    self._close_source()
                    self._set_state("lost", f"{type(exc).__name__}: {exc}")
                    continue
                if self._stop_event.is_set():
                    break
                backoff_s = 0.05
                seq += 1
                frame = replace(frame, seq=seq)
                stale = self.slot.put(frame)
                with self._lock:
                    self._frames += 1
                    self._stale += int(stale)
                    self._last_frame_ns = frame.t_capture_ns
                if self._state != "streaming":
                    self._set_state("streaming", self._source.name)
        finally:
            self._close_source()
            if self._state != "ended":
                self._set_state("stopped", "")
