"""Flight-mode names from an autopilot's HEARTBEAT, for activating the service only when landing.

The tables are the dialects' (:meth:`landing_target.mavlink.dialect.Dialect.mode_name`):
ArduPilot's custom_mode is the vehicle's mode number (Copter, or Plane for QuadPlanes), PX4's
is ``px4_custom_mode`` (main and sub mode). An autopilot that no dialect answers to (e.g. a
GENERIC heartbeat with ``[mavlink] autopilot`` forced) is read with ArduPilot's tables, as
before the dialects existed.
"""

from __future__ import annotations

from collections.abc import Iterable

from landing_target.mavlink.dialect import dialect_for_heartbeat, get_dialect

_FALLBACK = "ardupilot"


def mode_name(autopilot: int, mav_type: int, custom_mode: int) -> str:
    """The flight mode's name, or "MODE_<n>" for a number not in the tables."""
    dialect = dialect_for_heartbeat(autopilot) or get_dialect(_FALLBACK)
    return dialect.mode_name(mav_type, custom_mode)


def is_active_mode(name: str | None, active_modes: Iterable[str]) -> bool:
    """True when ``name`` is one of the configured modes (case-insensitive); unknown = False."""
    if name is None:
        return False
    wanted = {m.upper() for m in active_modes}
    return name.upper() in wanted
