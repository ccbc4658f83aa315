"""The encoders against synthetic ground truth, decoded with pymavlink from the packed bytes.

A short rendered descent (real detector, real pose) with a rotated, offset camera mount: every
LANDING_TARGET must match the truth - angles within 0.2 mrad plus the pose's own angle error,
the ArduPilot body vector and the PX4 local-NED position within 1% of range.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from landing_target.config import MountConfig, load_config
from landing_target.config.model import Config
from landing_target.mavlink import fields as F
from landing_target.mavlink.encode_ardupilot import encode_ardupilot
from landing_target.mavlink.encode_px4 import encode_px4
from landing_target.mavlink.fields import LandingTargetFields, Skip
from landing_target.mavlink.vehicle_state import VehicleState
from landing_target.model.rotation import rotation_to_quaternion_wxyz
from landing_target.pipeline import Pipeline
from landing_target.synth.descent import R_ENU_NED, DescentSpec, camera_pose, descent_poses, r_ned_body
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import Frame, TargetObservation
from landing_target.vision.geometry import r_body_cam

MRAD = 1e-3
TARGET_NED = np.array([3.0, -2.0, 0.4])  # where the pad's landing point is in the local frame


def _pack_and_decode(fields: LandingTargetFields) -> object:
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    msg = tx.landing_target_encode(
        fields.time_usec,
        fields.target_num,
        fields.frame,
        fields.angle_x_rad,
        fields.angle_y_rad,
        fields.distance_m,
        fields.size_x_rad,
        fields.size_y_rad,
        fields.x_m,
        fields.y_m,
        fields.z_m,
        list(fields.q_wxyz),
        fields.type,
        int(fields.position_valid),
    )
    data = msg.pack(tx)
    assert data[0] == 0xFD  # MAVLink 2: the extension fields are on the wire
    rx = mavlink2.MAVLink(None)
    out = rx.parse_buffer(data)
    assert out is not None and len(out) == 1 and out[0].get_type() == "LANDING_TARGET"
    return out[0]


@pytest.fixture(scope="module")
def descent(configs: Path) -> list[tuple[TargetObservation, np.ndarray, VehicleState, np.ndarray]]:
    """(observation, true camera LOS in body axes, vehicle state in NED, true body vector) per frame."""
    base = load_config(configs / "nested_pad.toml")
    mount = MountConfig(yaw_deg=30.0, offset_frd_m=(0.12, -0.05, 0.08))
    config: Config = replace(base, camera=replace(base.camera, mount=mount))
    cam = config.camera.model
    renderer = BoardRenderer(cam, config.board, supersample=2)
    fov_half = math.atan2(min(cam.width_px, cam.height_px) / 2.0, max(cam.fx, cam.fy))
    spec = DescentSpec(start_alt_m=9.0, end_alt_m=1.5, frames=6, seed=3)
    pipeline = Pipeline(config)
    rng = np.random.default_rng(0)
    out = []
    for i, vehicle in enumerate(descent_poses(spec, fov_half)):
        rvec, tvec = camera_pose(config, vehicle)
        image = renderer.render(rvec, tvec, Appearance(noise_sigma=1.0), rng)
        t_ns = 1_000_000_000 + i * 33_333_333
        result = pipeline.process(Frame(image, t_ns, i))
        assert result.target is not None, f"frame {i}: {result.rejected_reason}"
        los_true = r_body_cam(mount) @ tvec
        body_true = los_true + np.asarray(mount.offset_frd_m)
        r_nb = r_ned_body(vehicle.roll_rad, vehicle.pitch_rad, vehicle.yaw_rad)
        # Vehicle in NED: the board/world frame is ENU with the landing point at its origin.
        p_ned = TARGET_NED + R_ENU_NED.T @ vehicle.position_m
        state = VehicleState(t_ns, p_ned, rotation_to_quaternion_wxyz(r_nb))
        out.append((result.target, los_true, state, body_true))
    return out


def _angles(v: np.ndarray) -> tuple[float, float]:
    return math.atan2(v[1], v[2]), -math.atan2(v[0], v[2])


def test_constants_match_pymavlink() -> None:
    m = mavlink2
    assert F.MAV_FRAME_LOCAL_NED == m.MAV_FRAME_LOCAL_NED
    assert F.MAV_FRAME_BODY_FRD == m.MAV_FRAME_BODY_FRD
    assert F.LANDING_TARGET_TYPE_VISION_FIDUCIAL == m.LANDING_TARGET_TYPE_VISION_FIDUCIAL
    assert F.MAV_TYPE_ONBOARD_CONTROLLER == m.MAV_TYPE_ONBOARD_CONTROLLER
    assert F.MAV_TYPE_GCS == m.MAV_TYPE_GCS
    assert F.MAV_AUTOPILOT_INVALID == m.MAV_AUTOPILOT_INVALID
    assert F.MAV_AUTOPILOT_ARDUPILOTMEGA == m.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert F.MAV_AUTOPILOT_PX4 == m.MAV_AUTOPILOT_PX4
    assert F.MAV_STATE_ACTIVE == m.MAV_STATE_ACTIVE
    assert F.MAV_CMD_SET_MESSAGE_INTERVAL == m.MAV_CMD_SET_MESSAGE_INTERVAL
    assert F.MSG_ID_ATTITUDE_QUATERNION == m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
    assert F.MSG_ID_LOCAL_POSITION_NED == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert F.MSG_ID_LANDING_TARGET == m.MAVLINK_MSG_ID_LANDING_TARGET


@pytest.mark.parametrize("position_valid", [False, True])
def test_ardupilot_matches_truth(descent: list, position_valid: bool) -> None:
    for obs, los_true, state, _body in descent:
        fields = encode_ardupilot(obs, state.t_ns // 1000, position_valid)
        assert isinstance(fields, LandingTargetFields)
        msg = _pack_and_decode(fields)
        rng = float(np.linalg.norm(los_true))
        ax_true, ay_true = _angles(los_true)
        pose_err_x = abs(obs.angle_x_rad - ax_true)
        pose_err_y = abs(obs.angle_y_rad - ay_true)
        assert abs(msg.angle_x - ax_true) <= 0.2 * MRAD + pose_err_x
        assert abs(msg.angle_y - ay_true) <= 0.2 * MRAD + pose_err_y
        assert msg.frame == F.MAV_FRAME_BODY_FRD
        assert msg.type == F.LANDING_TARGET_TYPE_VISION_FIDUCIAL
        assert msg.time_usec == state.t_ns // 1000
        assert abs(msg.distance - rng) <= 0.01 * rng
        assert msg.position_valid == int(position_valid)
        # ArduPilot's own reconstruction (AC_PrecLand_MAVLink::handle_msg) gives the true direction.
        if position_valid:
            v = np.array([msg.x, msg.y, msg.z])
            # The camera's line of sight, no lever arm (that is PLND_CAM_POS_*'s job).
            assert np.linalg.norm(v - los_true) <= 0.01 * rng
            assert msg.distance == pytest.approx(float(np.linalg.norm(v)), rel=1e-6)
            unit = v / msg.distance
        else:
            u = np.array([-math.tan(msg.angle_y), math.tan(msg.angle_x), 1.0])
            unit = u / np.linalg.norm(u)
            assert msg.x == 0.0 and msg.y == 0.0 and msg.z == 0.0
        assert np.linalg.norm(unit * msg.distance - los_true) <= 0.01 * rng
        assert np.linalg.norm(np.array(msg.q)) == pytest.approx(1.0, abs=1e-5)


def test_px4_matches_truth(descent: list) -> None:
    for obs, los_true, state, body_true in descent:
        fields = encode_px4(obs, state, state.t_ns // 1000)
        assert isinstance(fields, LandingTargetFields)
        msg = _pack_and_decode(fields)
        rng = float(np.linalg.norm(los_true))
        assert msg.frame == F.MAV_FRAME_LOCAL_NED
        assert msg.position_valid == 1
        got = np.array([msg.x, msg.y, msg.z])
        # Absolute local-NED position of the pad (the lever arm is applied: body_frd_m).
        assert np.linalg.norm(got - TARGET_NED) <= 0.01 * rng, (got, TARGET_NED)
        ax_true, ay_true = _angles(los_true)
        assert abs(msg.angle_x - ax_true) <= 0.2 * MRAD + abs(obs.angle_x_rad - ax_true)
        assert abs(msg.angle_y - ay_true) <= 0.2 * MRAD + abs(obs.angle_y_rad - ay_true)
        assert msg.time_usec == state.t_ns // 1000
        assert np.linalg.norm(body_true - obs.body_frd_m) <= 0.01 * rng


def _obs(los: list[float], offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> TargetObservation:
    v = np.array(los, dtype=np.float64)
    return TargetObservation(
        camera_xyz_m=v,
        camera_los_frd_m=v,
        body_frd_m=v + np.array(offset),
        angle_x_rad=0.0,
        angle_y_rad=0.0,
        distance_m=float(np.linalg.norm(v)),
        size_x_rad=0.1,
        size_y_rad=0.1,
        q_body_board_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        reproj_rms_px=0.2,
        marker_ids=(0,),
    )


def test_sign_conventions() -> None:
    """Target to the right -> angle_x > 0; target toward the tail -> angle_y > 0 (PLND_ORIENT 25)."""
    right = encode_ardupilot(_obs([0.0, 1.0, 5.0]), 1)
    tail = encode_ardupilot(_obs([-1.0, 0.0, 5.0]), 2)
    ahead_left = encode_ardupilot(_obs([1.0, -1.0, 5.0]), 3)
    assert isinstance(right, LandingTargetFields) and isinstance(tail, LandingTargetFields)
    assert isinstance(ahead_left, LandingTargetFields)
    assert right.angle_x_rad == pytest.approx(math.atan(1 / 5)) and right.angle_y_rad == pytest.approx(0.0)
    assert tail.angle_y_rad == pytest.approx(math.atan(1 / 5)) and tail.angle_x_rad == pytest.approx(0.0)
    assert ahead_left.angle_x_rad < 0 and ahead_left.angle_y_rad < 0


def test_ardupilot_leaves_lever_arm_to_plnd_cam_pos() -> None:
    obs = _obs([0.5, 0.2, 6.0], offset=(0.3, 0.1, 0.05))
    f = encode_ardupilot(obs, 1, position_valid=True)
    assert isinstance(f, LandingTargetFields)
    assert (f.x_m, f.y_m, f.z_m) == pytest.approx((0.5, 0.2, 6.0))


def test_px4_applies_lever_arm_and_attitude() -> None:
    obs = _obs([0.0, 0.0, 6.0], offset=(0.3, 0.0, 0.0))
    # Yawed 90 degrees right (nose east), 10 m up above (1, 2): body forward = east.
    q = rotation_to_quaternion_wxyz(r_ned_body(0.0, 0.0, math.pi / 2))
    f = encode_px4(obs, VehicleState(0, np.array([1.0, 2.0, -10.0]), q), 1)
    assert isinstance(f, LandingTargetFields)
    assert (f.x_m, f.y_m, f.z_m) == pytest.approx((1.0, 2.3, -4.0))


def test_target_not_below_is_skipped() -> None:
    assert encode_ardupilot(_obs([1.0, 0.0, -0.5]), 1) == Skip("target_not_below")
