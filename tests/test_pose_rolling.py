"""The rolling-shutter pose (issue 13, item 3): corners at their own rows' instants, the gate
judged on what the camera model explains, the ``[camera] readout_ms`` contract."""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.config.model import Config, PoseConfig
from landing_target.errors import ConfigError
from landing_target.evaluate import summarize
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel, project_points
from landing_target.pipeline import Pipeline
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.effects import CameraEffects
from landing_target.synth.render import Appearance
from landing_target.types import MarkerDetection
from landing_target.vision import pose_rolling, pose_vibration
from landing_target.vision.pose import estimate_pose

ROOT = Path(__file__).resolve().parents[1]
CAM = CameraModel(np.array([[532.0, 0, 320], [0, 532.0, 180], [0, 0, 1]]), np.zeros(5), 640, 360)
BOARD = BoardSpec(
    "DICT_4X4_50",
    None,
    tuple(MarkerSpec(i, (x, y), s) for i, (x, y, s) in enumerate(
        [(0.0, 0.0, 0.09), (0.0, 0.22, 0.18), (0.22, 0.0, 0.18), (0.0, -0.22, 0.18), (-0.22, 0.0, 0.18),
         (-0.36, 0.36, 0.35), (0.36, 0.36, 0.35), (0.36, -0.36, 0.35), (-0.36, -0.36, 0.35)])),
    "markers",
)
READOUT_S = 0.022


def looking_down(tilt_deg: float = 6.0) -> np.ndarray:
    r = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    t = cv2.Rodrigues(np.array([math.radians(tilt_deg), math.radians(-0.5 * tilt_deg), 0.3]))[0]
    return np.asarray(cv2.Rodrigues(t @ r)[0], dtype=np.float64).reshape(3)


def sheared(rvec: np.ndarray, tvec: np.ndarray, omega: np.ndarray, v: np.ndarray,
            ids: tuple[int, ...] = tuple(range(9))) -> list[MarkerDetection]:
    """Each corner where a rolling shutter sees it: the board moving as dP/dt = omega x P + v,
    every corner at the instant of the row it lands on (found by fixed-point iteration),
    exactly (the rotation over each corner's offset is applied in full, not linearised)."""
    r, _ = cv2.Rodrigues(rvec)
    out = []
    for i in ids:
        m = BOARD.marker(i)
        assert m is not None
        p = m.corners_board_m() @ r.T + tvec
        tau = np.zeros(4)
        for _ in range(6):
            moved = np.array([cv2.Rodrigues(omega * ti)[0] @ pi + v * ti for pi, ti in zip(p, tau, strict=True)])
            px = project_points(CAM, moved)
            tau = ((px[:, 1] + 0.5) / CAM.height_px - 0.5) * READOUT_S
        out.append(MarkerDetection(i, px))
    return out


# A vehicle pitching at 80 deg/s and drifting at 2 m/s, seen from 2.5 m.
OMEGA = np.array([math.radians(80.0), math.radians(-30.0), math.radians(20.0)])
V = np.array([1.5, -1.0, 0.5])


def test_a_sheared_board_fails_the_rigid_gate_and_the_rolling_pose_recovers_it() -> None:
    rvec, tvec = looking_down(), np.array([0.3, -0.2, 2.5])
    dets = sheared(rvec, tvec, OMEGA, V)
    rigid = estimate_pose(dets, BOARD, CAM, PoseConfig())
    assert rigid.pose is None and rigid.reason is not None and rigid.reason.startswith("reprojection error")
    rolling = pose_rolling.RollingShutter(CAM.height_px, READOUT_S, None)
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=rolling)
    assert out.pose is not None, out.reason
    assert out.pose.method == "sqpnp+rs"
    # The pose at the frame's stamp (the centre row), to a small part of the range.
    assert np.linalg.norm(out.pose.tvec_m - tvec) / np.linalg.norm(tvec) < 0.002
    assert out.pose.reproj_rms_px < 0.3


def test_the_rolling_gate_still_refuses_what_the_model_cannot_explain() -> None:
    # Corners scattered by pixels are not a rolling shutter: the rate terms cannot absorb them.
    rvec, tvec = looking_down(), np.array([0.3, -0.2, 2.5])
    rng = np.random.default_rng(3)
    dets = [MarkerDetection(d.marker_id, d.corners_px + rng.normal(0.0, 3.0, (4, 2)))
            for d in sheared(rvec, tvec, OMEGA, V)]
    rolling = pose_rolling.RollingShutter(CAM.height_px, READOUT_S, None)
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(reweight_markers=False), rolling=rolling)
    assert out.pose is None and out.reason is not None and "reprojection error" in out.reason


def test_the_motion_between_two_poses_is_recovered_and_feeds_a_lone_marker() -> None:
    rvec0, tvec0 = looking_down(), np.array([0.3, -0.2, 2.5])
    dt_ns = 66_666_667
    r0, _ = cv2.Rodrigues(rvec0)
    dr, _ = cv2.Rodrigues(OMEGA * dt_ns / 1e9)
    rvec1 = np.asarray(cv2.Rodrigues(dr @ r0)[0], dtype=np.float64).reshape(3)
    tvec1 = dr @ tvec0 + V * dt_ns / 1e9
    m = pose_rolling.motion_between(rvec0, tvec0, 0, rvec1, tvec1, dt_ns)
    assert m is not None
    assert m.omega_rad_s == pytest.approx(OMEGA, abs=1e-6)
    assert m.v_m_s == pytest.approx(V, abs=1e-6)
    assert pose_rolling.motion_between(rvec0, tvec0, 5, rvec1, tvec1, 5) is None
    # One large marker, seen sheared: with the known motion its pose is better than the rigid one.
    dets = sheared(rvec1, tvec1, OMEGA, V, ids=(6,))
    rigid = estimate_pose(dets, BOARD, CAM, PoseConfig(max_reproj_rms_px=50.0))
    known = estimate_pose(dets, BOARD, CAM, PoseConfig(max_reproj_rms_px=50.0),
                          rolling=pose_rolling.RollingShutter(CAM.height_px, READOUT_S, m))
    assert rigid.pose is not None and known.pose is not None
    assert known.pose.method == "ippe_square+rs"
    err_rigid = np.linalg.norm(rigid.pose.tvec_m - tvec1)
    err_known = np.linalg.norm(known.pose.tvec_m - tvec1)
    assert err_known < 0.3 * err_rigid, (err_known, err_rigid)


def test_row_offsets_follow_the_centre_row_convention() -> None:
    off = pose_rolling.row_offsets_s(np.array([-0.5, 179.5, 359.5]), 360, 0.020)
    assert off == pytest.approx([-0.010, 0.0, 0.010])


PAD = ROOT / "sitl" / "pad_640x360.toml"


def _config(tmp_path: Path, camera_lines: str) -> Path:
    text = PAD.read_text().replace('calibration = "camera_640x360.yaml"',
                                   f'calibration = "{ROOT / "sitl" / "camera_640x360.yaml"}"\n{camera_lines}')
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_readout_ms_is_read_and_checked(tmp_path: Path) -> None:
    assert load_config(PAD).camera.readout_ms == 0.0
    assert load_config(_config(tmp_path, "readout_ms = 22.5")).camera.readout_ms == 22.5
    for line, fragment in (("readout_ms = -1", "out of range"), ("readout_ms = 'fast'", "expected a number"),
                           ("fps = 60.0\nreadout_ms = 30", "longer than the frame period")):
        with pytest.raises(ConfigError) as info:
            load_config(_config(tmp_path, line))
        msg = str(info.value)
        assert "camera.readout_ms" in msg and fragment in msg and "c.toml" in msg, msg


def _with_readout(config: Config, readout_ms: float) -> Config:
    return replace(config, camera=replace(config.camera, readout_ms=readout_ms))


def test_a_replay_of_plain_frames_with_readout_ms_set_holds_the_pose(tmp_path: Path) -> None:
    """The contract: a recording of a turning vehicle through a 22 ms rolling shutter, replayed
    with no attitude stream, gives a pose in more frames and nearer the truth with readout_ms set."""
    config = load_config(PAD)
    fx = CameraEffects(readout_ms=22.0, exposure_ms=8.0, reference_exposure_ms=8.0, vibration_hz=120.0,
                       vibration_deg=0.05, jpeg_quality=85)
    # 3 s of a descent that rolls and pitches up to 15 deg (~70 deg/s), at 10 fps to keep it quick.
    spec = DescentSpec(start_alt_m=9.0, end_alt_m=2.0, frames=30, fps=10.0, seed=8, max_tilt_deg=15.0,
                       look=Appearance(noise_sigma=2.0, blur_sigma_px=0.6), effects=fx)
    write_descent(config, spec, tmp_path / "rec", supersample=1)
    truth = read_truth(tmp_path / "rec")
    out = {}
    for readout in (0.0, 22.0):
        pipe = Pipeline(_with_readout(config, readout))
        res = [pipe.process(f) for f in RecordingSource(tmp_path / "rec")]
        out[readout] = summarize(res, truth, config.camera.model, config.board)
    rigid, rolling = out[0.0], out[22.0]
    assert rolling.eligible >= 25
    assert rolling.recall >= 0.95 and rolling.recall >= rigid.recall
    assert rolling.median_error_pct < 0.5 * rigid.median_error_pct, (rolling.median_error_pct, rigid.median_error_pct)


REAL = ROOT.parent / "shared" / "corpus" / "real"
REAL_VIDEO = REAL / "videos" / "aruco1_chessboard_original.avi"


@pytest.mark.skipif(not REAL_VIDEO.is_file(), reason="../shared/corpus/real is not here")
def test_real_webcam_frames_keep_every_rigid_pose_with_readout_ms_set(tmp_path: Path) -> None:
    """The contract on real footage: the corpus's hand-held MJPEG webcam clip (its readout is not
    published), played in sequence through the daemon's pipeline with ``readout_ms`` = 20, keeps a
    pose in every frame the rigid board gets one (frames 17-20 sit at the 2 px gate), and the
    poses agree with the rigid ones to a few percent of range (the board moves slowly)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_accuracy import real_config

    from landing_target.camera.sources import VideoFileSource

    config = real_config(tmp_path, "DICT_ARUCO_ORIGINAL", "boards/aruco1_chessboardinfo_meters.yml",
                         REAL / "calib/aruco1_chessboard_intrinsics.yml", True)
    poses = {}
    for readout in (0.0, 20.0):
        pipe = Pipeline(_with_readout(config, readout))
        poses[readout] = [pipe.process(f).pose for f in itertools.islice(VideoFileSource(REAL_VIDEO), 30)]
    rigid, rolling = poses[0.0], poses[20.0]
    assert sum(p is not None for p in rigid) >= 20
    for i, (a, b) in enumerate(zip(rigid, rolling, strict=True)):
        if a is None:
            continue
        assert b is not None, f"frame {i}: the rigid board has a pose, the rolling-shutter one none"
        rng = float(np.linalg.norm(a.tvec_m))
        assert float(np.linalg.norm(b.tvec_m - a.tvec_m)) < 0.05 * rng, i


# Jello: the camera shaking at about 120 Hz (each axis its own tone) through the readout.
TONES_HZ = np.array([120.0, 128.4, 111.6])
JITTER_RAD = np.radians([0.4, 0.4, 0.2])
PHASE = np.array([0.3, 2.1, 4.0])


def jello(rvec: np.ndarray, tvec: np.ndarray, ids: tuple[int, ...] = tuple(range(9)),
          moved: dict[int, np.ndarray] | None = None, still: bool = False) -> list[MarkerDetection]:
    """Each corner where a vibrating rolling-shutter camera sees it: the board still, the camera
    turned by its jitter at the instant of the row the corner lands on (fixed-point iteration),
    relative to its attitude at the frame's stamp. ``moved``: pixel offsets added to markers;
    ``still``: the same board with the camera still."""
    r, _ = cv2.Rodrigues(rvec)

    def jitter(tau: float) -> np.ndarray:
        return (0.0 if still else 1.0) * JITTER_RAD * (np.sin(2 * np.pi * TONES_HZ * tau + PHASE) - np.sin(PHASE))

    out = []
    for i in ids:
        m = BOARD.marker(i)
        assert m is not None
        p = m.corners_board_m() @ r.T + tvec
        tau = np.zeros(4)
        for _ in range(8):
            seen = np.array([cv2.Rodrigues(jitter(ti))[0] @ pi for pi, ti in zip(p, tau, strict=True)])
            px = project_points(CAM, seen)
            tau = ((px[:, 1] + 0.5) / CAM.height_px - 0.5) * READOUT_S
        out.append(MarkerDetection(i, px + (moved or {}).get(i, 0.0)))
    return out


def test_a_jello_board_fails_the_rates_and_the_vibration_pose_recovers_it() -> None:
    rvec, tvec = looking_down(), np.array([0.2, -0.1, 1.8])
    dets = jello(rvec, tvec)
    rolling = pose_rolling.RollingShutter(CAM.height_px, READOUT_S, None)
    pose_vibration.ENGAGE_FRACTION = 10.0  # the rates alone, for the record
    try:
        rates = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=rolling)
    finally:
        pose_vibration.ENGAGE_FRACTION = 1.0
    assert rates.pose is None and rates.reason is not None and "reprojection error" in rates.reason
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=rolling)
    assert out.pose is not None, out.reason
    assert out.pose.method == "sqpnp+rs+vib"
    assert np.linalg.norm(out.pose.tvec_m - tvec) / np.linalg.norm(tvec) < 0.003
    assert out.pose.reproj_rms_px < 0.5


@pytest.mark.parametrize("offset_px", [3.0, 8.0])
def test_a_displaced_marker_on_a_jello_board_is_not_taken_in(offset_px: float) -> None:
    # One marker moved alone is not a tone: its row neighbours are not moved with it.
    rvec, tvec = looking_down(), np.array([0.2, -0.1, 1.8])
    dets = jello(rvec, tvec, moved={6: np.array([offset_px, -offset_px])})
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=pose_rolling.RollingShutter(CAM.height_px, READOUT_S))
    assert out.pose is None or 6 not in out.pose.marker_ids, (out.pose.method, out.pose.reproj_rms_px)
    if out.pose is not None:
        assert np.linalg.norm(out.pose.tvec_m - tvec) / np.linalg.norm(tvec) < 0.005


def test_a_misdecoded_marker_on_a_jello_board_is_not_taken_in() -> None:
    # Marker 6's image read as id 7 (a bit flipped): 0.72 m away on the board.
    rvec, tvec = looking_down(), np.array([0.2, -0.1, 1.8])
    dets = [MarkerDetection(7 if d.marker_id == 6 else d.marker_id, d.corners_px)
            for d in jello(rvec, tvec, ids=(0, 1, 2, 3, 4, 5, 6, 8))]
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=pose_rolling.RollingShutter(CAM.height_px, READOUT_S))
    assert out.pose is None or 7 not in out.pose.marker_ids
    if out.pose is not None:
        assert np.linalg.norm(out.pose.tvec_m - tvec) / np.linalg.norm(tvec) < 0.005


def test_scattered_corners_are_not_a_tone_either() -> None:
    # Pixels of random scatter on a jello board: no frequency explains them (reweighting off,
    # so nothing is dropped and the gate alone must refuse).
    rvec, tvec = looking_down(), np.array([0.2, -0.1, 1.8])
    rng = np.random.default_rng(5)
    dets = [MarkerDetection(d.marker_id, d.corners_px + rng.normal(0.0, 2.5, (4, 2))) for d in jello(rvec, tvec)]
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(reweight_markers=False),
                        rolling=pose_rolling.RollingShutter(CAM.height_px, READOUT_S))
    assert out.pose is None and out.reason is not None and "reprojection error" in out.reason


def test_the_jitter_a_frame_measures_lets_a_few_marker_frame_through_and_not_a_misread_one() -> None:
    rvec, tvec = looking_down(), np.array([0.2, -0.1, 1.8])
    rolling = pose_rolling.RollingShutter(CAM.height_px, READOUT_S)
    full = estimate_pose(jello(rvec, tvec), BOARD, CAM, PoseConfig(), rolling=rolling)
    # 0.4 deg about x and about y at f = 532 px: a corner moves by up to 5.25 px.
    assert full.jitter_peak_px == pytest.approx(532.0 * math.radians(0.4) * math.sqrt(2.0), rel=0.05)
    # Four large markers: too few for the tones, and the rates leave the wave.
    few = (5, 6, 7, 8)
    dets = jello(rvec, tvec, ids=few)
    alone = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=rolling)
    assert alone.pose is None and alone.reason is not None and "reprojection error" in alone.reason
    told = replace(rolling, jitter_peak_px=float(full.jitter_peak_px or 0.0))
    out = estimate_pose(dets, BOARD, CAM, PoseConfig(), rolling=told)
    assert out.pose is not None and out.pose.method == "sqpnp+lm+jitter", out.reason
    # The rigid board averages the wave (a rate over the readout would take the jitter's).
    assert np.linalg.norm(out.pose.tvec_m - tvec) / np.linalg.norm(tvec) < 0.01
    # Its covariance says what the wave costs: far wider than the same markers' without it.
    still = estimate_pose(jello(rvec, tvec, ids=few, still=True), BOARD, CAM, PoseConfig(), rolling=told)
    assert still.pose is not None
    wide, narrow = out.pose.solution.cov_tvec_m2, still.pose.solution.cov_tvec_m2
    assert wide is not None and narrow is not None
    assert np.trace(wide) > 100.0 * np.trace(narrow)
    # A marker read as another id is tens of pixels off: the jitter's allowance does not cover it.
    misread = [MarkerDetection({8: 4}.get(d.marker_id, d.marker_id), d.corners_px) for d in dets]
    bad = estimate_pose(misread, BOARD, CAM, PoseConfig(), rolling=told)
    assert bad.pose is None or 4 not in bad.pose.marker_ids
