"""The vehicle's camera in the closed loop: frames rendered from the vehicle's true pose at the
camera's rate, stamped at mid-exposure (of the centre row, under a rolling shutter), handed over
``latency_s`` later.

With ``effects`` (a scenario's ``[camera_effects]``) the frame is a real camera's: each row band
at its own instant along the vehicle's motion, blurred by the motion during the exposure, with
vibration, auto-exposure and sensor noise (:mod:`landing_target.synth.realcam`). Without, the
plain renderer with a motion-blur kernel from the pad's image motion during ``exposure_s``.

Frames: the vehicle state is local NED with the pad at ``pad_ned_m`` on the ground; the
renderer's world is the board frame (x east, y north, z up, origin at the landing point), so the
pose is taken relative to the pad (the pad does not rotate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from landing_target.config.model import Config
from landing_target.model.camera import project_points
from landing_target.sim.vehicle import VehicleState
from landing_target.synth.descent import R_ENU_NED, VehiclePose, camera_pose
from landing_target.synth.effects import CameraEffects
from landing_target.synth.realcam import EffectsCamera
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import FloatArray, Frame, ImageU8

MAX_MOTION_BLUR_PX = 25.0


@dataclass(frozen=True)
class CameraSimParams:
    """``look`` is the base appearance; ``brightness_jitter`` varies exposure frame to frame
    (auto-exposure hunting). Motion blur comes from the vehicle's motion during ``exposure_s``."""

    fps: float = 15.0
    latency_s: float = 0.04
    exposure_s: float = 0.008
    supersample: int = 1
    look: Appearance = field(default_factory=Appearance)
    brightness_jitter: float = 0.05
    effects: CameraEffects | None = None


@dataclass(frozen=True)
class CapturedFrame:
    """A frame and what the simulator knows about it: the true board -> camera pose, when the
    companion gets it, and whether the pad centre was in the picture."""

    frame: Frame
    rvec: FloatArray
    tvec_m: FloatArray
    ready_ns: int
    pad_in_view: bool


def vehicle_pose_over_pad(s: VehicleState, pad_ned_m: FloatArray) -> VehiclePose:
    rel_enu = R_ENU_NED @ (s.position_ned_m - np.asarray(pad_ned_m, dtype=np.float64))
    roll, pitch, yaw = (float(a) for a in s.attitude_rad)
    return VehiclePose(rel_enu, roll, pitch, yaw)


def _extrapolate(s: VehicleState, dt_s: float) -> VehicleState:
    return replace(
        s,
        position_ned_m=s.position_ned_m + s.velocity_ned_m_s * dt_s,
        attitude_rad=s.attitude_rad + s.rates_rad_s * dt_s,
    )


class CameraSim:
    """Renders one frame per camera period; the caller asks :meth:`due` every loop."""

    def __init__(self, config: Config, params: CameraSimParams, rng: np.random.Generator) -> None:
        self.config = config
        self.params = params
        self.camera = config.camera.model
        self.renderer = BoardRenderer(self.camera, config.board, supersample=params.supersample)
        self._rng = rng
        self._period_ns = round(1e9 / params.fps)
        self.next_capture_ns = 0
        self._seq = 0
        self._real = EffectsCamera(self.renderer, params.effects, rng) if params.effects is not None else None
        self.last_exposure_ms = params.exposure_s * 1000.0
        self.last_gain = 1.0

    def due(self, t_ns: int) -> bool:
        return t_ns >= self.next_capture_ns

    def _project_pad(self, s: VehicleState, pad_ned_m: FloatArray) -> FloatArray | None:
        _, tvec = camera_pose(self.config, vehicle_pose_over_pad(s, pad_ned_m))
        if tvec[2] <= 0.05:
            return None
        return np.asarray(project_points(self.camera, tvec.reshape(1, 3))[0], dtype=np.float64)

    def _near_image(self, px: FloatArray) -> bool:
        # Where the distortion model is meaningful: within half an image of the frame.
        w, h = self.camera.width_px, self.camera.height_px
        return bool(-w / 2 <= px[0] <= 1.5 * w and -h / 2 <= px[1] <= 1.5 * h)

    def capture(self, s: VehicleState, pad_ned_m: FloatArray) -> CapturedFrame:
        """The frame whose mid-exposure instant is ``s.t_ns``."""
        p = self.params
        self.next_capture_ns = s.t_ns + self._period_ns
        rvec, tvec = camera_pose(self.config, vehicle_pose_over_pad(s, pad_ned_m))
        look = p.look
        if p.brightness_jitter:
            look = replace(look, brightness=look.brightness * (1.0 + self._rng.uniform(-1, 1) * p.brightness_jitter))
        if self._real is not None:
            t0_s = s.t_ns / 1e9

            def pose_at(t_s: float) -> tuple[FloatArray, FloatArray]:
                # Within a frame's readout and exposure (tens of ms) the motion is the state's rates.
                return camera_pose(self.config, vehicle_pose_over_pad(_extrapolate(s, t_s - t0_s), pad_ned_m))

            with np.errstate(invalid="ignore"):  # rays parallel to the ground at the image's edge
                shot = self._real.capture(pose_at, t0_s, look, self._rng)
            image, rvec, tvec = shot.image, shot.rvec, shot.tvec_m
            self.last_exposure_ms, self.last_gain = shot.exposure_ms, shot.gain
        else:
            image = self._plain(s, pad_ned_m, rvec, tvec, look)
        centre = self._project_pad(s, pad_ned_m)
        in_view = centre is not None and bool(
            0 <= centre[0] < self.camera.width_px and 0 <= centre[1] < self.camera.height_px
        )
        frame = Frame(image, s.t_ns, self._seq)
        self._seq += 1
        return CapturedFrame(frame, rvec, tvec, s.t_ns + round(p.latency_s * 1e9), in_view)

    def _plain(
        self, s: VehicleState, pad_ned_m: FloatArray, rvec: FloatArray, tvec: FloatArray, look: Appearance
    ) -> ImageU8:
        p = self.params
        a = self._project_pad(_extrapolate(s, -p.exposure_s / 2), pad_ned_m)
        b = self._project_pad(_extrapolate(s, p.exposure_s / 2), pad_ned_m)
        if a is not None and b is not None and self._near_image(a) and self._near_image(b):
            d = b - a
            # Capped: the blur kernel is a square of this side.
            blur = min(float(np.hypot(*d)), MAX_MOTION_BLUR_PX)
            look = replace(look, motion_blur_px=blur, motion_angle_rad=math.atan2(d[1], d[0]))
        with np.errstate(invalid="ignore"):  # rays parallel to the ground at the image's edge
            return self.renderer.render(rvec, tvec, look, self._rng)
