"""Exposure-instant stamps and attitude compensation (issue 13, item 4): the pure maths, the
frame-time rule, and the sender over a real UDP socket to the simulated ArduCopter's link end."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from landing_target import attitude_comp
from landing_target.clock import ManualClock
from landing_target.config import load_config
from landing_target.frame_time import exposure_instant_ns, row_offsets_ns
from landing_target.mavlink.sender import open_sender
from landing_target.sim.link import AutopilotEnd
from landing_target.types import FrameResult, TargetObservation
from landing_target.vision.geometry import los_angles, quaternion_to_rotation, r_ned_body, rotation_to_quaternion_wxyz

ROOT = Path(__file__).resolve().parents[1]


def obs(los: np.ndarray, lever: np.ndarray | None = None) -> TargetObservation:
    v = np.asarray(los, dtype=np.float64)
    off = np.zeros(3) if lever is None else lever
    ax, ay = los_angles(v)
    return TargetObservation(v, v, v + off, ax, ay, float(np.linalg.norm(v)), 0.1, 0.1,
                             np.array([1.0, 0.0, 0.0, 0.0]), 0.2, (0,))


def q_of(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rotation_to_quaternion_wxyz(r_ned_body(roll, pitch, yaw))


def test_the_line_of_sight_is_re_expressed_in_the_body_axes_of_the_use_instant() -> None:
    q_e, q_u = q_of(0.05, -0.03, 0.4), q_of(0.09, 0.01, 0.42)
    o = obs(np.array([0.4, -0.7, 6.0]), lever=np.array([0.1, 0.0, 0.05]))
    c = attitude_comp.compensate(o, q_e, q_u)
    assert c is not None
    # What ArduPilot computes with the use instant's attitude is the NED vector seen at exposure.
    ned_seen = quaternion_to_rotation(q_e) @ o.camera_los_frd_m
    assert quaternion_to_rotation(q_u) @ c.camera_los_frd_m == pytest.approx(ned_seen, abs=1e-9)
    assert (c.angle_x_rad, c.angle_y_rad) == pytest.approx(los_angles(c.camera_los_frd_m))
    assert c.body_frd_m - c.camera_los_frd_m == pytest.approx([0.1, 0.0, 0.05])  # the lever arm is body-fixed
    assert c.camera_xyz_m is o.camera_xyz_m  # what the camera measured is kept
    assert attitude_comp.compensate(o, q_e, q_e).camera_los_frd_m == pytest.approx(o.camera_los_frd_m)  # type: ignore[union-attr]
    # Not one vehicle a frame apart, or not a rotation: not compensated.
    assert attitude_comp.compensate(o, q_e, q_of(0.05 + math.radians(40), -0.03, 0.4)) is None
    assert attitude_comp.compensate(o, q_e, np.array([np.nan, 0, 0, 1.0])) is None


def test_the_use_instant_is_arrival_minus_plnd_lag_as_ardupilot_constrains_it() -> None:
    assert attitude_comp.use_instant_ns(1_000_000_000, 0.1, 2_000_000) == 902_000_000
    assert attitude_comp.use_instant_ns(1_000_000_000, 0.5) == 750_000_000  # PLND_LAG at most 0.25 s
    assert attitude_comp.use_instant_ns(1_000_000_000, 0.0) == 980_000_000  # at least 0.02 s


def test_a_boards_rows_give_its_exposure_instant() -> None:
    # 360 rows, 20 ms readout: the top row 10 ms before the stamp (the centre row), the bottom after.
    assert row_offsets_ns([-0.5, 179.5, 359.5], 360, 20.0) == pytest.approx([-10e6, 0.0, 10e6])
    assert exposure_instant_ns(1_000_000_000, [8.5, 26.5], 360, 20.0) == 1_000_000_000 - 9_000_000
    assert exposure_instant_ns(1_000_000_000, [9.5, 29.5], 360, 0.0) == 1_000_000_000
    assert exposure_instant_ns(1_000_000_000, [], 360, 20.0) == 1_000_000_000


ROLL_RATE = math.radians(30.0)
LAG_S = 0.1


@pytest.mark.parametrize("on", [False, True])
def test_the_sender_compensates_over_a_real_link(on: bool) -> None:
    """A vehicle rolling at 30 deg/s streams its attitude; a target straight below at an exposure
    150 ms before the send is paired by ArduPilot with the attitude 100 ms before: the message
    must carry the 1.5 deg roll between the two (compensation on), or none (off)."""
    config = load_config(ROOT / "sitl" / "pad_640x360.toml")
    mav = replace(config.mavlink, attitude_compensation=on)
    end = AutopilotEnd("udp", params={"PLND_LAG": LAG_S})
    clock = ManualClock()
    sender = open_sender(mav, url=end.url, autopilot="auto", clock=clock)
    got: list = []
    asked: set[int] = set()  # SET_MESSAGE_INTERVAL's message ids
    try:
        step = 10_000_000
        t = 0
        for i in range(300):
            t = i * step
            clock.set(t)
            if i % 100 == 0:
                end.send_heartbeat()
            if i % 2 == 0:
                end.send_state(t, np.zeros(3), np.zeros(3), q_of(ROLL_RATE * t / 1e9, 0.0, 0.0))
            sender.poll(t)
            for _ in range(20):  # the loopback is fast, not instant
                for m in end.read(t):
                    if m.get_type() == "COMMAND_LONG" and m.command == 511:
                        asked.add(int(m.param1))
                    got += [m] if m.get_type() == "LANDING_TARGET" else []
                if not end.wait_readable(0.002):
                    break
        assert sender.component.encoder_kind == "ardupilot"
        t_e = t - 150_000_000
        sent = sender.submit(FrameResult(1, t_e, (), (0,), (), None, obs(np.array([0.0, 0.0, 5.0])), None), t)
        assert sent
        for _ in range(100):
            got += [m for m in end.read(t) if m.get_type() == "LANDING_TARGET"]
            if got or not end.wait_readable(0.05):
                break
    finally:
        sender.close()
        end.close()
    assert len(got) == 1
    expected = ROLL_RATE * 0.05 if on else 0.0
    assert got[0].angle_x == pytest.approx(expected, abs=math.radians(0.15))
    assert got[0].angle_y == pytest.approx(0.0, abs=math.radians(0.05))
    assert (sender.compensated, sender.uncompensated) == ((1, 0) if on else (0, 0))
    # ArduPilot's dialect asks for no streams of its own; compensation needs the attitude one.
    assert asked == ({32, 31} if on else set())


def test_scenarios_tell_the_daemon_its_readout_and_jitter_the_latency(tmp_path: Path) -> None:
    from landing_target.errors import ConfigError
    from landing_target.sim.camera_sim import CameraSim
    from landing_target.sim.scenario import load_scenario
    from landing_target.sim.vehicle import initial_state

    sc = load_scenario(ROOT / "sitl" / "scenarios" / "latency_jitter.toml")
    assert sc.config.camera.readout_ms == 20.0  # the camera_module_3 preset's readout
    assert sc.camera.latency_s == pytest.approx(0.06) and sc.camera.latency_jitter_s == pytest.approx(0.1)
    assert load_scenario(ROOT / "sitl" / "scenarios" / "nominal_global_shutter.toml").config.camera.readout_ms == 0.0
    text = (ROOT / "sitl" / "scenarios" / "latency_jitter.toml").read_text()
    text = text.replace('"../pad_640x360.toml"', f'"{ROOT / "sitl" / "pad_640x360.toml"}"')
    told = text.replace("processing_ms = 15.0", "processing_ms = 15.0\ndaemon_readout_ms = 0")
    (tmp_path / "told.toml").write_text(told)
    assert load_scenario(tmp_path / "told.toml").config.camera.readout_ms == 0.0
    (tmp_path / "bad.toml").write_text(text.replace("latency_jitter_ms = 100.0", "latency_jitter_ms = -5"))
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "bad.toml")
    assert "camera.latency_jitter_ms" in str(info.value) and "bad.toml" in str(info.value)
    # Each frame's latency is drawn in [60, 160] ms, and they differ.
    cam = CameraSim(sc.config, replace(sc.camera, effects=None), np.random.default_rng(1))
    s = initial_state(np.array([0.0, 0.0, -8.0]), 0.0)
    lat = []
    for i in range(6):
        s = replace(s, t_ns=i * 66_666_667)
        cf = cam.capture(s, np.zeros(3))
        lat.append((cf.ready_ns - cf.frame.t_capture_ns) / 1e6)
    assert all(60.0 <= v <= 160.0 for v in lat) and max(lat) - min(lat) > 20.0, lat
