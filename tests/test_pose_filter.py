"""The pose filter (pure maths), per-marker re-weighting in the PnP, and the frame-time rules the
pipeline owns: a filtered position never lags a jump, bad input never reaches the state, noise is
reduced, an outlier marker does not move the pose, a gap resets everything."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.config import load_config
from landing_target.config.model import PoseConfig
from landing_target.frame_time import is_gap, too_old
from landing_target.model.board import BoardSpec, GridLayout, grid_markers
from landing_target.model.camera import CameraModel, project_points
from landing_target.pipeline import Pipeline
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import Frame, MarkerDetection
from landing_target.vision import pose_filter as pf
from landing_target.vision.pose import estimate_pose

P = pf.FilterParams()
DT_NS = 33_333_333
COV = np.diag([1e-6, 1e-6, 1e-4])  # 1 mm across, 1 cm in range: a pose at 10 m or so


def _hover(n: int, seed: int = 0, at: tuple[float, float, float] = (0.3, -0.2, 10.0)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.array(at) + rng.normal(0, np.sqrt(np.diag(COV))) for _ in range(n)]


def _run(zs: list[np.ndarray], t0: int = 0) -> list[pf.FilterStep]:
    state = None
    out = []
    for i, z in enumerate(zs):
        s = pf.step(state, t0 + i * DT_NS, z, COV, P)
        state = s.state
        out.append(s)
    return out


@pytest.mark.parametrize("jump", [(1.0, 0.0, 0.0), (0.0, 0.0, -2.0), (0.0, 0.15, 0.0), (0.0, 0.0, 0.1)])
def test_step_response_never_lags_a_jump(jump: tuple[float, float, float]) -> None:
    """A board that jumps (1 m sideways, 2 m closer, 15 cm, 10 cm in range) between two frames:
    the first filtered position after the jump is the measurement itself, as are the next ones
    within noise; nothing of the old track is left."""
    before = _hover(40)
    after = [z + np.array(jump) for z in _hover(10, seed=1)]
    steps = _run(before + after)
    first = steps[40]
    assert first.event == "reset_jump"
    np.testing.assert_allclose(first.position_m, after[0], atol=1e-12)
    truth = np.array((0.3, -0.2, 10.0)) + np.array(jump)
    for s in steps[41:]:
        err = s.position_m - truth
        assert abs(err[0]) < 0.005 and abs(err[1]) < 0.005 and abs(err[2]) < 0.04, (s.event, err)


@pytest.mark.parametrize("sigmas", [2.0, 3.2, 5.0])
def test_a_step_within_the_gate_is_followed_within_a_frame(sigmas: float) -> None:
    """A step too small for the gate (2 to 5 sigma of the range noise): most of it is in the
    first filtered position after it, and from the next frame on the error is noise-sized."""
    step = 0.01 * sigmas
    before = _hover(40)
    after = [z + np.array([0.0, 0.0, step]) for z in _hover(10, seed=2)]
    steps = _run(before + after)
    truth = 10.0 + step
    assert abs(steps[40].position_m[2] - truth) < 0.5 * step + 0.01
    later = np.array([s.position_m[2] - truth for s in steps[41:]])
    assert np.mean(np.abs(later)) < 0.01


def test_filter_reduces_noise_on_a_smooth_track() -> None:
    """Range noise of 1 cm at 10 m on a vehicle closing at 1 m/s: the filter's range error is
    well under the measurement's."""
    rng = np.random.default_rng(5)
    truth = [np.array([0.3, -0.2, 10.0 - 1.0 * i * DT_NS / 1e9]) for i in range(120)]
    zs = [t + rng.normal(0, np.sqrt(np.diag(COV))) for t in truth]
    steps = _run(zs)
    raw = np.array([z[2] - t[2] for z, t in zip(zs[30:], truth[30:], strict=True)])
    filt = np.array([s.position_m[2] - t[2] for s, t in zip(steps[30:], truth[30:], strict=True)])
    assert all(s.event == "update" for s in steps[1:])
    assert np.sqrt(np.mean(filt**2)) < 0.8 * np.sqrt(np.mean(raw**2))


@pytest.mark.parametrize(
    "z, cov",
    [
        ((np.nan, 0.0, 5.0), None),
        ((0.0, np.inf, 5.0), None),
        ((0.0, 0.0, -1.0), None),
        ((0.0, 0.0, 0.0), None),
        ((0.0, 0.0, 5.0), np.full((3, 3), np.nan)),
        ((0.0, 0.0, 5.0), -np.eye(3)),
        ((0.0, 5.0), None),
    ],
)
def test_impossible_measurements_are_rejected_before_the_state(z: tuple[float, ...], cov: np.ndarray | None) -> None:
    track = _run(_hover(5))[-1].state
    with pytest.raises(pf.FilterInputError):
        pf.step(track, 6 * DT_NS, np.array(z), cov, P)
    with pytest.raises(pf.FilterInputError):
        pf.step(None, 6 * DT_NS, np.array(z), cov, P)


def test_time_backwards_is_rejected_and_a_stale_track_restarts() -> None:
    track = _run(_hover(5))[-1].state
    with pytest.raises(pf.FilterInputError):
        pf.step(track, track.t_ns, np.array([0.0, 0.0, 5.0]), None, P)
    late = pf.step(track, track.t_ns + int(1.5e9), np.array([0.0, 0.0, 5.0]), None, P)
    assert late.event == "reset_stale"
    np.testing.assert_allclose(late.position_m, [0.0, 0.0, 5.0])


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_parameters_are_checked(bad: float) -> None:
    with pytest.raises(ValueError, match="gate_chi2"):
        pf.FilterParams(gate_chi2=bad)


def test_frame_time_rules() -> None:
    assert too_old(0, 250_000_001, 250.0) and not too_old(0, 250_000_000, 250.0)
    assert not is_gap(None, 5, 1.0)
    assert is_gap(10, 10, 1.0) and is_gap(10, 9, 1.0)  # repeated or backwards
    assert is_gap(0, 1_000_000_001, 1.0) and not is_gap(0, 1_000_000_000, 1.0)


# -- per-marker re-weighting inside the PnP -----------------------------------------------------

CAM = CameraModel(np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]]), np.zeros(5), 1280, 720)
GRID = BoardSpec("DICT_5X5_100", None, grid_markers(GridLayout(3, 3, 0.1, 0.03, 0)), "grid")


def _detections(rvec: np.ndarray, tvec: np.ndarray, noise_px: float, seed: int) -> list[MarkerDetection]:
    rng = np.random.default_rng(seed)
    r, _ = cv2.Rodrigues(rvec)
    out = []
    for m in GRID.markers:
        px = project_points(CAM, m.corners_board_m() @ r.T + tvec)
        out.append(MarkerDetection(m.marker_id, px + rng.normal(0, noise_px, (4, 2))))
    return out


def test_an_outlier_marker_is_dropped_and_does_not_move_the_pose() -> None:
    rvec = np.array([math.pi, 0.1, 0.05])
    tvec = np.array([0.1, -0.05, 2.0])
    dets = _detections(rvec, tvec, 0.05, 0)
    bad = dets[4]
    shift = np.array([[2.5, 0.0], [2.5, 0.0], [2.0, 1.0], [2.5, 0.5]])
    dets[4] = MarkerDetection(bad.marker_id, bad.corners_px + shift)
    plain = estimate_pose(dets, GRID, CAM, PoseConfig(reweight_markers=False))
    weighted = estimate_pose(dets, GRID, CAM, PoseConfig())
    assert plain.pose is not None and weighted.pose is not None
    err_plain = float(np.linalg.norm(plain.pose.tvec_m - tvec))
    err_weighted = float(np.linalg.norm(weighted.pose.tvec_m - tvec))
    assert bad.marker_id not in weighted.pose.marker_ids and bad.marker_id in plain.pose.marker_ids
    assert err_weighted < 0.25 * err_plain
    assert weighted.pose.reproj_rms_px < 0.15  # the residual is the inliers'
    cov = weighted.pose.solution.cov_tvec_m2
    assert cov is not None and np.all(np.linalg.eigvalsh(cov) > 0)


def test_noisier_markers_weigh_less() -> None:
    """Two markers' corners ten times noisier than the rest (small or badly lit ones): the
    re-weighted fit is closer to the truth than the plain one over many draws."""
    rvec = np.array([math.pi, -0.08, 0.1])
    tvec = np.array([-0.1, 0.05, 2.5])
    errs: dict[bool, list[float]] = {True: [], False: []}
    for seed in range(12):
        dets = _detections(rvec, tvec, 0.03, seed)
        rng = np.random.default_rng(100 + seed)
        for i in (0, 8):
            dets[i] = MarkerDetection(dets[i].marker_id, dets[i].corners_px + rng.normal(0, 0.3, (4, 2)))
        for on in (True, False):
            out = estimate_pose(dets, GRID, CAM, PoseConfig(reweight_markers=on))
            assert out.pose is not None
            errs[on].append(float(np.linalg.norm(out.pose.tvec_m - tvec)))
    assert np.median(errs[True]) < 0.8 * np.median(errs[False])


# -- the pipeline: filter step response on rendered frames, and the gap rule -----------------------


@pytest.fixture(scope="module")
def hover_frames(configs: Path) -> tuple[object, list[tuple[np.ndarray, np.ndarray]]]:
    config = load_config(configs / "nested_pad.toml")
    renderer = BoardRenderer(config.camera.model, config.board, supersample=2)
    rng = np.random.default_rng(7)
    look = Appearance(noise_sigma=2.0, blur_sigma_px=0.6)
    rvec = np.array([math.pi - 0.05, 0.03, 0.4])
    t0 = np.array([0.2, -0.1, 5.0])
    jump = np.array([0.8, 0.0, -1.0])
    base = renderer.render_linear(rvec, t0)
    moved = renderer.render_linear(rvec, t0 + jump)
    frames = [(renderer.shade(base, rvec, t0, look, rng), t0) for _ in range(12)]
    frames += [(renderer.shade(moved, rvec, t0 + jump, look, rng), t0 + jump) for _ in range(4)]
    return config, frames


def test_pipeline_filter_follows_a_jump_at_once(hover_frames: tuple) -> None:
    config, frames = hover_frames
    pipe = Pipeline(config)
    results = [pipe.process(Frame(img, i * DT_NS, i)) for i, (img, _) in enumerate(frames)]
    assert all(r.target is not None for r in results)
    assert results[0].pose_filter == "start" and results[5].pose_filter == "update"
    assert results[12].pose_filter == "reset_jump"
    for r, (_, truth) in zip(results[12:], frames[12:], strict=True):
        assert r.target is not None
        assert np.linalg.norm(r.target.camera_xyz_m - truth) < 0.005  # 5 mm at 4 m: no lag
    # The pose step's own measurement is kept beside the filtered target.
    assert results[12].pose is not None
    np.testing.assert_allclose(results[12].pose.tvec_m, results[12].target.camera_xyz_m)  # type: ignore[union-attr]


def test_pipeline_owns_the_gap_rule(hover_frames: tuple) -> None:
    config, frames = hover_frames
    pipe = Pipeline(config)
    stamps = [0, DT_NS, 2 * DT_NS, 2 * DT_NS + int(1.5e9), 2 * DT_NS + int(1.5e9) + DT_NS, DT_NS]
    results = [pipe.process(Frame(frames[i][0], t, i)) for i, t in enumerate(stamps)]
    assert [r.pose_filter for r in results] == ["start", "update", "update", "start", "update", "start"]
    assert pipe.resets == 2  # after the 1.5 s gap and when time went back
    off = Pipeline(replace(config, pose=replace(config.pose, filter=False)))
    r = off.process(Frame(frames[0][0], 0, 0))
    assert r.pose_filter == "off" and r.target is not None and r.pose is not None
    np.testing.assert_array_equal(r.target.camera_xyz_m, r.pose.tvec_m)
