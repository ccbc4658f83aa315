"""The rigid board fit's numerics: Gauss-Newton least squares and its per-marker re-weighting (pure).

Frames: ``obj`` is board points (board frame, m), ``img`` their ideal pixels (undistorted, seen
through the camera matrix alone), the pose maps board to camera (``X_cam = R(rvec) X + tvec``).

Why written here rather than through ``cv2.solvePnPRefineLM`` and numpy Jacobians: on a few
dozen points the cost of a fit is the number of calls, not the arithmetic. One
``cv2.projectPoints`` gives the projections and their Jacobian together (about 12 us for 36
points); ``solvePnPRefineLM`` runs its full 20 iterations even from a converged start (about
0.3 ms), and a Jacobian written out in numpy costs about 40 numpy calls. So every evaluation
here is one ``projectPoints``, a handful of array operations and a 6x6 Cholesky solve, and the
loops stop as soon as the steps are below what any figure could show (:data:`STEP_TOL`).

The rotation is updated additively in its Rodrigues vector (as OpenCV's own LM does). The
covariance of ``tvec`` does not depend on how the rotation is parameterised (the inverse's
translation block is invariant under a change of rotation coordinates), so it is the same
figure as with a small-angle parameterisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray

# A step smaller than this (rad for the rotation, fraction of the range for the translation)
# counts as converged: 1e-7 of the range is a thousandth of the accuracy targets (0.025 %).
STEP_TOL = 1e-7
# Corner noise floor (px): no marker's corners are trusted to better than this, so one whose
# residual happens to be tiny cannot take all the weight.
SIGMA_FLOOR_PX = 0.02
# A marker whose RMS residual is over this many times the weighted median of the others (and
# over OUTLIER_MIN_PX) is left out of the fit.
OUTLIER_RATIO = 6.0
OUTLIER_MIN_PX = 0.5
IRLS_ROUNDS = 3
# The least-squares fit's convergence (see least_squares): its steps fall by a factor of 100 or
# more each time near the optimum, so the next step is then far below the re-weighted ones.
LS_STEP_TOL = 1e-6
_LS_ITERATIONS = 8
_NO_DIST = np.zeros(5)


@dataclass(frozen=True)
class Evaluation:
    """The projection of ``obj`` at one pose: residuals (2N, ideal px, projection minus image),
    their Jacobian (2N x 6: rvec then tvec) and each marker's mean squared residual (px^2)."""

    rvec: FloatArray
    tvec_m: FloatArray
    residual_px: FloatArray
    jacobian: FloatArray
    marker_ms_px2: FloatArray

    @property
    def rms_px(self) -> float:
        return math.sqrt(float(self.marker_ms_px2.mean()))


def evaluate(obj: FloatArray, img_flat: FloatArray, k: FloatArray, rvec: FloatArray, tvec: FloatArray) -> Evaluation:
    """Residuals and Jacobian at (rvec, tvec); points four per marker."""
    proj, jac = cv2.projectPoints(obj, rvec, tvec, k, _NO_DIST)
    e = proj.reshape(-1) - img_flat
    ms = (e * e).reshape(-1, 8).sum(axis=1) * 0.25
    return Evaluation(rvec, tvec, e, cast(FloatArray, jac[:, :6]), ms)


def evaluate_points(obj: FloatArray, img_flat: FloatArray, k: FloatArray, rvec: FloatArray,
                    tvec: FloatArray) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Residuals (2N) and Jacobian (2N x 6) for any number of points (no per-marker grouping)."""
    proj, jac = cv2.projectPoints(obj, rvec, tvec, k, _NO_DIST)
    return proj.reshape(-1) - img_flat, cast(FloatArray, jac[:, :6])


def solve_step(jac: FloatArray, e: FloatArray, w: FloatArray | None) -> FloatArray | None:
    """The Gauss-Newton step (6) minimising sum w (e + J step)^2, or None if it is singular."""
    jw = jac if w is None else jac * w[:, None]
    info = jw.T @ jac
    # The same tiny damping as the fit had before this module: keeps a nearly degenerate
    # system solvable without moving a well-conditioned one.
    info.flat[::7] += 1e-9 * float(info.trace()) / 6.0
    ok, step = cv2.solve(info, -(jw.T @ e).reshape(6, 1), flags=cv2.DECOMP_CHOLESKY)
    if not ok:
        return None
    s = cast(FloatArray, step.reshape(6))
    return s if math.isfinite(float(s.sum())) else None


def small(step: FloatArray, tvec: FloatArray, tol: float = STEP_TOL) -> bool:
    """Whether a step is below ``tol`` (rad for the rotation, fraction of the range for the
    translation)."""
    r0, r1, r2, t0, t1, t2 = step.tolist()
    x, y, z = tvec.tolist()
    t_tol = tol * math.sqrt(x * x + y * y + z * z)
    return bool(max(abs(r0), abs(r1), abs(r2)) < tol and max(abs(t0), abs(t1), abs(t2)) < t_tol)


def least_squares(obj: FloatArray, img_flat: FloatArray, k: FloatArray, rvec: FloatArray,
                  tvec: FloatArray) -> tuple[Evaluation, bool]:  # fmt: skip
    """Unweighted Gauss-Newton from (rvec, tvec): the converged evaluation and whether it
    converged (a step that raised the cost, or too many steps, is not convergence: the
    evaluation returned is then the best one seen).

    Converged means the next step is below :data:`LS_STEP_TOL`: this fit gives the gate its
    RMS and the re-weighting its first weights, neither of which a pose that close to the
    optimum changes; the re-weighted steps that follow move the pose further anyway."""
    ev = evaluate(obj, img_flat, k, rvec, tvec)
    for _ in range(_LS_ITERATIONS):
        step = solve_step(ev.jacobian, ev.residual_px, None)
        if step is None:
            return ev, False
        if small(step, ev.tvec_m, LS_STEP_TOL):
            return ev, True
        nxt = evaluate(obj, img_flat, k, ev.rvec + step[:3], ev.tvec_m + step[3:])
        if float(nxt.marker_ms_px2.sum()) > float(ev.marker_ms_px2.sum()) * (1.0 + 1e-12) + 1e-18:
            return ev, False
        ev = nxt
    return ev, False


def _median(values: list[float]) -> float:
    # sorted() on a handful of floats is a twentieth of np.median's cost.
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def _weights(ms: FloatArray, keep: npt.NDArray[np.bool_]) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Per-residual weights (2N) from each marker's mean squared residual, and the markers kept."""
    if int(keep.sum()) >= 3:
        res = np.sqrt(ms)
        ref = _median(res[keep].tolist())
        keep = keep & ~(res > max(OUTLIER_RATIO * ref, OUTLIER_MIN_PX))
    var = ms * 4.0 + SIGMA_FLOOR_PX**2  # 8 residuals per marker share 6 dof: inflate by 8 / 2
    return np.repeat(np.where(keep, 1.0 / var, 0.0), 8), keep


def covariance_tvec(jac: FloatArray, w: FloatArray) -> FloatArray | None:
    """The 3x3 covariance of tvec (m^2) from the weighted Jacobian, or None if it is singular."""
    info = (jac * w[:, None]).T @ jac
    ok, cov = cv2.invert(info, flags=cv2.DECOMP_CHOLESKY)
    if not ok:
        return None
    c = np.asarray(cov[3:, 3:], dtype=np.float64)
    c = 0.5 * (c + c.T)
    return c if np.all(np.isfinite(c)) and np.all(np.diag(c) > 0) else None


@dataclass(frozen=True)
class ReweightedFit:
    """The re-weighted fit's pose, the markers it kept (one bool per marker), the covariance of
    tvec (m^2) when measurable, and its RMS residual over the kept markers (px)."""

    rvec: FloatArray
    tvec_m: FloatArray
    keep: npt.NDArray[np.bool_]
    cov_tvec_m2: FloatArray | None
    rms_px: float


def reweighted(obj: FloatArray, img_flat: FloatArray, k: FloatArray, start: Evaluation) -> ReweightedFit:
    """Per-marker re-weighted refinement from a converged least-squares evaluation.

    Each round weighs each marker by 1 / (its own mean squared residual x 4 + floor^2), drops
    a marker far off the others (three markers or more) and takes one weighted Gauss-Newton
    step; the rounds stop early once a step is negligible (the residuals were already even).

    The last step is not followed by another projection: its residuals are the linearised
    ``e + J step`` (the step is a few 1e-5 of the range by then, so the second-order term is
    below 1e-9 px), and the covariance is computed once, from that Jacobian with the final
    residuals' weights."""
    keep = np.ones(len(start.marker_ms_px2), dtype=bool)
    ev = start
    rvec, tvec, e, jac = ev.rvec, ev.tvec_m, ev.residual_px, ev.jacobian
    ms = ev.marker_ms_px2
    for round_i in range(IRLS_ROUNDS):
        w, keep = _weights(ms, keep)
        step = solve_step(jac, e, w)
        if step is None:
            break
        rvec, tvec = rvec + step[:3], tvec + step[3:]
        if round_i == IRLS_ROUNDS - 1 or small(step, tvec):
            e = e + jac @ step
            ms = (e * e).reshape(-1, 8).sum(axis=1) * 0.25
            break
        ev = evaluate(obj, img_flat, k, rvec, tvec)
        e, jac, ms = ev.residual_px, ev.jacobian, ev.marker_ms_px2
    w = np.repeat(np.where(keep, 1.0 / (ms * 4.0 + SIGMA_FLOOR_PX**2), 0.0), 8)
    kept = ms[keep]
    return ReweightedFit(rvec, tvec, keep, covariance_tvec(jac, w), math.sqrt(float(kept.mean())))
