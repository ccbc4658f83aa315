"""Landing aligned with the pad (issue 15, item 2): the pad's heading from a rendered frame through
the pipeline, the aligner's rules, and the turn on a real UDP link to the simulated ArduPilot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from landing_target.clock import ManualClock
from landing_target.config import load_config
from landing_target.config.model import MavlinkConfig, YawAlignConfig
from landing_target.errors import ConfigError
from landing_target.mavlink.dialect import get_dialect
from landing_target.mavlink.dialect_ardupilot import MAV_CMD_CONDITION_YAW
from landing_target.mavlink.sender import open_sender
from landing_target.mavlink.yaw_align import YawAligner, YawTurn, pad_yaw_error_deg
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim, CameraSimParams
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from landing_target.sim.vehicle import initial_state
from landing_target.types import FrameResult, TargetObservation

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000


def q_yaw(deg: float) -> np.ndarray:
    """Board -> body for a level vehicle whose nose is ``deg`` clockwise of the board's +y."""
    # body = Rz(-deg) about down, applied to the board's (x right, y up, z up) taken as (E, N, U).
    # Built through the rotation matrix so the test does not share the code's quaternion maths.
    a = math.radians(deg)
    # board (E, N, U) -> NED -> body FRD (yaw a about down)
    board_to_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    ned_to_body = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    r = ned_to_body @ board_to_ned
    return quaternion(r)


def quaternion(r: np.ndarray) -> np.ndarray:
    """Shepperd's method: the rotation matrix's unit quaternion (w, x, y, z)."""
    t = np.trace(r)
    k = int(np.argmax([t, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        w = math.sqrt(1.0 + t) / 2
        q = [w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)]
    elif k == 1:
        x = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) / 2
        q = [(r[2, 1] - r[1, 2]) / (4 * x), x, (r[0, 1] + r[1, 0]) / (4 * x), (r[0, 2] + r[2, 0]) / (4 * x)]
    elif k == 2:
        y = math.sqrt(1.0 - r[0, 0] + r[1, 1] - r[2, 2]) / 2
        q = [(r[0, 2] - r[2, 0]) / (4 * y), (r[0, 1] + r[1, 0]) / (4 * y), y, (r[1, 2] + r[2, 1]) / (4 * y)]
    else:
        z = math.sqrt(1.0 - r[0, 0] - r[1, 1] + r[2, 2]) / 2
        q = [(r[1, 0] - r[0, 1]) / (4 * z), (r[0, 2] + r[2, 0]) / (4 * z), (r[1, 2] + r[2, 1]) / (4 * z), z]
    return np.array(q)


@pytest.mark.parametrize(
    ("nose_deg", "heading_deg", "turn"), [(60, 0, -60), (-30, 0, 30), (0, 90, 90), (170, -170, 20), (-90, 0, 90)]
)
def test_pad_yaw_error_from_a_quaternion(nose_deg: float, heading_deg: float, turn: float) -> None:
    assert pad_yaw_error_deg(q_yaw(nose_deg), heading_deg) == pytest.approx(turn, abs=1e-6)


@pytest.mark.parametrize(("vehicle_yaw_deg", "pad_yaw_deg"), [(60.0, 0.0), (0.0, 60.0), (-100.0, 35.0)])
def test_the_pipeline_sees_how_far_to_turn(vehicle_yaw_deg: float, pad_yaw_deg: float) -> None:
    """Rendered by the simulator's camera (the pad turned, the vehicle turned) and measured by the
    daemon's own pipeline: the turn it asks for is the one that brings the nose along the pad."""
    cfg = load_config(ROOT / "sitl" / "pad_640x360.toml")
    cam = CameraSim(cfg, CameraSimParams(), np.random.default_rng(1), pad_yaw_rad=math.radians(pad_yaw_deg))
    pipe = Pipeline(cfg)
    errs = []
    for i in range(4):
        state = initial_state(np.array([0.3, -0.2, -4.0]), math.radians(vehicle_yaw_deg), t_ns=i * 66_666_667)
        r = pipe.process(cam.capture(state, np.zeros(3)).frame)
        assert r.target is not None
        errs.append(pad_yaw_error_deg(r.target.q_body_board_wxyz, 0.0))
    want = (pad_yaw_deg - vehicle_yaw_deg + 180.0) % 360.0 - 180.0
    assert np.median(errs) == pytest.approx(want, abs=1.0)


CFG = YawAlignConfig(rate_deg_s=20.0, tolerance_deg=2.0, min_track_frames=3, lost_s=1.0, settle_s=1.0)
FRAME = 66 * MS


def _run(al: YawAligner, t0: int, n: int, q: np.ndarray | None, mode: str | None = "LAND") -> list[YawTurn]:
    out = []
    for i in range(n):
        turn = al.update(t0 + i * FRAME, q, mode)
        if turn is not None:
            out.append(turn)
    return out


def test_one_turn_after_the_pad_is_tracked_then_wait_then_aligned() -> None:
    al = YawAligner(CFG)
    assert _run(al, 0, 10, q_yaw(60), mode="LOITER") == []  # not a landing mode
    assert al.state == "waiting"
    turns = _run(al, 10 * FRAME, 3, q_yaw(60))
    assert [round(t.relative_deg) for t in turns] == [-60]  # the 3rd tracked frame
    cmd = get_dialect("ardupilot").heading_turn(turns[0].relative_deg, turns[0].rate_deg_s)
    assert cmd is not None and cmd.command == MAV_CMD_CONDITION_YAW
    assert cmd.params[:4] == (pytest.approx(60.0), 20.0, -1.0, 1.0)
    assert get_dialect("px4").heading_turn(turns[0].relative_deg, turns[0].rate_deg_s) is None
    # While the turn runs (60 deg at 20 deg/s + 1 s), nothing more is asked, whatever is seen.
    assert _run(al, 13 * FRAME, 55, q_yaw(30)) == []
    assert al.state == "turning"
    # After it: 4 deg left -> one correction; then within tolerance -> aligned, nothing sent.
    fix = _run(al, 13 * FRAME + 4_100 * MS, 1, q_yaw(4))
    assert [round(t.relative_deg) for t in fix] == [-4]
    assert _run(al, 13 * FRAME + 6_000 * MS, 20, q_yaw(1)) == []
    assert al.state == "aligned" and al.turns_sent == 2


def test_target_loss_stops_and_ends_a_turn_under_way() -> None:
    al = YawAligner(CFG)
    assert len(_run(al, 0, 3, q_yaw(-90))) == 1
    assert _run(al, 3 * FRAME, 15, None) == []  # 1 s of loss allowed
    stop = _run(al, 18 * FRAME, 3, None)
    assert al.state == "stopped" and "target lost" in al.stop_reason
    assert [t.relative_deg for t in stop] == [0.0]  # the slew ends where it is
    assert _run(al, 21 * FRAME, 30, q_yaw(-90)) == []  # stopped for the rest of this landing


def test_a_mode_change_stops_and_a_new_landing_starts_again() -> None:
    al = YawAligner(CFG)
    assert len(_run(al, 0, 3, q_yaw(45))) == 1
    assert _run(al, 3 * FRAME, 5, q_yaw(45), mode="LOITER") == []
    assert al.state == "stopped" and "mode changed from LAND to LOITER" in al.stop_reason
    assert len(_run(al, 8 * FRAME, 3, q_yaw(45), mode="RTL")) == 1  # a new landing


def test_pilot_yaw_after_our_turn_stops_it() -> None:
    al = YawAligner(CFG)
    assert len(_run(al, 0, 3, q_yaw(20))) == 1
    t = 3 * FRAME + 2_100 * MS  # the turn's time is over
    assert _run(al, t, 5, q_yaw(1)) == [] and al.state == "aligned"
    assert _run(al, t + 5 * FRAME, 3, q_yaw(35)) == []  # someone turned it 35 deg away
    assert al.state == "stopped" and "yaw input" in al.stop_reason


def test_a_refusal_stops_it() -> None:
    al = YawAligner(CFG)
    assert len(_run(al, 0, 3, q_yaw(20))) == 1
    al.refused("UNSUPPORTED")
    assert al.state == "stopped" and _run(al, 3 * FRAME + 5_000 * MS, 10, q_yaw(20)) == []


def _obs_result(t_ns: int, q: np.ndarray) -> FrameResult:
    v = np.array([0.2, 0.1, 5.0])
    obs = TargetObservation(v, v, v, float(np.arctan2(v[1], v[2])), float(-np.arctan2(v[0], v[2])),
                            float(np.linalg.norm(v)), 0.1, 0.1, q, 0.2, (0,))  # fmt: skip
    return FrameResult(0, t_ns, (), (0,), (), None, obs, None)


@pytest.mark.parametrize("ack", [0, 3])
def test_the_turn_goes_to_ardupilot_as_condition_yaw_over_udp(ack: int) -> None:
    clock = ManualClock(10_000 * MS)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sim.custom_mode = 9  # LAND
        sim.command_results[MAV_CMD_CONDITION_YAW] = ack
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock, yaw_align=CFG)
        for _ in range(300):  # the heartbeat arrives: ArduPilot, in LAND
            clock.advance(5 * MS)
            sim.step()
            sender.poll()
        assert sender.yaw is not None and sender.yaw.mode() == "LAND"
        for _ in range(5):
            clock.advance(FRAME)
            sender.submit(_obs_result(clock.monotonic_ns() - 20 * MS, q_yaw(60)))
            for _ in range(4):
                clock.advance(5 * MS)
                sim.step()
                sender.poll()
        cmds = [r.msg for r in sim.messages("COMMAND_LONG") if r.msg.command == MAV_CMD_CONDITION_YAW]
        assert len(cmds) == 1
        c = cmds[0]
        assert (c.param1, c.param2, c.param3, c.param4) == (pytest.approx(60.0, abs=1e-3), 20.0, -1.0, 1.0)
        assert c.target_system == 1 and c.target_component == 1
        assert sender.yaw.acks == [{0: "ACCEPTED", 3: "UNSUPPORTED"}[ack]]
        assert (sender.yaw.aligner.state == "stopped") == (ack != 0)
        sender.close()


def test_px4_gets_no_turn(caplog: pytest.LogCaptureFixture) -> None:
    clock = ManualClock(10_000 * MS)
    with MavlinkSimAutopilot("px4", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock, yaw_align=CFG)
        for _ in range(300):
            clock.advance(5 * MS)
            sim.step()
            sender.poll()
        for _ in range(5):
            clock.advance(FRAME)
            sender.submit(_obs_result(clock.monotonic_ns() - 20 * MS, q_yaw(60)))
        clock.advance(20 * MS)
        sim.step()
        assert not [r for r in sim.messages("COMMAND_LONG") if r.msg.command == MAV_CMD_CONDITION_YAW]
        assert sum("PX4 honours no heading command" in r.getMessage() for r in caplog.records) == 1
        sender.close()


BASE = """
[camera]
calibration = "cam.yaml"
[board]
dictionary = "DICT_4X4_50"
[[board.markers]]
id = 3
center_m = [0.0, 0.0]
size_m = 0.2
[landing]
"""


@pytest.mark.parametrize(
    ("extra", "key", "words"),
    [
        ("align_heading_deg = 200.0", "landing.align_heading_deg", "out of range"),
        ("align_rate_deg_s = 0.0", "landing.align_rate_deg_s", "out of range"),
        ("align_tolerance_deg = 50.0", "landing.align_tolerance_deg", "out of range"),
        ("align_modes = []", "landing.align_modes", "non-empty"),
        ("align_yaw = 1", "landing.align_yaw", "true or false"),
    ],
)
def test_bad_align_keys(tmp_path: Path, extra: str, key: str, words: str) -> None:
    (tmp_path / "cam.yaml").write_text((ROOT / "configs" / "camera_1280x720.yaml").read_text())
    (tmp_path / "c.toml").write_text(BASE + extra + "\n")
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "c.toml")
    assert exc.value.key == key and words in str(exc.value), str(exc.value)


def test_align_keys_load(tmp_path: Path) -> None:
    (tmp_path / "cam.yaml").write_text((ROOT / "configs" / "camera_1280x720.yaml").read_text())
    (tmp_path / "c.toml").write_text(BASE + 'align_yaw = true\nalign_heading_deg = -90\nalign_modes = ["land"]\n')
    cfg = load_config(tmp_path / "c.toml")
    assert cfg.landing is not None and cfg.landing.align is not None
    assert cfg.landing.align.heading_deg == -90.0 and cfg.landing.align.modes == ("LAND",)
    (tmp_path / "c.toml").write_text(BASE + "align_heading_deg = 10\n")
    off = load_config(tmp_path / "c.toml")
    assert off.landing is not None and off.landing.align is None


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_check_autopilot_says_what_each_firmware_offers(
    tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from landing_target.cli import check_autopilot

    text = (ROOT / "sitl" / "nested_pad_align.toml").read_text()
    text = text.replace('"../configs/camera_1280x720.yaml"', f'"{ROOT / "configs" / "camera_1280x720.yaml"}"')
    (tmp_path / "c.toml").write_text(text + "distance_sensor = true\n")
    parser = argparse.ArgumentParser()
    check_autopilot.add_parser(parser.add_subparsers())
    with MavlinkSimAutopilot(kind, "pty") as sim:  # type: ignore[arg-type]
        sim.start()
        args = parser.parse_args(["check-autopilot", "--config", str(tmp_path / "c.toml"), "--mavlink", sim.url,
                                  "--timeout", "5", "--latency-ms", "25", "--target-lost-below", "0"])  # fmt: skip
        code = args.run(args)
    out = capsys.readouterr().out
    if kind == "px4":
        assert code == 1
        assert "WARNING: [landing] align_yaw: PX4 honours no heading command" in out
        assert "PX4's EKF2 fuses it as its range finder with the defaults (EKF2_RNG_CTRL 1" in out
    else:
        assert "align_yaw: turns are asked with MAV_CMD_CONDITION_YAW during LAND, RTL" in out
        assert "set RNGFND1_TYPE = 10 (MAVLink), RNGFND1_ORIENT = 25 (down), RNGFND1_MAX = 62 m" in out
        assert "align_yaw" not in "".join(line for line in out.splitlines() if line.startswith("WARNING"))


def test_real_hand_held_sheet_the_turn_matches_an_independent_pose(tmp_path: Path, corpus: Path) -> None:
    """The aruco1 hand-held sheet video (turned and tilted by hand, motion blur) through the
    pipeline, its 5 cm marker 701 alone as the pad: the turn the aligner would ask agrees with the
    one from OpenCV's reference detections of the same frames (cv2.solvePnP, IPPE_SQUARE), over
    turns of both signs. benchmarks/bench_pad_yaw_real.py measures the whole video."""
    import json

    import cv2

    from landing_target.camera.calibration import load_calibration, write_calibration
    from landing_target.camera.sources import VideoFileSource
    from landing_target.replay import replay
    from landing_target.vision.geometry import R_BODY_CAM_DOWN, rotation_to_quaternion_wxyz

    video = corpus / "videos" / "aruco1_single_6markers_original.avi"
    write_calibration(load_calibration(corpus / "calib" / "aruco1_single_intrinsics.yml"), tmp_path / "c.yaml")
    (tmp_path / "c.toml").write_text('[camera]\ncalibration = "c.yaml"\n[board]\ndictionary = "DICT_ARUCO_ORIGINAL"\n'
                                     '[[board.markers]]\nid = 701\ncenter_m = [0.0, 0.0]\nsize_m = 0.05\n'
                                     '[detector]\nbackend = "opencv"\n')  # fmt: skip
    cfg = load_config(tmp_path / "c.toml")
    cam = cfg.camera.model
    ref = json.loads((corpus / "reference_detections.json").read_text())["files"]["videos/" + video.name]["frames"]
    diffs, turns = [], []
    for i, r in enumerate(replay(cfg, VideoFileSource(video))):
        found = [m for m in ref[i]["markers"] if m["id"] == 701]
        if r.target is None or not found:
            continue
        ok, rvec, _ = cv2.solvePnP(cfg.board.markers[0].corners_board_m(), np.asarray(found[0]["corners"]),
                                   cam.camera_matrix, cam.dist_coeffs, flags=cv2.SOLVEPNP_IPPE_SQUARE)  # fmt: skip
        assert ok
        r_cam_board, _ = cv2.Rodrigues(rvec)
        want = pad_yaw_error_deg(rotation_to_quaternion_wxyz(R_BODY_CAM_DOWN @ r_cam_board), 0.0)
        got = pad_yaw_error_deg(r.target.q_body_board_wxyz, 0.0)
        turns.append(got)
        diffs.append(abs((got - want + 180.0) % 360.0 - 180.0))
    assert len(diffs) >= 120
    assert min(turns) < -80.0 and max(turns) > 60.0  # the sheet turns both ways
    assert float(np.median(diffs)) < 1.0 and max(diffs) < 4.0
