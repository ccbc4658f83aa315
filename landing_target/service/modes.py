"""Flight-mode names from an autopilot's HEARTBEAT, for activating the service only when landing.

Pure functions. ArduPilot's custom_mode is the vehicle's mode number (the tables differ per
vehicle: Copter here, Plane for QuadPlanes' QLAND/QRTL; from ArduCopter/mode.h and
ArduPlane/mode.h). PX4's custom_mode is ``px4_custom_mode`` (src/modules/commander/
px4_custom_mode.h): main_mode in bits 16-23, sub_mode in bits 24-31; AUTO modes are named by
their sub-mode ("LAND", "RTL", "PRECLAND", "MISSION", ...), the others by their main mode.
"""

from __future__ import annotations

from collections.abc import Iterable

# ArduCopter Mode::Number
ARDUCOPTER_MODES = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}  # fmt: skip

# ArduPlane Mode::Number (QuadPlanes land precisely in QLAND, QRTL and AUTO's VTOL landing)
ARDUPLANE_MODES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND",
    21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL", 25: "LOITER_ALT_QLAND",
}  # fmt: skip

PX4_MAIN_MODES = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
    8: "RATTITUDE",
}  # fmt: skip
PX4_AUTO_SUB_MODES = {
    1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
    9: "PRECLAND", 10: "VTOL_TAKEOFF",
}  # fmt: skip
PX4_MAIN_AUTO = 4

# MAV_TYPE values flown with ArduPlane's mode table (fixed wing and the VTOL types).
_PLANE_TYPES = {1, 19, 20, 21, 22, 23, 24, 25}

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12


def mode_name(autopilot: int, mav_type: int, custom_mode: int) -> str:
    """The flight mode's name, or "MODE_<n>" for a number not in the tables."""
    if autopilot == MAV_AUTOPILOT_PX4:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main == PX4_MAIN_AUTO:
            return PX4_AUTO_SUB_MODES.get(sub, f"AUTO_{sub}")
        return PX4_MAIN_MODES.get(main, f"MODE_{custom_mode}")
    table = ARDUPLANE_MODES if mav_type in _PLANE_TYPES else ARDUCOPTER_MODES
    return table.get(custom_mode, f"MODE_{custom_mode}")


def is_active_mode(name: str | None, active_modes: Iterable[str]) -> bool:
    """True when ``name`` is one of the configured modes (case-insensitive); unknown = False."""
    if name is None:
        return False
    wanted = {m.upper() for m in active_modes}
    return name.upper() in wanted
