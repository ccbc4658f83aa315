"""The MAVLink link (landing_target.mavlink.TargetSender) adapted to the daemon's
:class:`~landing_target.service.sink.TargetSink`.

The sender's transport is wrapped so the daemon sees every packet in and out, whole, for the
flight recording's .tlog: writes are one packet each already; reads are cut into packets by a
second, independent MAVLink parser. That parser also keeps the autopilot's last HEARTBEAT
(custom_mode is the flight mode the service activates on).
"""

from __future__ import annotations

import logging
from typing import Any

from landing_target.clock import Clock
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.mavlink.sender import TargetSender
from landing_target.mavlink.transport import Transport, make_transport
from landing_target.mavlink.url import UrlError, parse_url
from landing_target.service.sink import LinkState, PacketHook
from landing_target.types import FrameResult

log = logging.getLogger(__name__)

MAV_AUTOPILOT_INVALID = 8
MAV_COMP_ID_AUTOPILOT1 = 1
_NOT_AUTOPILOT_TYPES = (6, 18)  # MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER


class TappedTransport:
    """A transport that reports every whole packet read or written to ``hook``."""

    def __init__(self, inner: Transport, hook: PacketHook | None) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self._inner = inner
        self._hook = hook
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.heartbeat: Any = None  # the autopilot's last HEARTBEAT

    def open(self) -> None:
        self._inner.open()

    def close(self) -> None:
        self._inner.close()

    def read(self) -> bytes:
        data = self._inner.read()
        if data:
            try:
                msgs = self._parser.parse_buffer(data) or []
            except Exception:  # malformed input; the sender's own parser counts it
                msgs = []
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    continue
                if self._hook is not None:
                    self._hook(bytes(msg.get_msgbuf()), False)
                if (
                    msg.get_type() == "HEARTBEAT"
                    and msg.get_srcComponent() == MAV_COMP_ID_AUTOPILOT1
                    and msg.autopilot != MAV_AUTOPILOT_INVALID
                    and msg.type not in _NOT_AUTOPILOT_TYPES
                ):
                    self.heartbeat = msg
        return data

    def write(self, data: bytes) -> bool:
        ok = self._inner.write(data)
        if ok and self._hook is not None:
            self._hook(data, True)
        return ok


class MavlinkSink:
    """The daemon's view of the link: submit, poll, statustext, close."""

    def __init__(self, config: Config, clock: Clock, packet_hook: PacketHook | None = None) -> None:
        url = config.mavlink.url
        if not url:
            raise ConfigError(
                str(config.file), "mavlink.url", "is required to run (e.g. serial:/dev/ttyAMA0:921600)"
            )
        try:
            parsed = parse_url(url)
        except UrlError as exc:
            raise ConfigError(str(config.file), "mavlink.url", str(exc)) from exc
        self._tap = TappedTransport(make_transport(parsed), packet_hook)
        self.sender = TargetSender(
            config.mavlink, clock, transport=self._tap, camera_offset_frd_m=config.camera.mount.offset_frd_m
        )
        self._clock = clock
        from pymavlink.dialects.v20 import common as mavlink2

        self._mavlink2 = mavlink2

    def submit(self, result: FrameResult, now_ns: int) -> bool:
        return self.sender.submit(result, now_ns)

    def poll(self, now_ns: int) -> LinkState:
        try:
            self.sender.poll(now_ns)
        except Exception as exc:  # the sender promises not to raise for link trouble; be sure
            log.exception("MAVLink poll failed")
            return LinkState(False, detail=str(exc))
        link = self.sender.link
        ap = self.sender.component.autopilot
        hb = self._tap.heartbeat
        if ap is None:
            return LinkState(link.is_up, False, detail=str(link.url))
        custom = int(hb.custom_mode) if hb is not None and hb.get_srcSystem() == ap.system_id else None
        return LinkState(link.is_up, True, ap.autopilot_enum, ap.mav_type, custom, str(link.url))

    def statustext(self, text: str, severity: int) -> None:
        msg = self._mavlink2.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])
        self.sender.component.send(msg, self._clock.monotonic_ns())

    def close(self) -> None:
        self.sender.close()


def open_sink(config: Config, clock: Clock, packet_hook: PacketHook | None = None) -> MavlinkSink:
    """The sink for ``[mavlink] url`` (required to run; a bad url is a ConfigError)."""
    return MavlinkSink(config, clock, packet_hook)
