"""Synthetic descents: a vehicle coming down over the pad, and recordings of what it sees.

World frame = board frame (x right/east, y up/north, z up), landing point at the origin.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from landing_target.camera.calibration import calibration_to_dict
from landing_target.camera.recording import RecordingWriter
from landing_target.config.model import Config
from landing_target.model.rotation import R_ENU_NED, r_ned_body
from landing_target.synth.effects import CameraEffects
from landing_target.synth.realcam import EffectsCamera
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import FloatArray, Frame
from landing_target.vision.geometry import r_body_cam

__all__ = ["R_ENU_NED", "DescentSpec", "VehiclePose", "camera_pose", "descent_poses", "r_ned_body", "write_descent"]

@dataclass(frozen=True)
class VehiclePose:
    """Vehicle position in the board/world frame (ENU, m) and attitude (rad, NED Euler)."""

    position_m: FloatArray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


def camera_pose(config: Config, vehicle: VehiclePose) -> tuple[FloatArray, FloatArray]:
    """(rvec, tvec_m) board -> camera for the configured mount on this vehicle pose."""
    r_world_body = R_ENU_NED @ r_ned_body(vehicle.roll_rad, vehicle.pitch_rad, vehicle.yaw_rad)
    r_world_cam = r_world_body @ r_body_cam(config.camera.mount)
    p_cam = vehicle.position_m + r_world_body @ np.asarray(config.camera.mount.offset_frd_m)
    r_cam_world = r_world_cam.T
    tvec = -r_cam_world @ p_cam
    rvec, _ = cv2.Rodrigues(r_cam_world)
    return np.asarray(rvec, dtype=np.float64).reshape(3), np.asarray(tvec, dtype=np.float64)


@dataclass(frozen=True)
class DescentSpec:
    start_alt_m: float = 15.0
    end_alt_m: float = 0.7
    frames: int = 150
    fps: float = 30.0
    max_offset_m: float = 0.8
    max_tilt_deg: float = 8.0
    seed: int = 0
    look: Appearance = field(default_factory=Appearance)
    vary_look: bool = True
    # Physical camera effects (rolling shutter, exposure, sensor...); None: the plain renderer.
    effects: CameraEffects | None = None


def _pose_at(spec: DescentSpec, fov_half_rad: float, phase: FloatArray, a: float) -> VehiclePose:
    alt = spec.start_alt_m * (spec.end_alt_m / spec.start_alt_m) ** a
    # Keep the pad near the view's centre at low altitude (an offset of a fixed fraction of
    # the footprint), and within max_offset_m higher up.
    reach = min(spec.max_offset_m, 0.35 * alt * math.tan(fov_half_rad))
    x = reach * math.sin(2 * math.pi * 1.3 * a + phase[0])
    y = reach * math.cos(2 * math.pi * 0.9 * a + phase[1])
    tilt = math.radians(spec.max_tilt_deg)
    roll = tilt * math.sin(2 * math.pi * 2.1 * a + phase[2])
    pitch = tilt * math.sin(2 * math.pi * 1.7 * a + phase[3])
    yaw = math.radians(40.0) * math.sin(2 * math.pi * 0.5 * a + phase[4]) + phase[5]
    return VehiclePose(np.array([x, y, alt]), roll, pitch, yaw)


def descent_trajectory(spec: DescentSpec, fov_half_rad: float) -> Callable[[float], VehiclePose]:
    """The descent as a smooth function of time (s; frame i at i / fps), for cameras that see
    it between frames (rolling shutter, exposure)."""
    phase = np.random.default_rng(spec.seed).uniform(0, 2 * math.pi, 6)
    span_s = (max(spec.frames, 2) - 1) / spec.fps
    return lambda t_s: _pose_at(spec, fov_half_rad, phase, t_s / span_s)


def descent_poses(spec: DescentSpec, fov_half_rad: float) -> list[VehiclePose]:
    """A wobbly descent: altitude falls geometrically (more frames near the ground, where it
    matters), the vehicle drifts over the pad within the camera's view and tilts and yaws."""
    at = descent_trajectory(spec, fov_half_rad)
    return [at(i / spec.fps) for i in range(spec.frames)]


def frame_look(spec: DescentSpec, i: int, rng: np.random.Generator) -> Appearance:
    base = spec.look
    if not spec.vary_look:
        return base
    return Appearance(
        brightness=base.brightness * rng.uniform(0.85, 1.1),
        gradient=base.gradient,
        gradient_angle_rad=rng.uniform(0, 2 * math.pi),
        noise_sigma=base.noise_sigma,
        blur_sigma_px=base.blur_sigma_px * rng.uniform(0.8, 1.25),
        motion_blur_px=base.motion_blur_px,
        motion_angle_rad=rng.uniform(0, math.pi),
        occlusion=base.occlusion,
        occlusion_is_shadow=base.occlusion_is_shadow,
        white=base.white,
        black=base.black,
    )


def write_descent(config: Config, spec: DescentSpec, out: Path, supersample: int = 3) -> int:
    """Render a descent into a recording folder with ground truth; returns frames written."""
    camera = config.camera.model
    renderer = BoardRenderer(camera, config.board, supersample=supersample)
    fov_half = math.atan2(min(camera.width_px, camera.height_px) / 2.0, max(camera.fx, camera.fy))
    poses = descent_poses(spec, fov_half)
    rng = np.random.default_rng(spec.seed + 1)
    real = EffectsCamera(renderer, spec.effects, np.random.default_rng(spec.seed + 2)) if spec.effects else None
    trajectory = descent_trajectory(spec, fov_half)
    meta = {
        "source": "synth",
        "fps": spec.fps,
        "width_px": camera.width_px,
        "height_px": camera.height_px,
        "config_toml": config.file.read_text(encoding="utf-8") if config.file.exists() else "",
        "config_file": config.file.name,
        "calibration": calibration_to_dict(camera),
        "descent": {
            "start_alt_m": spec.start_alt_m,
            "end_alt_m": spec.end_alt_m,
            "frames": spec.frames,
            "seed": spec.seed,
        },
    }
    if spec.effects is not None:
        meta["camera_effects"] = dataclasses.asdict(spec.effects)
    period_ns = round(1e9 / spec.fps)
    with RecordingWriter(out, meta, with_truth=True) as writer:
        for i, vehicle in enumerate(poses):
            look = frame_look(spec, i, rng)
            if real is not None:
                shot = real.capture(lambda t: camera_pose(config, trajectory(t)), i / spec.fps, look, rng)
                image, rvec, tvec = shot.image, shot.rvec, shot.tvec_m
            else:
                rvec, tvec = camera_pose(config, vehicle)
                image = renderer.render(rvec, tvec, look, rng)
            writer.write_frame(Frame(image, i * period_ns, i), (rvec, tvec))
    return len(poses)
