"""Vision distance for vehicles without a rangefinder (``[landing] distance_sensor``).

From each frame's board pose, a DISTANCE_SENSOR as a downward rangefinder would report it: the
range from the camera along the vehicle's down axis to the pad's plane (what a rangefinder
fixed to the frame measures; ArduPilot tilt-corrects it into a height itself), orientation
MAV_SENSOR_ROTATION_PITCH_270 (25, down), the pose's variance along the pad's normal as the
covariance (cm^2), and min/max the range over which the pad is readable (below min the pad
no longer fits the picture, above max its largest marker is under the detector's smallest
side). Sent only beside a LANDING_TARGET, so only while a fresh pose exists: with no pose the
autopilot's MAVLink rangefinder times out (ArduPilot: 500 ms, AP_RangeFinder_MAVLink) and reads
"no data", which is the truth.

ArduPilot reads it with RNGFND1_TYPE = 10 (MAVLink) and RNGFND1_ORIENT = 25; its precision
landing then has the PLND_ALT_MIN/MAX behaviour and LAND its slow final descent on it.

Pure: results in, fields out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from landing_target.config.model import Config
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.pads import PadSet
from landing_target.types import FrameResult

MAV_SENSOR_ROTATION_PITCH_270 = 25  # looking down
MAV_DISTANCE_SENSOR_UNKNOWN = 4  # MAVLink has no "vision" kind
COVARIANCE_UNKNOWN = 255  # DISTANCE_SENSOR.covariance: UINT8_MAX if unknown
_U16_MAX_CM = 65535
# Below this the smallest marker fills more than half the shorter image side (the last one a
# nested pad keeps in view); the pose goes before.
_MIN_FILL = 0.5


@dataclass(frozen=True)
class DistanceFields:
    """DISTANCE_SENSOR's fields (MAVLink units: cm, cm^2, ms)."""

    time_boot_ms: int
    min_distance_cm: int
    max_distance_cm: int
    current_distance_cm: int
    covariance_cm2: int
    orientation: int = MAV_SENSOR_ROTATION_PITCH_270
    type: int = MAV_DISTANCE_SENSOR_UNKNOWN
    sensor_id: int = 0


def readable_range_m(board: BoardSpec, camera: CameraModel, min_marker_side_px: float) -> tuple[float, float]:
    """(min, max) distances over which ``board`` is readable by ``camera`` looking straight down:
    max where its largest marker shrinks to ``min_marker_side_px``, min where its smallest fills
    half the shorter image side."""
    sizes = [m.size_m for m in board.markers]
    f = min(camera.fx, camera.fy)
    short_px = float(min(camera.width_px, camera.height_px))
    return f * min(sizes) / (_MIN_FILL * short_px), f * max(sizes) / min_marker_side_px


def readable_range_all_m(pads: PadSet, camera: CameraModel, min_marker_side_px: float) -> tuple[float, float]:
    """The same over every pad of a config (the chosen one may change in flight)."""
    ranges = [readable_range_m(p.board, camera, min_marker_side_px) for p in pads.pads]
    return min(r[0] for r in ranges), max(r[1] for r in ranges)


def distance_fields(
    result: FrameResult, range_m: tuple[float, float], time_boot_ms: int
) -> DistanceFields | None:
    """The DISTANCE_SENSOR for this frame's target, or None (no target, the pad's plane not below
    the vehicle, a range that does not fit the message)."""
    t = result.target
    if t is None:
        return None
    q = np.asarray(t.q_body_board_wxyz, dtype=np.float64)
    if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
        return None
    w, x, y, z = q / np.linalg.norm(q)
    # The board's +z (up, out of the pad) in body FRD: the rotation's third column.
    n_body = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    los = np.asarray(t.camera_los_frd_m, dtype=np.float64)
    down_dot = float(n_body[2])  # n . (0, 0, 1)
    if down_dot > -0.2:  # the pad's plane more than ~78 deg from level, or facing away
        return None
    dist_m = float(n_body @ los) / down_dot
    if not math.isfinite(dist_m) or dist_m <= 0.0 or dist_m * 100.0 > _U16_MAX_CM:
        return None
    cov = COVARIANCE_UNKNOWN
    pose = result.pose
    if pose is not None and pose.solution.cov_tvec_m2 is not None:
        r_cam_board, _ = cv2.Rodrigues(np.asarray(pose.rvec, dtype=np.float64).reshape(3, 1))
        n_cam = r_cam_board[:, 2]
        var_m2 = float(n_cam @ np.asarray(pose.solution.cov_tvec_m2, dtype=np.float64) @ n_cam) / down_dot**2
        if math.isfinite(var_m2) and var_m2 >= 0.0:
            cov = min(254, max(0, round(var_m2 * 1e4)))
    lo, hi = range_m
    return DistanceFields(
        time_boot_ms=time_boot_ms % 2**32,
        min_distance_cm=max(1, min(_U16_MAX_CM, round(lo * 100.0))),
        max_distance_cm=max(1, min(_U16_MAX_CM, round(hi * 100.0))),
        current_distance_cm=round(dist_m * 100.0),
        covariance_cm2=cov,
    )


def distance_sensor_message(f: DistanceFields) -> object:
    """The pymavlink message (MAVLink 2, common dialect) for these fields."""
    from pymavlink.dialects.v20 import common as mavlink2

    return mavlink2.MAVLink_distance_sensor_message(
        f.time_boot_ms, f.min_distance_cm, f.max_distance_cm, f.current_distance_cm, f.type, f.sensor_id,
        f.orientation, f.covariance_cm2, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0], 0,
    )  # fmt: skip


def distance_range_for(config: Config) -> tuple[float, float] | None:
    """The readable range to send with, when ``[landing] distance_sensor`` is on; else None."""
    if config.landing is None or not config.landing.distance_sensor:
        return None
    return readable_range_all_m(config.pad_set, config.camera.model, config.detector.min_marker_side_px)
