"""Board pose from marker detections: pure functions over pixels, board and camera model.

* One marker: IPPE_SQUARE, which returns both planar solutions with their errors (a square
  seen nearly head-on is ambiguous). The clearly better one wins; when they are close, the one
  nearer the previous pose wins (as AprilTag and ArduPilot's users learned the hard way).
* Several markers: a least-squares fit over every visible corner (Gauss-Newton,
  :mod:`.pose_fit`), started from the previous pose while tracking and from SQPNP otherwise,
  then re-weighted marker by marker (below).

Markers do not locate their corners equally well: a small one (cells of two or three pixels)
has corners a few tenths of a pixel off where a large one's are within a few hundredths, and a
marker half in a shadow or misread can be off by pixels. So the multi-marker fit is iteratively
re-weighted per marker: each marker's weight is 1 / (its own RMS residual^2 + a floor^2), a
marker whose residual is many times the others' is dropped (with three or more markers, where
"the others" means something), and the fit repeated. The weights are that marker's measured
corner variance, so the same fit also gives the covariance of the landing point, which the
pose filter (:mod:`landing_target.vision.pose_filter`) weighs each measurement by.

Image points are undistorted once to ideal pixels (camera matrix, no distortion), so pinhole and
fisheye lenses go through the same solver, and reprojection errors stay in pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from landing_target.config.model import PoseConfig
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel, undistort_to_normalized
from landing_target.types import BoardPose, FloatArray, MarkerDetection, PoseSolution
from landing_target.vision import pose_fit, pose_rolling, pose_vibration

_NO_DIST = np.zeros(5)


@dataclass(frozen=True)
class PosePrior:
    """The previous accepted pose, when it was seen (monotonic ns) and its fit's RMS residual
    (px; None: not known)."""

    rvec: FloatArray
    tvec_m: FloatArray
    t_capture_ns: int
    rms_px: float | None = None


@dataclass(frozen=True)
class PoseOutcome:
    pose: BoardPose | None
    reason: str | None  # why there is no pose, when there is none
    # The camera's jitter a vibration fit measured on this frame (its peak image motion, px).
    jitter_peak_px: float | None = None


# A fit started from the previous pose is checked against one started from SQPNP (the better
# one is kept) when its least-squares RMS is over both this (px) and _WARM_CHECK_GROWTH times the
# previous fit's: a wrong basin shows as a residual that grew, and the check costs only on such
# frames. Sharp rendered frames fit to about 0.1 px, real blurred video to 1-2.5 px.
_WARM_CHECK_RMS_PX = 0.5
_WARM_CHECK_GROWTH = 1.5


def least_squares_fit(obj: FloatArray, img: FloatArray, k: FloatArray,
                      prior: PosePrior | None) -> pose_fit.Evaluation | None:  # fmt: skip
    """The least-squares multi-marker fit (ideal pixels), or None if no solver found one.

    Started from the previous pose when there is one (a frame later, the board has moved a
    few pixels: Gauss-Newton converges from there in two or three steps, where SQPNP costs as
    much as the whole refinement); from SQPNP when there is none, when that fit does not
    converge, or when its residual grew enough that a wrong basin is possible
    (:data:`_WARM_CHECK_RMS_PX`, :data:`_WARM_CHECK_GROWTH`: then both are fitted and the
    smaller residual wins)."""
    img_flat = img.reshape(-1)
    warm: pose_fit.Evaluation | None = None
    if prior is not None:
        ev, converged = pose_fit.least_squares(obj, img_flat, k, prior.rvec, prior.tvec_m)
        usual = _WARM_CHECK_RMS_PX
        if prior.rms_px is not None:
            usual = max(usual, _WARM_CHECK_GROWTH * prior.rms_px)
        if converged and ev.rms_px <= usual:
            return ev
        warm = ev if converged else None
    ok, rvec, tvec = cv2.solvePnP(obj, img.reshape(-1, 1, 2), k, _NO_DIST, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return warm
    cold, _ = pose_fit.least_squares(obj, img_flat, k, np.asarray(rvec, dtype=np.float64).reshape(3),
                                     np.asarray(tvec, dtype=np.float64).reshape(3))  # fmt: skip
    if warm is not None and float(warm.marker_ms_px2.sum()) < float(cold.marker_ms_px2.sum()):
        return warm
    return cold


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
    img_flat = np.ascontiguousarray(img, dtype=np.float64).reshape(-1)
    sols = []
    for i in range(int(n)):
        # IPPE's solutions come from the homography of the four corners, not from a least-squares
        # fit: on a large marker that alone leaves px-level reprojection error, so each one is
        # polished (it stays in its own basin, so the two solutions remain distinct).
        ev, _ = pose_fit.least_squares(obj, img_flat, k, np.asarray(rvecs[i], dtype=np.float64).reshape(3),
                                       np.asarray(tvecs[i], dtype=np.float64).reshape(3))  # fmt: skip
        rvec = ev.rvec
        r, _ = cv2.Rodrigues(rvec)
        tvec = ev.tvec_m - r @ offset
        rms = ev.rms_px
        # Four corners fix all six degrees of freedom, so the residual says little about the
        # corners' noise: the floor keeps the covariance from claiming a perfect fit.
        var = max(rms * rms * 4.0, pose_fit.SIGMA_FLOOR_PX**2 * 25.0)
        if offset.any():  # the covariance of the board origin's tvec, not the marker centre's
            _, jac = pose_fit.evaluate_points(obj + offset, img_flat, k, rvec, tvec)
        else:
            jac = ev.jacobian
        cov = pose_fit.covariance_tvec(jac, np.full(8, 1.0 / var))
        sols.append(PoseSolution(rvec, tvec, rms, cov))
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
    rolling: pose_rolling.RollingShutter | None = None,
) -> PoseOutcome:
    """Pose of the board from the detections of its markers (foreign ids already removed).

    With ``rolling`` (a rolling-shutter sensor), each corner is taken at its own row's instant
    and the pose is the board's at the frame's stamp (:mod:`.pose_rolling`)."""
    jitter: float | None = None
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
    rigid_start: tuple[FloatArray, FloatArray, FloatArray, list[tuple[MarkerDetection, MarkerSpec]],
                       pose_fit.Evaluation] | None = None
    if len(pairs) == 1:
        d, m = pairs[0]
        best, alt, ratio = _single_marker(d, m.size_m, m.center_m, img, k, config, prior)
        gate_rms_px = best.reproj_rms_px
        method = "ippe_square"
        if rolling is not None and rolling.prior is not None:
            # One marker cannot tell a shear from a tilt: only a known motion is modelled.
            rs = pose_rolling.fit(board.corners_by_id_m[m.marker_id], img, corners[:, 1], rolling.height_px,
                                  rolling.readout_s, k, best.rvec, best.tvec_m, rolling.prior, reweight=False)
            if rs is not None:
                best = PoseSolution(rs.rvec, rs.tvec_m, rs.rms_px, best.cov_tvec_m2)
                gate_rms_px = min(rs.gate_rms_px, gate_rms_px)  # never stricter than the rigid gate
                method = "ippe_square+rs"
    else:
        by_id = board.corners_by_id_m
        obj = np.concatenate([by_id[m.marker_id] for _, m in pairs])
        ls = least_squares_fit(obj, img, k, prior)
        if ls is None:
            return PoseOutcome(None, "solver failed")
        rvec, tvec = ls.rvec, ls.tvec_m
        method = "sqpnp+lm"
        cov: FloatArray | None = None
        # The gate asks whether a rigid board explains the corners: the least-squares fit has
        # the smallest RMS there is, and a re-weighted fit over the same markers trades some of
        # it for accuracy (a down-weighted marker's residual grows), so with every marker kept
        # the gate is judged on the least-squares fit's RMS.
        gate_rms_px = ls.rms_px
        final_rms_px = gate_rms_px
        rigid_start = (obj, img, corners, pairs, ls)
        rs = None
        if rolling is not None:
            rs = pose_rolling.fit(obj, img, corners[:, 1], rolling.height_px, rolling.readout_s, k, rvec, tvec,
                                  rolling.prior, reweight=config.reweight_markers)
        if rs is not None:
            # The rolling-shutter model replaces the rigid one, gate included (its own residual).
            # A rigid board is the model with its rates at zero, so a frame the rigid fit explains
            # is explained: the gate is never stricter than the rigid one (its re-weighting and
            # the rates' charged degrees of freedom can put a 2.0 px real frame at 2.1 px).
            rvec, tvec, cov, keep = rs.rvec, rs.tvec_m, rs.cov_tvec_m2, rs.keep
            gate_rms_px = min(rs.gate_rms_px, gate_rms_px)
            if not keep.all():
                drop = {pairs[i][0].marker_id for i in np.flatnonzero(~keep)}
                pairs = [p for p in pairs if p[0].marker_id not in drop]
                ids = tuple(d.marker_id for d, _ in pairs)
                sel = np.repeat(keep, 4)
                obj, img, corners = obj[sel], img[sel], corners[sel]
            method = "sqpnp+rs"
            best = PoseSolution(rvec, tvec, rs.rms_px, cov)
            if rolling is not None and gate_rms_px > pose_vibration.ENGAGE_FRACTION * config.max_reproj_rms_px:
                # The rates did not explain the frame: try the camera's jitter as well ("jello").
                vib = pose_vibration.fit(obj, img, corners[:, 1], rolling.height_px, rolling.readout_s, k, rs,
                                         rolling.prior)
                if vib is not None and vib.explains(rs) and vib.fit.gate_rms_px < gate_rms_px:
                    vf = vib.fit
                    # Remembered for the next frames only when the tones explained this one.
                    jitter = vib.jitter_peak_px(k) if vf.gate_rms_px <= config.max_reproj_rms_px else None
                    gate_rms_px = vf.gate_rms_px
                    if not vf.keep.all():
                        drop = {pairs[i][0].marker_id for i in np.flatnonzero(~vf.keep)}
                        pairs = [p for p in pairs if p[0].marker_id not in drop]
                        ids = tuple(d.marker_id for d, _ in pairs)
                        sel = np.repeat(vf.keep, 4)
                        obj, img, corners = obj[sel], img[sel], corners[sel]
                    method = "sqpnp+rs+vib"
                    best = PoseSolution(vf.rvec, vf.tvec_m, vf.rms_px, vf.cov_tvec_m2)
        elif config.reweight_markers:
            fit = pose_fit.reweighted(obj, img.reshape(-1), k, ls)
            rvec, tvec, keep, cov, final_rms_px = fit.rvec, fit.tvec_m, fit.keep, fit.cov_tvec_m2, fit.rms_px
            if not keep.all():
                drop = {pairs[i][0].marker_id for i in np.flatnonzero(~keep)}
                pairs = [p for p in pairs if p[0].marker_id not in drop]
                ids = tuple(d.marker_id for d, _ in pairs)
                sel = np.repeat(keep, 4)
                obj, img = obj[sel], img[sel]
                corners = corners[sel]
                gate_rms_px = float("inf")  # other markers now: judged on this fit alone
            method = "sqpnp+irls"
        if rs is None:
            best = PoseSolution(rvec, tvec, final_rms_px, cov)
            gate_rms_px = min(gate_rms_px, best.reproj_rms_px)
        alt, ratio = None, 0.0
    limit = config.max_reproj_rms_px
    if rolling is not None and rolling.jitter_peak_px > 0 and gate_rms_px > limit:
        # The camera shakes (a recent frame's tones measured it), and this frame's markers are too
        # few for the tones, or their edges too bent by it for the detector to place the corners:
        # the jitter moves each corner by up to its peak, which is residual the camera model
        # accounts for, so that much is allowed on top of the gate, and the covariance takes it in.
        limit = math.hypot(limit, rolling.jitter_peak_px)
        if rigid_start is not None and "+vib" not in method:
            # Without the tones, a rate over the readout takes the jitter's own rate (5 rad/s at
            # 0.4 deg and 120 Hz) for the board's motion and tilts the pose (5 % of range on four
            # markers, where the rigid board is within 0.5-1.3 %: tests/test_pose_rolling.py):
            # the rigid board averages the wave instead.
            obj, img, corners, pairs, rigid = rigid_start
            rvec, tvec = rigid.rvec, rigid.tvec_m
            ids = tuple(d.marker_id for d, _ in pairs)
            # Unweighted (the least-squares fit): the residual is the wave, not each marker's
            # noise, so weighing markers by it would lean on whichever the wave happened to spare.
            # The covariance takes the residual as every corner's variance.
            gate_rms_px = rigid.rms_px
            var = max(gate_rms_px * gate_rms_px / 2.0, pose_rolling.CORNER_SIGMA_PX**2)
            cov = pose_fit.covariance_tvec(rigid.jacobian, np.full(2 * len(obj), 1.0 / var))
            best = PoseSolution(rvec, tvec, gate_rms_px, cov)
            method = "sqpnp+lm+jitter"
        else:
            method += "+jitter"
            best = _inflated(best, gate_rms_px)
    if not (np.all(np.isfinite(best.rvec)) and np.all(np.isfinite(best.tvec_m))):
        return PoseOutcome(None, "non-finite pose")
    if best.tvec_m[2] <= 0:
        return PoseOutcome(None, "board behind the camera")
    r, _ = cv2.Rodrigues(best.rvec)
    if float(r[:, 2] @ best.tvec_m) >= 0:
        return PoseOutcome(None, "board seen from behind")
    if gate_rms_px > limit:
        return PoseOutcome(None, f"reprojection error {gate_rms_px:.2f} px > {limit:.3g} px", jitter)
    return PoseOutcome(BoardPose(best, alt, ratio, ids, len(corners), method), None, jitter)


def _inflated(sol: PoseSolution, gate_rms_px: float) -> PoseSolution:
    """``sol`` with its covariance scaled to a corner variance of the residual left (per
    coordinate) where that is more than the corner noise the fit assumed."""
    if sol.cov_tvec_m2 is None:
        return sol
    scale = max(1.0, gate_rms_px * gate_rms_px / 2.0 / pose_rolling.CORNER_SIGMA_PX**2)
    return PoseSolution(sol.rvec, sol.tvec_m, sol.reproj_rms_px, sol.cov_tvec_m2 * scale)
