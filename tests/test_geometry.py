"""Signs and frames: the conventions ArduPilot's precision landing depends on."""

from __future__ import annotations

import math

import cv2
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from landing_target.config.model import MountConfig
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.types import BoardPose, PoseSolution
from landing_target.vision.geometry import (
    los_angles,
    observe,
    quaternion_to_rotation,
    r_body_cam,
    rotation_to_quaternion_wxyz,
)

BOARD = BoardSpec("DICT_4X4_50", None, (MarkerSpec(0, (0.0, 0.0), 0.4),), "markers")


def pose_at(cam_xyz: tuple[float, float, float]) -> BoardPose:
    # Board flat below a downward camera: board x = image right, board y = image up.
    r = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    rvec, _ = cv2.Rodrigues(r)
    return BoardPose(PoseSolution(rvec.reshape(3), np.array(cam_xyz), 0.1), None, 0.0, (0,), 4, "test")


def test_target_right_gives_positive_angle_x() -> None:
    obs = observe(pose_at((1.0, 0.0, 10.0)), BOARD, MountConfig())  # image right
    assert obs.angle_x_rad > 0 and abs(obs.angle_y_rad) < 1e-12
    assert obs.body_frd_m[1] > 0  # to the right of the vehicle
    assert math.isclose(obs.angle_x_rad, math.atan2(1.0, 10.0))


def test_target_toward_the_tail_gives_positive_angle_y() -> None:
    # Image down = toward the tail for the default mount (image top toward the nose).
    obs = observe(pose_at((0.0, 2.0, 10.0)), BOARD, MountConfig())
    assert obs.body_frd_m[0] < 0
    assert obs.angle_y_rad > 0 and abs(obs.angle_x_rad) < 1e-12
    # ArduPilot rebuilds the line of sight as (-tan(angle_y), tan(angle_x), 1).
    los = np.array([-math.tan(obs.angle_y_rad), math.tan(obs.angle_x_rad), 1.0])
    assert np.allclose(los / np.linalg.norm(los), obs.camera_los_frd_m / np.linalg.norm(obs.camera_los_frd_m))


def test_yawed_camera_and_lever_arm() -> None:
    # Camera turned 90 degrees clockwise (seen from above): image top points to the right wing.
    mount = MountConfig(yaw_deg=90.0, offset_frd_m=(0.1, 0.0, 0.05))
    obs = observe(pose_at((0.0, -1.0, 10.0)), BOARD, mount)  # image up
    assert np.allclose(obs.camera_los_frd_m, [0.0, 1.0, 10.0])
    assert np.allclose(obs.body_frd_m, [0.1, 1.0, 10.05])
    # Angles are from the camera (no lever arm): ArduPilot applies PLND_CAM_POS_* itself.
    assert math.isclose(obs.angle_x_rad, math.atan2(1.0, 10.0))
    assert math.isclose(obs.distance_m, math.sqrt(101.0))


def test_mount_rotation_is_proper() -> None:
    for yaw in (-135.0, 0.0, 33.0, 180.0):
        r = r_body_cam(MountConfig(yaw_deg=yaw))
        assert np.allclose(r @ r.T, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r_body_cam(MountConfig()) @ [0, -1, 0], [1, 0, 0])  # image up = nose


def test_board_orientation_quaternion_for_level_board_heading_north() -> None:
    obs = observe(pose_at((0.0, 0.0, 5.0)), BOARD, MountConfig())
    r = quaternion_to_rotation(obs.q_body_board_wxyz)
    # Board +y (its "up" as printed) points to the nose, board +z (sky) points up (-z body).
    assert np.allclose(r @ [0, 1, 0], [1, 0, 0]) and np.allclose(r @ [0, 0, 1], [0, 0, -1])


QUATS = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: sum(x * x for x in v) > 1e-3
)


@given(QUATS)
def test_quaternion_round_trip(v: list[float]) -> None:
    q = np.array(v) / np.linalg.norm(v)
    r = quaternion_to_rotation(q)
    q2 = rotation_to_quaternion_wxyz(r)
    assert np.allclose(quaternion_to_rotation(q2), r, atol=1e-9)


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.2, 50))
def test_los_angles_invert_arducopter_reconstruction(x: float, y: float, z: float) -> None:
    ax, ay = los_angles(np.array([x, y, z]))
    los = np.array([-math.tan(ay), math.tan(ax), 1.0])
    assert np.allclose(los * z, [x, y, z], atol=1e-9)
