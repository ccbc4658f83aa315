"""The MAVLink side of the daemon, behind :class:`~landing_target.service.sink.TargetSink`.

:func:`open_sink` builds the sink for ``[mavlink] url``. :class:`SerialTargetSink` is a small
serial-only MAVLink 2 link (HEARTBEAT at 1 Hz as an onboard controller, ArduPilot's angle form
of LANDING_TARGET, reconnection with back-off) used until the full link of
landing_target.mavlink is wired in.
"""

from __future__ import annotations

import contextlib
import logging
from typing import Any

from landing_target.clock import Clock
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.service.sink import LinkState, PacketHook, TargetSink
from landing_target.types import FrameResult

log = logging.getLogger(__name__)

MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_FRAME_BODY_FRD = 12
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2
HEARTBEAT_PERIOD_NS = 1_000_000_000
AUTOPILOT_TIMEOUT_NS = 3_000_000_000


def parse_serial_url(url: str, file: str) -> tuple[str, int]:
    """``serial:/dev/ttyAMA0:921600`` -> (device, baud)."""
    if not url.startswith("serial:"):
        raise ConfigError(file, "mavlink.url", f"{url!r}: expected serial:DEVICE:BAUD")
    device, _, baud = url[len("serial:") :].rpartition(":")
    if not device or not baud.isdigit():
        raise ConfigError(
            file, "mavlink.url", f"{url!r}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyAMA0:921600"
        )
    return device, int(baud)


class SerialTargetSink:
    """MAVLink 2 over a serial port; survives the port vanishing and coming back."""

    def __init__(
        self,
        device: str,
        baud: int,
        clock: Clock,
        packet_hook: PacketHook | None = None,
        component_id: int = 191,
        retry_max_s: float = 1.0,
    ) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self._mavlink2 = mavlink2
        self._device, self._baud = device, baud
        self._clock = clock
        self._hook = packet_hook
        self._mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._port: Any = None
        self._retry_max_ns = int(retry_max_s * 1e9)
        self._backoff_ns = 50_000_000
        self._next_open_ns = 0
        self._last_heartbeat_ns: int | None = None
        self._last_autopilot_ns: int | None = None
        self._last_time_usec = 0
        self._state = LinkState(False, detail="not opened")
        self.sent_targets = 0
        self.write_errors = 0

    def _try_open(self, now_ns: int) -> None:
        import serial

        if now_ns < self._next_open_ns:
            return
        try:
            self._port = serial.Serial(
                self._device, self._baud, timeout=0, write_timeout=0.05, exclusive=True
            )
        except (serial.SerialException, OSError) as exc:
            self._next_open_ns = now_ns + self._backoff_ns
            self._backoff_ns = min(self._backoff_ns * 2, self._retry_max_ns)
            self._state = LinkState(False, detail=f"{self._device}: {exc}")
            return
        self._backoff_ns = 50_000_000
        self._last_heartbeat_ns = None
        self._state = LinkState(True, detail=self._device)

    def _lost(self, exc: BaseException) -> None:
        with contextlib.suppress(OSError):
            if self._port is not None:
                self._port.close()
        self._port = None
        self._state = LinkState(False, detail=f"{self._device}: {exc}")
        self._next_open_ns = self._clock.monotonic_ns() + self._backoff_ns

    def _send(self, msg: Any) -> bool:
        if self._port is None:
            return False
        buf = msg.pack(self._mav)
        try:
            self._port.write(buf)
        except Exception as exc:  # serial.SerialException, OSError, SerialTimeoutException
            self.write_errors += 1
            self._lost(exc)
            return False
        if self._hook is not None:
            self._hook(bytes(buf), True)
        return True

    def poll(self, now_ns: int) -> LinkState:
        import serial

        if self._port is None:
            self._try_open(now_ns)
            if self._port is None:
                return self._state
        try:
            data = self._port.read(self._port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return self._state
        if data:
            for msg in self._mav.parse_buffer(data) or []:
                if self._hook is not None:
                    self._hook(bytes(msg.get_msgbuf()), False)
                if msg.get_type() == "HEARTBEAT" and msg.autopilot != MAV_AUTOPILOT_INVALID:
                    self._last_autopilot_ns = now_ns
                    self._mav.srcSystem = msg.get_srcSystem()
                    self._state = LinkState(
                        True, True, msg.autopilot, msg.type, msg.custom_mode, self._device
                    )
        if self._last_heartbeat_ns is None or now_ns - self._last_heartbeat_ns >= HEARTBEAT_PERIOD_NS:
            self._last_heartbeat_ns = now_ns
            self._send(
                self._mav.heartbeat_encode(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, 0)
            )
        seen = self._last_autopilot_ns is not None and now_ns - self._last_autopilot_ns < AUTOPILOT_TIMEOUT_NS
        if self._port is not None and seen != self._state.autopilot_seen:
            s = self._state
            self._state = LinkState(True, seen, s.autopilot, s.mav_type, s.custom_mode, s.detail)
        return self._state

    def submit(self, result: FrameResult, now_ns: int) -> bool:
        target = result.target
        if target is None or self._port is None:
            return False
        time_usec = target.t_capture_ns // 1000
        if time_usec <= self._last_time_usec:  # never a repeated or decreasing timestamp
            return False
        msg = self._mav.landing_target_encode(
            time_usec,
            0,
            MAV_FRAME_BODY_FRD,
            target.angle_x_rad,
            target.angle_y_rad,
            target.distance_m,
            target.size_x_rad,
            target.size_y_rad,
            q=[float(v) for v in target.q_body_board_wxyz],
            type=LANDING_TARGET_TYPE_VISION_FIDUCIAL,
            position_valid=0,
        )
        if not self._send(msg):
            return False
        self._last_time_usec = time_usec
        self.sent_targets += 1
        return True

    def statustext(self, text: str, severity: int) -> None:
        self._send(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def close(self) -> None:
        if self._port is not None:
            with contextlib.suppress(OSError):
                self._port.close()
            self._port = None


def open_sink(config: Config, clock: Clock, packet_hook: PacketHook | None = None) -> TargetSink:
    """The sink for ``[mavlink] url`` (required to run)."""
    url = config.mavlink.url
    if not url:
        raise ConfigError(
            str(config.file), "mavlink.url", "is required to run (e.g. serial:/dev/ttyAMA0:921600)"
        )
    device, baud = parse_serial_url(url, str(config.file))
    return SerialTargetSink(device, baud, clock, packet_hook, retry_max_s=config.service.camera_retry_max_s)
