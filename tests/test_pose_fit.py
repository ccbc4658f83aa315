"""The rigid fit's numerics (vision/pose_fit.py) and its warm start: a fit started from the
previous pose is the fit started from SQPNP, on a real video played in sequence and with a
previous pose that is wrong; the shortcuts (rotation coordinates, a linearised last step) give
the figures the long forms give."""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import landing_target.pipeline as pipeline_module
from landing_target.config.model import PoseConfig
from landing_target.pipeline import Pipeline
from landing_target.types import FloatArray, MarkerDetection
from landing_target.vision import pose_fit
from landing_target.vision.pose import PosePrior, estimate_pose, ideal_pixels
from tests.test_pose import BOARD, CAM, detections, looking_down

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "corpus" / "real"
REAL_VIDEO = REAL / "videos" / "aruco1_chessboard_original.avi"


def _same_pose(a: Any, b: Any, what: str) -> None:
    assert a.pose is not None and b.pose is not None, (what, a.reason, b.reason)
    rng = float(np.linalg.norm(b.pose.tvec_m))
    # 1e-5 of the range: the re-weighting's three rounds stop short of full convergence, so two
    # starts a least-squares tolerance apart end a little apart; the accuracy target is 2.5e-4.
    assert float(np.linalg.norm(a.pose.tvec_m - b.pose.tvec_m)) < 1e-5 * rng, what
    assert a.pose.marker_ids == b.pose.marker_ids, what
    assert abs(a.pose.reproj_rms_px - b.pose.reproj_rms_px) < 1e-3, what
    ca, cb = a.pose.solution.cov_tvec_m2, b.pose.solution.cov_tvec_m2
    assert ca is not None and cb is not None
    np.testing.assert_allclose(ca, cb, rtol=1e-3, err_msg=what)


@pytest.mark.skipif(not REAL_VIDEO.is_file(), reason="../shared/corpus/real is not here")
def test_on_a_real_video_the_warm_started_fit_is_the_cold_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The corpus's hand-held chessboard video (18 markers, real blur and noise) played in
    sequence through the daemon's pipeline: every frame's pose, fitted from the previous pose
    as the pipeline does, is the pose SQPNP's start gives, and most frames really do start warm
    (SQPNP is not called)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_accuracy import real_config

    config = real_config(tmp_path, "DICT_ARUCO_ORIGINAL", "boards/aruco1_chessboardinfo_meters.yml",
                         REAL / "calib/aruco1_chessboard_intrinsics.yml", True)  # fmt: skip
    calls: list[tuple[Any, ...]] = []
    real_estimate = pipeline_module.estimate_pose_with_logo

    def recorded(*args: Any) -> Any:
        calls.append(args)
        return real_estimate(*args)

    monkeypatch.setattr(pipeline_module, "estimate_pose_with_logo", recorded)
    pipe = Pipeline(config)
    from landing_target.camera.sources import VideoFileSource

    for frame in itertools.islice(VideoFileSource(REAL_VIDEO), 40):
        pipe.process(frame)
    monkeypatch.undo()
    sqpnp = 0
    real_solve = cv2.solvePnP

    def counted(*args: Any, **kwargs: Any) -> Any:
        nonlocal sqpnp
        sqpnp += 1
        return real_solve(*args, **kwargs)

    warm_frames = 0
    for i, (dets, _logo, board, camera, pose_config, prior, rolling) in enumerate(calls):
        if prior is None or len(dets) < 2:
            continue
        warm_frames += 1
        monkeypatch.setattr(cv2, "solvePnP", counted)
        warm = estimate_pose(dets, board, camera, pose_config, prior, rolling)
        monkeypatch.undo()
        cold = estimate_pose(dets, board, camera, pose_config, None, rolling)
        if cold.pose is None:
            assert warm.pose is None, f"frame {i}"
            continue
        _same_pose(warm, cold, f"frame {i}")
    assert warm_frames >= 30
    assert sqpnp <= 0.2 * warm_frames, (sqpnp, warm_frames)


@pytest.mark.parametrize(
    "prior_shift",
    [
        (np.zeros(3), np.array([0.01, -0.02, 0.05])),  # a frame's motion
        (np.array([0.0, 0.0, 1.5]), np.array([1.0, 0.0, 0.0])),  # turned 90 degrees, a metre off
        (np.array([math.pi, 0.0, 0.0]), np.array([0.0, 0.0, -6.0])),  # upside down, behind the camera
    ],
)
def test_a_previous_pose_anywhere_gives_the_fit_sqpnp_gives(prior_shift: tuple[FloatArray, FloatArray]) -> None:
    rvec = looking_down(12.0)
    tvec = np.array([0.3, -0.2, 4.0])
    dets = detections(rvec, tvec, (0, 1, 2), noise_px=0.3, seed=5)
    dr, dt = prior_shift
    prior = PosePrior(rvec + dr, tvec + dt, 0)
    warm = estimate_pose(dets, BOARD, CAM, PoseConfig(), prior)
    cold = estimate_pose(dets, BOARD, CAM, PoseConfig(), None)
    _same_pose(warm, cold, str(prior_shift))
    assert float(np.linalg.norm(cold.pose.tvec_m - tvec)) < 0.01 * 4.0  # type: ignore[union-attr]


def _problem(seed: int = 2) -> tuple[FloatArray, FloatArray, FloatArray, list[MarkerDetection]]:
    rvec = looking_down(15.0)
    tvec = np.array([-0.2, 0.1, 3.0])
    dets = detections(rvec, tvec, (0, 1, 2), noise_px=0.4, seed=seed)
    obj = np.concatenate([BOARD.corners_by_id_m[d.marker_id] for d in dets])
    img = ideal_pixels(CAM, np.concatenate([d.corners_px for d in dets]))
    return obj, img, CAM.camera_matrix, dets


def test_the_covariance_does_not_depend_on_the_rotation_coordinates() -> None:
    """The covariance of tvec from projectPoints' Rodrigues-vector Jacobian equals the one from a
    small-rotation (R <- exp(w) R) Jacobian differentiated numerically at the same pose."""
    obj, img, k, _ = _problem()
    ev, converged = pose_fit.least_squares(obj, img.reshape(-1), k, looking_down(15.0), np.array([-0.2, 0.1, 3.0]))
    assert converged
    w = np.full(len(img) * 2, 1.0 / 0.16)
    cov = pose_fit.covariance_tvec(ev.jacobian, w)
    r0, _ = cv2.Rodrigues(ev.rvec)

    def project(p: FloatArray) -> FloatArray:
        r = cv2.Rodrigues(p[:3])[0] @ r0
        proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(r)[0], ev.tvec_m + p[3:], k, np.zeros(5))
        return np.asarray(proj, dtype=np.float64).reshape(-1)

    h = 1e-7
    jac = np.column_stack([(project(h * e) - project(-h * e)) / (2 * h) for e in np.eye(6)])
    reference = np.linalg.inv((jac * w[:, None]).T @ jac)[3:, 3:]
    assert cov is not None
    np.testing.assert_allclose(cov, reference, rtol=1e-5)


def test_the_linearised_last_step_gives_the_residual_a_projection_gives() -> None:
    obj, img, k, _ = _problem(seed=7)
    start, _ = pose_fit.least_squares(obj, img.reshape(-1), k, looking_down(15.0), np.array([-0.2, 0.1, 3.0]))
    fit = pose_fit.reweighted(obj, img.reshape(-1), k, start)
    proj, _ = cv2.projectPoints(obj, fit.rvec, fit.tvec_m, k, np.zeros(5))
    d = (np.asarray(proj).reshape(-1, 2) - img).reshape(-1, 4, 2)[fit.keep]
    rms = math.sqrt(float(np.mean(np.sum(d * d, axis=2))))
    assert fit.rms_px > 0.1  # noisy corners: a residual worth comparing
    assert abs(fit.rms_px - rms) < 1e-6


def test_a_gauss_newton_step_that_raises_the_cost_is_not_taken() -> None:
    """From a start far outside the basin (the board behind the camera) least squares stops at
    the best evaluation it saw and says it did not converge, rather than wander."""
    obj, img, k, _ = _problem()
    ev, converged = pose_fit.least_squares(obj, img.reshape(-1), k, np.array([math.pi, 0.0, 0.0]),
                                           np.array([0.0, 0.0, -3.0]))  # fmt: skip
    start_cost = float(pose_fit.evaluate(obj, img.reshape(-1), k, np.array([math.pi, 0.0, 0.0]),
                                         np.array([0.0, 0.0, -3.0])).marker_ms_px2.sum())  # fmt: skip
    assert float(ev.marker_ms_px2.sum()) <= start_cost
    assert not converged or ev.rms_px < 1.0
