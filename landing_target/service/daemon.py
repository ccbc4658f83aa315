"""The daemon: wires camera, pipeline, link, recorder, notifier and debug stream, and runs them
until told to stop.

Threads: capture (camera -> newest-frame slot), processing (slot -> pipeline -> link), recorder
(disk), optionally the frame encoder with the debug HTTP server and the field page's server;
the calling thread only waits for signals. Stopping
takes well under 2 s: every thread waits on events with short timeouts.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from landing_target.camera.live import LiveSource, SourceSpec, check_source, open_live_source
from landing_target.clock import Clock, SystemClock
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.pipeline import Pipeline
from landing_target.service.capture import CaptureThread
from landing_target.service.link import open_sink
from landing_target.service.loop import DebugHook, FrameTiming, LoopSnapshot, ProcessingLoop
from landing_target.service.notify import Notifier
from landing_target.service.recorder import Recorder
from landing_target.service.selfcheck import check_pipeline
from landing_target.service.sink import TargetSink
from landing_target.types import Frame, FrameResult

if TYPE_CHECKING:
    from landing_target.service.debug_stream import FramePublisher
    from landing_target.service.web import WebServer

log = logging.getLogger(__name__)


def _both(first: DebugHook, second: DebugHook) -> DebugHook:
    def hook(frame: Frame, result: FrameResult | None, timing: FrameTiming | None) -> None:
        first(frame, result, timing)
        second(frame, result, timing)

    return hook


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
        self._web_token: bytes | None = None
        if config.service.web_port and config.service.web_token_file is not None:
            from landing_target.service.web.token import load_token

            try:
                self._web_token = load_token(config.service.web_token_file)
            except ConfigError:
                self.sink.close()
                raise

    def _open_camera(self, stop: threading.Event) -> LiveSource:
        return open_live_source(self.config.camera, self.spec, self.clock, sleep=stop.wait)

    def _open_web(self, frames: FramePublisher | None) -> WebServer:
        """The field page (``[service] web_port``): bound here, so a taken port is a ConfigError."""
        from landing_target.service.web import WebServer
        from landing_target.service.web.logbuffer import LogBuffer
        from landing_target.service.web.status import StatusBoard

        assert frames is not None
        svc = self.config.service
        logs = LogBuffer()
        try:
            web = WebServer(self.config, svc.web_host, svc.web_port, StatusBoard(fps_expected=self.config.camera.fps),
                            frames, logs, self._web_token)  # fmt: skip
        except OSError as exc:
            raise ConfigError(
                str(self.config.file), "service.web_port",
                f"cannot listen on {svc.web_host}:{svc.web_port} ({exc.strerror})",
            ) from exc  # fmt: skip
        logging.getLogger().addHandler(logs)
        return web

    def run(self, stop: threading.Event, hup: threading.Event | None = None,
            on_hup: Callable[[], None] | None = None) -> RunSummary:  # fmt: skip
        notifier = Notifier(self._environ)
        pipeline = Pipeline(self.config)
        sender = getattr(self.sink, "sender", None)  # the MAVLink sink's: answers the pad command
        if sender is not None and len(self.config.pad_set.pads) > 1:
            sender.attach_pads(pipeline.pads)
        debug = None
        svc = self.config.service
        frames = None
        if svc.debug_stream_port or svc.web_port:
            from landing_target.service.debug_stream import FramePublisher

            # One encoder for the debug stream and the page; the page's view is at most 640 px
            # wide (a phone's screen; a quarter of the encoding time of a 1280 px frame).
            frames = FramePublisher(self.config, max_width_px=640 if svc.web_port else None)
        if svc.debug_stream_port:
            from landing_target.service.debug_stream import DebugStream

            try:
                debug = DebugStream(self.config, svc.debug_stream_host, svc.debug_stream_port, publisher=frames)
            except OSError as exc:
                raise ConfigError(
                    str(self.config.file),
                    "service.debug_stream_port",
                    f"cannot listen on {svc.debug_stream_host}:{svc.debug_stream_port} ({exc.strerror})",
                ) from exc
        web = self._open_web(frames) if svc.web_port else None
        capture = CaptureThread(
            self._open_camera,
            self.clock,
            self.config.service.camera_retry_max_s,
            on_state=lambda s: loop.on_camera_state(s),
        )
        hook: DebugHook | None = frames.publish if frames is not None else None
        if web is not None:
            assert hook is not None
            hook = _both(hook, web.board.on_frame)
        loop = ProcessingLoop(
            self.config, capture, pipeline, self.sink, self.recorder, notifier, self.clock,
            hook, web.board.on_tick if web is not None else None,
        )  # fmt: skip
        if web is not None:
            web.board.attach(loop, capture, self.sink)
        self.loop, self.capture = loop, capture
        if self.recorder is not None:
            self.recorder.start()
        if debug is not None:
            debug.start()
        if web is not None:
            web.start()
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
            if web is not None:
                web.close()
                if web.logs is not None:
                    logging.getLogger().removeHandler(web.logs)
            if frames is not None:
                frames.close()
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
