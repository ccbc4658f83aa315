"""Load a TOML config file into :class:`~landing_target.config.model.Config`.

Everything is checked here, up front: unknown keys, wrong types, out-of-range values and
missing files are :class:`~landing_target.errors.ConfigError` naming file, key and value.
Paths are relative to the config file's folder.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2

from landing_target.camera.calibration import load_calibration
from landing_target.config.landing import parse_landing
from landing_target.config.model import (
    CameraConfig,
    CaptureConfig,
    Config,
    DetectorConfig,
    ExposureConfig,
    MavlinkConfig,
    MountConfig,
    NativeConfig,
    PoseConfig,
    RecordingConfig,
    ServiceConfig,
)
from landing_target.config.opencv_ranges import OPENCV_PARAM_RANGES, REFUSED
from landing_target.config.reader import Table
from landing_target.errors import ConfigError
from landing_target.fileio import MB, read_regular_file
from landing_target.model.autopilots import AUTO, AUTOPILOT_CHOICES
from landing_target.model.board import BoardSpec, GridLayout, MarkerSpec, grid_markers, overlapping_pair
from landing_target.model.dictionaries import dictionary_size, load_dictionary
from landing_target.model.link_url import UrlError, parse_url
from landing_target.model.logo import LogoImageError, LogoSpec, make_logo, place_markers

MAX_CONFIG_BYTES = 1 * MB


def load_config(path: str | Path) -> Config:
    file = Path(path)
    try:
        raw = read_regular_file(file, MAX_CONFIG_BYTES)
    except FileNotFoundError as exc:
        raise ConfigError(str(file), "", "config file not found") from exc
    except OSError as exc:
        raise ConfigError(str(file), "", f"cannot read config file: {exc.strerror}") from exc
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(str(file), "", f"not UTF-8 text (byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(file), "", f"not valid TOML: {exc}") from exc
    except RecursionError as exc:
        raise ConfigError(str(file), "", "not valid TOML: nested too deeply") from exc
    except ValueError as exc:  # an integer of more than 4300 digits
        raise ConfigError(str(file), "", f"not valid TOML: {' '.join(str(exc).split()[:8])}") from exc
    return parse_config(data, file.resolve())


def parse_config(data: dict[str, Any], file: Path) -> Config:
    root = Table(data, file)
    camera = _camera(root.table("camera", required=True))
    board = _board(root.table("board", required=True))
    detector = _detector(root.table("detector"))
    pose = _pose(root.table("pose"))
    mavlink = _mavlink(root.table("mavlink"))
    service = _service(root.table("service"))
    recording = _recording(root.table("recording"))
    landing = parse_landing(root.table("landing"), board, _board) if root.has("landing") else None
    root.finish()
    return Config(
        file=file,
        camera=camera,
        board=board,
        detector=detector,
        pose=pose,
        mavlink=mavlink,
        service=service,
        recording=recording,
        landing=landing,
    )


def _camera(t: Table) -> CameraConfig:
    calib_path = t.path("calibration")
    model = load_calibration(calib_path)
    lens = t.str("model", None, choices=("pinhole", "fisheye"))
    if lens is not None and lens != model.lens:
        raise t.error("model", f"{lens!r} contradicts {calib_path.name}, which describes a {model.lens} lens")
    scale = t.bool("scale_intrinsics", False)
    m = t.table("mount")
    mount = MountConfig(
        yaw_deg=m.float("yaw_deg", 0.0, -180.0, 180.0),
        offset_frd_m=m.floats("offset_frd_m", 3, (0.0, 0.0, 0.0)),
        stabilised=m.bool("stabilised", False),
    )
    if any(abs(v) > 10.0 for v in mount.offset_frd_m):
        raise m.error("offset_frd_m", f"{list(mount.offset_frd_m)} is out of range: each within +-10 m")
    m.finish()
    source = t.str("source", None)
    fps = t.float("fps", None, 0.0, 1000.0, min_exclusive=True)
    loop = t.bool("loop", False)
    readout_ms = t.float("readout_ms", 0.0, 0.0, 100.0)
    if fps is not None and readout_ms > 1000.0 / fps:
        raise t.error("readout_ms", f"{readout_ms:g} ms is longer than the frame period at fps = {fps:g}")
    c = t.table("capture")
    fourcc = c.str("fourcc", None)
    if fourcc is not None and (len(fourcc) != 4 or not fourcc.isascii()):
        raise c.error("fourcc", f"expected four ASCII characters such as 'MJPG' or 'YUYV', got {fourcc!r}")
    capture = CaptureConfig(
        width_px=c.int("width_px", None, 16, 16384),
        height_px=c.int("height_px", None, 16, 16384),
        fourcc=fourcc,
        exposure=c.float("exposure", None),
        gain=c.float("gain", None),
    )
    c.finish()
    exposure = _exposure(t.table("exposure"), fps, capture)
    t.finish()
    camera = CameraConfig(calib_path, model, scale, mount, source, fps, loop, capture, exposure, readout_ms)
    # What each source kind can take is the camera layer's to say (imported here, as it builds
    # on this package's model): an exposure key the configured camera has no control for.
    from landing_target.camera.live.registry import validate_source

    validate_source(camera, t.file)
    return camera


# The longest exposure accepted: a landing camera that exposes longer than this smears the board
# by metres of image motion; sensors go further (the HQ camera to minutes) but not usefully here.
_MAX_EXPOSURE_US = 1_000_000.0
_MAX_GAIN = 64.0  # above every Pi sensor's analogue range (imx477 22.3, imx708 16, imx219 10.7)


def _exposure(t: Table, fps: float | None, capture: CaptureConfig) -> ExposureConfig:
    """``[camera.exposure]``, checked as a whole: each key only in the modes it means something in,
    and no exposure longer than the frame period the camera is asked to hold."""
    mode = t.str("mode", "auto", choices=("auto", "manual", "shutter"))
    time_us = t.float("time_us", None, 1.0, _MAX_EXPOSURE_US)
    gain = t.float("gain", None, 1.0, _MAX_GAIN)
    max_time_us = t.float("max_time_us", None, 1.0, _MAX_EXPOSURE_US)
    max_gain = t.float("max_gain", None, 1.0, _MAX_GAIN)
    profile = t.str("ae_profile", None, choices=("normal", "short", "long", "custom"))
    t.finish()
    if mode in ("manual", "shutter") and time_us is None:
        raise t.error("time_us", f"is required with mode = {mode!r} (the exposure time in microseconds)")
    if mode == "auto" and time_us is not None:
        raise t.error("time_us", "fixes the exposure: set mode = 'manual' or 'shutter', or use max_time_us")
    if mode != "manual" and gain is not None:
        raise t.error("gain", f"fixes the gain, which mode = {mode!r} leaves to auto-exposure: use max_gain")
    if mode != "auto" and max_time_us is not None:
        raise t.error("max_time_us", f"limits auto-exposure; with mode = {mode!r} time_us is the exposure")
    if mode == "manual" and (max_gain is not None or profile is not None):
        key = "max_gain" if max_gain is not None else "ae_profile"
        raise t.error(key, "limits auto-exposure, which mode = 'manual' switches off")
    if fps is not None:
        period_us = 1e6 / fps
        for key, value in (("time_us", time_us), ("max_time_us", max_time_us)):
            if value is not None and value > period_us:
                raise t.error(
                    key, f"{value:g} us is longer than the frame period ({period_us:.0f} us at fps = {fps:g})"
                )
    cfg = ExposureConfig(mode, time_us, gain, max_time_us, max_gain, profile)
    if not cfg.is_default and capture.exposure is not None:
        raise t.error("mode", "give either [camera.capture] exposure (driver units) or [camera.exposure], not both")
    if capture.gain is not None and (gain is not None or max_gain is not None):
        key = "gain" if gain is not None else "max_gain"
        raise t.error(key, "give either [camera.capture] gain (driver units) or this, not both")
    return cfg


def _board(t: Table) -> BoardSpec:
    dict_name = t.str("dictionary", None)
    dict_file = t.path("dictionary_file", None)
    if (dict_name is None) == (dict_file is None):
        raise t.error("dictionary", "give exactly one of dictionary (a predefined name) or dictionary_file")
    dictionary = load_dictionary(dict_name, dict_file, str(t.file))
    n_ids = dictionary_size(dictionary)

    has_grid = t.has("grid")
    has_list = t.has("markers")
    logo = _logo(t.table("logo")) if t.has("logo") else None
    if (has_grid and has_list) or (not has_grid and not has_list and logo is None):
        raise t.error("markers", "give exactly one of [board.grid] or [[board.markers]] entries (or a [board.logo])")
    grid: GridLayout | None = None
    markers: tuple[MarkerSpec, ...] = ()
    if has_grid:
        g = t.table("grid")
        grid = GridLayout(
            markers_x=g.int("markers_x", min_value=1, max_value=64),
            markers_y=g.int("markers_y", min_value=1, max_value=64),
            marker_size_m=g.float("marker_size_m", min_value=0.0, max_value=100.0, min_exclusive=True),
            gap_m=g.float("gap_m", min_value=0.0, max_value=100.0),
            first_id=g.int("first_id", 0, min_value=0),
        )
        g.finish()
        markers = grid_markers(grid)
        last = grid.first_id + grid.markers_x * grid.markers_y - 1
        if last >= n_ids:
            raise t.error("grid.first_id", f"ids up to {last} needed but the dictionary has only {n_ids}")
    elif has_list:
        entries = []
        seen: set[int] = set()
        for m in t.tables("markers"):
            marker_id = m.int("id", min_value=0, max_value=n_ids - 1)
            if marker_id in seen:
                raise m.error("id", f"id {marker_id} appears twice on the board")
            seen.add(marker_id)
            entries.append(
                MarkerSpec(
                    marker_id,
                    _center(m),
                    m.float("size_m", min_value=0.0, max_value=100.0, min_exclusive=True),
                )
            )
            m.finish()
        if not entries:
            raise t.error("markers", "the board needs at least one marker")
        markers = tuple(entries)
        clash = overlapping_pair(markers)
        if clash is not None:
            raise t.error("markers", f"markers {clash[0]} and {clash[1]} overlap")
    if logo is not None:
        try:
            logo = place_markers(logo, markers)
        except ValueError as exc:
            raise t.error("logo", str(exc)) from exc
    t.finish()
    return BoardSpec(
        dictionary=dict_name if dict_name is not None else str(dict_file),
        dictionary_file=dict_file,
        markers=markers,
        kind="grid" if has_grid else "markers",
        grid=grid,
        logo=logo,
    )


def _logo(t: Table) -> LogoSpec:
    """``[board.logo]``: a black-on-white PNG whose square is the logo's extent on the pad."""
    image = t.path("image")
    size_m = t.float("size_m", min_value=0.0, max_value=100.0, min_exclusive=True)
    center = _center(t)
    rotation = t.float("rotation_deg", 0.0, -180.0, 180.0)
    t.finish()
    try:
        return make_logo(image, size_m, center, rotation)
    except LogoImageError as exc:
        raise t.error("image", f"{image.name} {exc}") from exc
    except OSError as exc:
        raise t.error("image", f"cannot read {image.name}: {exc.strerror}") from exc


MAX_BOARD_EXTENT_M = 1000.0


def _center(m: Table) -> tuple[float, float]:
    center: tuple[float, float] = m.floats("center_m", 2)
    if any(abs(v) > MAX_BOARD_EXTENT_M for v in center):
        raise m.error("center_m", f"{list(center)} is out of range: each within +-{MAX_BOARD_EXTENT_M:g} m")
    return center


def _detector(t: Table) -> DetectorConfig:
    backend = t.str("backend", "opencv", choices=("opencv", "native"))
    refine = t.str("corner_refinement", "lines", choices=("none", "subpix", "contour", "apriltag", "lines"))
    min_side = t.float("min_marker_side_px", 6.0, 4.0, 10000.0)
    windows = t.ints("adaptive_window_px", (3, 13, 23), 3, 301)
    if not windows or any(w % 2 == 0 for w in windows):
        raise t.error("adaptive_window_px", f"expected a non-empty list of odd window sizes, got {list(windows)}")
    track = t.bool("track_roi", True)
    interval = t.int("full_search_interval", 15, min_value=1, max_value=10000)
    decimate = t.bool("decimate", True)
    dec_side = t.float("decimated_min_side_px", 24.0, 12.0, 1000.0)
    track_corners = t.bool("track_corners", True)
    max_shift = t.float("max_refine_shift_px", 1.5, 0.5, 10.0)
    threads = t.int("threads", DetectorConfig.threads, min_value=0, max_value=64)
    p = t.table("opencv")
    params = []
    probe = cv2.aruco.DetectorParameters()
    for name in p.keys():  # noqa: SIM118 - Table.keys() lists the unread keys
        if not hasattr(probe, name) or name.startswith("_") or callable(getattr(probe, name)):
            raise p.error(name, "not a cv2.aruco.DetectorParameters field")
        params.append((name, _opencv_param(p, name)))
    p.finish()
    native = _native(t.table("native"))
    t.finish()
    return DetectorConfig(
        backend, refine, min_side, windows, tuple(params), track, interval, decimate, dec_side, native,
        track_corners=track_corners,
        max_refine_shift_px=max_shift,
        threads=threads,
    )


def _opencv_param(p: Table, name: str) -> float | int | bool:
    """One ``[detector.opencv]`` value, checked against its range (config/opencv_ranges.py)."""
    if name in REFUSED:
        raise p.error(name, f"not settable here: {REFUSED[name]}")
    spec = OPENCV_PARAM_RANGES.get(name)
    if spec is None:
        raise p.error(name, "this OpenCV field has no known safe range; it cannot be set")
    if spec.kind == "bool":
        value: float | int | bool = p.bool(name)
    elif spec.kind == "int":
        value = p.int(name)
    else:
        value = p.float(name)
    if not spec.allows(float(value)):
        raise p.error(name, f"{value!r} is out of range: expected {spec.describe()}")
    return value


def _native(t: Table) -> NativeConfig:
    d = NativeConfig()
    cfg = NativeConfig(
        blur_sigma_px=t.float("blur_sigma_px", d.blur_sigma_px, 0.0, 10.0),
        window_cells=t.float("window_cells", d.window_cells, 0.5, 20.0),
        min_border_contrast=t.float("min_border_contrast", d.min_border_contrast, 0.0, 255.0),
        min_side_ratio=t.float("min_side_ratio", d.min_side_ratio, 0.0, 1.0),
        error_correction_rate=t.float("error_correction_rate", d.error_correction_rate, 0.0, 1.0),
        refine=t.str("refine", d.refine, choices=("lines", "subpix", "none")),
        board_ids_only=t.bool("board_ids_only", d.board_ids_only),
        roi_margin=t.float("roi_margin", d.roi_margin, 0.0, 10.0),
        max_decimation=t.int("max_decimation", d.max_decimation, 1, 16),
        track_corners=t.bool("track_corners", d.track_corners),
    )
    t.finish()
    return cfg


def _pose(t: Table) -> PoseConfig:
    cfg = PoseConfig(
        max_reproj_rms_px=t.float("max_reproj_rms_px", 2.0, 0.0, 100.0, min_exclusive=True),
        ambiguity_ratio=t.float("ambiguity_ratio", 0.6, 0.0, 1.0),
        max_prior_age_s=t.float("max_prior_age_s", 1.0, 0.0, 60.0),
        filter=t.bool("filter", PoseConfig.filter),
        reweight_markers=t.bool("reweight_markers", PoseConfig.reweight_markers),
    )
    t.finish()
    return cfg


def _mavlink(t: Table) -> MavlinkConfig:
    url = t.str("url", None)
    if url is not None:
        try:
            parse_url(url)
        except UrlError as exc:
            raise t.error("url", str(exc)) from exc
    cfg = MavlinkConfig(
        url=url,
        autopilot=t.str("autopilot", AUTO, choices=AUTOPILOT_CHOICES),
        system_id=t.int("system_id", None, 1, 255),
        component_id=t.int("component_id", 191, 1, 255),
        max_frame_age_ms=t.float("max_frame_age_ms", 250.0, 0.0, 5000.0, min_exclusive=True),
        position_valid=t.bool("position_valid", False),
        heartbeat_rate_hz=t.float("heartbeat_rate_hz", 1.0, 0.1, 10.0),
        state_rate_hz=t.float("state_rate_hz", 50.0, 1.0, 200.0),
        attitude_compensation=t.bool("attitude_compensation", False),
        signing_key_file=t.path("signing_key_file", None, must_exist=False),
        signing_link_id=t.int("signing_link_id", 0, 0, 255),
        require_signed_incoming=t.bool("require_signed_incoming") if t.has("require_signed_incoming") else None,
    )
    state_dir = t.path("signing_state_dir", None, must_exist=False)
    t.finish()
    if cfg.signing_key_file is not None:
        from landing_target.config.signing_key import load_signing_key, state_directory

        cfg = replace(cfg, signing_state_dir=state_dir or state_directory(t.file))
        assert cfg.signing_key_file is not None

        load_signing_key(cfg.signing_key_file)  # owner, mode and form checked up front; key dropped
    elif cfg.require_signed_incoming:
        raise t.error("require_signed_incoming", "true needs a signing_key_file to verify with")
    return cfg


def _service(t: Table) -> ServiceConfig:
    modes = t.strs("active_modes", ServiceConfig.active_modes)
    if not modes or any(not m.strip() for m in modes):
        raise t.error("active_modes", f"expected a non-empty list of flight mode names, got {list(modes)}")
    cfg = ServiceConfig(
        activation=t.str("activation", "always", choices=("always", "modes")),
        active_modes=tuple(m.strip().upper() for m in modes),
        stats_interval_s=t.float("stats_interval_s", 5.0, 0.0, 3600.0, min_exclusive=True),
        status_interval_s=t.float("status_interval_s", 1.0, 0.0, 3600.0, min_exclusive=True),
        camera_retry_max_s=t.float("camera_retry_max_s", 1.0, 0.0, 60.0, min_exclusive=True),
        camera_lost_restart_s=t.float("camera_lost_restart_s", 20.0, 0.0, 3600.0),
        debug_stream_host=t.str("debug_stream_host", "127.0.0.1"),
        debug_stream_port=t.int("debug_stream_port", 0, 0, 65535),
        web_host=t.str("web_host", "127.0.0.1"),
        web_port=t.int("web_port", 0, 0, 65535),
        web_token_file=t.path("web_token_file", None),
        log_file=t.path("log_file", None, must_exist=False),
    )
    t.finish()
    if cfg.web_port and cfg.web_port == cfg.debug_stream_port:
        raise t.error("web_port", f"{cfg.web_port} is also debug_stream_port: expected another port")
    if cfg.web_port and not _is_loopback(cfg.web_host) and cfg.web_token_file is None:
        raise t.error(
            "web_host",
            f"{cfg.web_host!r} opens the field page beyond this machine: set web_token_file "
            "(a file of the service user's, mode 0600, holding the token) or use 127.0.0.1",
        )
    return cfg


def _is_loopback(host: str) -> bool:
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _recording(t: Table) -> RecordingConfig:
    cfg = RecordingConfig(
        mode=t.str("mode", "never", choices=("always", "active", "never")),
        directory=t.path("directory", None, must_exist=False),
        budget_mb=t.float("budget_mb", 2000.0, 1.0, 1e7),
        segment_s=t.float("segment_s", 60.0, 1.0, 86400.0),
        queue_frames=t.int("queue_frames", 30, 1, 1000),
        queue_mb=t.float("queue_mb", 8.0, 1.0, 1000.0),
    )
    t.finish()
    return cfg


__all__ = ["ConfigError", "load_config", "parse_config"]
