"""Pure geometry: the camera mount, frame changes and line-of-sight angles.

Frames are those of :mod:`landing_target.types`. ``R_a_b`` maps vectors from frame b into
frame a (``v_a = R_a_b @ v_b``).
"""

from __future__ import annotations

import math
from dataclasses import replace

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


# A gimbal's own frame (MAVLink's gimbal messages: x along the lens, y right, z down when it looks
# forward and level) -> camera optical axes: the image's x is the gimbal's y, the image's y (down
# in the picture) its z, the optical axis its x. Pitched -90 deg it is R_BODY_CAM_DOWN.
R_GIMBAL_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def r_level_cam_from_gimbal(r_level_gimbal: FloatArray, mount: MountConfig) -> FloatArray:
    """Rotation camera -> level, heading-aligned frame for a camera on a gimbal whose attitude in
    that frame is ``r_level_gimbal`` (turned ``mount.yaw_deg`` about its optical axis, as
    :func:`r_body_cam`). A gimbal at pitch -90 deg gives :func:`r_body_cam` exactly."""
    return np.asarray(r_level_gimbal @ R_GIMBAL_CAM @ rot_z(math.radians(mount.yaw_deg)), dtype=np.float64)


def reobserve(obs: TargetObservation, r_frame_cam: FloatArray, mount: MountConfig) -> TargetObservation:
    """``obs`` (made by :func:`observe` with the mount's nominal camera rotation) for a camera whose
    rotation into the observation's frame is ``r_frame_cam`` instead: the camera-frame vector and
    the board's attitude seen by the camera stay, everything in the vehicle's frame is turned."""
    r_nominal = r_body_cam(mount)
    cam = np.asarray(obs.camera_xyz_m, dtype=np.float64).reshape(3)
    los = r_frame_cam @ cam
    ax, ay = los_angles(los)
    r_frame_board = r_frame_cam @ r_nominal.T @ quaternion_to_rotation(obs.q_body_board_wxyz)
    return replace(
        obs,
        camera_los_frd_m=los,
        body_frd_m=los + np.asarray(mount.offset_frd_m, dtype=np.float64),
        angle_x_rad=ax,
        angle_y_rad=ay,
        q_body_board_wxyz=rotation_to_quaternion_wxyz(r_frame_board),
    )


def los_angles(v_frd: FloatArray) -> tuple[float, float]:
    """(angle_x, angle_y) of a body-axes vector: atan2(y, z) and -atan2(x, z).

    This is the inverse of ArduPilot's ``(-tan(angle_y), tan(angle_x), 1)`` for its default
    downward camera (PLND_ORIENT = 25).
    """
    x, y, z = (float(c) for c in v_frd)
    return math.atan2(y, z), -math.atan2(x, z)


def observe(pose: BoardPose, board: BoardSpec, mount: MountConfig) -> TargetObservation:
    """Turn a board pose (camera frame) into what the vehicle needs (body frame, angles).

    With ``mount.stabilised`` the camera is fixed in the level, heading-aligned frame instead of
    the body (a gimbal holds it), so the same rotation gives vectors in that frame
    (``frame = "level"``)."""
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
        frame="level" if mount.stabilised else "body",
        yaw_ambiguous=pose.yaw_ambiguous,
    )


__all__ = [
    "R_BODY_CAM_DOWN",
    "R_ENU_NED",
    "R_GIMBAL_CAM",
    "los_angles",
    "observe",
    "quaternion_to_rotation",
    "r_body_cam",
    "r_level_cam_from_gimbal",
    "r_ned_body",
    "reobserve",
    "rot_z",
    "rotation_to_quaternion_wxyz",
]
