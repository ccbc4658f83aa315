"""A board pose through a rolling shutter: each corner at its own row's instant (pure).

A rolling-shutter sensor exposes row ``r`` of an ``H``-row frame at
``t + tau(r)``, ``tau(r) = ((r + 0.5) / H - 0.5) * readout`` (the frame's stamp ``t`` is the
mid-exposure of its centre row: :func:`landing_target.frame_time.row_offsets_ns`). While the
vehicle turns, the board moves in the camera frame during the readout, so its image is sheared
and bent, and a rigid board cannot explain it: the rigid fit leaves pixels of residual (and a
fixed reprojection gate refuses the frame) and its pose is biased.

Model: the board's points move in the camera frame as ``dP/dt = omega x P + v`` over the
readout (``omega``, rad/s, and ``v``, m/s, camera frame: the board's motion seen from the
camera, i.e. minus the camera's own rate). Corner ``i`` is seen where
``P_i + tau_i (omega x P_i + v)`` projects, ``P_i = R X_i + t`` being the board's pose at the
frame's stamp, which is what is returned. The 12 unknowns (pose, omega, v) are fitted by
Gauss-Newton to the corners, with a Gaussian prior on (omega, v): its mean is the motion
between the last two accepted poses when there are any (:func:`motion_between`), else zero.
A planar board's image says little about some combinations of the rate terms (a rotation and
a translation whose image motions nearly match); there the prior decides, elsewhere the image.

The gate: the fit's residual, with the degrees of freedom the rate terms took charged to it
(``rms * sqrt(N / (N - extra / 2))``, ``extra`` = the effective number of rate parameters the
data determined, the trace of the rate block of the hat matrix, N points): a camera model
that explains the image leaves the corners' noise; one that does not, pixels. So the gate is
the same number (``[pose] max_reproj_rms_px``), judged against what the model explains, not
widened.

No attitude stream is needed: the prior comes from the poses themselves, so a replay of plain
frames with ``[camera] readout_ms`` set gives the same poses as the live daemon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.frame_time import row_offsets_ns
from landing_target.types import FloatArray

# Prior sigmas of the rate terms: without a previous motion, about what a copter's attitude
# loop and descent do (60 deg/s, 3 m/s); with one, how much they change in a frame period.
SIGMA_OMEGA_FREE_RAD_S = 1.0
SIGMA_V_FREE_M_S = 3.0
SIGMA_OMEGA_TRACKED_RAD_S = 0.5
SIGMA_V_TRACKED_M_S = 1.5
# The corners' noise the residuals are weighed against when balancing them with the prior.
CORNER_SIGMA_PX = 0.3
_ITERATIONS = 8
# Per-marker re-weighting, as the rigid fit does (pose_fit.reweighted).
_SIGMA_FLOOR_PX = 0.02
_IRLS_ROUNDS = 2


@dataclass(frozen=True)
class BoardMotion:
    """The board's motion in the camera frame: ``dP/dt = omega x P + v`` (rad/s, m/s)."""

    omega_rad_s: FloatArray
    v_m_s: FloatArray


@dataclass(frozen=True)
class RollingFit:
    """The pose at the frame's stamp and the motion fitted with it.

    ``rms_px``: RMS residual of the fit; ``gate_rms_px``: the same with the rate terms' degrees
    of freedom charged (what the gate judges); ``rigid_rms_px`` is the rigid model's, for the
    record. ``cov_tvec_m2`` is the covariance of ``tvec_m`` with the rate terms marginalised.
    """

    rvec: FloatArray
    tvec_m: FloatArray
    motion: BoardMotion
    rms_px: float
    gate_rms_px: float
    extra_dof: float
    cov_tvec_m2: FloatArray | None
    keep: npt.NDArray[np.bool_]  # per-marker inlier flags


@dataclass(frozen=True)
class RollingShutter:
    """What the pose step needs to model a rolling shutter for one frame: the frame's height,
    the sensor's readout (first row to last, s), the board's motion expected from the
    previous poses (None: not known) and the camera's jitter as a recent frame measured it
    (:mod:`.pose_vibration`: how far it can move a corner, px; 0: none measured)."""

    height_px: int
    readout_s: float
    prior: BoardMotion | None = None
    jitter_peak_px: float = 0.0


def row_offsets_s(rows_px: FloatArray, height_px: int, readout_s: float) -> FloatArray:
    """Each row's exposure instant relative to the frame's stamp (the centre row), seconds
    (the rule is :func:`landing_target.frame_time.row_offsets_ns`)."""
    return row_offsets_ns(rows_px, height_px, readout_s * 1e3) / 1e9


def motion_between(
    rvec0: FloatArray, tvec0: FloatArray, t0_ns: int, rvec1: FloatArray, tvec1: FloatArray, t1_ns: int
) -> BoardMotion | None:
    """The board's mean motion in the camera frame between two poses (None if not later)."""
    dt = (t1_ns - t0_ns) / 1e9
    if dt <= 0:
        return None
    r0, _ = cv2.Rodrigues(np.asarray(rvec0, dtype=np.float64).reshape(3, 1))
    r1, _ = cv2.Rodrigues(np.asarray(rvec1, dtype=np.float64).reshape(3, 1))
    dr = np.asarray(r1, dtype=np.float64) @ np.asarray(r0, dtype=np.float64).T
    w, _ = cv2.Rodrigues(dr)
    omega = np.asarray(w, dtype=np.float64).reshape(3) / dt
    # P1 = dR P0 + d for every board point; the origin's path gives d.
    v = (np.asarray(tvec1, dtype=np.float64) - dr @ np.asarray(tvec0, dtype=np.float64)) / dt
    if not (np.all(np.isfinite(omega)) and np.all(np.isfinite(v))):
        return None
    return BoardMotion(omega, v)


def skew_stack(a: FloatArray) -> FloatArray:
    """Stacked cross-product matrices [a]x of N vectors (N x 3 x 3)."""
    z = np.zeros(len(a))
    return np.stack(
        [
            np.stack([z, -a[:, 2], a[:, 1]], axis=1),
            np.stack([a[:, 2], z, -a[:, 0]], axis=1),
            np.stack([-a[:, 1], a[:, 0], z], axis=1),
        ],
        axis=1,
    )


def damped_pose_step(h: FloatArray, grad: FloatArray, r: FloatArray,
                     t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray] | None:  # fmt: skip
    """One Gauss-Newton step of a fit whose first six unknowns are the pose (a small rotation
    w: R <- exp(w) R, then t): the step solving ``h step = -grad`` (a 1e-12 relative damping
    keeps a nearly singular system solvable), and the pose it moves to; None when singular or
    not finite. The rest of the step (the model's own terms) is the caller's to apply."""
    try:
        step = np.asarray(np.linalg.solve(h + 1e-12 * float(np.trace(h)) * np.eye(len(h)), -grad), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(step)):
        return None
    dr, _ = cv2.Rodrigues(step[:3].reshape(3, 1))
    return step, np.asarray(dr, dtype=np.float64) @ r, np.asarray(t + step[3:6], dtype=np.float64)


def pinhole(q: FloatArray, k: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Pixels (N x 2) of camera-frame points ``q`` (N x 3) through ``k`` (no distortion: ideal
    pixels), and the projection's Jacobian with respect to each point (N x 2 x 3)."""
    iz = 1.0 / q[:, 2]
    fx, skew, cx, fy, cy = k[0, 0], k[0, 1], k[0, 2], k[1, 1], k[1, 2]
    x, y = q[:, 0] * iz, q[:, 1] * iz
    proj = np.column_stack([fx * x + skew * y + cx, fy * y + cy])
    dpi = np.zeros((len(q), 2, 3))
    dpi[:, 0, 0] = fx * iz
    dpi[:, 0, 1] = skew * iz
    dpi[:, 0, 2] = -(fx * x + skew * y) * iz
    dpi[:, 1, 1] = fy * iz
    dpi[:, 1, 2] = -fy * y * iz
    return proj, dpi


def _project(
    obj: FloatArray, r: FloatArray, t: FloatArray, omega: FloatArray, v: FloatArray, tau: FloatArray, k: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Projections (N x 2) of the board points at their own instants and the Jacobian
    (2N x 12) with respect to (small rotation w: R <- exp(w) R, t, omega, v)."""
    n = len(obj)
    a = obj @ r.T
    p = a + t
    q = p + tau[:, None] * (np.cross(omega, p) + v)
    proj, dpi = pinhole(q, k)
    om = np.broadcast_to(omega, (n, 3))
    m = np.eye(3)[None] + tau[:, None, None] * skew_stack(om)  # dQ/dP
    dq_dw = -m @ skew_stack(a)
    dq_domega = -tau[:, None, None] * skew_stack(p)
    dq_dv = tau[:, None, None] * np.eye(3)[None]
    dq = np.concatenate([dq_dw, m, dq_domega, dq_dv], axis=2)  # N x 3 x 12
    jac = (dpi @ dq).reshape(2 * n, 12)
    return proj, jac


def fit(
    obj: FloatArray,
    img: FloatArray,
    rows_px: FloatArray,
    height_px: int,
    readout_s: float,
    k: FloatArray,
    rvec: FloatArray,
    tvec: FloatArray,
    prior: BoardMotion | None,
    reweight: bool = True,
) -> RollingFit | None:
    """The rolling-shutter pose of a board (points four per marker, ideal pixels; ``rows_px``
    the corners' rows as the sensor read them), started from a rigid fit. None if it fails."""
    tau = row_offsets_s(rows_px, height_px, readout_s)
    n = len(obj)
    n_markers = n // 4
    if prior is None:
        mean = np.zeros(6)
        sig = np.array([SIGMA_OMEGA_FREE_RAD_S] * 3 + [SIGMA_V_FREE_M_S] * 3)
    else:
        mean = np.concatenate([prior.omega_rad_s, prior.v_m_s])
        sig = np.array([SIGMA_OMEGA_TRACKED_RAD_S] * 3 + [SIGMA_V_TRACKED_M_S] * 3)
    lam = np.zeros((12, 12))
    lam[6:, 6:] = np.diag((CORNER_SIGMA_PX / sig) ** 2)  # in units of the corner weight
    rm, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    r = np.asarray(rm, dtype=np.float64)
    t = np.asarray(tvec, dtype=np.float64).reshape(3).copy()
    theta = mean.copy()
    target = np.asarray(img, dtype=np.float64).reshape(-1)
    keep = np.ones(n_markers, dtype=bool)
    w_marker = np.ones(n_markers)
    rounds = (_IRLS_ROUNDS if reweight and n_markers > 1 else 0) + 1
    h = np.eye(12)
    jw = np.zeros((2 * n, 12))
    jac = np.zeros((2 * n, 12))
    for round_i in range(rounds):
        w2 = np.repeat(np.where(keep, w_marker, 0.0), 8)
        for _ in range(_ITERATIONS):
            proj, jac = _project(obj, r, t, theta[:3], theta[3:], tau, k)
            res = proj.reshape(-1) - target
            jw = jac * w2[:, None]
            h = jac.T @ jw + lam * float(np.mean(w2[w2 > 0]))
            g = jw.T @ res
            g[6:] += (lam[6:, 6:] * float(np.mean(w2[w2 > 0]))) @ (theta - mean)
            stepped = damped_pose_step(h, g, r, t)
            if stepped is None:
                return None
            step, r, t = stepped
            theta = theta + step[6:]
            if float(np.max(np.abs(step[:6]))) < 1e-9:
                break
        if round_i == rounds - 1:
            break
        proj, _ = _project(obj, r, t, theta[:3], theta[3:], tau, k)
        d = (proj - img.reshape(-1, 2)).reshape(-1, 4, 2)
        res_m = np.sqrt(np.mean(np.sum(d * d, axis=2), axis=1))
        if keep.sum() >= 3:
            ref = float(np.median(res_m[keep]))
            keep = keep & ~(res_m > max(6.0 * ref, 0.5))
        var = res_m * res_m * 4.0 + _SIGMA_FLOOR_PX**2
        w_marker = (CORNER_SIGMA_PX**2) / var
    proj, jac = _project(obj, r, t, theta[:3], theta[3:], tau, k)
    sel = np.repeat(keep, 4)
    d = proj[sel] - img.reshape(-1, 2)[sel]
    n_used = int(sel.sum())
    rms = float(math.sqrt(float(np.mean(np.sum(d * d, axis=1)))))
    # Effective rate parameters: the rate block of the hat matrix, unweighted (each point alike).
    j_used = jac[np.repeat(sel, 2)]
    jtj = j_used.T @ j_used
    lam_u = lam  # the prior in units of one unit-weight point
    try:
        hat = np.linalg.solve(jtj + lam_u + 1e-12 * float(np.trace(jtj)) * np.eye(12), jtj)
    except np.linalg.LinAlgError:
        return None
    extra = float(np.clip(np.trace(hat[6:, 6:]), 0.0, 6.0))
    left = n_used - extra / 2.0
    gate = rms * math.sqrt(n_used / left) if left > 3.0 else float("inf")
    cov = None
    try:
        c = np.linalg.inv(h) * CORNER_SIGMA_PX**2
        ct = np.asarray(0.5 * (c[3:6, 3:6] + c[3:6, 3:6].T), dtype=np.float64)
        if np.all(np.isfinite(ct)) and np.all(np.diag(ct) > 0):
            cov = ct
    except np.linalg.LinAlgError:
        cov = None
    rv, _ = cv2.Rodrigues(r)
    out_r = np.asarray(rv, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(out_r)) and np.all(np.isfinite(t)) and np.all(np.isfinite(theta))):
        return None
    return RollingFit(out_r, t, BoardMotion(theta[:3].copy(), theta[3:].copy()), rms, gate, extra, cov, keep)
