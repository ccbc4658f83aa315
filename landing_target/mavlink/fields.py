"""LANDING_TARGET (#149) as a frozen dataclass, and the MAVLink constants this package uses.

The constants are written out (not imported from pymavlink) so the pure encoders load without
it; ``tests/test_mavlink_encode.py`` checks each against pymavlink's generated dialect.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAV_FRAME
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20  # level, heading-aligned (ArduPilot 4.7+: a gimbal-stabilised camera)
# LANDING_TARGET_TYPE
LANDING_TARGET_TYPE_VISION_FIDUCIAL = 2
# MAV_TYPE / MAV_AUTOPILOT / MAV_STATE / MAV_COMPONENT
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_ACTIVE = 4
MAV_COMP_ID_AUTOPILOT1 = 1
# MAV_CMD
MAV_CMD_SET_MESSAGE_INTERVAL = 511
# message ids
MSG_ID_ATTITUDE_QUATERNION = 31
MSG_ID_LOCAL_POSITION_NED = 32
MSG_ID_LANDING_TARGET = 149


@dataclass(frozen=True)
class LandingTargetFields:
    """Exactly what goes into one LANDING_TARGET, in MAVLink's units (rad, m, us).

    ``q_wxyz`` is MAVLink's ``q`` (w first). ``frame`` is a MAV_FRAME value. ``x_m, y_m, z_m`` are
    only meaningful with ``position_valid`` (their frame is ``frame``).
    """

    time_usec: int
    frame: int
    angle_x_rad: float
    angle_y_rad: float
    distance_m: float
    size_x_rad: float
    size_y_rad: float
    x_m: float
    y_m: float
    z_m: float
    q_wxyz: tuple[float, float, float, float]
    type: int
    position_valid: bool
    target_num: int = 0


@dataclass(frozen=True)
class Skip:
    """Why an observation produced no message (a reason name counted by the sender)."""

    reason: str
