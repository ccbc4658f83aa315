"""Board pose from marker detections: pure functions over pixels, board and camera model.

* One marker: IPPE_SQUARE, which returns both planar solutions with their errors (a square
  seen nearly head-on is ambiguous). The clearly better one wins; when they are close, the one
  nearer the previous pose wins (as AprilTag and ArduPilot's users learned the hard way).
* Several markers: SQPNP over every visible corner, polished with Levenberg-Marquardt.

Image points are undistorted once to ideal pixels (camera matrix, no distortion), so pinhole and
fisheye lenses go through the same solver, and reprojection errors stay in pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from landing_target.camera.model import CameraModel, undistort_to_normalized
from landing_target.config.model import PoseConfig
from landing_target.types import BoardPose, FloatArray, MarkerDetection, PoseSolution
from landing_target.vision.board import BoardSpec

_NO_DIST = np.zeros(5)


@dataclass(frozen=True)
class PosePrior:
    """The previous accepted pose and when it was seen (monotonic ns)."""

    rvec: FloatArray
    tvec_m: FloatArray
    t_capture_ns: int


@dataclass(frozen=True)
class PoseOutcome:
    pose: BoardPose | None
    reason: str | None  # why there is no pose, when there is none


def _rms(obj: FloatArray, img: FloatArray, rvec: FloatArray, tvec: FloatArray, k: FloatArray) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, _NO_DIST)
    d = proj.reshape(-1, 2) - img.reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _rotation_distance(r1: FloatArray, r2: FloatArray) -> float:
    m1, _ = cv2.Rodrigues(r1)
    m2, _ = cv2.Rodrigues(r2)
    c = (np.trace(m1.T @ m2) - 1.0) / 2.0
    return math.acos(float(np.clip(c, -1.0, 1.0)))


def ideal_pixels(camera: CameraModel, pixels: FloatArray) -> FloatArray:
    """Undistorted pixel coordinates (as if seen through the camera matrix alone)."""
    xy = undistort_to_normalized(camera, pixels)
    k = camera.camera_matrix
    return np.column_stack([xy[:, 0] * k[0, 0] + xy[:, 1] * k[0, 1] + k[0, 2], xy[:, 1] * k[1, 1] + k[1, 2]])


def _single_marker(
    det: MarkerDetection,
    size_m: float,
    center_m: tuple[float, float],
    img: FloatArray,
    k: FloatArray,
    config: PoseConfig,
    prior: PosePrior | None,
) -> tuple[PoseSolution, PoseSolution | None, float]:
    h = size_m / 2.0
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        obj, img.reshape(4, 1, 2), k, _NO_DIST, flags=cv2.SOLVEPNP_IPPE_SQUARE
    )
    offset = np.array([center_m[0], center_m[1], 0.0])
    sols = []
    for i in range(int(n)):
        # IPPE's solutions come from the homography of the four corners, not from a least-squares
        # fit: on a large marker that alone leaves px-level reprojection error, so each one is
        # polished (it stays in its own basin, so the two solutions remain distinct).
        rv, tv = cv2.solvePnPRefineLM(obj, img.reshape(4, 1, 2), k, _NO_DIST, rvecs[i], tvecs[i])
        rvecs_i = np.asarray(rv, dtype=np.float64)
        tvecs_i = np.asarray(tv, dtype=np.float64)
        rvec = rvecs_i.reshape(3)
        r, _ = cv2.Rodrigues(rvec)
        tvec = tvecs_i.reshape(3) - r @ offset
        rms = _rms(obj, img, rvecs_i, tvecs_i, k)
        sols.append(PoseSolution(rvec, tvec, rms))
    sols.sort(key=lambda s: s.reproj_rms_px)
    best = sols[0]
    alt = sols[1] if len(sols) > 1 else None
    if alt is None:
        return best, None, 0.0
    ratio = best.reproj_rms_px / max(alt.reproj_rms_px, 1e-12)
    if ratio > config.ambiguity_ratio and prior is not None:
        # Ambiguous: trust continuity with the previous pose over a small error difference.
        if _rotation_distance(alt.rvec, prior.rvec) < _rotation_distance(best.rvec, prior.rvec):
            best, alt = alt, best
    return best, alt, ratio


def estimate_pose(
    detections: Sequence[MarkerDetection],
    board: BoardSpec,
    camera: CameraModel,
    config: PoseConfig,
    prior: PosePrior | None = None,
) -> PoseOutcome:
    """Pose of the board from the detections of its markers (foreign ids already removed)."""
    used = [(d, board.marker(d.marker_id)) for d in detections]
    pairs = [(d, m) for d, m in used if m is not None]
    if not pairs:
        return PoseOutcome(None, "no board marker")
    corners = np.concatenate([d.corners_px for d, _ in pairs]).reshape(-1, 2)
    if not np.all(np.isfinite(corners)):
        return PoseOutcome(None, "non-finite corners")
    img = ideal_pixels(camera, corners)
    k = camera.camera_matrix
    ids = tuple(d.marker_id for d, _ in pairs)
    if len(pairs) == 1:
        d, m = pairs[0]
        best, alt, ratio = _single_marker(d, m.size_m, m.center_m, img, k, config, prior)
        method = "ippe_square"
    else:
        by_id = board.corners_by_id_m
        obj = np.concatenate([by_id[m.marker_id] for _, m in pairs])
        ok, rvec, tvec = cv2.solvePnP(obj, img.reshape(-1, 1, 2), k, _NO_DIST, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return PoseOutcome(None, "solver failed")
        rvec, tvec = cv2.solvePnPRefineLM(obj, img.reshape(-1, 1, 2), k, _NO_DIST, rvec, tvec)
        rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
        tvec = np.asarray(tvec, dtype=np.float64).reshape(3)
        best = PoseSolution(rvec, tvec, _rms(obj, img, rvec, tvec, k))
        alt, ratio = None, 0.0
        method = "sqpnp+lm"
    if not (np.all(np.isfinite(best.rvec)) and np.all(np.isfinite(best.tvec_m))):
        return PoseOutcome(None, "non-finite pose")
    if best.tvec_m[2] <= 0:
        return PoseOutcome(None, "board behind the camera")
    r, _ = cv2.Rodrigues(best.rvec)
    if float(r[:, 2] @ best.tvec_m) >= 0:
        return PoseOutcome(None, "board seen from behind")
    if best.reproj_rms_px > config.max_reproj_rms_px:
        return PoseOutcome(
            None, f"reprojection error {best.reproj_rms_px:.2f} px > {config.max_reproj_rms_px:g} px"
        )
    return PoseOutcome(BoardPose(best, alt, ratio, ids, len(corners), method), None)
