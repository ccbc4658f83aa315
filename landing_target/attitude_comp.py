"""Attitude compensation of a target observation (pure; issue 13, item 4).

ArduPilot does not read ``LANDING_TARGET.time_usec``: it rotates the line of sight from body
axes into NED with the attitude it had ``PLND_LAG`` before the message *arrived*
(AC_PrecLand's inertial history). When the true delay from the exposure to the arrival is not
PLND_LAG (a latency that jitters frame to frame, or a board read out early or late in a rolling
shutter), the vehicle's attitude change over the difference turns into an apparent target
move of range x angle, frame after frame: wobble in the estimate and in the landing.

So the line of sight measured in the body axes of the exposure instant ``t_e`` is re-expressed
in the body axes of the instant ArduPilot will use, ``t_u``: with ``R(t)`` the body -> NED
rotation, ArduPilot computes ``R(t_u) los'`` and should get ``R(t_e) los``, so
``los' = R(t_u)^T R(t_e) los``. Both attitudes come from the vehicle's own ATTITUDE_QUATERNION
stream, stamped on its boot clock and mapped through TIMESYNC (the sender's
:class:`~landing_target.mavlink.vehicle_state.VehicleStateHistory`); ``t_u`` is the send instant
on that clock plus the link's delay, minus PLND_LAG.

Frames: body FRD; quaternions Hamilton, w first, body -> NED. The lever arm (the camera's
offset from the vehicle centre) is a body-fixed vector and does not rotate with the line of
sight; ArduPilot applies PLND_CAM_POS_* itself.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from landing_target.types import FloatArray, TargetObservation
from landing_target.vision.geometry import los_angles, quaternion_to_rotation, rotation_to_quaternion_wxyz

# Beyond this the two attitudes are not one vehicle a frame apart: a wrong stamp or a reset.
MAX_ROTATION_RAD = math.radians(30.0)


def use_instant_ns(send_remote_ns: int, plnd_lag_s: float, link_delay_ns: int = 0) -> int:
    """The instant (autopilot clock) whose attitude ArduPilot pairs with a message sent at
    ``send_remote_ns``: its arrival minus PLND_LAG (constrained to [0.02, 0.25] s as ArduPilot does)."""
    lag = min(max(plnd_lag_s, 0.02), 0.25)
    return send_remote_ns + link_delay_ns - round(lag * 1e9)


def body_change(q_exposure_wxyz: FloatArray, q_use_wxyz: FloatArray) -> FloatArray:
    """``R(t_u)^T R(t_e)``: body axes at the exposure -> body axes at the use instant."""
    r_e = quaternion_to_rotation(np.asarray(q_exposure_wxyz, dtype=np.float64))
    r_u = quaternion_to_rotation(np.asarray(q_use_wxyz, dtype=np.float64))
    return np.asarray(r_u.T @ r_e, dtype=np.float64)


def rotation_angle_rad(r: FloatArray) -> float:
    return math.acos(float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))


def compensate(obs: TargetObservation, q_exposure_wxyz: FloatArray, q_use_wxyz: FloatArray) -> TargetObservation | None:
    """The observation as seen from the body axes of the use instant (None when the attitude
    change is not plausible, or an input is not finite: then send it uncompensated or not at all).

    The line of sight, the body-frame landing point (its lever arm kept body-fixed), the
    angles and the board's orientation are rotated; the camera-frame point is what the camera
    measured and stays as it is.
    """
    qe = np.asarray(q_exposure_wxyz, dtype=np.float64)
    qu = np.asarray(q_use_wxyz, dtype=np.float64)
    if not (np.all(np.isfinite(qe)) and np.all(np.isfinite(qu))) or min(np.linalg.norm(qe), np.linalg.norm(qu)) < 0.5:
        return None
    d = body_change(qe / np.linalg.norm(qe), qu / np.linalg.norm(qu))
    if rotation_angle_rad(d) > MAX_ROTATION_RAD:
        return None
    los = np.asarray(d @ obs.camera_los_frd_m, dtype=np.float64)
    lever = np.asarray(obs.body_frd_m - obs.camera_los_frd_m, dtype=np.float64)
    ax, ay = los_angles(los)
    r_board = quaternion_to_rotation(np.asarray(obs.q_body_board_wxyz, dtype=np.float64))
    return replace(
        obs,
        camera_los_frd_m=los,
        body_frd_m=np.asarray(los + lever, dtype=np.float64),
        angle_x_rad=ax,
        angle_y_rad=ay,
        q_body_board_wxyz=rotation_to_quaternion_wxyz(d @ r_board),
    )
