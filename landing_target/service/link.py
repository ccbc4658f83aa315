"""The MAVLink link (landing_target.mavlink.TargetSender) adapted to the daemon's
:class:`~landing_target.service.sink.TargetSink`.

The sender's transport is wrapped so the daemon sees every packet in and out, whole, for the
flight recording's .tlog: writes are one packet each already; packets read are the ones the
component's own framer cut (one parser: crafted noise costs its bounded work once). The flight
mode the service activates on is the custom_mode of the chosen autopilot's own last HEARTBEAT
(another system's heartbeats never change it).
"""

from __future__ import annotations

import logging

from landing_target.clock import Clock
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.mavlink.sender import TargetSender
from landing_target.mavlink.transport import Source, Transport, make_transport, read_sources
from landing_target.model.link_url import UrlError, parse_url
from landing_target.service.sink import LinkState, PacketHook
from landing_target.types import FrameResult

log = logging.getLogger(__name__)

class TappedTransport:
    """A transport that reports every whole packet written to ``hook`` (packets read are
    reported by the component's framer); UDP senders and the peer lock pass through."""

    def __init__(self, inner: Transport, hook: PacketHook | None) -> None:
        self._inner = inner
        self._hook = hook

    def open(self) -> None:
        self._inner.open()

    def close(self) -> None:
        self._inner.close()

    def read(self) -> bytes:
        return self._inner.read()

    def read_datagrams(self) -> list[tuple[Source, bytes]]:
        return read_sources(self._inner)

    def prefer_peer(self, source: Source) -> None:
        fn = getattr(self._inner, "prefer_peer", None)
        if fn is not None:
            fn(source)

    def lock_peer(self, source: Source) -> None:
        fn = getattr(self._inner, "lock_peer", None)
        if fn is not None:
            fn(source)

    def unlock_peer(self) -> None:
        fn = getattr(self._inner, "unlock_peer", None)
        if fn is not None:
            fn()

    @property
    def locked(self) -> bool:
        return bool(getattr(self._inner, "locked", False))

    @property
    def foreign_datagrams(self) -> int:
        return int(getattr(self._inner, "foreign_datagrams", 0))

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
        if packet_hook is not None:
            hook = packet_hook
            self.sender.component.rx_hook = lambda raw: hook(raw, False)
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
        comp = self.sender.component
        ap = comp.autopilot
        if ap is None or comp.undecided:
            return LinkState(link.is_up, False, detail=f"{link.url}: {comp.choice or 'no autopilot heartbeat'}")
        return LinkState(link.is_up, True, ap.autopilot_enum, ap.mav_type, comp.custom_mode, str(link.url))

    def statustext(self, text: str, severity: int) -> None:
        msg = self._mavlink2.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50])
        self.sender.component.send(msg, self._clock.monotonic_ns())

    def close(self) -> None:
        self.sender.close()


def open_sink(config: Config, clock: Clock, packet_hook: PacketHook | None = None) -> MavlinkSink:
    """The sink for ``[mavlink] url`` (required to run; a bad url is a ConfigError)."""
    return MavlinkSink(config, clock, packet_hook)
