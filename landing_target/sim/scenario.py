"""Scenario files: one TOML file per simulated landing (sitl/scenarios/*.toml).

Layout (every table and key is optional except ``config``; units are in the key names)::

    name = "nominal"
    description = "..."
    config = "../pad_640x360.toml"   # the daemon's own config file, relative to this file
    duration_max_s = 120.0
    loop_rate_hz = 200.0             # the autopilot's and the vehicle model's fixed step

    [start]      offset_ne_m = [2.4, 3.2]  # vehicle start, north/east of the pad (m)
                 altitude_m = 20.0, yaw_deg = 0.0
    [mission]    land_at_ne_m = [n, e]     # fly there first (AUTO), then LAND; absent: LAND at once
                 speed_m_s = 5.0, hover_s = 0.0  # LAND holds its height this long first
    [pad]        velocity_ne_m_s = [0, 0]  # a slowly moving pad
                 yaw_deg = 0.0             # the pad turned clockwise seen from above (board +y
                                           # toward that heading; 0: north)
    [pads]       NAME = [n, e]             # another pad of the config ([[landing.pads]]), placed
                                           # north/east of the chosen one (which is at the origin)
    [camera]     fps, latency_ms, exposure_ms, processing_ms, supersample, mount_yaw_deg,
                 brightness, brightness_jitter, noise_sigma, blur_sigma_px, gradient,
                 occlusion, occlusion_is_shadow,
                 latency_jitter_ms  # each frame's latency: latency_ms + uniform(0, this)
                 daemon_readout_ms  # the daemon's [camera] readout_ms (default: the sensor's,
                                    # camera_effects.readout_ms, unless the daemon config sets it)
    [camera_effects]  preset = "camera_module_3" | "usb_mjpeg", then any field of
                 landing_target.synth.effects.CameraEffects overriding it: readout_ms,
                 exposure_ms, gain, auto_exposure, ae_*, electrons_per_dn, read_noise_e,
                 jpeg_quality, vignetting, defocus_px, vibration_hz, vibration_deg, glare, ...
                 (absent: the plain renderer, a global shutter; with it, [camera] exposure_ms
                 and, under a sensor noise model, noise_sigma are the table's to set)
    [wind]       mean_ne_m_s, gust_sigma_m_s, gust_tc_s, gust_peak_m_s, gust_duration_s, gusts_per_min
    [autopilot]  plnd_lag_s, plnd_strict, plnd_ret_max, plnd_timeout_s, plnd_ret_behave,
                 plnd_xy_dist_max_m, plnd_options, plnd_acc_p_nse, land_speed_m_s,
                 land_speed_high_m_s, land_alt_low_m, rangefinder,
                 ahrs_tilt_sigma_deg = 0.3, ahrs_yaw_sigma_deg = 1.0  # the AHRS's attitude error
    [link]       transport = "udp" | "pty", delay_ms = 2.0
    [gimbal]     lag_s = 0.05, bias_deg = [0.3, -0.2], noise_deg = 0.1  # a gimbal holds the camera
                 # level (the config's [camera.mount] stabilised = true must say so)
                 report = false  # true: it sends GIMBAL_DEVICE_ATTITUDE_STATUS at every frame
                 pitch_deg = -90.0  # the pitch it holds, earth frame (-90 to -70; -90: straight down)
                 sitl_mount = false  # true: the ArduCopter SITL's own mount (MNT1) commands it and
                 # reports its attitude (SITL bridge only: sitl/bridge_stabilised_mount.toml)

The frames: north/east/down around the pad's starting point on the ground.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from landing_target.config import load_config
from landing_target.config.model import Config, MountConfig
from landing_target.config.reader import Table
from landing_target.errors import ConfigError
from landing_target.sim.camera_sim import CameraSimParams, GimbalParams
from landing_target.sim.precland import Mission, PrecLandParams
from landing_target.sim.vehicle import WindParams
from landing_target.synth.effects import EffectsError, effects_from_table
from landing_target.synth.render import Appearance

# The scenarios the issue asks for, in the order the benchmark table lists them (the files are
# sitl/scenarios/<name>.toml).
STANDARD_SCENARIOS = (
    "nominal",
    "nominal_global_shutter",
    "gusty",
    "low_light",
    "shadowed",
    "occluded",
    "latency_matched",
    "latency_mismatched",
    "latency_default_lag",
    "latency_jitter",
    "yaw_offset",
    "moving_pad",
    "out_of_view",
)


@dataclass(frozen=True)
class Scenario:
    file: Path
    name: str
    description: str
    config: Config
    duration_max_s: float = 120.0
    loop_rate_hz: float = 200.0
    start_ne_m: tuple[float, float] = (0.0, 0.0)
    start_altitude_m: float = 20.0
    start_yaw_rad: float = 0.0
    mission: Mission = field(default_factory=Mission)
    pad_velocity_ne_m_s: tuple[float, float] = (0.0, 0.0)
    camera: CameraSimParams = field(default_factory=CameraSimParams)
    processing_s: float = 0.015
    wind: WindParams = field(default_factory=WindParams)
    autopilot: PrecLandParams = field(default_factory=PrecLandParams)
    rangefinder: bool = True
    ahrs_tilt_sigma_rad: float = math.radians(0.3)
    ahrs_yaw_sigma_rad: float = math.radians(1.0)
    transport: Literal["udp", "pty"] = "udp"
    link_delay_s: float = 0.002
    other_pads_ne_m: tuple[tuple[str, tuple[float, float]], ...] = ()
    pad_yaw_rad: float = 0.0
    gimbal: GimbalParams | None = None


def load_scenario(path: str | Path) -> Scenario:
    file = Path(path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError(str(file), "", "scenario file not found") from exc
    except OSError as exc:
        raise ConfigError(str(file), "", f"cannot read scenario file: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(str(file), "", "not UTF-8 text") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(file), "", f"not valid TOML: {exc}") from exc
    return parse_scenario(data, file.resolve())


def parse_scenario(data: dict[str, Any], file: Path) -> Scenario:
    root = Table(data, file)
    name = root.str("name", file.stem)
    description = root.str("description", "")
    config = load_config(root.path("config"))
    duration = root.float("duration_max_s", 120.0, 1.0, 3600.0)
    loop_rate = root.float("loop_rate_hz", 200.0, 50.0, 1000.0)

    st = root.table("start")
    start_ne = st.floats("offset_ne_m", 2, (0.0, 0.0))
    start_alt = st.float("altitude_m", 20.0, 0.5, 200.0)
    start_yaw = math.radians(st.float("yaw_deg", 0.0, -180.0, 360.0))
    st.finish()

    mi = root.table("mission")
    land_at = mi.floats("land_at_ne_m", 2, None)
    mission = Mission(
        land_at,
        mi.float("speed_m_s", 5.0, 0.1, 20.0, min_exclusive=True),
        mi.float("hover_s", 0.0, 0.0, 600.0),
    )
    mi.finish()

    pad = root.table("pad")
    pad_vel = pad.floats("velocity_ne_m_s", 2, (0.0, 0.0))
    pad_yaw = math.radians(pad.float("yaw_deg", 0.0, -180.0, 360.0))
    pad.finish()
    others = _other_pads(root.table("pads"), config)

    effects = None
    if root.has("camera_effects"):
        ce = root.table("camera_effects")
        effects = effects_from_table(ce)
    c = root.table("camera")
    fps = c.float("fps", 15.0, 1.0, 120.0)
    if effects is not None:
        try:
            effects.check_rate(fps)
        except EffectsError as exc:
            raise ce.error(exc.key, exc.detail) from None
        for key, why in (
            ("exposure_ms", "camera_effects.exposure_ms (and auto-exposure) set the exposure"),
            ("noise_sigma", "camera_effects' sensor model (electrons_per_dn) sets the noise"),
        ):
            if c.has(key) and (key == "exposure_ms" or effects.noise_model):
                raise c.error(key, f"not used with [camera_effects]: {why}")
    latency = c.float("latency_ms", 40.0, 0.0, 1000.0) / 1000.0
    exposure = c.float("exposure_ms", 8.0, 0.0, 100.0) / 1000.0
    processing = c.float("processing_ms", 15.0, 0.0, 1000.0) / 1000.0
    supersample = c.int("supersample", 1, 1, 4)
    mount_yaw = c.float("mount_yaw_deg", None, -180.0, 180.0)
    look = Appearance(
        brightness=c.float("brightness", 1.0, 0.01, 4.0),
        gradient=c.float("gradient", 0.25, 0.0, 1.0),
        noise_sigma=c.float("noise_sigma", 2.0, 0.0, 50.0),
        blur_sigma_px=c.float("blur_sigma_px", 0.6, 0.0, 10.0),
        occlusion=c.float("occlusion", 0.0, 0.0, 0.9),
        occlusion_is_shadow=c.bool("occlusion_is_shadow", True),
    )
    jitter = c.float("brightness_jitter", 0.05, 0.0, 0.5)
    daemon_readout = c.float("daemon_readout_ms", None, 0.0, 100.0)
    latency_jitter = c.float("latency_jitter_ms", 0.0, 0.0, 1000.0) / 1000.0
    c.finish()
    if daemon_readout is None and effects is not None and config.camera.readout_ms == 0.0:
        # The daemon is told its sensor's readout, as a user who read the datasheet would.
        daemon_readout = effects.readout_ms
    if daemon_readout is not None:
        config = replace(config, camera=replace(config.camera, readout_ms=daemon_readout))
    if effects is not None:
        exposure = effects.exposure_ms / 1000.0
    camera = CameraSimParams(fps, latency, exposure, supersample, look, jitter, effects, latency_jitter)
    if mount_yaw is not None:
        # The daemon is told the truth about the mount, as a user who measured it would.
        mount = MountConfig(yaw_deg=mount_yaw, offset_frd_m=config.camera.mount.offset_frd_m)
        config = replace(config, camera=replace(config.camera, mount=mount))

    w = root.table("wind")
    mean = w.floats("mean_ne_m_s", 2, (0.0, 0.0))
    wind = WindParams(
        mean_ned_m_s=(mean[0], mean[1], 0.0),
        gust_sigma_m_s=w.float("gust_sigma_m_s", 0.0, 0.0, 10.0),
        gust_tc_s=w.float("gust_tc_s", 2.0, 0.1, 60.0),
        gust_peak_m_s=w.float("gust_peak_m_s", 0.0, 0.0, 15.0),
        gust_duration_s=w.float("gust_duration_s", 2.0, 0.2, 20.0),
        gusts_per_min=w.float("gusts_per_min", 0.0, 0.0, 60.0),
    )
    w.finish()

    a = root.table("autopilot")
    ap = PrecLandParams(
        lag_s=a.float("plnd_lag_s", 0.02, 0.02, 0.25),
        accel_noise=a.float("plnd_acc_p_nse", 2.5, 0.5, 5.0),
        xy_dist_max_m=a.float("plnd_xy_dist_max_m", 2.5, 0.0, 10.0),
        strict=a.int("plnd_strict", 1, 0, 2),
        retry_max=a.int("plnd_ret_max", 4, 0, 10),
        retry_timeout_s=a.float("plnd_timeout_s", 4.0, 0.0, 20.0),
        retry_behave=a.int("plnd_ret_behave", 0, 0, 1),
        options=a.int("plnd_options", 0, 0, 7),
        cam_pos_frd_m=config.camera.mount.offset_frd_m,
        land_speed_m_s=a.float("land_speed_m_s", 0.5, 0.1, 5.0),
        land_speed_high_m_s=a.float("land_speed_high_m_s", 1.5, 0.1, 5.0),
        land_alt_low_m=a.float("land_alt_low_m", 10.0, 1.0, 100.0),
    )
    rangefinder = a.bool("rangefinder", True)
    ahrs_tilt = math.radians(a.float("ahrs_tilt_sigma_deg", 0.3, 0.0, 5.0))
    ahrs_yaw = math.radians(a.float("ahrs_yaw_sigma_deg", 1.0, 0.0, 20.0))
    a.finish()

    gimbal = None
    if root.has("gimbal"):
        gt = root.table("gimbal")
        d = GimbalParams()
        bias: tuple[float, float] = gt.floats("bias_deg", 2, d.bias_deg)
        if any(abs(v) > 10.0 for v in bias):
            raise gt.error("bias_deg", f"{list(bias)} is out of range: each within +-10 deg")
        gimbal = GimbalParams(gt.float("lag_s", d.lag_s, 0.0, 2.0), bias, gt.float("noise_deg", d.noise_deg, 0.0, 5.0),
                              gt.bool("report", d.report), gt.float("pitch_deg", d.pitch_deg, -90.0, -70.0),
                              gt.bool("sitl_mount", d.sitl_mount))  # fmt: skip
        if gimbal.sitl_mount and gimbal.report:
            raise gt.error("report", "true with sitl_mount = true: the SITL's mount reports, not the bridge's gimbal")
        gt.finish()
    if (gimbal is not None) != config.camera.mount.stabilised:
        raise root.error(
            "gimbal",
            "a [gimbal] table needs a config with [camera.mount] stabilised = true, and such a config a [gimbal] table"
            f" ({config.file.name} has stabilised = {str(config.camera.mount.stabilised).lower()})",
        )
    ln = root.table("link")
    transport = ln.str("transport", "udp", choices=("udp", "pty"))
    delay = ln.float("delay_ms", 2.0, 0.0, 500.0) / 1000.0
    ln.finish()
    root.finish()
    return Scenario(
        file=file,
        name=name,
        description=description,
        config=config,
        duration_max_s=duration,
        loop_rate_hz=loop_rate,
        start_ne_m=start_ne,
        start_altitude_m=start_alt,
        start_yaw_rad=start_yaw,
        mission=mission,
        pad_velocity_ne_m_s=pad_vel,
        camera=camera,
        processing_s=processing,
        wind=wind,
        autopilot=ap,
        rangefinder=rangefinder,
        ahrs_tilt_sigma_rad=ahrs_tilt,
        ahrs_yaw_sigma_rad=ahrs_yaw,
        transport=transport,
        link_delay_s=delay,
        other_pads_ne_m=others,
        pad_yaw_rad=pad_yaw,
        gimbal=gimbal,
    )


def _other_pads(t: Table, config: Config) -> tuple[tuple[str, tuple[float, float]], ...]:
    pads = config.pad_set
    out = []
    for name in t.keys():  # noqa: SIM118 - Table.keys() lists the unread keys
        if pads.pad(name) is None:
            raise t.error(name, f"not a pad of {config.file.name}: expected one of {', '.join(pads.names)}")
        if name == pads.initial:
            raise t.error(name, "is the chosen pad ([landing] pad), which lies at the origin")
        ne: tuple[float, float] = t.floats(name, 2)
        if any(abs(v) > 100.0 for v in ne):
            raise t.error(name, f"{list(ne)} is out of range: each within +-100 m")
        out.append((name, ne))
    t.finish()
    return tuple(out)
