"""An annotated MJPEG-over-HTTP stream for tuning at the field (127.0.0.1 by default).

Open ``http://HOST:PORT/`` in a browser (through ``ssh -L`` to the Pi). Frames are annotated
with the detected markers and their ids, the board's pose axes and the latency. Nothing is
drawn or encoded while no client is connected, and at most ``max_fps`` frames a second are
encoded, so the stream costs nothing in flight.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from landing_target.config.model import Config
from landing_target.types import Frame, FrameResult

log = logging.getLogger(__name__)

BOUNDARY = "landingtargetframe"
# At most this many connections at once (each is a thread); more are answered 503 and closed
# on the accepting thread. A connection that sends no request, or stops reading the stream, for
# IDLE_TIMEOUT_S is dropped.
MAX_CLIENTS = 4
IDLE_TIMEOUT_S = 5.0


class _BoundedServer(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    request_queue_size = 64

    def __init__(self, address: tuple[str, int], handler: Any, max_clients: int) -> None:
        self._slots = threading.BoundedSemaphore(max_clients)
        self.refused = 0
        super().__init__(address, handler)

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(blocking=False):
            self.refused += 1
            try:
                request.settimeout(0.2)
                request.sendall(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\n\r\n")
            except OSError:
                pass
            self.shutdown_request(request)
            return
        try:
            super().process_request(request, client_address)
        except Exception:
            self._slots.release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


def annotate(
    frame: Frame, result: FrameResult | None, latency_ms: float | None, config: Config
) -> np.ndarray:
    """The frame in colour with markers, pose axes and latency drawn on it (pure)."""
    img = cv2.cvtColor(frame.image, cv2.COLOR_GRAY2BGR)
    if result is not None:
        for det in result.detections:
            on_board = det.marker_id in result.board_marker_ids
            color = (0, 220, 0) if on_board else (0, 140, 255)
            pts = np.round(det.corners_px).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], True, color, 2)
            c0 = tuple(int(v) for v in det.corners_px[0])
            cv2.circle(img, c0, 4, (0, 0, 255), -1)
            cv2.putText(img, str(det.marker_id), c0, cv2.FONT_HERSHEY_SIMPLEX, 0.7, color, 2)
        cam = config.camera.model
        if (
            result.pose is not None
            and cam.lens == "pinhole"
            and (cam.width_px, cam.height_px)
            in (
                (frame.width_px, frame.height_px),
                (0, 0),
            )
        ):
            logo = config.board.logo
            size = max([m.size_m for m in config.board.markers] + ([logo.size_m / 2] if logo else []))
            cv2.drawFrameAxes(
                img, cam.camera_matrix, cam.dist_coeffs, result.pose.rvec, result.pose.tvec_m, size, 3
            )
    lines = [f"frame {frame.seq}"]
    if latency_ms is not None:
        lines.append(f"latency {latency_ms:.1f} ms")
    if result is not None and result.target is not None:
        t = result.target
        ax, ay = np.degrees(t.angle_x_rad), np.degrees(t.angle_y_rad)
        lines.append(f"dist {t.distance_m:.2f} m  ax {ax:+.1f}  ay {ay:+.1f} deg")
    elif result is not None and result.rejected_reason:
        lines.append(f"rejected: {result.rejected_reason}")
    for i, text in enumerate(lines):
        cv2.putText(img, text, (10, 28 + 26 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 0), 2)
    return img


class DebugStream:
    def __init__(
        self,
        config: Config,
        host: str,
        port: int,
        max_fps: float = 10.0,
        max_clients: int = MAX_CLIENTS,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
    ) -> None:
        self._config = config
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._version = 0
        self._clients = 0
        self._min_period_ns = int(1e9 / max_fps)
        self._last_ns = 0
        self._closed = False
        stream = self

        class Handler(BaseHTTPRequestHandler):
            timeout = idle_timeout_s  # the socket's timeout: reading the request and every write

            def log_message(self, format: str, *args: Any) -> None:
                log.debug("debug stream: " + format, *args)

            def do_GET(self) -> None:
                if self.path not in ("/", "/stream.mjpg"):
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                stream._serve(self)

        self._server = _BoundedServer((host, port), Handler, max_clients)
        self.address = self._server.server_address
        self._thread = threading.Thread(target=self._server.serve_forever, name="debug-http", daemon=True)

    def start(self) -> None:
        self._thread.start()
        host = str(self.address[0])
        log.warning("debug stream on http://%s:%d/", host, self.address[1])
        if not (host.startswith("127.") or host in ("::1", "localhost")):
            log.warning(
                "the debug stream listens beyond this machine (%s): anyone on that network sees it", host
            )

    def _serve(self, handler: BaseHTTPRequestHandler) -> None:
        with self._cond:
            self._clients += 1
            seen = self._version
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(functools.partial(self._changed, seen), timeout=1.0)
                    if self._closed:
                        return
                    if self._version == seen or self._jpeg is None:
                        continue
                    seen, jpeg = self._version, self._jpeg
                head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                handler.wfile.write(head.encode() + jpeg + b"\r\n")
                handler.wfile.flush()
        except OSError:
            return
        finally:
            with self._cond:
                self._clients -= 1

    def _changed(self, seen: int) -> bool:
        return self._version != seen or self._closed

    def publish(self, frame: Frame, result: FrameResult | None, timing: Any) -> None:
        if self._clients == 0:
            return
        now = time.monotonic_ns()
        if now - self._last_ns < self._min_period_ns:
            return
        self._last_ns = now
        latency = timing.total_ns / 1e6 if timing is not None else None
        ok, buf = cv2.imencode(
            ".jpg", annotate(frame, result, latency, self._config), [cv2.IMWRITE_JPEG_QUALITY, 75]
        )
        if not ok:
            return
        with self._cond:
            self._jpeg = buf.tobytes()
            self._version += 1
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._server.shutdown()
        self._server.server_close()
