"""LANDING_TARGET for ArduPilot (pure).

What ArduPilot does with the message (ArduPilot/ardupilot, read at commits 2b30683d193f and
01c6d5dad30b: libraries/AC_PrecLand/AC_PrecLand_MAVLink.cpp ``AC_PrecLand_MAVLink::handle_msg``,
libraries/AC_PrecLand/AC_PrecLand.cpp ``retrieve_los_meas``, ``construct_pos_meas_using_rangefinder``,
``run_output_prediction``; the behaviour checked in SITL is in the project's notes,
landing-target-on-the-wire.md):

* ``position_valid == 0``: the unit vector ``(-tan(angle_y), tan(angle_x), 1)`` normalised, in the
  *sensor* frame; then rotated by PLND_YAW_ALIGN, then (unless PLND_ORIENT = 25, down) by
  PLND_ORIENT. So angle_x = atan2(y, z) and angle_y = -atan2(x, z) of the body-axes line of
  sight: positive angle_x = target to the right, positive angle_y = target toward the tail.
* ``position_valid == 1``: only ``frame == MAV_FRAME_BODY_FRD`` is accepted (else one STATUSTEXT
  "Plnd: Frame not supported" and the message is dropped), ``distance`` must be > 0 and
  ``(x, y, z) / distance`` is used as the unit vector, so distance must be their norm.
* ``distance`` > 0 is the range along that vector (without it ArduPilot needs a rangefinder).
* ``time_usec``, ``q``, ``type``, ``size_x``, ``size_y`` are not used (the arrival time is, and lag is
  the fixed PLND_LAG); we still fill them truthfully.

**Lever arm: left to PLND_CAM_POS_X/Y/Z, never applied here.** ArduPilot adds
``Tbn * PLND_CAM_POS`` to ``unit vector * distance`` (construct_pos_meas_using_rangefinder) and
subtracts the horizontal camera offset again in run_output_prediction ("so that vehicle lands
lens-to-target": with PLND_CAM_POS set, ArduPilot puts the *camera* over the pad). So this
encoder sends the line of sight *from the camera's optical centre*
(``TargetObservation.camera_los_frd_m``, body axes, no offset); :mod:`landing_target.mavlink.params`
warns when PLND_CAM_POS_* differs from ``camera.mount.offset_frd_m``. Applying the offset here
as well would count it twice.

The camera mount's rotation *is* applied here (the vectors are already in body axes), so
PLND_YAW_ALIGN must be 0 and PLND_ORIENT 25; the parameter check says so when they are not.
"""

from __future__ import annotations

import math

import numpy as np

from landing_target.mavlink.fields import (
    LANDING_TARGET_TYPE_VISION_FIDUCIAL,
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_FRD,
    LandingTargetFields,
    Skip,
)
from landing_target.types import TargetObservation


def encode_ardupilot(
    obs: TargetObservation, time_usec: int, position_valid: bool = False
) -> LandingTargetFields | Skip:
    """The LANDING_TARGET ArduPilot acts on for this observation.

    ``time_usec`` is the frame's capture time in our clock (the sender makes it strictly
    increasing). With ``position_valid`` the body-FRD vector is sent as well, and
    ``distance`` is then exactly its norm (which ArduPilot divides by). An observation in the level,
    heading-aligned frame (``obs.frame == "level"``: a gimbal-held camera, ``[camera.mount]
    stabilised``) is sent in MAV_FRAME_LOCAL_FRD (ArduPilot 4.7 and later
    rotate it by the heading only, no roll or pitch; builds before the fix of ArduPilot issue
    #31651 rotate it by minus the heading, which diverges away from north: docs/landing.md).
    """
    los = np.asarray(obs.camera_los_frd_m, dtype=np.float64).reshape(3)
    x, y, z = (float(v) for v in los)
    distance = float(np.linalg.norm(los))
    if not math.isfinite(distance) or distance <= 0.0:
        return Skip("bad_range")
    # ArduPilot rejects a vector pointing away from its approach vector (down, for PLND_ORIENT=25),
    # and the angle form cannot express one: tan() of the angles would flip it below.
    if z <= 0.0:
        return Skip("target_not_below")
    ax, ay = math.atan2(y, z), -math.atan2(x, z)
    q = tuple(float(v) for v in obs.q_body_board_wxyz)
    return LandingTargetFields(
        time_usec=int(time_usec),
        frame=MAV_FRAME_LOCAL_FRD if obs.frame == "level" else MAV_FRAME_BODY_FRD,
        angle_x_rad=ax,
        angle_y_rad=ay,
        distance_m=distance,
        size_x_rad=float(obs.size_x_rad),
        size_y_rad=float(obs.size_y_rad),
        x_m=x if position_valid else 0.0,
        y_m=y if position_valid else 0.0,
        z_m=z if position_valid else 0.0,
        q_wxyz=(q[0], q[1], q[2], q[3]),
        type=LANDING_TARGET_TYPE_VISION_FIDUCIAL,
        position_valid=position_valid,
    )
