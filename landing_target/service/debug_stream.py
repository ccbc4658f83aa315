"""An annotated MJPEG-over-HTTP stream for tuning at the field (127.0.0.1 by default).

Open ``http://HOST:PORT/`` in a browser (through ``ssh -L`` to the Pi). Frames are annotated
with the detected markers and their ids, the board's pose axes and the latency. Nothing is
drawn or encoded while no client is connected, and at most ``max_fps`` frames a second are
encoded, on a thread of their own (:class:`FramePublisher`, shared with the field page), so
the stream costs the pipeline one attribute store per frame.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import cv2
import numpy as np

from landing_target.config.model import Config
from landing_target.service.thread_priority import lower_this_thread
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

    def serve_in_background(self) -> None:
        """The server thread's target: below the pipeline's priority, as are the request
        threads it starts (they inherit it)."""
        lower_this_thread()
        self.serve_forever()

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
    frame: Frame, result: FrameResult | None, latency_ms: float | None, config: Config, shrink: int = 1
) -> np.ndarray:
    """The frame in colour with markers, pose axes, the target point and latency drawn on it (pure),
    ``shrink`` times smaller than the frame (an integer: OpenCV's fast area-averaging path)."""
    gray: np.ndarray = frame.image
    if shrink > 1:
        h, w = gray.shape[:2]
        gray = cv2.resize(gray, (max(1, w // shrink), max(1, h // shrink)), interpolation=cv2.INTER_AREA)
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    k = 1.0 / shrink
    thick = 2  # two pixels at any size: one-pixel colour lines blur away in JPEG chroma
    font = 0.7 if shrink == 1 else 0.5
    if result is not None:
        for det in result.detections:
            on_board = det.marker_id in result.board_marker_ids
            color = (0, 220, 0) if on_board else (0, 140, 255)
            pts = np.round(np.asarray(det.corners_px) * k).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], True, color, thick)
            c0 = (int(pts[0, 0, 0]), int(pts[0, 0, 1]))
            cv2.circle(img, c0, 4 // shrink + 1, (0, 0, 255), -1)
            cv2.putText(img, str(det.marker_id), c0, cv2.FONT_HERSHEY_SIMPLEX, font, color, thick)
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
            # The board's axes (x red, y green, z blue), projected here rather than by
            # cv2.drawFrameAxes, which logs a warning whenever an end leaves the frame.
            logo = config.board.logo
            size = max([m.size_m for m in config.board.markers] + ([logo.size_m / 2] if logo else []))
            ends = np.array([[0, 0, 0], [size, 0, 0], [0, size, 0], [0, 0, size]], np.float64)
            proj, _ = cv2.projectPoints(ends, result.pose.rvec, result.pose.tvec_m, cam.camera_matrix, cam.dist_coeffs)
            p = np.clip(np.asarray(proj).reshape(4, 2) * k, -10_000, 10_000).round().astype(int)
            for i, color in ((1, (0, 0, 255)), (2, (0, 255, 0)), (3, (255, 0, 0))):
                cv2.line(img, (int(p[0, 0]), int(p[0, 1])), (int(p[i, 0]), int(p[i, 1])), color, thick + 1)
        if result.target is not None and cam.lens == "pinhole" and float(result.target.camera_xyz_m[2]) > 0:
            # The landing point sent (the filtered target), as a magenta cross in a ring.
            proj, _ = cv2.projectPoints(
                np.asarray(result.target.camera_xyz_m, np.float64).reshape(1, 1, 3),
                np.zeros(3), np.zeros(3), cam.camera_matrix, cam.dist_coeffs,
            )  # fmt: skip
            x, y = (int(round(float(v) * k)) for v in np.asarray(proj).reshape(2))
            if -10_000 < x < 10_000 and -10_000 < y < 10_000:
                cv2.drawMarker(img, (x, y), (255, 0, 255), cv2.MARKER_CROSS, 28 // shrink + 6, thick)
                cv2.circle(img, (x, y), 16 // shrink + 4, (255, 0, 255), thick)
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
        step = 26 if shrink == 1 else 17
        cv2.putText(img, text, (8, step + 2 + step * i), cv2.FONT_HERSHEY_SIMPLEX, font, (255, 255, 0), thick)
    return img


class FramePublisher:
    """The latest annotated JPEG, for any number of HTTP readers (this stream, the field page).

    The processing thread only hands over references (:meth:`publish`: one attribute store, no
    lock, no drawing, no encoding): a thread of its own draws and encodes at most ``max_fps``
    frames a second, and only while someone watches (a stream reader, or a still frame asked for
    in the last ``still_linger_s``). Readers wait on this object's condition, which the encoder
    holds only to swap in the new bytes: a slow reader never holds anything the pipeline needs.
    Memory: the newest frame reference and the newest JPEG, nothing per reader. With
    ``max_width_px`` frames are shrunk by the smallest integer factor that fits (a quarter of the
    encoding time at half size).
    """

    def __init__(
        self,
        config: Config,
        max_fps: float = 10.0,
        quality: int = 75,
        still_linger_s: float = 3.0,
        max_width_px: int | None = None,
    ) -> None:
        self._config = config
        self._max_width = max_width_px
        self._period_s = 1.0 / max_fps
        self._quality = quality
        self._linger_ns = int(still_linger_s * 1e9)
        self._pending: tuple[Frame, FrameResult | None, Any] | None = None
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._part: bytes | None = None  # the same as a multipart/x-mixed-replace part
        self._jpeg_seq = -1
        self._version = 0
        self._watchers = 0
        self._still_ns = 0
        self._closed = False
        self._wake = threading.Event()
        self.encoded = 0
        self._thread = threading.Thread(target=self._run, name="frame-encoder", daemon=True)

    def start(self) -> None:
        if not self._thread.is_alive():
            self._thread.start()

    @property
    def watchers(self) -> int:
        return self._watchers

    def publish(self, frame: Frame, result: FrameResult | None, timing: Any) -> None:
        """The processing thread's hook: keep a reference to the newest frame, nothing more."""
        self._pending = (frame, result, timing)

    def _wanted(self) -> bool:
        return self._watchers > 0 or time.monotonic_ns() - self._still_ns < self._linger_ns

    def _run(self) -> None:
        lower_this_thread()  # drawing and encoding yield the CPU to the pipeline
        done: tuple[Frame, FrameResult | None, Any] | None = None
        while not self._closed:
            if not self._wanted():
                self._wake.wait(0.2)
                self._wake.clear()
                continue
            t0 = time.monotonic()
            item = self._pending
            if item is not None and item is not done:
                done = item
                frame, result, timing = item
                latency = timing.total_ns / 1e6 if timing is not None else None
                try:
                    shrink = 1 if not self._max_width else -(-frame.width_px // self._max_width)
                    image = annotate(frame, result, latency, self._config, shrink)
                    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self._quality])
                except cv2.error as exc:  # a frame the drawing cannot take must not end the encoder
                    log.warning("frame %d not drawn: %s", frame.seq, exc)
                    ok = False
                if ok:
                    jpeg = buf.tobytes()
                    # The stream's part, built once here for every reader: a reader copies nothing.
                    head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
                    part = b"".join((head.encode(), jpeg, b"\r\n"))
                    with self._cond:
                        self._jpeg, self._jpeg_seq, self._part = jpeg, frame.seq, part
                        self._version += 1
                        self.encoded += 1
                        self._cond.notify_all()
            self._wake.wait(max(0.0, self._period_s - (time.monotonic() - t0)))
            self._wake.clear()

    @contextlib.contextmanager
    def watching(self) -> Iterator[None]:
        """While inside, frames are encoded (a stream reader)."""
        with self._cond:
            self._watchers += 1
        self._wake.set()
        try:
            yield
        finally:
            with self._cond:
                self._watchers -= 1

    def latest(self, wait_s: float = 0.0) -> tuple[int, bytes] | None:
        """The newest JPEG and its frame number (a still frame); waits up to ``wait_s`` for the
        first one. Keeps the encoder going for ``still_linger_s``, so a page that polls sees
        fresh frames."""
        self._still_ns = time.monotonic_ns()
        self._wake.set()
        with self._cond:
            self._cond.wait_for(lambda: self._jpeg is not None or self._closed, timeout=wait_s)
            return None if self._jpeg is None else (self._jpeg_seq, self._jpeg)

    def wait_newer(self, seen: int, timeout_s: float = 1.0) -> tuple[int, bytes] | None:
        """The next frame after version ``seen`` as (version, its multipart part: boundary,
        headers, JPEG, CRLF); None on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self._version != seen or self._closed, timeout=timeout_s)
            if self._closed or self._version == seen or self._part is None:
                return None
            return self._version, self._part

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(2.0)


def write_mjpeg(publisher: FramePublisher, wfile: Any) -> None:
    """Serve ``multipart/x-mixed-replace`` JPEG parts from ``publisher`` until the reader goes
    (or stops reading for the socket's timeout) or the publisher closes."""
    seen = 0
    with publisher.watching():
        try:
            while not publisher.closed:
                got = publisher.wait_newer(seen)
                if got is None:
                    continue
                seen, part = got
                wfile.write(part)
                wfile.flush()
        except OSError:
            return


class DebugStream:
    def __init__(
        self,
        config: Config,
        host: str,
        port: int,
        max_fps: float = 10.0,
        max_clients: int = MAX_CLIENTS,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        publisher: FramePublisher | None = None,
    ) -> None:
        # A publisher given is shared (with the field page) and owned by whoever made it.
        self._own_publisher = publisher is None
        self.publisher = publisher if publisher is not None else FramePublisher(config, max_fps)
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
                write_mjpeg(stream.publisher, self.wfile)

        self._server = _BoundedServer((host, port), Handler, max_clients)
        self.address = self._server.server_address
        self._thread = threading.Thread(target=self._server.serve_in_background, name="debug-http", daemon=True)

    @property
    def _clients(self) -> int:
        return self.publisher.watchers

    def start(self) -> None:
        self.publisher.start()
        self._thread.start()
        host = str(self.address[0])
        log.warning("debug stream on http://%s:%d/", host, self.address[1])
        if not (host.startswith("127.") or host in ("::1", "localhost")):
            log.warning(
                "the debug stream listens beyond this machine (%s): anyone on that network sees it", host
            )

    def publish(self, frame: Frame, result: FrameResult | None, timing: Any) -> None:
        self.publisher.publish(frame, result, timing)

    def close(self) -> None:
        if self._own_publisher:
            self.publisher.close()
        self._server.shutdown()
        self._server.server_close()
