"""Pure geometry: the camera mount, frame changes and line-of-sight angles.

Frames are those of :mod:`landing_target.types`. ``R_a_b`` maps vectors from frame b into
frame a (``v_a = R_a_b @ v_b``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from landing_target.config.model import MountConfig
from landing_target.types import BoardPose, FloatArray, TargetObservation
from landing_target.vision.board import BoardSpec

# Camera looking straight down, image top toward the nose: camera x (image right) is body y
# (right), camera y (image down) is body -x (toward the tail), camera z (optical axis) is body z.
R_BODY_CAM_DOWN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# ENU (the board/world frame of simulations: x east, y north, z up) <- NED: swap x/y, flip z.
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def r_ned_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Body FRD -> NED for aerospace Euler angles (yaw, then pitch, then roll)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return np.asarray(rz @ ry @ rx, dtype=np.float64)


def rot_z(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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


def rotation_to_quaternion_wxyz(r: FloatArray) -> FloatArray:
    """Hamilton quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    m = np.asarray(r, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out


def quaternion_to_rotation(q_wxyz: FloatArray) -> FloatArray:
    w, x, y, z = (float(v) for v in np.asarray(q_wxyz) / np.linalg.norm(q_wxyz))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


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
        yaw_ambiguous=pose.yaw_ambiguous,
    )
