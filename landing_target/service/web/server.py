"""The field page's HTTP server: read-only, bounded, on threads of its own.

Every route is a GET (any other method: 405); nothing here can reach the vehicle or the config.
At most ``max_clients`` requests are served at once (more: 503, answered on the accepting
thread); a client that sends nothing or stops reading for ``idle_timeout_s`` is dropped. Bound
to a loopback address it answers only requests whose Host is a loopback name (a web page
elsewhere cannot read it through DNS rebinding); with a token every request must carry it
(``Authorization: Bearer``, the ``lt_token`` cookie, or ``?token=`` once, which sets the
cookie), compared in constant time.
"""

from __future__ import annotations

import contextlib
import hmac
import http.cookies
import importlib.resources
import ipaddress
import json
import logging
import math
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import asdict
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import Any

from landing_target.config.model import Config
from landing_target.service.debug_stream import BOUNDARY, FramePublisher, _BoundedServer, write_mjpeg
from landing_target.service.recorder import default_directory
from landing_target.service.web.checks import lag_advice, live_checks, param_table
from landing_target.service.web.logbuffer import LogBuffer
from landing_target.service.web.recordings import find_recording, list_recordings, write_tar
from landing_target.service.web.status import LiveStatus, StatusBoard, quantiles_ms

log = logging.getLogger(__name__)

MAX_CLIENTS = 16
IDLE_TIMEOUT_S = 10.0
# /api/status answers are reused this long (the ages in them are at most this old).
STATUS_REUSE_NS = 250_000_000
COOKIE = "lt_token"
_STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
           "/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
           "/static/style.css": ("style.css", "text/css; charset=utf-8")}  # fmt: skip
_SECURITY_HEADERS = (
    ("X-Content-Type-Options", "nosniff"),
    ("Referrer-Policy", "no-referrer"),
    ("X-Frame-Options", "DENY"),
    ("Content-Security-Policy", "default-src 'self'; img-src 'self'; object-src 'none'; frame-ancestors 'none'"),
)


def _finite(value: Any) -> Any:
    """JSON for a browser: NaN and infinities become null, tuples lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def is_loopback_host(host: str) -> bool:
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def status_json(status: LiveStatus | None, started_ns: int, now_ns: int) -> dict[str, Any]:
    if status is None:
        return {"ready": False, "uptime_s": (now_ns - started_ns) / 1e9, "status_age_s": None}
    s = status.loop
    t = status.target
    p50, p90, p99, mx = status.latency_ms
    out: dict[str, Any] = _finite({
        "ready": s.ready,
        "active": s.active,
        "uptime_s": (now_ns - started_ns) / 1e9,
        "status_age_s": (now_ns - status.t_ns) / 1e9,
        "camera": {"state": s.camera, "fps": s.fps, "fps_expected": status.camera_fps_expected,
                   "frames": status.camera_frames, "detail": status.camera_detail},
        "link": {"state": s.link, "detail": status.link_detail},
        "autopilot": {"name": status.link.autopilot, "kind": status.link.kind, "verified": status.link.verified,
                      "choice": status.link.choice, "flight_mode": s.mode},
        "target": None if t is None else {
            "state": s.target, "found": t.found, "distance_m": t.distance_m, "angle_x_deg": t.angle_x_deg,
            "angle_y_deg": t.angle_y_deg, "marker_ids": list(t.marker_ids), "foreign_ids": list(t.foreign_ids),
            "rejected": t.rejected, "frame": t.frame_seq, "frame_age_s": (now_ns - t.t_capture_ns) / 1e9,
            "width_px": t.width_px, "height_px": t.height_px, "detect_pose_ms": t.detect_pose_ms},
        "messages": {"sent": s.sent, "rate_hz": status.message_rate_hz,
                     "latency_ms": {"p50": p50, "p90": p90, "p99": p99, "max": mx, "samples": status.latency_samples}},
        "counters": {"processed": s.processed, "with_pose": s.with_pose, "stale_dropped": s.stale_dropped,
                     "late_not_sent": s.late_not_sent, "errors": s.errors,
                     "detect_pose_p50_ms": status.detect_pose_p50_ms},
    })  # fmt: skip
    return out


class WebServer:
    """The field page. Construct (binds the port: OSError), :meth:`start`, :meth:`close`."""

    def __init__(
        self,
        config: Config,
        host: str,
        port: int,
        board: StatusBoard,
        frames: FramePublisher,
        logs: LogBuffer | None = None,
        token: bytes | None = None,
        recordings_dir: Path | None = None,
        max_clients: int = MAX_CLIENTS,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.board = board
        self.frames = frames
        self.logs = logs
        self._token = token
        self._loopback_only = token is None
        self.recordings_dir = recordings_dir if recordings_dir is not None else default_directory(config)
        self._clock_ns = clock_ns
        self._assets = {
            route: (importlib.resources.files(__package__).joinpath("static", name).read_bytes(), ctype)
            for route, (name, ctype) in _STATIC.items()
        }
        self.requests = 0
        self.unauthorized = 0
        self.status_builds = 0
        self._status_lock = threading.Lock()
        self._status_cache: tuple[tuple[int | None, int], bytes] | None = None
        web = self

        class Handler(BaseHTTPRequestHandler):
            timeout = idle_timeout_s  # reading the request and every write
            server_version = "landing-target"
            sys_version = ""

            def log_message(self, format: str, *args: Any) -> None:
                log.debug("field page: " + format, *args)

            def __getattr__(self, name: str) -> Any:
                if name.startswith("do_") and name != "do_GET":  # every other method, named or not
                    return self._not_allowed
                raise AttributeError(name)

            def _not_allowed(self) -> None:
                # Read (and drop) a small body first: closing on unread bytes resets the
                # connection, and the client may then lose the 405 it was sent.
                with contextlib.suppress(OSError, ValueError):
                    length = int(self.headers.get("Content-Length") or 0)
                    if 0 < length <= 65536:
                        self.rfile.read(length)
                self.close_connection = True
                self.send_response(405)
                self.send_header("Allow", "GET")
                self.send_header("Content-Length", "0")
                self.end_headers()

            def do_GET(self) -> None:
                web.requests += 1
                try:
                    web._get(self)
                except (OSError, ValueError):  # the client went away, or wrote garbage
                    self.close_connection = True

        self._server = _BoundedServer((host, port), Handler, max_clients)
        self.address = self._server.server_address
        self._thread = threading.Thread(target=self._server.serve_in_background, name="web-http", daemon=True)

    @property
    def refused(self) -> int:
        return self._server.refused

    def start(self) -> None:
        self.frames.start()
        self._thread.start()
        host = str(self.address[0])
        log.warning("field page on http://%s:%d/%s", host, self.address[1],
                    "" if self._token is None else " (token required)")  # fmt: skip

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()

    # -- requests (server threads) --------------------------------------------------------------
    def _authorized(self, h: BaseHTTPRequestHandler, query: dict[str, list[str]]) -> tuple[bool, bool]:
        """(allowed, came in the query: set the cookie)."""
        if self._token is None:
            return is_loopback_host(_host_name(h.headers.get("Host") or "")), False
        offered: list[bytes] = []
        auth = h.headers.get("Authorization") or ""
        if auth.startswith("Bearer "):
            offered.append(auth[7:].strip().encode("utf-8", "replace"))
        cookie = http.cookies.SimpleCookie()
        with contextlib.suppress(http.cookies.CookieError):
            cookie.load(h.headers.get("Cookie") or "")
        if COOKIE in cookie:
            offered.append(cookie[COOKIE].value.encode("utf-8", "replace"))
        from_query = query.get("token", [])
        offered += [q.encode("utf-8", "replace") for q in from_query[:1]]
        ok = False
        for candidate in offered:  # every candidate compared, in constant time each
            ok |= hmac.compare_digest(candidate, self._token)
        return ok, ok and bool(from_query)

    def _send(self, h: BaseHTTPRequestHandler, code: int, body: bytes, ctype: str,
              extra: tuple[tuple[str, str], ...] = ()) -> None:  # fmt: skip
        h.send_response(code)
        h.send_header("Content-Type", ctype)
        h.send_header("Content-Length", str(len(body)))
        h.send_header("Cache-Control", "no-store")
        for k, v in (*_SECURITY_HEADERS, *extra):
            h.send_header(k, v)
        h.end_headers()
        h.wfile.write(body)

    def _json(self, h: BaseHTTPRequestHandler, obj: Any, code: int = 200) -> None:
        self._send(h, code, json.dumps(obj, allow_nan=False).encode(), "application/json")

    def _get(self, h: BaseHTTPRequestHandler) -> None:
        url = urllib.parse.urlsplit(h.path)
        path = url.path
        try:
            query = urllib.parse.parse_qs(url.query, max_num_fields=8)
        except ValueError:
            self._send(h, 400, b"too many query fields\n", "text/plain; charset=utf-8")
            return
        ok, set_cookie = self._authorized(h, query)
        if not ok:
            self.unauthorized += 1
            self._send(h, 401 if self._token is not None else 403, b"not allowed\n", "text/plain; charset=utf-8")
            return
        if set_cookie:  # the token leaves the address bar (and the history) at once
            value = self._token.decode() if self._token is not None else ""
            clean = urllib.parse.urlencode([(k, v) for k, vs in query.items() if k != "token" for v in vs])
            self._send(h, 303, b"", "text/plain", (
                ("Location", path + (f"?{clean}" if clean else "")),
                ("Set-Cookie", f"{COOKIE}={value}; HttpOnly; SameSite=Strict; Path=/"),
            ))  # fmt: skip
            return
        if path in self._assets:
            body, ctype = self._assets[path]
            self._send(h, 200, body, ctype)
        elif path == "/frame.jpg":
            got = self.frames.latest(wait_s=1.0)
            if got is None:
                self._send(h, 503, b"no frame yet\n", "text/plain; charset=utf-8")
            else:
                self._send(h, 200, got[1], "image/jpeg", (("X-Frame-Seq", str(got[0])),))
        elif path == "/stream.mjpg":
            h.send_response(200)
            h.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            h.send_header("Cache-Control", "no-store")
            h.end_headers()
            write_mjpeg(self.frames, h.wfile)
        elif path == "/api/status":
            self._send(h, 200, self.status_body(), "application/json")
        elif path == "/api/params":
            self._json(h, self.params_json())
        elif path == "/api/doctor":
            checks = live_checks(self.board.read(), self.config)
            self._json(h, {"checks": [asdict(c) for c in checks]})
        elif path == "/api/log":
            n = _int_arg(query, "n", 50, 0, 200)
            self._json(h, {"lines": self.logs.lines(n) if self.logs is not None else []})
        elif path == "/api/recordings":
            self._json(h, {"directory": str(self.recordings_dir), "recordings": [
                {**asdict(r), "download": f"/recordings/{urllib.parse.quote(r.name)}.tar"}
                for r in list_recordings(self.recordings_dir)]})  # fmt: skip
        elif path.startswith("/recordings/") and path.endswith(".tar"):
            name = urllib.parse.unquote(path[len("/recordings/") : -len(".tar")])
            folder = find_recording(self.recordings_dir, name)
            if folder is None:
                self._send(h, 404, b"no such recording\n", "text/plain; charset=utf-8")
                return
            h.send_response(200)
            h.send_header("Content-Type", "application/x-tar")
            h.send_header("Content-Disposition", f'attachment; filename="{folder.name}.tar"')
            for k, v in _SECURITY_HEADERS:
                h.send_header(k, v)
            h.end_headers()
            h.close_connection = True  # no length: the end of the tar is the end of the connection
            write_tar(folder, h.wfile)
        else:
            self._send(h, 404, b"not found\n", "text/plain; charset=utf-8")

    def status_body(self) -> bytes:
        """``/api/status``: built once per snapshot and ``STATUS_REUSE_NS`` (its ages move on),
        however many pages ask: one build, the same bytes for all of them."""
        status = self.board.read()
        now = self._clock_ns()
        key = (status.t_ns if status is not None else None, now // STATUS_REUSE_NS)
        with self._status_lock:
            if self._status_cache is not None and self._status_cache[0] == key:
                return self._status_cache[1]
            out = status_json(status, self.board.started_ns, now)
            # what building the snapshots costs the processing thread (the longest one so far)
            out["snapshot_build_max_ms"] = self.board.build_ns_max / 1e6
            out["snapshot_build_p50_ms"] = _finite(quantiles_ms(tuple(self.board.build_ns), (50.0,))[0])
            out["snapshot_builds"] = self.board.builds
            body = json.dumps(out, allow_nan=False).encode()
            self._status_cache = (key, body)
            self.status_builds += 1
            return body

    def params_json(self) -> dict[str, Any]:
        status = self.board.read()
        if status is None:
            return {"kind": None, "params_done": False, "rows": [], "lag_advice": "no status yet", "advice_log": []}
        kind, rows = param_table(status, self.config)
        out: dict[str, Any] = _finite({
            "kind": kind,
            "params_done": status.link.params_done,
            "measured_latency_ms": status.latency_ms[0] if status.latency_samples else None,
            "rows": [asdict(r) for r in rows],
            "lag_advice": lag_advice(status, self.config),
            "advice_log": list(status.link.advice),
        })  # fmt: skip
        return out


def _host_name(header: str) -> str:
    """The name in a Host header, without the port ("[::1]:8080" -> "[::1]")."""
    if header.startswith("["):
        return header.split("]", 1)[0] + "]"
    return header.rsplit(":", 1)[0]


def _int_arg(query: dict[str, list[str]], name: str, default: int, lo: int, hi: int) -> int:
    try:
        return min(hi, max(lo, int(query.get(name, [str(default)])[0])))
    except ValueError:
        return default
