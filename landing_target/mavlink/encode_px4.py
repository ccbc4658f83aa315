"""LANDING_TARGET for PX4 (pure).

What PX4 does with the message (PX4/PX4-Autopilot, src/modules/mavlink/mavlink_receiver.cpp
``MavlinkReceiver::handle_message_landing_target``, read at commit 00113a325d09 and in a newer
copy): only ``position_valid`` with ``frame == MAV_FRAME_LOCAL_NED`` is published as
``landing_target_pose`` (abs_pos_valid, ``x_abs, y_abs, z_abs = x, y, z``), stamped
``_mavlink_timesync.sync_stamp(time_usec)``. Other frames with position_valid are dropped
("coordinate frame N unsupported"); position_valid = 0 becomes an IR-lock report (angles as
tangents) that needs the landing-target estimator and a distance sensor.

So x, y, z are the target's *absolute* position in PX4's local NED frame
(the frame of LOCAL_POSITION_NED), not an offset from the vehicle, and the precision-land
navigator compares that against the vehicle's own local position.

``sync_stamp`` (src/lib/timesync/Timesync.cpp) returns ``usec + offset`` once its TIMESYNC
filter has converged, where the offset comes from our answers to PX4's TIMESYNC requests
(our ``tc1``). So ``time_usec`` is in *our* clock, the one our TIMESYNC answers use, and PX4 maps
it into its own time base; before convergence PX4 stamps the arrival time instead.

The lever arm is applied here (``TargetObservation.body_frd_m`` is from the vehicle centre):
PX4 has no camera-offset parameter on this path.
"""

from __future__ import annotations

import math

import numpy as np

from landing_target.mavlink.fields import (
    LANDING_TARGET_TYPE_VISION_FIDUCIAL,
    MAV_FRAME_LOCAL_NED,
    LandingTargetFields,
    Skip,
)
from landing_target.mavlink.vehicle_state import VehicleState
from landing_target.model.rotation import quaternion_to_rotation, rotation_to_quaternion_wxyz
from landing_target.types import TargetObservation


def encode_px4(obs: TargetObservation, state: VehicleState, time_usec: int) -> LandingTargetFields | Skip:
    """The LANDING_TARGET PX4 acts on: the target in local NED at the frame's capture time.

    ``state`` must be the vehicle's position and attitude *at the capture instant* (see
    :meth:`~landing_target.mavlink.vehicle_state.VehicleStateHistory.at`).
    """
    los = np.asarray(obs.camera_los_frd_m, dtype=np.float64).reshape(3)
    distance = float(np.linalg.norm(los))
    if not math.isfinite(distance) or distance <= 0.0:
        return Skip("bad_range")
    r_ned_body = quaternion_to_rotation(state.q_ned_body_wxyz)
    target_ned = state.position_ned_m + r_ned_body @ np.asarray(obs.body_frd_m, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(target_ned)):
        return Skip("bad_state")
    r_body_board = quaternion_to_rotation(obs.q_body_board_wxyz)
    q = rotation_to_quaternion_wxyz(r_ned_body @ r_body_board)
    z = float(los[2])
    # Angles are informational for PX4 (position form); fill them as for ArduPilot.
    ax = math.atan2(float(los[1]), z)
    ay = -math.atan2(float(los[0]), z)
    return LandingTargetFields(
        time_usec=int(time_usec),
        frame=MAV_FRAME_LOCAL_NED,
        angle_x_rad=ax,
        angle_y_rad=ay,
        distance_m=distance,
        size_x_rad=float(obs.size_x_rad),
        size_y_rad=float(obs.size_y_rad),
        x_m=float(target_ned[0]),
        y_m=float(target_ned[1]),
        z_m=float(target_ned[2]),
        q_wxyz=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
        type=LANDING_TARGET_TYPE_VISION_FIDUCIAL,
        position_valid=True,
    )
