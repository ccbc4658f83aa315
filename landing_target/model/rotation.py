"""Rotations: matrices and Hamilton quaternions between the body, NED and ENU frames (pure).

``R_a_b`` maps vectors from frame b into frame a (``v_a = R_a_b @ v_b``); quaternions are
(w, x, y, z). Frames are those of :mod:`landing_target.types`.
"""

from __future__ import annotations

import math

import numpy as np

from landing_target.types import FloatArray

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


def euler_from_rotation(r: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a body FRD -> NED rotation, the inverse of :func:`r_ned_body`
    (pitch within +-90 deg)."""
    m = np.asarray(r, dtype=np.float64)
    pitch = -math.asin(max(-1.0, min(1.0, float(m[2, 0]))))
    return math.atan2(float(m[2, 1]), float(m[2, 2])), pitch, math.atan2(float(m[1, 0]), float(m[0, 0]))


def rot_z(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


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
