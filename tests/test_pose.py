"""Pose from exact projections: both IPPE solutions kept, the right one chosen, rejections."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from landing_target.config.model import PoseConfig
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel, project_points
from landing_target.types import MarkerDetection
from landing_target.vision.pose import PosePrior, estimate_pose

CAM = CameraModel(np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]]), np.array([0.1, -0.2, 0, 0, 0.05]),
                  1280, 720)
BOARD = BoardSpec(
    "DICT_4X4_50",
    None,
    (MarkerSpec(0, (0.0, 0.0), 0.1), MarkerSpec(1, (0.3, 0.2), 0.25), MarkerSpec(2, (-0.3, -0.2), 0.25)),
    "markers",
)


def detections(rvec: np.ndarray, tvec: np.ndarray, ids: tuple[int, ...], noise_px: float = 0.0,
               seed: int = 0) -> list[MarkerDetection]:
    rng = np.random.default_rng(seed)
    r, _ = cv2.Rodrigues(rvec)
    out = []
    for i in ids:
        m = BOARD.marker(i)
        assert m is not None
        px = project_points(CAM, m.corners_board_m() @ r.T + tvec) + rng.normal(0, noise_px, (4, 2))
        out.append(MarkerDetection(i, px))
    return out


def looking_down(tilt_deg: float = 10.0) -> np.ndarray:
    r = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    t = cv2.Rodrigues(np.array([math.radians(tilt_deg), math.radians(-0.5 * tilt_deg), 0.3]))[0]
    return np.asarray(cv2.Rodrigues(t @ r)[0], dtype=np.float64).reshape(3)


@pytest.mark.parametrize("ids", [(0,), (1,), (0, 1), (0, 1, 2)])
def test_exact_projections_give_the_exact_pose(ids: tuple[int, ...]) -> None:
    rvec = looking_down()
    tvec = np.array([0.2, -0.1, 3.0])
    out = estimate_pose(detections(rvec, tvec, ids), BOARD, CAM, PoseConfig())
    assert out.pose is not None, out.reason
    assert np.linalg.norm(out.pose.tvec_m - tvec) < 1e-6
    assert out.pose.reproj_rms_px < 1e-4
    assert out.pose.marker_ids == ids
    assert out.pose.method == ("ippe_square" if len(ids) == 1 else "sqpnp+irls")
    if len(ids) == 1:
        assert out.pose.alternative is not None  # both planar solutions are kept
        assert out.pose.alternative.reproj_rms_px >= out.pose.reproj_rms_px


def test_ambiguous_lone_marker_follows_the_previous_pose() -> None:
    # Far and nearly head-on: the two IPPE solutions fit noisy corners almost equally well.
    rvec = looking_down(tilt_deg=4.0)
    tvec = np.array([0.0, 0.0, 9.0])
    dets = detections(rvec, tvec, (0,), noise_px=0.3, seed=3)
    free = estimate_pose(dets, BOARD, CAM, PoseConfig(ambiguity_ratio=0.0))
    assert free.pose is not None and free.pose.alternative is not None
    prior = PosePrior(rvec, tvec, 0)
    held = estimate_pose(dets, BOARD, CAM, PoseConfig(ambiguity_ratio=0.0), prior)
    assert held.pose is not None
    r_true = cv2.Rodrigues(rvec)[0]
    r_held = cv2.Rodrigues(held.pose.rvec)[0]
    angle_held = math.degrees(math.acos(np.clip((np.trace(r_true.T @ r_held) - 1) / 2, -1, 1)))
    alt = held.pose.alternative
    assert alt is not None
    r_alt = cv2.Rodrigues(alt.rvec)[0]
    angle_alt = math.degrees(math.acos(np.clip((np.trace(r_true.T @ r_alt) - 1) / 2, -1, 1)))
    assert angle_held <= angle_alt


def test_bad_corners_are_rejected_with_a_reason() -> None:
    rvec = looking_down()
    tvec = np.array([0.0, 0.0, 3.0])
    dets = detections(rvec, tvec, (0, 1))
    bent = MarkerDetection(1, dets[1].corners_px + [[0, 0], [15, 0], [0, 0], [0, 0]])
    out = estimate_pose([dets[0], bent], BOARD, CAM, PoseConfig(max_reproj_rms_px=1.0))
    assert out.pose is None and out.reason is not None and "reprojection error" in out.reason
    nan = MarkerDetection(0, np.full((4, 2), np.nan))
    assert estimate_pose([nan], BOARD, CAM, PoseConfig()).reason == "non-finite corners"
    assert estimate_pose([MarkerDetection(7, dets[0].corners_px)], BOARD, CAM, PoseConfig()).reason == "no board marker"


def test_large_lone_marker_with_noisy_corners_passes_the_gate() -> None:
    # About 1000 px across, nearly head-on, with 0.6 px corner noise: IPPE's homography-based
    # pose alone leaves about 2 px of reprojection error here (found by the pad study).
    rvec = looking_down(tilt_deg=5.0)
    tvec = np.array([0.0, 0.0, 0.1])
    for seed in range(1, 6):
        out = estimate_pose(detections(rvec, tvec, (0,), noise_px=0.6, seed=seed), BOARD, CAM, PoseConfig())
        assert out.pose is not None, out.reason
        assert out.pose.reproj_rms_px < 1.0
        assert np.linalg.norm(out.pose.tvec_m - tvec) < 0.01 * np.linalg.norm(tvec)
