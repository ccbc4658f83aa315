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
from landing_target.model.board import BoardSpec
from landing_target.model.camera import project_points
from landing_target.model.rotation import euler_from_rotation, r_ned_body, rotation_to_quaternion_wxyz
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
    latency_jitter_s: float = 0.0  # each frame's latency: latency_s + uniform(0, this)


@dataclass(frozen=True)
class GimbalParams:
    """A gimbal holding the camera level (``[camera.mount] stabilised``), its yaw following the
    vehicle's: it measures the tilt with a first-order lag of ``lag_s`` and removes what it
    measured, so the camera keeps the tilt change of the last ``lag_s`` plus a fixed ``bias_deg``
    (roll, pitch) and a random ``noise_deg`` per frame. With ``report`` it tells the autopilot's
    link its attitude at every frame (GIMBAL_DEVICE_ATTITUDE_STATUS, yaw in the vehicle's frame):
    the lag's and the noise's part of the residual, which it knows, not its bias, which it does
    not (the bias is its own level reference's error).

    ``pitch_deg`` is the pitch it is told to hold (earth frame, -90: straight down; -80 looks
    10 deg ahead of the nadir). With ``sitl_mount`` (the SITL bridge, ArduCopter) the gimbal is
    the SITL's own mount (MNT1, a self-stabilising PWM gimbal): its pitch is the one the SITL's
    servo output commands, and the report is the SITL's, not this model's."""

    lag_s: float = 0.05
    bias_deg: tuple[float, float] = (0.3, -0.2)
    noise_deg: float = 0.1
    report: bool = False
    pitch_deg: float = -90.0
    sitl_mount: bool = False


@dataclass(frozen=True)
class CapturedFrame:
    """A frame and what the simulator knows about it: the true board -> camera pose, when the
    companion gets it, and whether the pad centre was in the picture."""

    frame: Frame
    rvec: FloatArray
    tvec_m: FloatArray
    ready_ns: int
    pad_in_view: bool


def vehicle_pose_over_pad(s: VehicleState, pad_ned_m: FloatArray, pad_yaw_rad: float = 0.0) -> VehiclePose:
    """The vehicle in the pad's frame. ``pad_yaw_rad``: the pad turned clockwise seen from above
    (its board +y then points at that heading instead of north)."""
    rel_ned = s.position_ned_m - np.asarray(pad_ned_m, dtype=np.float64)
    if pad_yaw_rad:
        c, sn = math.cos(pad_yaw_rad), math.sin(pad_yaw_rad)
        rel_ned = np.array([c * rel_ned[0] + sn * rel_ned[1], -sn * rel_ned[0] + c * rel_ned[1], rel_ned[2]])
    rel_enu = R_ENU_NED @ rel_ned
    roll, pitch, yaw = (float(a) for a in s.attitude_rad)
    return VehiclePose(rel_enu, roll, pitch, yaw - pad_yaw_rad)


def _extrapolate(s: VehicleState, dt_s: float) -> VehicleState:
    return replace(
        s,
        position_ned_m=s.position_ned_m + s.velocity_ned_m_s * dt_s,
        attitude_rad=s.attitude_rad + s.rates_rad_s * dt_s,
    )


class CameraSim:
    """Renders one frame per camera period; the caller asks :meth:`due` every loop."""

    def __init__(
        self,
        config: Config,
        params: CameraSimParams,
        rng: np.random.Generator,
        scene: BoardSpec | None = None,
        pad_yaw_rad: float = 0.0,
        gimbal: GimbalParams | None = None,
    ) -> None:
        """``scene``: what lies on the ground, in the pad's board frame (default: the config's
        board; :func:`landing_target.sim.scene_pads.scene_board` for several pads), turned by
        ``pad_yaw_rad`` (clockwise seen from above; 0: the board's +y north)."""
        self.pad_yaw_rad = pad_yaw_rad
        self.gimbal = gimbal
        self._gimbal_tilt: FloatArray | None = None  # the gimbal's lagged measure of (roll, pitch)
        self._gimbal_t_ns = 0
        self._gimbal_noise = np.zeros(2)
        # The gimbal's report at the last capture: its frame in the level, heading-aligned frame
        # (x along the lens), w-x-y-z; None without a gimbal or before the first frame.
        self.gimbal_report_q_wxyz: FloatArray | None = None
        # The pitch the gimbal holds (earth frame): its configured one, or what the SITL's mount
        # commands (:meth:`set_gimbal_pitch`).
        self.gimbal_pitch_rad = math.radians(gimbal.pitch_deg) if gimbal is not None else -math.pi / 2
        self.config = config
        self.params = params
        self.camera = config.camera.model
        self.renderer = BoardRenderer(self.camera, scene or config.board, supersample=params.supersample)
        self._rng = rng
        self._period_ns = round(1e9 / params.fps)
        self.next_capture_ns = 0
        self._seq = 0
        self._real = EffectsCamera(self.renderer, params.effects, rng) if params.effects is not None else None
        self.last_exposure_ms = params.exposure_s * 1000.0
        self.last_gain = 1.0

    def _over_pad(self, s: VehicleState, pad_ned_m: FloatArray) -> VehiclePose:
        """The pose the camera is carried at: the vehicle's, or with a gimbal, level but for its
        residual tilt (the lever arm is small beside that and taken at the vehicle's attitude)."""
        v = vehicle_pose_over_pad(s, pad_ned_m, self.pad_yaw_rad)
        g = self.gimbal
        if g is None or self._gimbal_tilt is None:
            return v
        tilt = np.array([v.roll_rad, v.pitch_rad])
        res = tilt - self._gimbal_tilt + np.radians(np.asarray(g.bias_deg)) + self._gimbal_noise
        ahead = self.gimbal_pitch_rad + math.pi / 2
        if abs(ahead) < 1e-9:
            return replace(v, roll_rad=float(res[0]), pitch_rad=float(res[1]))
        # Pitched off the nadir: the camera's frame is the residual's, then the gimbal's pitch
        # (r_body_cam is the camera at pitch -90, so the rest is a pitch of ahead about y).
        r = r_ned_body(float(res[0]), float(res[1]), v.yaw_rad) @ r_ned_body(0.0, ahead, 0.0)
        roll, pitch, yaw = euler_from_rotation(r)
        return replace(v, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw)

    def set_gimbal_pitch(self, pitch_rad: float) -> None:
        """The pitch the gimbal is commanded to (earth frame): the SITL's mount output."""
        self.gimbal_pitch_rad = pitch_rad

    def _gimbal_step(self, s: VehicleState) -> None:
        g = self.gimbal
        if g is None:
            return
        tilt = np.asarray(s.attitude_rad[:2], dtype=np.float64)
        if self._gimbal_tilt is None:
            self._gimbal_tilt = tilt.copy()
        else:
            dt = max(0.0, (s.t_ns - self._gimbal_t_ns) / 1e9)
            a = 1.0 - math.exp(-dt / g.lag_s) if g.lag_s > 0 else 1.0
            self._gimbal_tilt = self._gimbal_tilt + a * (tilt - self._gimbal_tilt)
        self._gimbal_t_ns = s.t_ns
        self._gimbal_noise = self._rng.normal(0.0, math.radians(g.noise_deg), 2)
        known = tilt - self._gimbal_tilt + self._gimbal_noise  # what it holds, less its bias
        r_level_gimbal = r_ned_body(float(known[0]), float(known[1]), 0.0) @ r_ned_body(0.0, self.gimbal_pitch_rad, 0.0)
        self.gimbal_report_q_wxyz = rotation_to_quaternion_wxyz(r_level_gimbal)

    def due(self, t_ns: int) -> bool:
        return t_ns >= self.next_capture_ns

    def _project_pad(self, s: VehicleState, pad_ned_m: FloatArray) -> FloatArray | None:
        _, tvec = camera_pose(self.config, self._over_pad(s, pad_ned_m))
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
        self._gimbal_step(s)
        rvec, tvec = camera_pose(self.config, self._over_pad(s, pad_ned_m))
        look = p.look
        if p.brightness_jitter:
            look = replace(look, brightness=look.brightness * (1.0 + self._rng.uniform(-1, 1) * p.brightness_jitter))
        if self._real is not None:
            t0_s = s.t_ns / 1e9

            def pose_at(t_s: float) -> tuple[FloatArray, FloatArray]:
                # Within a frame's readout and exposure (tens of ms) the motion is the state's rates.
                moved = _extrapolate(s, t_s - t0_s)
                return camera_pose(self.config, self._over_pad(moved, pad_ned_m))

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
        latency = p.latency_s
        if p.latency_jitter_s > 0:  # drawn only then, so scenarios without jitter keep their frames
            latency += float(self._rng.uniform(0.0, p.latency_jitter_s))
        return CapturedFrame(frame, rvec, tvec, s.t_ns + round(latency * 1e9), in_view)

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
