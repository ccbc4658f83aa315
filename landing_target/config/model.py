"""The validated configuration, as frozen dataclasses.

Built only by :func:`landing_target.config.load_config`; every value here has been checked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.mount import MountConfig as MountConfig  # [camera.mount]; vision needs it too
from landing_target.model.pads import PadSet

CornerRefinement = Literal["none", "subpix", "contour", "apriltag", "lines"]


@dataclass(frozen=True)
class CaptureConfig:
    """How a live camera is opened (``[camera.capture]``); None leaves the driver's setting.

    ``width_px``/``height_px`` default to the calibration's size. ``fourcc`` is the pixel format
    asked of a V4L2 camera ("MJPG" keeps the camera's own JPEG bytes for recording, "YUYV" is
    uncompressed). ``exposure`` and ``gain`` are passed to the driver as they are (their units
    are the driver's: V4L2 exposure_time_absolute is in 100 us steps).
    """

    width_px: int | None = None
    height_px: int | None = None
    fourcc: str | None = None
    exposure: float | None = None
    gain: float | None = None


ExposureMode = Literal["auto", "manual", "shutter"]
AeProfile = Literal["normal", "short", "long", "custom"]


@dataclass(frozen=True)
class ExposureConfig:
    """``[camera.exposure]``: exposure time, analogue gain and auto-exposure limits, in physical
    units (see docs/camera.md for what each camera accepts).

    * ``mode``: "auto" (the camera's own auto-exposure, within ``max_time_us``/``max_gain``),
      "manual" (``time_us`` and ``gain`` fixed) or "shutter" (``time_us`` fixed, the camera's
      auto-exposure varies the gain only, within ``max_gain``).
    * ``time_us``: the exposure time, microseconds (manual, shutter).
    * ``gain``: analogue gain as a multiplier, 1.0 = none (manual; required for the Pi camera;
      a V4L2 gain has no unit and is ``[camera.capture] gain``).
    * ``max_time_us`` / ``max_gain``: the longest exposure and highest gain auto-exposure may
      choose (auto; ``max_gain`` also in shutter).
    * ``ae_profile``: libcamera's AeExposureMode (normal, short, long, custom from the tuning
      file); "short" makes the Pi's auto-exposure raise the gain before the exposure time.
    """

    mode: ExposureMode = "auto"
    time_us: float | None = None
    gain: float | None = None
    max_time_us: float | None = None
    max_gain: float | None = None
    ae_profile: AeProfile | None = None

    @property
    def is_default(self) -> bool:
        """Nothing asked of the camera: its exposure is left as the driver has it."""
        return self == ExposureConfig()


@dataclass(frozen=True)
class CameraConfig:
    """``source`` is a V4L2 device ("/dev/video0" or an index), a GStreamer pipeline (it holds
    " ! " or starts with "gst:"), "picamera2", or a recording, video file or image folder
    (played as a live camera at its recorded rate, or at ``fps``; ``loop`` restarts it).

    ``readout_ms`` is the sensor's rolling-shutter readout for the frame size in use, first row
    to last (0: a global shutter). With it the pose models each corner at its own row's instant
    (:mod:`landing_target.vision.pose_rolling`) and a frame's board is stamped at its own rows'
    exposure (:mod:`landing_target.frame_time`)."""

    calibration_file: Path
    model: CameraModel
    scale_intrinsics: bool = False
    mount: MountConfig = field(default_factory=MountConfig)
    source: str | None = None
    fps: float | None = None
    loop: bool = False
    capture: CaptureConfig = field(default_factory=CaptureConfig)
    exposure: ExposureConfig = field(default_factory=ExposureConfig)
    readout_ms: float = 0.0


NativeRefinement = Literal["lines", "subpix", "none"]


@dataclass(frozen=True)
class NativeConfig:
    """Settings of the ``native`` backend (``[detector.native]``); see landing_target/vision/native.

    * ``blur_sigma_px``: Gaussian blur before thresholding (0 = off).
    * ``window_cells``: adaptive-threshold window, in cells of the smallest expected marker.
    * ``min_border_contrast``: least grey-level step from the quiet zone to the black border.
    * ``min_side_ratio``: shortest over longest side of a candidate quad.
    * ``error_correction_rate``: fraction of the dictionary's correction distance used.
    * ``refine``: corner refinement ("lines": edge line fit, "subpix": cornerSubPix, "none").
    * ``board_ids_only``: decode against the board's ids only.
    * ``roi_margin``: the tracking window's margin around the predicted board, as a fraction
      of its size (plus the board's image motion and 16 px).
    * ``max_decimation``: the coarsest decimation of a search (a power of two).
    * ``track_corners``: while tracking, first measure the board's image translation since the
      last frame, fit the edges at the corners predicted from it and confirm each marker's id
      there (no threshold, contours or search); the window is searched only when a marker found
      last frame, or one that should certainly be seen, is not confirmed.

    Tracking and decimation are switched by the detector-wide keys (``track_roi``,
    ``full_search_interval``, ``decimate``, ``decimated_min_side_px``), as for the OpenCV
    backend: the native backend searches a window around the board predicted from the previous
    frame, searches a decimated image when every marker expected is at least
    ``decimated_min_side_px`` after decimation, and its full-frame search is a pyramid (one pass
    per decimation level) when ``decimate`` is on.
    """

    blur_sigma_px: float = 0.7
    window_cells: float = 3.0
    min_border_contrast: float = 8.0
    min_side_ratio: float = 0.2
    error_correction_rate: float = 0.6
    refine: NativeRefinement = "lines"
    board_ids_only: bool = True
    roi_margin: float = 0.2
    max_decimation: int = 4
    track_corners: bool = True


@dataclass(frozen=True)
class DetectorConfig:
    """Marker detection settings.

    ``backend`` picks the detector ("opencv" is cv2.aruco). ``opencv_params`` are raw
    ``cv2.aruco.DetectorParameters`` overrides, applied after the tuned defaults. ``native``
    holds the settings of the native backend (``[detector.native]``).

    Board-aware speed-ups (a general-purpose detector cannot make them):
    ``track_roi`` searches only around where the board was in the previous frame, with a
    full-frame search every ``full_search_interval`` frames and whenever the board is lost;
    ``decimate`` searches a downscaled image when the markers seen last were large (the smallest
    stays at least ``decimated_min_side_px`` after scaling). Corners are always refined at full
    resolution. ``track_corners`` (OpenCV backend, with ``lines`` refinement; the native backend
    has its own under ``[detector.native]``): while tracking, first fit and confirm the markers
    found last frame where they are predicted to be, and search only when one is not confirmed
    (see :mod:`landing_target.vision.tracked`). ``max_refine_shift_px``: how far the edge fit
    may move a full-resolution contour corner before the contour corner is kept instead (a fit
    that moves further may have locked onto a neighbour or glare). OpenCV's contour lies
    inside a blurred marker's edge, by 1.5-3 px on soft lenses: there 3.0 is more accurate
    (``benchmarks/corpus_geometry.py``).
    """

    backend: Literal["opencv", "native"] = "opencv"
    corner_refinement: CornerRefinement = "lines"
    min_marker_side_px: float = 6.0
    adaptive_window_px: tuple[int, ...] = (3, 13, 23)
    opencv_params: tuple[tuple[str, float | int | bool], ...] = ()
    track_roi: bool = True
    full_search_interval: int = 15
    decimate: bool = True
    decimated_min_side_px: float = 24.0
    native: NativeConfig = field(default_factory=NativeConfig)
    track_corners: bool = True
    max_refine_shift_px: float = 1.5
    # OpenCV's worker threads (cv2.setNumThreads; 0 and 1: none). Why 1: vision/threads.py.
    threads: int = 1


@dataclass(frozen=True)
class PoseConfig:
    """Pose estimation settings.

    ``max_reproj_rms_px``: poses whose RMS reprojection error exceeds this are rejected.
    ``ambiguity_ratio``: for a lone marker, IPPE's two solutions are considered ambiguous when
    the better one's error is more than this fraction of the worse one's; then the one closer
    to the previous pose wins.
    """

    max_reproj_rms_px: float = 2.0
    ambiguity_ratio: float = 0.6
    max_prior_age_s: float = 1.0
    filter: bool = True
    reweight_markers: bool = True


Activation = Literal["always", "modes"]
RecordMode = Literal["always", "active", "never"]
AutopilotChoice = str  # "auto" or a dialect name: landing_target.model.autopilots.AUTOPILOT_CHOICES


@dataclass(frozen=True)
class MavlinkConfig:
    """The MAVLink link and how LANDING_TARGET is sent (see :mod:`landing_target.mavlink`).

    * ``url``: ``serial:/dev/ttyAMA0:921600[:rtscts]``, ``udpout:HOST:PORT``, ``udpin:HOST:PORT``
      or ``tcp:HOST:PORT``; None means no link is configured (replay can still give one).
    * ``autopilot``: "auto" picks the encoder from the autopilot's HEARTBEAT; else a dialect
      name from the registry, :mod:`landing_target.model.autopilots` ("ardupilot", "px4").
    * ``system_id``: pins the vehicle: only this system is taken as the autopilot (and it is our
      own system id). None: the autopilot is chosen from the link (see
      :mod:`landing_target.mavlink.component`) and ours follows its id.
    * ``component_id``: 191 (MAV_COMP_ID_ONBOARD_COMPUTER, the conventional companion id).
    * ``max_frame_age_ms``: frames older than this when they reach the sender are dropped.
    * ``position_valid``: ArduPilot only. False (the default) sends the angle form
      (angle_x, angle_y, distance), True adds x, y, z in body FRD with position_valid = 1.
      ArduPilot lands equally well on both (AC_PrecLand_MAVLink.cpp turns either into the same
      unit vector), but the angle form survives a MAVLink 1 hop (a router or radio that
      downgrades): the position form as MAVLink 1 loses its extension fields and ArduPilot then
      takes the target as straight below, which lands metres off. PX4 always gets the
      position form (it needs it).
    * ``heartbeat_rate_hz``: our HEARTBEAT rate (1 Hz is what the MAVLink spec asks for).
    * ``state_rate_hz``: the rate asked for LOCAL_POSITION_NED and ATTITUDE_QUATERNION (PX4).
    * ``attitude_compensation``: ArduPilot only. Re-express each line of sight in the body axes
      of the instant ArduPilot pairs it with (arrival - PLND_LAG) from the attitude at the
      board's exposure (:mod:`landing_target.attitude_comp`); the state streams are then asked
      of ArduPilot too. Without the stream or PLND_LAG a message goes uncompensated.
    * ``signing_key_file``: MAVLink 2 signing (:mod:`landing_target.config.signing_key`): every
      message sent is signed with this key, link id ``signing_link_id``. The file is checked at
      load (owner, mode 0600, form) but the key itself is read by the component, never kept here.
    * ``require_signed_incoming``: drop unsigned messages (wrongly signed ones are always
      dropped when a key is set). None: true when a key is set.
    * ``signing_state_dir``: where the signing timestamp is kept
      (:mod:`landing_target.mavlink.signing_clock`); default $STATE_DIRECTORY, else the config
      file's folder. None when built in code: the timestamp is then kept in memory only.
    """

    url: str | None = None
    autopilot: AutopilotChoice = "auto"
    system_id: int | None = None
    component_id: int = 191
    max_frame_age_ms: float = 250.0
    position_valid: bool = False
    heartbeat_rate_hz: float = 1.0
    state_rate_hz: float = 50.0
    attitude_compensation: bool = False
    signing_key_file: Path | None = None
    signing_link_id: int = 0
    require_signed_incoming: bool | None = None
    signing_state_dir: Path | None = None  # the loader fills it: $STATE_DIRECTORY, else the config's folder

    @property
    def signed_incoming_required(self) -> bool:
        if self.require_signed_incoming is None:
            return self.signing_key_file is not None
        return self.require_signed_incoming


@dataclass(frozen=True)
class ServiceConfig:
    """``[service]``: how the daemon runs.

    ``activation = "modes"`` processes and sends only while the autopilot's flight mode (from
    its HEARTBEAT) is one of ``active_modes`` (names such as "LAND", "RTL", "PRECLAND").
    Frames older than ``[mavlink] max_frame_age_ms`` when their turn comes are dropped unsent.
    ``camera_retry_max_s``: the longest wait between attempts to reopen a lost camera.
    ``camera_lost_restart_s``: after the camera has been gone this long, the watchdog is no
    longer fed, so systemd restarts the service.
    ``debug_stream_port``: 0 = off; else an annotated MJPEG stream on ``debug_stream_host``.
    ``web_port``: 0 = off; else the field page (docs/field-page.md) on ``web_host``, which may
    be a loopback address only unless ``web_token_file`` names the token every request must carry.
    """

    activation: Activation = "always"
    active_modes: tuple[str, ...] = ("LAND", "RTL", "PRECLAND")
    stats_interval_s: float = 5.0
    status_interval_s: float = 1.0
    camera_retry_max_s: float = 1.0
    camera_lost_restart_s: float = 20.0
    debug_stream_host: str = "127.0.0.1"
    debug_stream_port: int = 0
    web_host: str = "127.0.0.1"
    web_port: int = 0
    web_token_file: Path | None = None
    log_file: Path | None = None


@dataclass(frozen=True)
class RecordingConfig:
    """``[recording]``: flight recordings in rotating folders under ``directory``.

    ``mode``: "always", "active" (only while the service is active, see ServiceConfig) or
    "never". ``directory`` defaults to $STATE_DIRECTORY/recordings (systemd's StateDirectory),
    else ./recordings beside the config. Oldest folders are deleted to keep the total under
    ``budget_mb``; a new folder is started every ``segment_s``. The queue to the recorder's
    thread holds at most ``queue_frames`` frames and ``queue_mb`` of image data (decoded and
    encoded bytes): a slow card drops frames instead of growing the daemon's memory.
    """

    mode: RecordMode = "never"
    directory: Path | None = None
    budget_mb: float = 2000.0
    segment_s: float = 60.0
    queue_frames: int = 30
    queue_mb: float = 8.0


@dataclass(frozen=True)
class YawAlignConfig:
    """``[landing] align_*`` keys (docs/landing.md; the rules in landing_target/mavlink/yaw_align.py).

    ``heading_deg``: the direction of the pad the nose should point along, clockwise from the
    board's +y seen from above (0: the board's +y, "up" on the printed board, toward the nose;
    90: its +x)."""

    heading_deg: float = 0.0
    rate_deg_s: float = 20.0
    tolerance_deg: float = 2.0
    modes: tuple[str, ...] = ("LAND", "RTL")
    min_track_frames: int = 5
    lost_s: float = 1.0
    settle_s: float = 1.5
    override_deg: float = 10.0


@dataclass(frozen=True)
class LandingConfig:
    """``[landing]`` (see :mod:`landing_target.config.landing`): every pad the config describes
    and the one chosen at start-up (``pads``), ``pad_file``, a file whose pad name switches
    the pad while the daemon runs (None: no file watched), and ``align``, landing aligned with
    the pad's heading (None: off)."""

    pads: PadSet
    pad_file: Path | None = None
    align: YawAlignConfig | None = None  # None: no yaw alignment (align_yaw = false)
    distance_sensor: bool = False  # DISTANCE_SENSOR from the pose (mavlink/distance_sensor.py)


@dataclass(frozen=True)
class Config:
    file: Path
    camera: CameraConfig
    board: BoardSpec
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    mavlink: MavlinkConfig = field(default_factory=MavlinkConfig)
    service: ServiceConfig = field(default_factory=ServiceConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    landing: LandingConfig | None = None  # None: [board] is the only pad

    @property
    def pad_set(self) -> PadSet:
        """The pads to choose from: ``[landing]``'s, else ``[board]`` alone."""
        return self.landing.pads if self.landing is not None else PadSet.single(self.board)
