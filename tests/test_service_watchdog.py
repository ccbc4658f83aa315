"""A camera that hangs (no error, no frames) must stop the watchdog, so systemd restarts us."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import numpy as np

from landing_target.clock import SystemClock
from landing_target.config import load_config
from landing_target.pipeline import Pipeline
from landing_target.service.capture import CaptureThread
from landing_target.service.link import MavlinkSink
from landing_target.service.loop import ProcessingLoop
from landing_target.service.notify import Notifier
from landing_target.types import Frame
from tests.service_util import NotifyListener, write_config


class HangingCamera:
    """Delivers ``n`` frames at 50 Hz, then blocks in read() the way a wedged driver does."""

    name = "hanging"
    fps = 50.0

    def __init__(self, n: int, release: threading.Event) -> None:
        self._n = n
        self._release = release
        self._seq = 0

    def read(self) -> Frame:
        if self._seq >= self._n:
            self._release.wait()
        time.sleep(0.02)
        self._seq += 1
        return Frame(np.zeros((720, 1280), np.uint8), time.monotonic_ns(), self._seq)

    def close(self) -> None:
        pass


def test_watchdog_stops_when_frames_stop(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a UDP port nobody reads
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = load_config(write_config(tmp_path, tmp_path, f"udpout:127.0.0.1:{port}"))
    listener = NotifyListener.bind(path=tmp_path / "notify")
    release = threading.Event()
    clock = SystemClock()
    notifier = Notifier({"NOTIFY_SOCKET": listener.address, "WATCHDOG_USEC": "300000"})
    sink = MavlinkSink(config, clock)
    capture = CaptureThread(lambda stop: HangingCamera(25, release), clock)
    loop = ProcessingLoop(config, capture, Pipeline(config), sink, None, notifier, clock)
    loop.start()
    capture.start()
    try:
        time.sleep(0.4)
        assert listener.with_field("WATCHDOG=1"), "fed while frames flow"
        time.sleep(2.5)  # the camera has been hung for about 2 s
        t_check = time.monotonic()
        late = [t for t, _ in listener.with_field("WATCHDOG=1") if t > t_check - 0.8]
        assert late == [], "no WATCHDOG=1 once frames stopped: systemd will restart the service"
        assert loop.is_alive() and capture.stats().state == "streaming"
    finally:
        loop.stop()
        capture.stop()
        release.set()
        loop.join(1.0)
        capture.join(1.0)
        sink.close()
        notifier.close()
        listener.close()
    assert listener.first("READY=1", 0.1) is not None
