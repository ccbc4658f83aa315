"""Pure geometry: the camera mount, frame changes and line-of-sight angles.

Frames are those of :mod:`landing_target.types`. ``R_a_b`` maps vectors from frame b into
frame a (``v_a = R_a_b @ v_b``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from landing_target.model.board import BoardSpec
from landing_target.model.mount import MountConfig
from landing_target.model.rotation import (  # the rotation helpers moved below config/; re-exported
    R_ENU_NED,
    quaternion_to_rotation,
    r_ned_body,
    rot_z,
    rotation_to_quaternion_wxyz,
)
from landing_target.types import BoardPose, FloatArray, TargetObservation

# Camera looking straight down, image top toward the nose: camera x (image right) is body y
# (right), camera y (image down) is body -x (toward the tail), camera z (optical axis) is body z.
R_BODY_CAM_DOWN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def r_body_cam(mount: MountConfig) -> FloatArray:
    """Rotation camera -> body for a downward camera turned ``yaw_deg`` about its axis.

    Positive yaw turns the camera clockwise seen from above (about body +z, down), so the top
    of the image points ``yaw_deg`` to the right of the nose.
    """
    return np.asarray(rot_z(math.radians(mount.yaw_deg)) @ R_BODY_CAM_DOWN, dtype=np.float64)


def los_angles(v_frd: FloatArray) -> tuple[float, float]:
    """(angle_x, angle_y) of a body-axes vector: atan2(y, z) and -atan2(x, z).

    This is the inverse of ArduPilot's ``(-tan(angle_y), tan(angle_x), 1)`` for its default
    downward camera (PLND_ORIENT = 25).
    """
    x, y, z = (float(c) for c in v_frd)
    return math.atan2(y, z), -math.atan2(x, z)


def observe(pose: BoardPose, board: BoardSpec, mount: MountConfig) -> TargetObservation:
    """Turn a board pose (camera frame) into what the vehicle needs (body frame, angles)."""
    r_bc = r_body_cam(mount)
    cam = np.asarray(pose.tvec_m, dtype=np.float64).reshape(3)
    los = r_bc @ cam
    body = los + np.asarray(mount.offset_frd_m, dtype=np.float64)
    ax, ay = los_angles(los)
    distance = float(np.linalg.norm(cam))
    x0, x1, y0, y1 = board.extent_m()
    size_x = 2.0 * math.atan2((x1 - x0) / 2.0, distance)
    size_y = 2.0 * math.atan2((y1 - y0) / 2.0, distance)
    r_cam_board, _ = cv2.Rodrigues(np.asarray(pose.rvec, dtype=np.float64).reshape(3, 1))
    q = rotation_to_quaternion_wxyz(r_bc @ r_cam_board)
    return TargetObservation(
        camera_xyz_m=cam,
        camera_los_frd_m=los,
        body_frd_m=body,
        angle_x_rad=ax,
        angle_y_rad=ay,
        distance_m=distance,
        size_x_rad=size_x,
        size_y_rad=size_y,
        q_body_board_wxyz=q,
        reproj_rms_px=pose.reproj_rms_px,
        marker_ids=pose.marker_ids,
    )


__all__ = [
    "R_BODY_CAM_DOWN",
    "R_ENU_NED",
    "los_angles",
    "observe",
    "quaternion_to_rotation",
    "r_body_cam",
    "r_ned_body",
    "rot_z",
    "rotation_to_quaternion_wxyz",
]
