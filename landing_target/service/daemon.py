"""The daemon: wires camera, pipeline, link, recorder, notifier and debug stream, and runs them
until told to stop.

Threads: capture (camera -> newest-frame slot), processing (slot -> pipeline -> link), recorder
(disk), optionally the debug HTTP server; the calling thread only waits for signals. Stopping
takes well under 2 s: every thread waits on events with short timeouts.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from landing_target.camera.live import LiveSource, SourceSpec, check_source, open_live_source
from landing_target.clock import Clock, SystemClock
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.pipeline import Pipeline
from landing_target.service.capture import CaptureThread
from landing_target.service.link import open_sink
from landing_target.service.loop import LoopSnapshot, ProcessingLoop
from landing_target.service.notify import Notifier
from landing_target.service.recorder import Recorder
from landing_target.service.selfcheck import check_pipeline
from landing_target.service.sink import TargetSink

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSummary:
    snapshot: LoopSnapshot
    camera_frames: int
    camera_stale_dropped: int
    camera_corrupt: int
    camera_losses: int
    recorded_frames: int
    failed: bool = False  # ended by an internal failure, not by a stop request


SinkFactory = Callable[[Config, Clock, Callable[[bytes, bool], None] | None], TargetSink]


class Daemon:
    """One run of the service. Construct (validates what can be validated: ConfigError), then
    :meth:`run` until ``stop`` is set."""

    def __init__(
        self,
        config: Config,
        clock: Clock | None = None,
        environ: Mapping[str, str] | None = None,
        sink_factory: SinkFactory | None = None,
    ) -> None:
        self.config = config
        self.clock = clock or SystemClock()
        self._environ = environ
        self.spec: SourceSpec = check_source(config.camera, config.file)
        self._sink_factory = sink_factory or open_sink
        # Fails here, before anything starts, if mavlink.url is missing or malformed.
        self.recorder: Recorder | None = (
            Recorder(config, config.camera.fps) if config.recording.mode != "never" else None
        )
        hook = self.recorder.add_packet if self.recorder is not None else None
        self.sink = self._sink_factory(config, self.clock, hook)
        # One frame through the pipeline before anything starts (ConfigError: exit 2, no READY).
        try:
            check_pipeline(config)
        except ConfigError:
            self.sink.close()
            raise
        self.loop: ProcessingLoop | None = None
        self.capture: CaptureThread | None = None

    def _open_camera(self, stop: threading.Event) -> LiveSource:
        return open_live_source(self.config.camera, self.spec, self.clock, sleep=stop.wait)

    def run(self, stop: threading.Event, hup: threading.Event | None = None,
            on_hup: Callable[[], None] | None = None) -> RunSummary:  # fmt: skip
        notifier = Notifier(self._environ)
        pipeline = Pipeline(self.config)
        sender = getattr(self.sink, "sender", None)  # the MAVLink sink's: answers the pad command
        if sender is not None and len(self.config.pad_set.pads) > 1:
            sender.attach_pads(pipeline.pads)
        debug = None
        svc = self.config.service
        if svc.debug_stream_port:
            from landing_target.service.debug_stream import DebugStream

            try:
                debug = DebugStream(self.config, svc.debug_stream_host, svc.debug_stream_port)
            except OSError as exc:
                raise ConfigError(
                    str(self.config.file),
                    "service.debug_stream_port",
                    f"cannot listen on {svc.debug_stream_host}:{svc.debug_stream_port} ({exc.strerror})",
                ) from exc
        capture = CaptureThread(
            self._open_camera,
            self.clock,
            self.config.service.camera_retry_max_s,
            on_state=lambda s: loop.on_camera_state(s),
        )
        loop = ProcessingLoop(
            self.config, capture, pipeline, self.sink, self.recorder, notifier, self.clock,
            debug.publish if debug is not None else None,
        )  # fmt: skip
        self.loop, self.capture = loop, capture
        if self.recorder is not None:
            self.recorder.start()
        if debug is not None:
            debug.start()
        loop.start()
        capture.start()
        log.info("running: camera %s, link %s", self.config.camera.source, self.config.mavlink.url)
        failed = False
        try:
            while not stop.wait(0.1):
                if hup is not None and hup.is_set():
                    hup.clear()
                    if on_hup is not None:
                        on_hup()
                    log.warning("SIGHUP: log reopened; starting a new recording folder")
                    if self.recorder is not None:
                        self.recorder.reopen()
                if not loop.is_alive():
                    log.error("processing thread ended unexpectedly")
                    failed = True
                    break
        finally:
            notifier.stopping()
            loop.stop()
            capture.stop()
            loop.join(1.0)
            capture.join(0.5)
            if self.recorder is not None:
                self.recorder.stop()
                self.recorder.join(1.0)
            try:
                self.sink.close()
            except Exception as exc:
                log.warning("closing the link: %s", exc)
            if debug is not None:
                debug.close()
            notifier.close()
        cs = capture.stats()
        rs = self.recorder.stats() if self.recorder is not None else None
        summary = RunSummary(
            loop.snapshot(),
            cs.frames,
            cs.stale_dropped,
            cs.corrupt,
            cs.losses,
            rs.frames_written if rs else 0,
            failed,
        )
        log.warning(
            "stopped: %d frames, %d with a pose, %d LANDING_TARGET sent, %d stale dropped, %d corrupt, "
            "%d camera losses, %d frames recorded",
            summary.camera_frames, summary.snapshot.with_pose, summary.snapshot.sent,
            summary.snapshot.stale_dropped + summary.camera_stale_dropped, summary.camera_corrupt,
            summary.camera_losses, summary.recorded_frames,
        )  # fmt: skip
        return summary
