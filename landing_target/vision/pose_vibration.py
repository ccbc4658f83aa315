"""A board pose through a rolling shutter on a vibrating camera ("jello") (pure).

Props shake a camera at 50-250 Hz. Through a rolling shutter each row sees the camera at its
own attitude, so a board's image is waved row by row: a 20 ms readout spans 2.4 periods of a
120 Hz tone, which one rate per frame (:mod:`.pose_rolling`) cannot explain, and its gate
refuses the frame (at 0.4 deg, 3.7 px of wave at f = 532 px) or keeps a biased pose.

Model: :mod:`.pose_rolling`'s ``q_i = P_i + tau_i (omega x P_i + v)`` plus the camera's attitude
jitter ``delta(tau)`` (rad, camera frame), which turns each point about the camera:
``q_i += delta(tau_i) x P_i``. Each axis ``j`` is one tone,
``delta_j(tau) = a_j sin(2 pi f_j tau) + b_j (cos(2 pi f_j tau) - 1)``: zero at the frame's
stamp, so the pose returned is the board's at the stamp (vibration included), as
:mod:`.pose_rolling`'s is. The axes get their own frequencies because props do not spin in
step. The three frequencies are searched over :data:`BAND_HZ` on the linearised problem (every
candidate at once, then axis by axis), and the 18 unknowns (pose, omega, v, a, b) are then
refined by Gauss-Newton; a, b have a zero-mean prior of :data:`SIGMA_VIB_RAD`.

The gate is :mod:`.pose_rolling`'s: the residual with the degrees of freedom the motion terms
took charged to it (the trace of their block of the hat matrix), plus one per searched
frequency. So corners scattered at random, or a marker moved alone, stay unexplained: a tone
moves every marker on the same rows alike. It needs :data:`MIN_MARKERS` markers (a few
markers' rows are too few samples to tell a tone from a displaced marker), and drops a marker
whose residual is many times the others', as the other fits do.

The covariance is the fit's with the corner variance taken from the residual left (never below
:data:`.pose_rolling.CORNER_SIGMA_PX`), so what the model did not explain widens it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray
from landing_target.vision import pose_rolling
from landing_target.vision.pose_rolling import BoardMotion, RollingFit

# Props and motors of small multirotors: 2400-15000 rpm.
BAND_HZ = (40.0, 250.0)
# The candidates' spacing (Gauss-Newton refines the frequencies from there): over a 20 ms
# readout a 2 Hz error turns the tone by 0.25 rad.
STEP_HZ = 4.0
# How far Gauss-Newton may move a searched frequency per step (and its prior's width about it).
SIGMA_F_HZ = 10.0
# A soft-mounted camera's jitter is a fraction of a degree; a hard-mounted one a degree or two.
SIGMA_VIB_RAD = math.radians(1.0)
MIN_MARKERS = 5
# The share of the rates' residual variance the tones must take out to count as explaining a frame.
# (The corpus's hand-held webcam clip, which has no props: the tones shave 0.2-0.6 px off 2.1-2.4
# px, or only by dropping markers; a 0.15-0.4 deg jello render: 2-5 px down to 0.2-1.4 px.)
MIN_EXPLAINED = 0.5
# How long the jitter a frame measured is taken as the camera's (the pose gate allows it on the
# next frames): a vehicle's vibration follows its throttle, which changes over seconds.
JITTER_MEMORY_S = 2.0
# Tried when the rates' fit leaves more than this fraction of [pose] max_reproj_rms_px.
ENGAGE_FRACTION = 1.0
_ITERATIONS = 8
_AXIS_ROUNDS = 1  # a second sweep changed no pose on the severe jello descents (seeds 0, 1) at 1.7x the CPU
_PASSES = 2  # search, refine, search again about the refined pose, refine
_OUTLIER_RATIO = 6.0
_OUTLIER_MIN_PX = 0.5
_SIGMA_FLOOR_PX = 0.02
_ROUNDS = 3  # unit weights, then re-weighted twice


@dataclass(frozen=True)
class VibrationFit:
    """The fit (pose at the stamp, motion, residuals, gate, covariance, kept markers) and the
    jitter found: ``tone_hz`` per camera axis and its peak amplitude (rad) over the readout."""

    fit: RollingFit
    tone_hz: FloatArray
    amplitude_rad: FloatArray

    def explains(self, rates: RollingFit) -> bool:
        """Whether the tones explain what the rates' fit of the same markers left: every marker
        kept (a fit that had to drop one to look good explains less, not more) and at least
        :data:`MIN_EXPLAINED` of the rates' residual variance taken out (a few tenths of a pixel
        shaved off by 15 more unknowns is fitting the corners' noise, not a tone)."""
        return bool(self.fit.keep.all()) and self.fit.rms_px**2 <= (1.0 - MIN_EXPLAINED) * rates.rms_px**2

    def jitter_peak_px(self, k: FloatArray) -> float:
        """How far the jitter can move a corner near the optical axis (px, both tones at their
        peaks): a turn about the camera's x axis moves the image along y by fy per rad, one
        about y along x by fx. (The roll about the optical axis moves the image edges only;
        left out.) No corner residual the jitter causes is larger."""
        ax, ay = float(self.amplitude_rad[0]), float(self.amplitude_rad[1])
        return math.sqrt((float(k[1, 1]) * ax) ** 2 + (float(k[0, 0]) * ay) ** 2)


def _parts(
    obj: FloatArray, r: FloatArray, t: FloatArray, theta: FloatArray, tau: FloatArray, k: FloatArray,
    s: FloatArray, c: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Projections (N x 2), the Jacobian (2N x 12) of (w, t, omega, v) and the per-point
    Jacobian of the jitter ``delta`` (N x 2 x 3), at ``theta`` = (omega, v, a, b)."""
    n = len(obj)
    a_pts = obj @ r.T
    p = a_pts + t
    omega, v = theta[0:3], theta[3:6]
    delta = s * theta[6:9] + c * theta[9:12]
    q = p + tau[:, None] * (np.cross(omega, p) + v) + np.cross(delta, p)
    proj, dpi = pose_rolling.pinhole(q, k)
    sk = pose_rolling.skew_stack
    m = np.eye(3)[None] + tau[:, None, None] * sk(np.broadcast_to(omega, (n, 3))) + sk(delta)  # dQ/dP
    dq = np.concatenate([-m @ sk(a_pts), m, -tau[:, None, None] * sk(p), tau[:, None, None] * np.eye(3)[None]], axis=2)
    jac = (dpi @ dq).reshape(2 * n, 12)
    g = dpi @ -sk(p)  # d proj / d delta
    return proj, jac, g


def _tones(tau: FloatArray, f_hz: FloatArray) -> tuple[FloatArray, FloatArray]:
    """sin and cos - 1 of each axis's tone at each point's instant (... x N x 3)."""
    ph = 2.0 * math.pi * tau[..., :, None] * f_hz[..., None, :]
    return np.sin(ph), np.cos(ph) - 1.0


def _full_jacobian(jac: FloatArray, g: FloatArray, s: FloatArray, c: FloatArray) -> FloatArray:
    """(..., 2N, 18): the 12 columns of ``jac`` and the six of the tones' amplitudes."""
    n = g.shape[0]
    ja = (g * s[..., :, None, :]).reshape(*s.shape[:-2], 2 * n, 3)
    jb = (g * c[..., :, None, :]).reshape(*s.shape[:-2], 2 * n, 3)
    base = np.broadcast_to(jac, (*s.shape[:-2], 2 * n, 12))
    return np.concatenate([base, ja, jb], axis=-1)


def _search(
    tau: FloatArray, jac: FloatArray, g: FloatArray, res: FloatArray, w: FloatArray, lam: FloatArray,
    dev: FloatArray, start_hz: FloatArray | None = None,
) -> FloatArray:
    """The axes' frequencies that leave the least linearised cost (residual + prior), from the
    rates' fit with no jitter: one frequency for all three axes first (unless ``start_hz``),
    then axis by axis."""
    grid = np.arange(BAND_HZ[0], BAND_HZ[1] + 1e-9, STEP_HZ)
    prior_cost = float(dev @ lam @ dev)

    def costs(freqs: FloatArray) -> FloatArray:  # freqs: F x 3
        s, c = _tones(np.broadcast_to(tau, (len(freqs), len(tau))), freqs)
        jf = _full_jacobian(jac, g, s, c)
        jw = jf * w[None, :, None]
        h = np.swapaxes(jf, 1, 2) @ jw + lam[None]
        grad = np.swapaxes(jw, 1, 2) @ res + (lam @ dev)[None]
        h = h + 1e-12 * np.trace(h, axis1=1, axis2=2)[:, None, None] * np.eye(18)[None]
        try:
            step = np.linalg.solve(h, grad[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return np.full(len(freqs), np.inf)
        out = float(res @ (w * res)) + prior_cost - np.sum(grad * step, axis=1)
        return np.where(np.isfinite(out), out, np.inf)

    if start_hz is None:
        best = np.full(3, grid[int(np.argmin(costs(np.repeat(grid[:, None], 3, axis=1))))])
    else:
        best = start_hz.copy()
    for _ in range(_AXIS_ROUNDS):
        for j in range(3):
            cand = np.repeat(best[None], len(grid), axis=0)
            cand[:, j] = grid
            best = cand[int(np.argmin(costs(cand)))].copy()
    return best


def _with_frequencies(jf: FloatArray, g: FloatArray, tau: FloatArray, f_hz: FloatArray,
                      theta: FloatArray) -> FloatArray:
    """``jf`` (2N x 18) with the three columns of the tones' frequencies (per Hz)."""
    ph = 2.0 * math.pi * tau[:, None] * f_hz[None, :]
    d_delta = 2.0 * math.pi * tau[:, None] * (theta[6:9] * np.cos(ph) - theta[9:12] * np.sin(ph))  # N x 3
    jfreq = (g * d_delta[:, None, :]).reshape(-1, 3)
    return np.concatenate([jf, jfreq], axis=1)


def fit(
    obj: FloatArray,
    img: FloatArray,
    rows_px: FloatArray,
    height_px: int,
    readout_s: float,
    k: FloatArray,
    start: RollingFit,
    prior: BoardMotion | None,
) -> VibrationFit | None:
    """The pose with the camera's jitter modelled (points four per marker, ideal pixels,
    ``rows_px`` the corners' rows as read), started from a rolling-shutter fit of the same
    points (its kept markers only). None if there are too few markers or the fit fails."""
    n = len(obj)
    n_markers = n // 4
    if n_markers < MIN_MARKERS or readout_s <= 0:
        return None
    tau = pose_rolling.row_offsets_s(rows_px, height_px, readout_s)
    if prior is None:
        mean = np.zeros(6)
        sig = [pose_rolling.SIGMA_OMEGA_FREE_RAD_S] * 3 + [pose_rolling.SIGMA_V_FREE_M_S] * 3
    else:
        mean = np.concatenate([prior.omega_rad_s, prior.v_m_s])
        sig = [pose_rolling.SIGMA_OMEGA_TRACKED_RAD_S] * 3 + [pose_rolling.SIGMA_V_TRACKED_M_S] * 3
    mu = np.concatenate([mean, np.zeros(6)])
    lam = np.zeros((18, 18))
    lam[6:, 6:] = np.diag((pose_rolling.CORNER_SIGMA_PX / np.array(sig + [SIGMA_VIB_RAD] * 6)) ** 2)
    lam_f = np.zeros((21, 21))
    lam_f[:18, :18] = lam
    lam_f[18:, 18:] = np.eye(3) * (pose_rolling.CORNER_SIGMA_PX / SIGMA_F_HZ) ** 2
    rm, _ = cv2.Rodrigues(np.asarray(start.rvec, dtype=np.float64).reshape(3, 1))
    r0 = np.asarray(rm, dtype=np.float64)
    t0 = np.asarray(start.tvec_m, dtype=np.float64).reshape(3).copy()
    theta0 = np.concatenate([start.motion.omega_rad_s, start.motion.v_m_s, np.zeros(6)])
    target = np.asarray(img, dtype=np.float64).reshape(-1)
    keep: npt.NDArray[np.bool_] = np.ones(n_markers, dtype=bool)
    w_marker = np.ones(n_markers)
    for attempt in range(_ROUNDS):
        w = np.repeat(np.where(keep, w_marker, 0.0), 8)
        r, t, theta = r0.copy(), t0.copy(), theta0.copy()
        f_hz = np.zeros(3)
        for _pass in range(_PASSES):
            # Frequencies from the linearised problem at the current pose and rates, jitter zero
            # (the tones are linear in their amplitudes, so each candidate is solved exactly).
            theta[6:] = 0.0
            s0, c0 = _tones(tau, np.zeros(3))
            proj, jac, g = _parts(obj, r, t, theta, tau, k, s0, c0)
            res = proj.reshape(-1) - target
            dev = np.concatenate([np.zeros(6), theta - mu])
            f_hz = _search(tau, jac, g, res, w, lam, dev, f_hz if _pass else None)
            f_searched = f_hz.copy()
            for _ in range(_ITERATIONS):
                s, c = _tones(tau, f_hz)
                proj, jac, g = _parts(obj, r, t, theta, tau, k, s, c)
                res = proj.reshape(-1) - target
                jf = _with_frequencies(_full_jacobian(jac, g, s, c), g, tau, f_hz, theta)
                jw = jf * w[:, None]
                h = jf.T @ jw + lam_f
                grad = jw.T @ res
                grad[6:18] += lam[6:, 6:] @ (theta - mu)
                grad[18:] += lam_f[18:, 18:] @ (f_hz - f_searched)
                stepped = pose_rolling.damped_pose_step(h, grad, r, t)
                if stepped is None:
                    return None
                step, r, t = stepped
                theta = theta + step[6:18]
                f_hz = np.clip(f_hz + np.clip(step[18:], -SIGMA_F_HZ, SIGMA_F_HZ), *BAND_HZ)
                if float(np.max(np.abs(step[:6]))) < 1e-9:
                    break
        s, c = _tones(tau, f_hz)
        proj, jac, g = _parts(obj, r, t, theta, tau, k, s, c)
        d = (proj - img.reshape(-1, 2)).reshape(-1, 4, 2)
        res_m = np.sqrt(np.mean(np.sum(d * d, axis=2), axis=1))
        if attempt == _ROUNDS - 1:
            break
        if keep.sum() > MIN_MARKERS:
            ref = float(np.median(res_m[keep]))
            keep = keep & ~(res_m > max(_OUTLIER_RATIO * ref, _OUTLIER_MIN_PX))
        # Re-weighted marker by marker, as the rigid fit is (a marker the tones cannot place
        # loses its weight, so it cannot pull the tones towards itself), from where this round
        # ended, tones searched afresh.
        w_marker = 1.0 / (res_m * res_m * 4.0 + _SIGMA_FLOOR_PX**2)
        w_marker = w_marker / float(np.mean(w_marker[keep])) if keep.any() else w_marker
        r0, t0 = r, t
        theta0 = np.concatenate([theta[:6], np.zeros(6)])
    if keep.sum() < MIN_MARKERS:
        return None
    sel = np.repeat(keep, 4)
    n_used = int(sel.sum())
    rms = float(math.sqrt(float(np.mean(np.sum(d.reshape(-1, 2)[sel] ** 2, axis=1)))))
    jf = _with_frequencies(_full_jacobian(jac, g, s, c), g, tau, f_hz, theta)
    j_used = jf[np.repeat(sel, 2)]
    jtj = j_used.T @ j_used
    try:
        hat = np.linalg.solve(jtj + lam_f + 1e-12 * float(np.trace(jtj)) * np.eye(21), jtj)
    except np.linalg.LinAlgError:
        return None
    # The motion terms' share of the hat matrix (rates, tones and their frequencies), plus one
    # per frequency for the search that chose their starting points among the band's.
    extra = float(np.clip(np.trace(hat[6:, 6:]), 0.0, 15.0)) + 3.0
    left = n_used - extra / 2.0
    gate = rms * math.sqrt(n_used / left) if left > 3.0 else float("inf")
    cov = None
    # Per-coordinate corner variance: what the residual says, never less than the corners' noise.
    var = max(pose_rolling.CORNER_SIGMA_PX**2, gate * gate / 2.0)
    try:
        cfull = np.linalg.inv(jtj + lam_f) * var
        ct = np.asarray(0.5 * (cfull[3:6, 3:6] + cfull[3:6, 3:6].T), dtype=np.float64)
        if np.all(np.isfinite(ct)) and np.all(np.diag(ct) > 0):
            cov = ct
    except np.linalg.LinAlgError:
        cov = None
    rv, _ = cv2.Rodrigues(r)
    out_r = np.asarray(rv, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(out_r)) and np.all(np.isfinite(t)) and np.all(np.isfinite(theta))):
        return None
    motion = BoardMotion(theta[0:3].copy(), theta[3:6].copy())
    rolling = RollingFit(out_r, t, motion, rms, gate, extra, cov, keep)
    return VibrationFit(rolling, f_hz, np.hypot(theta[6:9], theta[9:12]))
