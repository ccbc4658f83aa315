"""The pose filter's maths: a Kalman filter on the landing point across frames of one board.

Pure functions over frozen values (no clock, no config, no logging), in the manner of PX4's
landing_target_estimator: the pipeline (:mod:`landing_target.pipeline`) is the thin layer that
holds the state, feeds it each frame's measurement and capture time, and resets it after a gap.

* **State**: the landing point in the camera frame (OpenCV's: x right, y down, z forward, m) and
  its rate of change (m/s), with their 6x6 covariance. The camera frame is where the pose is
  measured; the vehicle's own rotation moves the point there too, which the process noise
  covers (``accel_sigma_m_s2``, the largest acceleration the point is expected to show).
* **Motion model**: constant velocity over the time between captures, with a piecewise
  constant random acceleration (the discrete white-noise acceleration model). Along the line of
  sight it is the vehicle's own (``accel_sigma_m_s2``); across it, the vehicle's rotation
  sweeps the point through the view, many times faster (``cross_accel_sigma_m_s2``). So the
  filter smooths range, where a pose is noisiest, and follows the point across the image.
* **Measurement**: the solver's landing point with its own covariance (``cov_tvec_m2``, from
  the fit's residuals), floored at ``min_sigma_rel`` of the range: a fit's residuals cannot
  show its corners' common bias, so no measurement is trusted to better than that.
* **Jumps**: a measurement whose innovation is beyond ``gate_chi2`` (Mahalanobis, 3 degrees of
  freedom) restarts the filter on it. The output is then that measurement itself, so a filtered
  position never lags a real jump (the board moved, a different pose was chosen, a gust): it is
  either consistent with the track or it replaces it. Two innovations in a row on the same side
  beyond ``drift_chi2`` restart it too (a real change of motion that is too slow for the gate).
* **Input**: a non-finite or non-positive-depth measurement, a non-finite or non-positive
  covariance or time going backwards are rejected (:class:`FilterInputError`) before they touch
  the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from landing_target.types import FloatArray

FilterEvent = Literal["start", "update", "reset_jump", "reset_drift", "reset_stale"]


@dataclass(frozen=True)
class FilterParams:
    """Every parameter of the pose filter, declared here once.

    ``max_coast_s``: a track not updated for longer than this is restarted (the pipeline passes
    its ``pose.max_prior_age_s``: the same "too old to say anything" as the previous pose).
    """

    accel_sigma_m_s2: float = 3.0
    cross_accel_sigma_m_s2: float = 20.0
    min_sigma_rel: float = 5e-5
    min_sigma_m: float = 2e-4
    gate_chi2: float = 16.27  # chi-square, 3 dof, 99.9 %
    drift_chi2: float = 7.81  # chi-square, 3 dof, 95 %
    start_velocity_sigma_m_s: float = 5.0
    max_coast_s: float = 1.0

    def __post_init__(self) -> None:
        for name, v in vars(self).items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"FilterParams.{name} must be finite and > 0, got {v!r}")


@dataclass(frozen=True)
class FilterState:
    """The track: time of the last update (ns), state [x, y, z, vx, vy, vz], its covariance,
    and the sign of the last innovation along its largest component (for the drift test)."""

    t_ns: int
    x: FloatArray
    p: FloatArray
    last_innovation: FloatArray


@dataclass(frozen=True)
class FilterStep:
    """One measurement's result: the new state, the filtered position (camera frame, m), its
    covariance, what happened, and the innovation's squared Mahalanobis distance (NaN on a
    start)."""

    state: FilterState
    position_m: FloatArray
    cov_m2: FloatArray
    event: FilterEvent
    nis: float


class FilterInputError(ValueError):
    """A measurement the filter must not take (non-finite, behind the camera, time backwards)."""


# The filter runs once per frame on 3- and 6-vectors, where numpy's cost is its calls, not
# their arithmetic: so the blocks are written out (no kron, no eye per call) and the 3x3
# inverse and Cholesky factor are OpenCV's and plain floats (numpy.linalg's wrappers cost
# more than the maths). The results are those of the textbook forms named in the comments.
_EYE3 = np.eye(3)


def measurement_cov(z_m: FloatArray, cov_m2: FloatArray | None, params: FilterParams) -> FloatArray:
    """The covariance the filter uses for a measurement: the solver's, floored."""
    x, y, z = z_m.tolist()
    floor = max(params.min_sigma_m, params.min_sigma_rel * math.sqrt(x * x + y * y + z * z)) ** 2
    if cov_m2 is None:
        return _EYE3 * floor
    r = np.array(cov_m2, dtype=np.float64)
    r.flat[::4] += floor
    return r


def check_measurement(t_ns: int, z_m: FloatArray, cov_m2: FloatArray | None) -> FloatArray:
    z = np.asarray(z_m, dtype=np.float64).reshape(-1)
    # A sum is finite only if every term is (NaN and infinities propagate).
    if z.shape != (3,) or not math.isfinite(float(z.sum())):
        raise FilterInputError(f"measurement must be 3 finite numbers, got {z_m!r}")
    if z[2] <= 0:
        raise FilterInputError(f"measurement depth must be > 0 m, got {z[2]!r}")
    if cov_m2 is not None:
        c = np.asarray(cov_m2, dtype=np.float64)
        if c.shape != (3, 3) or not math.isfinite(float(c.sum())) or min(c[0, 0], c[1, 1], c[2, 2]) < 0:
            raise FilterInputError("measurement covariance must be a finite 3x3 with a non-negative diagonal")
    return z


def start(t_ns: int, z_m: FloatArray, cov_m2: FloatArray | None, params: FilterParams,
          event: FilterEvent = "start") -> FilterStep:  # fmt: skip
    """A new track on one measurement: position = the measurement, velocity unknown."""
    return _start(t_ns, check_measurement(t_ns, z_m, cov_m2), cov_m2, params, event)


def _start(t_ns: int, z: FloatArray, cov_m2: FloatArray | None, params: FilterParams, event: FilterEvent) -> FilterStep:
    r = measurement_cov(z, cov_m2, params)
    p = np.zeros((6, 6))
    p[:3, :3] = r
    p.flat[21::7] = params.start_velocity_sigma_m_s**2  # the velocity block's diagonal
    x = np.zeros(6)
    x[:3] = z
    return FilterStep(FilterState(t_ns, x, p, np.zeros(3)), z.copy(), r, event, float("nan"))


def predict(state: FilterState, t_ns: int, params: FilterParams) -> tuple[FloatArray, FloatArray]:
    """State and covariance carried forward to ``t_ns`` by the constant-velocity model:
    ``x' = F x``, ``P' = F P F^T + Q`` with ``F = [[I, dt I], [0, I]]`` and
    ``Q = [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] (x) A``, ``A`` the acceleration covariance
    (``accel_sigma`` along the line of sight, ``cross_accel_sigma`` across it)."""
    dt = (t_ns - state.t_ns) / 1e9
    x = state.x
    pos = x[:3]
    u = pos / max(math.sqrt(float(pos @ pos)), 1e-9)
    sa2, sc2 = params.accel_sigma_m_s2**2, params.cross_accel_sigma_m_s2**2
    accel = u[:, None] * (u * (sa2 - sc2))  # sa2 u u^T + sc2 (I - u u^T)
    accel.flat[::4] += sc2
    f = np.eye(6)
    f.flat[3:18:7] = dt  # the dt I block
    m = np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt * dt]])
    q = (m[:, None, :, None] * accel[None, :, None, :]).reshape(6, 6)  # kron(m, accel)
    return f @ x, f @ state.p @ f.T + q


def _cholesky3(m: FloatArray) -> FloatArray | None:
    """Lower Cholesky factor of a 3x3 symmetric positive definite matrix (None if it is not)."""
    (a, _, _), (b, c, _), (d, e, f) = m.tolist()
    if not a > 0:
        return None
    l00 = math.sqrt(a)
    l10, l20 = b / l00, d / l00
    q = c - l10 * l10
    if not q > 0:
        return None
    l11 = math.sqrt(q)
    l21 = (e - l20 * l10) / l11
    q = f - l20 * l20 - l21 * l21
    if not q > 0:
        return None
    return np.array([[l00, 0.0, 0.0], [l10, l11, 0.0], [l20, l21, math.sqrt(q)]])


def step(state: FilterState | None, t_ns: int, z_m: FloatArray, cov_m2: FloatArray | None,
         params: FilterParams) -> FilterStep:  # fmt: skip
    """Take one measurement (camera frame, m) captured at ``t_ns``; ``state`` None starts a track."""
    z = check_measurement(t_ns, z_m, cov_m2)
    if state is None:
        return _start(t_ns, z, cov_m2, params, "start")
    if t_ns <= state.t_ns:
        raise FilterInputError(f"capture time {t_ns} ns is not after the track's {state.t_ns} ns")
    if (t_ns - state.t_ns) / 1e9 > params.max_coast_s:
        return _start(t_ns, z, cov_m2, params, "reset_stale")
    x_pred, p_pred = predict(state, t_ns, params)
    r = measurement_cov(z, cov_m2, params)
    s = p_pred[:3, :3] + r
    nu = z - x_pred[:3]
    ok, s_inv = cv2.invert(s, flags=cv2.DECOMP_CHOLESKY)
    if not ok or not math.isfinite(float(s_inv.sum())):
        return _start(t_ns, z, cov_m2, params, "reset_jump")
    nis = float(nu @ s_inv @ nu)
    if not math.isfinite(nis) or nis > params.gate_chi2:
        return _start(t_ns, z, cov_m2, params, "reset_jump")
    # Whitened innovation: a drift shows as two in a row beyond the lower gate pointing the same
    # way (their directions agree), which a jump-free track does only rarely.
    chol = _cholesky3(0.5 * (s_inv + s_inv.T))
    if chol is None:
        return _start(t_ns, z, cov_m2, params, "reset_jump")
    white = chol.T @ nu
    prev = state.last_innovation
    if nis > params.drift_chi2 and float(white @ prev) > 0.5 * params.drift_chi2:
        return _start(t_ns, z, cov_m2, params, "reset_drift")
    k = p_pred[:, :3] @ s_inv
    x = x_pred + k @ nu
    # Joseph form, (I - K H) P (I - K H)^T + K R K^T, H = [I 0]: stays symmetric positive definite.
    i_kh = np.eye(6)
    i_kh[:, :3] -= k
    p = i_kh @ p_pred @ i_kh.T + k @ r @ k.T
    p = 0.5 * (p + p.T)
    mark = white if nis > params.drift_chi2 else np.zeros(3)
    new = FilterState(t_ns, x, p, mark)
    return FilterStep(new, x[:3].copy(), p[:3, :3].copy(), "update", nis)
