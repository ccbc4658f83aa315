"""Vision distance (issue 15, item 3): DISTANCE_SENSOR from the pose, against the simulator's true
range, and on the wire beside LANDING_TARGET only while a pose exists."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from landing_target.clock import ManualClock
from landing_target.config import load_config
from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.distance_sensor import (
    COVARIANCE_UNKNOWN,
    MAV_SENSOR_ROTATION_PITCH_270,
    distance_fields,
    distance_range_for,
    readable_range_m,
)
from landing_target.mavlink.sender import open_sender
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim, CameraSimParams
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from landing_target.sim.scenario import load_scenario
from landing_target.sim.vehicle import initial_state

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000


def test_readable_range_from_the_pad_and_camera() -> None:
    cfg = load_config(ROOT / "sitl" / "nested_pad_distance.toml")
    lo, hi = readable_range_m(cfg.board, cfg.camera.model, cfg.detector.min_marker_side_px)
    f = min(cfg.camera.model.fx, cfg.camera.model.fy)
    assert hi == pytest.approx(f * 0.35 / 6.0)  # the 0.35 m markers shrink to 6 px
    assert lo == pytest.approx(f * 0.09 / (0.5 * 720))  # the 0.09 m one fills half the 720 px side
    assert distance_range_for(cfg) == (lo, hi)
    assert distance_range_for(load_config(ROOT / "configs" / "nested_pad.toml")) is None  # off by default


@pytest.mark.parametrize(
    ("height_m", "roll_deg", "pitch_deg", "yaw_deg"),
    [(1.5, 0.0, 0.0, 0.0), (4.0, 6.0, -4.0, 70.0), (9.0, -3.0, 8.0, -120.0)],
)
def test_the_distance_from_rendered_frames_with_camera_effects(
    height_m: float, roll_deg: float, pitch_deg: float, yaw_deg: float
) -> None:
    """The nominal scenario's Camera Module 3-like camera (rolling shutter, noise, auto-exposure),
    the vehicle tilted and turned over the pad: the range sent is the true range along the
    body's down axis to the pad's plane."""
    sc = load_scenario(ROOT / "sitl" / "scenarios" / "nominal.toml")
    cfg = sc.config
    cam = CameraSim(cfg, sc.camera, np.random.default_rng(7))
    pipe = Pipeline(cfg)
    rng = readable_range_m(cfg.board, cfg.camera.model, cfg.detector.min_marker_side_px)
    truth = height_m / (math.cos(math.radians(roll_deg)) * math.cos(math.radians(pitch_deg)))
    errs = []
    covs = []
    for i in range(6):
        s = initial_state(np.array([0.4, -0.3, -height_m]), math.radians(yaw_deg), t_ns=i * 66_666_667)
        s = replace(s, attitude_rad=np.radians([roll_deg, pitch_deg, yaw_deg]))
        r = pipe.process(cam.capture(s, np.zeros(3)).frame)
        d = distance_fields(r, rng, i * 66)
        if d is None:
            continue
        assert d.orientation == MAV_SENSOR_ROTATION_PITCH_270
        assert d.min_distance_cm < d.current_distance_cm < d.max_distance_cm
        errs.append(d.current_distance_cm / 100.0 - truth)
        covs.append(d.covariance_cm2)
    assert len(errs) >= 4
    # Within 3 % of the range: what the pose itself gives under these camera effects (measured:
    # 0.2 %, 0.3 % and 2.3 % for the three cases; the effects off, 0.05 %, 0.05 %, 0.01 %).
    assert abs(float(np.median(errs))) < 0.03 * truth, errs
    assert all(0 <= c <= 254 for c in covs)  # measured, not "unknown"
    assert min(covs) < COVARIANCE_UNKNOWN


def test_no_pose_no_distance() -> None:
    sc = load_scenario(ROOT / "sitl" / "scenarios" / "nominal.toml")
    cam = CameraSim(sc.config, CameraSimParams(), np.random.default_rng(7))
    r = Pipeline(sc.config).process(cam.capture(initial_state(np.array([30.0, 0.0, -5.0])), np.zeros(3)).frame)
    assert r.target is None and distance_fields(r, (0.3, 60.0), 0) is None


def test_distance_sensor_goes_beside_each_landing_target_over_udp() -> None:
    cfg = load_config(ROOT / "sitl" / "pad_640x360.toml")
    cam = CameraSim(cfg, CameraSimParams(), np.random.default_rng(3))
    pipe = Pipeline(cfg)
    clock = ManualClock(10_000 * MS)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock, distance_range_m=(0.2, 30.0))
        for _ in range(300):
            clock.advance(5 * MS)
            sim.step()
            sender.poll()
        sent_with_target = 0
        for i in range(8):
            clock.advance(66 * MS)
            off = 40.0 if i % 2 else 0.0  # every other frame: the pad far out of view, no pose
            s = initial_state(np.array([off, 0.2, -3.0]), 0.0, t_ns=clock.monotonic_ns() - 20 * MS)
            r = pipe.process(cam.capture(s, np.zeros(3)).frame)
            sent_with_target += sender.submit(r)
            for _ in range(4):
                clock.advance(5 * MS)
                sim.step()
                sender.poll()
        ds = sim.messages("DISTANCE_SENSOR")
        lt = sim.messages("LANDING_TARGET")
        assert sent_with_target == 4 and len(lt) == 4 and len(ds) == 4
        for m in ds:
            assert m.msg.orientation == 25 and m.msg.min_distance == 20 and m.msg.max_distance == 3000
            assert m.msg.current_distance == pytest.approx(300, abs=5)
        sender.close()
