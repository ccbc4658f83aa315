"""Board pose from a detected logo, alone or with the board's markers. Pure, as pose.py.

The logo's square is a square target like a marker (its corners from the detector's homography),
so it goes through the same pose step:

* **Logo alone** (no marker read, or the markers' pose rejected): IPPE_SQUARE on the square's
  four corners (:func:`landing_target.vision.pose._single_marker`, both planar solutions kept,
  the previous pose breaking a near tie), then placed on the board by the logo's centre and
  rotation.
* **Logo and markers**: the markers' pose first (:func:`estimate_pose`, unchanged). The logo's
  corners join the fit only when that pose explains them (they then add four points spread
  over the pad, which settles a lone marker's planar ambiguity); the joint fit is the markers'
  re-weighted fit, where the logo counts as one more four-corner group weighed by its own
  residual, and it must pass the same reprojection gate or the markers' pose stands. So markers
  dominate whenever they are readable.

**Symmetry.** An artwork that looks alike turned by 180 degrees (an "H") or by 90 degrees
cannot give the pad's yaw by itself. With markers, the orientation their pose explains is taken.
With the logo alone, the one nearest the previous pose (within ``pose.max_prior_age_s``) is
taken, else the detector's; the pose then carries ``yaw_ambiguous = True`` (and so does the
target observation). When the logo's centre is the landing point the landing point is the same
in every orientation, so only the yaw is in doubt; an off-centre symmetric logo alone with no
previous pose gives no pose at all ("logo orientation ambiguous"), since the landing point
itself would be a guess.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import cv2
import numpy as np

from landing_target.config.model import PoseConfig
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.types import BoardPose, FloatArray, LogoDetection, MarkerDetection, PoseSolution
from landing_target.vision import pose_fit, pose_rolling
from landing_target.vision.pose import (
    PoseOutcome,
    PosePrior,
    _rotation_distance,
    _single_marker,
    estimate_pose,
    ideal_pixels,
    least_squares_fit,
)

_NO_DIST = np.zeros(5)
# The logo's corners join a marker pose when it reprojects them within this many pixels, or this
# fraction of the logo's side, whichever is larger.
_AGREE_PX = 3.0
_AGREE_FRACTION = 0.08


def _rms(obj: FloatArray, img: FloatArray, rvec: FloatArray, tvec: FloatArray, k: FloatArray) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, _NO_DIST)
    d = proj.reshape(-1, 2) - img.reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def _orderings(img: FloatArray, symmetry: int) -> list[FloatArray]:
    """The logo's corners in each of its alike orientations (the detector's first)."""
    step = 4 // max(symmetry, 1) if symmetry in (1, 2, 4) else 4
    return [np.roll(img, -j * step, axis=0) for j in range(4 // step)]


def _checked(best: PoseSolution, config: PoseConfig) -> str | None:
    if not (np.all(np.isfinite(best.rvec)) and np.all(np.isfinite(best.tvec_m))):
        return "non-finite pose"
    if best.tvec_m[2] <= 0:
        return "board behind the camera"
    r, _ = cv2.Rodrigues(best.rvec)
    if float(r[:, 2] @ best.tvec_m) >= 0:
        return "board seen from behind"
    if best.reproj_rms_px > config.max_reproj_rms_px:
        return f"reprojection error {best.reproj_rms_px:.2f} px > {config.max_reproj_rms_px:g} px"
    return None


def _to_board(sol: PoseSolution, rotation_deg: float, center_m: tuple[float, float]) -> PoseSolution:
    """A pose of the logo's own frame (centred, axis-aligned) as a pose of the board frame."""
    a = math.radians(rotation_deg)
    c, s = math.cos(a), math.sin(a)
    rz_inv = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    r_l, _ = cv2.Rodrigues(np.asarray(sol.rvec, dtype=np.float64).reshape(3, 1))
    r_b = np.asarray(r_l, dtype=np.float64) @ rz_inv
    t_b = np.asarray(sol.tvec_m, dtype=np.float64) - r_b @ np.array([center_m[0], center_m[1], 0.0])
    rv, _ = cv2.Rodrigues(r_b)
    return PoseSolution(np.asarray(rv, dtype=np.float64).reshape(3), t_b, sol.reproj_rms_px, sol.cov_tvec_m2)


def logo_alone(
    logo: LogoDetection, board: BoardSpec, camera: CameraModel, config: PoseConfig, prior: PosePrior | None
) -> PoseOutcome:
    spec = board.logo
    assert spec is not None
    if not np.all(np.isfinite(logo.corners_px)):
        return PoseOutcome(None, "non-finite logo corners")
    img = ideal_pixels(camera, np.asarray(logo.corners_px, dtype=np.float64))
    k = camera.camera_matrix
    options = []
    for order in _orderings(img, logo.symmetry):
        det = MarkerDetection(-1, order)
        best, alt, ratio = _single_marker(det, spec.size_m, (0.0, 0.0), order, k, config, prior)
        options.append(
            (
                _to_board(best, spec.rotation_deg, spec.center_m),
                None if alt is None else _to_board(alt, spec.rotation_deg, spec.center_m),
                ratio,
            )
        )
    symmetric = len(options) > 1
    if symmetric:
        if prior is not None:
            options.sort(key=lambda o: _rotation_distance(o[0].rvec, prior.rvec))
        elif spec.center_m != (0.0, 0.0):
            return PoseOutcome(None, "logo orientation ambiguous (off-centre symmetric logo, no markers, no prior)")
    best, alt, ratio = options[0]
    reason = _checked(best, config)
    if reason is not None:
        return PoseOutcome(None, reason)
    return PoseOutcome(BoardPose(best, alt, ratio, (), 4, "logo+ippe_square", yaw_ambiguous=symmetric), None)


def estimate_pose_with_logo(
    detections: Sequence[MarkerDetection],
    logo: LogoDetection | None,
    board: BoardSpec,
    camera: CameraModel,
    config: PoseConfig,
    prior: PosePrior | None = None,
    rolling: pose_rolling.RollingShutter | None = None,
) -> PoseOutcome:
    """The board's pose from its markers (foreign ids removed) and its logo, when found.
    ``rolling`` is for the markers' fit (:func:`estimate_pose`); the logo's own fit is rigid."""
    markers = estimate_pose(detections, board, camera, config, prior, rolling) if detections else None
    out = _with_logo(markers, detections, logo, board, camera, config, prior)
    if markers is not None and markers.jitter_peak_px is not None and out.jitter_peak_px is None:
        out = replace(out, jitter_peak_px=markers.jitter_peak_px)  # what the markers measured stands
    return out


def _with_logo(
    markers: PoseOutcome | None,
    detections: Sequence[MarkerDetection],
    logo: LogoDetection | None,
    board: BoardSpec,
    camera: CameraModel,
    config: PoseConfig,
    prior: PosePrior | None,
) -> PoseOutcome:
    if logo is None or board.logo is None:
        return markers if markers is not None else PoseOutcome(None, "no board marker")
    if markers is None or markers.pose is None:
        return logo_alone(logo, board, camera, config, prior)
    mp = markers.pose
    if not np.all(np.isfinite(logo.corners_px)):
        return markers
    k = camera.camera_matrix
    obj_logo = board.logo.corners_board_m()
    img_logo = ideal_pixels(camera, np.asarray(logo.corners_px, dtype=np.float64))
    orders = _orderings(img_logo, logo.symmetry)
    errs = [_rms(obj_logo, o, mp.rvec, mp.tvec_m, k) for o in orders]
    j = int(np.argmin(errs))
    if errs[j] > max(_AGREE_PX, _AGREE_FRACTION * logo.side_px):
        return markers  # the markers say the logo is elsewhere: they win
    used = [d for d in detections if d.marker_id in mp.marker_ids]
    by_id = board.corners_by_id_m
    obj = np.concatenate([by_id[d.marker_id] for d in used] + [obj_logo])
    img = np.concatenate([ideal_pixels(camera, d.corners_px) for d in used] + [orders[j]])
    # The markers' own pose is the start: the logo's corners agree with it (checked above).
    ls = least_squares_fit(obj, img, k, PosePrior(mp.rvec, mp.tvec_m, 0))
    if ls is None:
        return markers
    rv, tv = ls.rvec, ls.tvec_m
    cov: FloatArray | None = None
    gate = ls.rms_px
    final_rms = gate
    if config.reweight_markers:
        fit = pose_fit.reweighted(obj, img.reshape(-1), k, ls)
        rv, tv, keep, cov, final_rms = fit.rvec, fit.tvec_m, fit.keep, fit.cov_tvec_m2, fit.rms_px
        if not keep[-1]:
            return markers  # the logo was the outlier
        if not keep.all():
            sel = np.repeat(keep, 4)
            obj, img = obj[sel], img[sel]
            used = [d for d, kept in zip(used, keep[:-1], strict=True) if kept]
            gate = float("inf")
    sol = PoseSolution(rv, tv, final_rms, cov)
    gate = min(gate, sol.reproj_rms_px)
    if _checked(PoseSolution(rv, tv, gate), config) is not None:
        return markers
    ids = tuple(d.marker_id for d in used)
    return PoseOutcome(BoardPose(sol, None, 0.0, ids, len(obj), "sqpnp+irls+logo"), None)
