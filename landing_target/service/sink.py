"""What the processing loop sends results into, and what it learns back about the link.

The daemon depends only on :class:`TargetSink`; the MAVLink link (landing_target.mavlink) is
adapted to it in :mod:`landing_target.service.link`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from landing_target.types import FrameResult

# Called with the raw bytes of one MAVLink packet and True when we sent it (False: received).
PacketHook = Callable[[bytes, bool], None]

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6


@dataclass(frozen=True)
class LinkState:
    """What the link knows now.

    ``connected``: the transport is open (port present, socket bound). ``autopilot_seen``: an
    autopilot heartbeat arrived recently. ``autopilot`` (MAV_AUTOPILOT), ``mav_type``
    (MAV_TYPE) and ``custom_mode`` are from the autopilot's last HEARTBEAT.
    """

    connected: bool
    autopilot_seen: bool = False
    autopilot: int | None = None
    mav_type: int | None = None
    custom_mode: int | None = None
    detail: str = ""


class TargetSink(Protocol):
    def submit(self, result: FrameResult, now_ns: int) -> bool:
        """Send what this frame warrants; True when a LANDING_TARGET went out."""
        ...

    def poll(self, now_ns: int) -> LinkState:
        """Service the link (read, heartbeat, reconnect) and report its state. Never raises."""
        ...

    def statustext(self, text: str, severity: int) -> None:
        """Tell the autopilot (and through it the GCS) something once."""
        ...

    def close(self) -> None: ...
