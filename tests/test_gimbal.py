"""Gimbal-stabilised camera (issue 15, item 1): the contract (a level camera, ArduPilot gets
MAV_FRAME_LOCAL_FRD with the line of sight in the level, heading-aligned frame), PX4's vector
turned by the heading alone, and the scenario's checks."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.mavlink.encode_ardupilot import encode_ardupilot
from landing_target.mavlink.encode_px4 import encode_px4
from landing_target.mavlink.fields import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_FRD, LandingTargetFields
from landing_target.mavlink.vehicle_state import VehicleState as LinkState
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim, CameraSimParams, GimbalParams
from landing_target.sim.scenario import load_scenario, parse_scenario
from landing_target.sim.vehicle import initial_state
from landing_target.vision.geometry import quaternion_to_rotation, r_ned_body, rot_z, rotation_to_quaternion_wxyz

ROOT = Path(__file__).resolve().parents[1]
PAD_NE = np.array([1.2, -0.8])  # the pad from the vehicle, north/east (m)
HEIGHT = 5.0


def _frames(stabilised: bool, roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[LandingTargetFields]:
    name = "pad_640x360_stabilised.toml" if stabilised else "pad_640x360.toml"
    cfg = load_config(ROOT / "sitl" / name)
    gimbal = GimbalParams(lag_s=0.0, bias_deg=(0.0, 0.0), noise_deg=0.0) if stabilised else None
    cam = CameraSim(cfg, CameraSimParams(), np.random.default_rng(2), gimbal=gimbal)
    pipe = Pipeline(cfg)
    out = []
    for i in range(4):
        s = initial_state(np.array([-PAD_NE[0], -PAD_NE[1], -HEIGHT]), math.radians(yaw_deg), t_ns=i * 66_666_667)
        s = replace(s, attitude_rad=np.radians([roll_deg, pitch_deg, yaw_deg]))
        r = pipe.process(cam.capture(s, np.zeros(3)).frame)
        assert r.target is not None
        assert r.target.frame == ("level" if stabilised else "body")
        f = encode_ardupilot(r.target, i + 1)
        assert isinstance(f, LandingTargetFields)
        out.append(f)
    return out


def _level_angles(yaw_deg: float) -> tuple[float, float]:
    """The truth: the pad's line of sight in the level, heading-aligned frame (FRD)."""
    a = math.radians(yaw_deg)
    fwd = PAD_NE[0] * math.cos(a) + PAD_NE[1] * math.sin(a)
    right = -PAD_NE[0] * math.sin(a) + PAD_NE[1] * math.cos(a)
    return math.atan2(right, HEIGHT), -math.atan2(fwd, HEIGHT)


@pytest.mark.parametrize(
    ("roll_deg", "pitch_deg", "yaw_deg"), [(0.0, 0.0, 0.0), (8.0, -6.0, 40.0), (-5.0, 10.0, -150.0)]
)
def test_contract_stabilised_level_camera_sends_local_frd_angles(
    roll_deg: float, pitch_deg: float, yaw_deg: float
) -> None:
    got = _frames(True, roll_deg, pitch_deg, yaw_deg)
    want_x, want_y = _level_angles(yaw_deg)
    for f in got:
        assert f.frame == MAV_FRAME_LOCAL_FRD
        # Whatever the vehicle's tilt: the angles are the level frame's (the gimbal took the tilt).
        assert f.angle_x_rad == pytest.approx(want_x, abs=2e-3)
        assert f.angle_y_rad == pytest.approx(want_y, abs=2e-3)


def test_a_rigid_camera_on_a_tilted_vehicle_sends_body_angles_instead() -> None:
    got = _frames(False, 8.0, -6.0, 40.0)
    want_x, _ = _level_angles(40.0)
    assert all(f.frame == MAV_FRAME_BODY_FRD for f in got)
    # The body frame's angles differ from the level frame's by about the tilt.
    assert abs(got[-1].angle_x_rad - want_x) > math.radians(5)


def test_px4_stabilised_target_is_turned_by_the_heading_alone() -> None:
    """A tilted vehicle, the level-frame observation of a pad: with stabilised the target lands in
    NED where the pad is; taken as a body vector (the rigid path), it would be off by the tilt."""
    cfg = load_config(ROOT / "sitl" / "pad_640x360_stabilised.toml")
    gimbal = GimbalParams(lag_s=0.0, bias_deg=(0.0, 0.0), noise_deg=0.0)
    cam = CameraSim(cfg, CameraSimParams(), np.random.default_rng(2), gimbal=gimbal)
    roll, pitch, yaw = 7.0, -9.0, 65.0
    s = initial_state(np.array([-PAD_NE[0], -PAD_NE[1], -HEIGHT]), math.radians(yaw))
    s = replace(s, attitude_rad=np.radians([roll, pitch, yaw]))
    r = Pipeline(cfg).process(cam.capture(s, np.zeros(3)).frame)
    assert r.target is not None
    from landing_target.vision.geometry import rotation_to_quaternion_wxyz

    q = rotation_to_quaternion_wxyz(r_ned_body(*np.radians([roll, pitch, yaw])))
    state = LinkState(0, s.position_ned_m.copy(), q)
    assert r.target.frame == "level"
    good = encode_px4(r.target, state, 1)
    bad = encode_px4(replace(r.target, frame="body"), state, 1)  # the same vectors taken as the body's
    assert isinstance(good, LandingTargetFields) and isinstance(bad, LandingTargetFields)
    assert np.hypot(good.x_m, good.y_m) < 0.02  # the pad is at the origin
    assert np.hypot(bad.x_m, bad.y_m) > 0.5


def test_scenario_and_config_must_agree_on_the_gimbal(tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "sitl" / "scenarios" / "stabilised.toml")
    assert sc.gimbal is not None and sc.config.camera.mount.stabilised
    with pytest.raises(ConfigError) as exc:
        parse_scenario({"config": str(ROOT / "sitl" / "pad_640x360.toml"), "gimbal": {"lag_s": 0.05}},
                       tmp_path / "s.toml")  # fmt: skip
    assert exc.value.key == "gimbal" and "stabilised = false" in str(exc.value)
    with pytest.raises(ConfigError) as exc:
        parse_scenario({"config": str(ROOT / "sitl" / "pad_640x360_stabilised.toml")}, tmp_path / "s.toml")
    assert exc.value.key == "gimbal"
    with pytest.raises(ConfigError) as exc:
        parse_scenario({"config": str(ROOT / "sitl" / "pad_640x360_stabilised.toml"),
                        "gimbal": {"bias_deg": [20.0, 0.0]}}, tmp_path / "s.toml")  # fmt: skip
    assert exc.value.key == "gimbal.bias_deg"


def test_stabilised_is_a_checked_bool(tmp_path: Path) -> None:
    text = (ROOT / "sitl" / "pad_640x360_stabilised.toml").read_text()
    calib = ROOT / "sitl" / "camera_640x360.yaml"
    text = text.replace('calibration = "camera_640x360.yaml"', f'calibration = "{calib}"')
    (tmp_path / "c.toml").write_text(text.replace("stabilised = true", 'stabilised = "yes"'))
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "c.toml")
    assert exc.value.key == "camera.mount.stabilised"


@pytest.mark.parametrize(("version", "code", "words"), [
    ((4 << 24) | (6 << 16) | (2 << 8), 1, "this one is 4.6.2 and drops it"),
    ((4 << 24) | (7 << 16), 0, "stabilised: ArduPilot 4.7.0 takes MAV_FRAME_LOCAL_FRD"),
    (None, 1, "did not say its version"),
])  # fmt: skip
def test_check_autopilot_warns_when_arducopter_is_older_than_4_7(
    version: int | None, code: int, words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    import argparse

    from landing_target.cli import check_autopilot
    from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot

    parser = argparse.ArgumentParser()
    check_autopilot.add_parser(parser.add_subparsers())
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sim.flight_sw_version = version
        sim.start()
        args = parser.parse_args(["check-autopilot", "--config", str(ROOT / "sitl" / "pad_640x360_stabilised.toml"),
                                  "--mavlink", sim.url, "--timeout", "5", "--latency-ms", "20",
                                  "--target-lost-below", "0"])  # fmt: skip
        assert args.run(args) == code
    assert words in capsys.readouterr().out


def _q_gimbal(roll_deg: float, pitch_off_nadir_deg: float) -> np.ndarray:
    """The truth, written from the MAVLink definition: a gimbal looking down (pitch -90 deg about
    its y) and then tilted by roll/pitch in the level, heading-aligned frame."""
    r = r_ned_body(math.radians(roll_deg), math.radians(pitch_off_nadir_deg), 0.0) @ r_ned_body(0.0, -math.pi / 2, 0.0)
    return rotation_to_quaternion_wxyz(r)


def _sent_over_udp(
    gimbal: GimbalParams, report: tuple[np.ndarray, int] | None, mount_type: float | None = 7.0
) -> tuple[float, tuple[int, int]]:
    """The camera held by ``gimbal`` on a tilted vehicle at heading 30 deg; ``report`` (q, flags)
    sent in GIMBAL_DEVICE_ATTITUDE_STATUS over a real UDP socket before the target. Returns the
    sent angles' distance from the level frame's truth (rad) and the sender's (corrected,
    nominal) counts. ``mount_type``: the MNT1_TYPE the autopilot answers (None: it does not)."""
    from landing_target.clock import ManualClock
    from landing_target.mavlink.sender import open_sender
    from landing_target.sim.link import AutopilotEnd

    cfg = load_config(ROOT / "sitl" / "pad_640x360_stabilised.toml")
    cam = CameraSim(cfg, CameraSimParams(), np.random.default_rng(2), gimbal=gimbal)
    yaw = 30.0
    clock = ManualClock(5_000_000_000)
    end = AutopilotEnd("udp", params={"MNT1_TYPE": mount_type} if mount_type is not None else {})
    try:
        sender = open_sender(cfg.mavlink, url=end.url, autopilot="ardupilot", clock=clock,
                             gimbal_mount=cfg.camera.mount)  # fmt: skip
        for _ in range(100):
            sender.poll(clock.monotonic_ns())
            end.read(clock.monotonic_ns())
            if sender.component.autopilot is not None:
                break
            clock.advance(10_000_000)
        assert sender.component.autopilot is not None
        s = initial_state(np.array([-PAD_NE[0], -PAD_NE[1], -HEIGHT]), math.radians(yaw), t_ns=clock.monotonic_ns())
        s = replace(s, attitude_rad=np.radians([6.0, -5.0, yaw]))  # the vehicle's tilt: the gimbal's to remove
        r = Pipeline(cfg).process(cam.capture(s, np.zeros(3)).frame)
        assert r.target is not None
        if report is not None:
            # The first report asks for the mount's MNT1_TYPE; the ones after its answer are used.
            for _ in range(3):
                end.send_gimbal_status(report[0], 5000, report[1])
                for _ in range(10):
                    time.sleep(0.005)
                    sender.poll(clock.monotonic_ns())
                    end.read(clock.monotonic_ns())
        for _ in range(20):
            time.sleep(0.005)
            sender.poll(clock.monotonic_ns())
        clock.advance(30_000_000)
        assert sender.submit(r, clock.monotonic_ns())
        f = sender.last_fields
        assert f is not None and f.frame == MAV_FRAME_LOCAL_FRD
        assert sender.gimbal is not None
        want_x, want_y = _level_angles(yaw)
        counts = (sender.gimbal.corrected, sender.gimbal.nominal)
        sender.close()
        return math.hypot(f.angle_x_rad - want_x, f.angle_y_rad - want_y), counts
    finally:
        end.close()


@pytest.mark.parametrize("report", [True, False])
def test_the_gimbals_reported_attitude_turns_the_target_over_udp(report: bool) -> None:
    """The camera is held 4 deg rolled and 3 deg pitched off nadir (a gimbal lagging, or told to);
    the gimbal reports that. With the report the LANDING_TARGET angles are the level frame's;
    without, they are off by the tilt."""
    gimbal = GimbalParams(lag_s=0.0, bias_deg=(4.0, -3.0), noise_deg=0.0)  # lag 0: the camera is off by the "bias"
    err, counts = _sent_over_udp(gimbal, (_q_gimbal(4.0, -3.0), 4 | 8 | 32) if report else None)
    assert counts == ((1, 0) if report else (0, 1))
    if report:
        assert err < 2e-3
    else:
        assert err > math.radians(3.0)


@pytest.mark.parametrize("report", [True, False])
def test_arducopter_mount_report_of_a_pitched_gimbal_turns_the_target(report: bool) -> None:
    """ArduPilot's MNT1_TYPE 7 mount in its neutral mode at MNT1_NEUTRAL_Y = -84: the camera
    looks 6 deg ahead of the nadir, and ArduPilot reports the demanded attitude as its
    AP_Mount_Servo does (Quaternion::from_euler(0, -84 deg, 0); flags NEUTRAL | ROLL_LOCK |
    PITCH_LOCK | YAW_IN_VEHICLE_FRAME), what sitl/bridge_stabilised_mount.toml flies. Without
    the report the target is the 6 deg off that the bridge's flight would chase."""
    gimbal = GimbalParams(lag_s=0.0, bias_deg=(0.0, 0.0), noise_deg=0.0, pitch_deg=-84.0)
    q = rotation_to_quaternion_wxyz(r_ned_body(0.0, math.radians(-84.0), 0.0))
    err, counts = _sent_over_udp(gimbal, (q, 2 | 4 | 8 | 32) if report else None)
    assert counts == ((1, 0) if report else (0, 1))
    if report:
        assert err < 2e-3
    else:
        assert err > math.radians(5.0)


@pytest.mark.parametrize("mount_type", [1.0, None])
def test_an_arducopter_servo_mounts_reports_and_an_unknown_mounts_are_not_used(mount_type: float | None) -> None:
    """MNT1_TYPE 1 (Servo): ArduPilot reports the stabilising servo angles, body-frame, under
    earth-frame flags; a report read as the message defines it would put the vehicle's tilt back
    in. Such reports, and those of a mount whose type never comes, are not used: nadir is."""
    gimbal = GimbalParams(lag_s=0.0, bias_deg=(0.0, 0.0), noise_deg=0.0)  # held level, as the servo gimbal does
    body_frame_q = _q_gimbal(-6.0, 5.0)  # what a Servo mount reports on the vehicle tilted (6, -5) deg
    err, counts = _sent_over_udp(gimbal, (body_frame_q, 4 | 8 | 32), mount_type=mount_type)
    assert counts == (0, 1)
    assert err < 2e-3  # the camera is level and nadir is assumed: right


def test_the_bridges_mount_pitch_is_read_back_from_the_servo_pulse() -> None:
    """SRV_Channels::move_servo maps the pitch (deg*10) from MNT1_PITCH_MIN..MAX onto
    SERVO9_MIN..MAX and cuts to a whole microsecond; the bridge reads the pitch back from it."""
    from landing_target.sim.sitl_ardupilot import MOUNT_PITCH_RANGE_DEG, MOUNT_PWM, mount_pitch_deg_from_pwm

    lo, hi = MOUNT_PITCH_RANGE_DEG
    for pitch in (-90.0, -84.0, -80.0, -45.5, 0.0):
        v = (round(pitch * 10) - lo * 10) / ((hi - lo) * 10)
        pwm = int(MOUNT_PWM[0] + v * (MOUNT_PWM[1] - MOUNT_PWM[0]))
        assert abs(mount_pitch_deg_from_pwm(pwm) - pitch) <= (hi - lo) / (MOUNT_PWM[1] - MOUNT_PWM[0])
    assert mount_pitch_deg_from_pwm(900) == lo and mount_pitch_deg_from_pwm(2100) == hi


def test_sitl_mount_scenario_checks(tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "sitl" / "bridge_stabilised_mount.toml")
    assert sc.gimbal is not None and sc.gimbal.sitl_mount and sc.gimbal.pitch_deg == -84.0
    text = (ROOT / "sitl" / "bridge_stabilised_mount.toml").read_text()
    text = text.replace('"nested_pad_stabilised.toml"', f'"{ROOT / "sitl" / "nested_pad_stabilised.toml"}"')
    bad = tmp_path / "s.toml"
    bad.write_text(text.replace("sitl_mount = true", "sitl_mount = true\nreport = true"))
    with pytest.raises(ConfigError, match="report"):
        load_scenario(bad)
    bad.write_text(text.replace("pitch_deg = -84.0", "pitch_deg = -60.0"))
    with pytest.raises(ConfigError, match="pitch_deg"):
        load_scenario(bad)


def test_gimbal_reports_in_each_yaw_frame() -> None:
    from landing_target.mavlink.gimbal import gimbal_in_vehicle_frame

    q = _q_gimbal(2.0, 1.0)
    r = quaternion_to_rotation(q)
    np.testing.assert_allclose(gimbal_in_vehicle_frame(q, 32, math.nan), r, atol=1e-12)  # vehicle frame
    np.testing.assert_allclose(gimbal_in_vehicle_frame(q, 4 | 8, math.nan), r, atol=1e-12)  # old flags, no lock
    # Earth frame: q_earth = q_delta_yaw * q_vehicle; delta_yaw turns it back.
    q_earth = rotation_to_quaternion_wxyz(rot_z(math.radians(70.0)) @ r)
    np.testing.assert_allclose(gimbal_in_vehicle_frame(q_earth, 64, math.radians(70.0)), r, atol=1e-9)
    assert gimbal_in_vehicle_frame(q_earth, 64, math.nan) is None  # the vehicle's heading would be needed
    assert gimbal_in_vehicle_frame(q_earth, 16, math.nan) is None  # old flags, YAW_LOCK: earth frame
    assert gimbal_in_vehicle_frame(q, 1 | 32, math.nan) is None  # retracted
    assert gimbal_in_vehicle_frame(q, 32 | 64, math.nan) is None  # both frames: not allowed
    assert gimbal_in_vehicle_frame(np.array([math.nan, 0, 0, 0]), 32, math.nan) is None
