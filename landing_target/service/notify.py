"""systemd's notification protocol (sd_notify), written directly on an AF_UNIX datagram socket.

``$NOTIFY_SOCKET`` names the socket: a filesystem path, or an abstract address written with a
leading "@" (sent with a leading NUL byte). Without it every call is a no-op, so the daemon runs
the same outside systemd. ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``, when set, naming us) turns
on the watchdog; pings are then sent at most every third of that interval.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


def _address(raw: str) -> str | bytes:
    if raw.startswith("@"):
        return b"\0" + raw[1:].encode()
    return raw


class Notifier:
    """Sends READY=1, STATUS=..., WATCHDOG=1 and STOPPING=1 to the service manager."""

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        self._addr: str | bytes | None = None
        self._sock: socket.socket | None = None
        raw = env.get("NOTIFY_SOCKET", "")
        if raw and (raw.startswith("/") or raw.startswith("@")):
            self._addr = _address(raw)
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        elif raw:
            log.warning("NOTIFY_SOCKET=%r is neither a path nor an abstract address; not notifying", raw)
        self.watchdog_interval_ns: int | None = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            self.watchdog_interval_ns = int(usec) * 1000
        self._last_ping_ns: int | None = None
        self._failed = False
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *fields: str) -> bool:
        """Send one datagram of ``KEY=value`` lines; False if there is no manager or it failed."""
        if self._sock is None or self._addr is None:
            return False
        payload = "\n".join(f.replace("\n", " ") for f in fields).encode("utf-8", "replace")
        try:
            self._sock.sendto(payload, self._addr)
        except OSError as exc:
            if not self._failed:  # log once, not at 30 Hz
                log.warning("sd_notify to %r failed: %s", self._addr, exc)
                self._failed = True
            return False
        self._failed = False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1", *([f"STATUS={status}"] if status else []))

    def status(self, status: str) -> bool:
        return self.notify(f"STATUS={status}")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def watchdog(self, now_ns: int) -> bool:
        """Ping the watchdog, rate-limited to a third of its interval."""
        if self.watchdog_interval_ns is None:
            return False
        if self._last_ping_ns is not None and now_ns - self._last_ping_ns < self.watchdog_interval_ns // 3:
            return False
        self._last_ping_ns = now_ns
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
