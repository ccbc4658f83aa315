"""The data that flows between pipeline stages.

Every stage hands the next one a frozen dataclass; arrays inside are treated as read-only.
Units are in the field names (``_m``, ``_px``, ``_rad``, ``_ns``).

Coordinate frames used throughout the project:

* **Image**: pixels, x right, y down, origin at the centre of the top-left pixel (OpenCV's).
* **Camera**: OpenCV's: x right, y down, z along the optical axis, metres.
* **Board**: origin at the landing point; x right and y up as the printed board is seen from
  above with its markers upright; z out of the board toward the sky.
* **Body**: FRD (x forward, y right, z down), origin at the vehicle centre.
* **Local NED**: the autopilot's local frame (north, east, down) - used by the PX4 encoder.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ImageU8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class Frame:
    """One grayscale image and the instant it was captured.

    ``t_capture_ns`` is on the monotonic clock of the machine that captured it (for recordings,
    the clock of the original flight). ``encoded`` holds the camera's own compressed bytes (JPEG
    from an MJPEG camera) when the source has them, so a recorder can store them unchanged.
    """

    image: ImageU8
    t_capture_ns: int
    seq: int
    encoded: bytes | None = None
    encoded_ext: str | None = None

    @property
    def width_px(self) -> int:
        return int(self.image.shape[1])

    @property
    def height_px(self) -> int:
        return int(self.image.shape[0])


@dataclass(frozen=True)
class MarkerDetection:
    """One square marker found in an image: pixels only, no geometry.

    ``corners_px`` is 4x2 in OpenCV's order: the marker's own top-left, top-right, bottom-right,
    bottom-left (clockwise in the image when the marker faces the camera). ``quality`` is in
    [0, 1]: how cleanly the bits read (OpenCV's detection confidence for that backend).
    """

    marker_id: int
    corners_px: FloatArray
    quality: float = 1.0

    @property
    def side_px(self) -> float:
        """Shortest side in pixels (the figure detectability is judged by)."""
        c = self.corners_px
        sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
        return float(sides.min())


@dataclass(frozen=True)
class LogoDetection:
    """A pad's logo found in an image: pixels only, no geometry.

    ``corners_px`` is 4x2: the corners of the logo's square (its own top-left, top-right,
    bottom-right, bottom-left, as a marker's). ``symmetry`` is how many orientations of the
    logo look alike (2 for an "H"): the corners rolled by ``4 // symmetry`` places fit the image
    as well, and only the pose step, with markers or the previous pose, can choose.
    ``score`` in [0, 1] is the agreement of the image with the logo (correlation of the fit).
    """

    corners_px: FloatArray
    score: float
    symmetry: int = 1

    @property
    def side_px(self) -> float:
        c = self.corners_px
        return float(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).min())


@dataclass(frozen=True)
class StageTimes:
    """Wall time spent in each stage for one frame, nanoseconds (monotonic clock)."""

    decode_ns: int = 0
    detect_ns: int = 0
    pose_ns: int = 0
    encode_ns: int = 0


@dataclass(frozen=True)
class PoseSolution:
    """A board pose: board frame -> camera frame (``X_cam = R(rvec) @ X_board + tvec_m``).

    ``cov_tvec_m2`` is the 3x3 covariance of ``tvec_m`` (camera frame, m^2) from the fit's own
    residuals, when the solver measured it (the pose filter weighs measurements by it).
    """

    rvec: FloatArray
    tvec_m: FloatArray
    reproj_rms_px: float
    cov_tvec_m2: FloatArray | None = None


@dataclass(frozen=True)
class BoardPose:
    """The chosen pose of the board and how it was reached.

    ``tvec_m`` is the board origin (the landing point) in the camera frame. ``alternative`` is the
    other planar solution when only one marker was used (IPPE keeps both, as AprilTag does) and
    ``ambiguity`` the ratio of the chosen error to the alternative's (near 1 means ambiguous).
    """

    solution: PoseSolution
    alternative: PoseSolution | None
    ambiguity: float
    marker_ids: tuple[int, ...]
    n_points: int
    method: str
    # The logo alone gave the pose and it looks alike in several orientations: the board's yaw
    # is one of them (chosen by continuity with the previous pose when there is one).
    yaw_ambiguous: bool = False

    @property
    def rvec(self) -> FloatArray:
        return self.solution.rvec

    @property
    def tvec_m(self) -> FloatArray:
        return self.solution.tvec_m

    @property
    def reproj_rms_px(self) -> float:
        return self.solution.reproj_rms_px


ObservationFrame = Literal["body", "level"]  # see TargetObservation.frame


@dataclass(frozen=True)
class TargetObservation:
    """The landing point as seen from the vehicle, for one frame.

    * ``camera_xyz_m``: landing point in the camera frame.
    * ``camera_los_frd_m``: the same vector rotated into body axes but still from the camera's
      optical centre (no lever arm). The line-of-sight angles come from this one, because that
      is what the camera measures and what ArduPilot corrects with PLND_CAM_POS_*.
    * ``body_frd_m``: landing point relative to the vehicle centre in FRD (lever arm applied).
    * ``angle_x_rad`` = atan2(y, z) and ``angle_y_rad`` = -atan2(x, z) of ``camera_los_frd_m``:
      positive angle_x = target to the right, positive angle_y = target toward the tail.
    * ``distance_m``: slant range from the camera to the landing point.
    * ``size_x_rad``, ``size_y_rad``: angular size of the visible board's extent.
    * ``q_body_board_wxyz``: rotation of the board frame into the body frame (Hamilton, w first).
    * ``frame``: the frame all of the "body" vectors and the rotation are in: ``"body"`` (the
      vehicle's FRD axes, a camera fixed to the frame) or ``"level"`` (a gimbal-stabilised
      camera, ``[camera.mount] stabilised``: forward-right-down with x along the vehicle's
      heading and z straight down, no roll or pitch). The dialects encode each as their
      autopilot takes it (ArduPilot: MAV_FRAME_BODY_FRD / MAV_FRAME_LOCAL_FRD).

    Its capture time is its frame result's (``FrameResult.t_capture_ns``), the only one.
    """

    camera_xyz_m: FloatArray
    camera_los_frd_m: FloatArray
    body_frd_m: FloatArray
    angle_x_rad: float
    angle_y_rad: float
    distance_m: float
    size_x_rad: float
    size_y_rad: float
    q_body_board_wxyz: FloatArray
    reproj_rms_px: float
    marker_ids: tuple[int, ...]
    frame: ObservationFrame = "body"
    yaw_ambiguous: bool = False  # see BoardPose.yaw_ambiguous


@dataclass(frozen=True)
class FrameResult:
    """Everything the pipeline learned from one frame.

    ``t_capture_ns`` is the frame's capture time and the one time of everything in it (the
    target's too). ``pose`` is the pose step's measurement; ``target`` is built from the pose
    filter's landing point when the filter is on. ``pose_filter`` says what the filter did:
    "off", "start", "update", "reset_jump", "reset_drift", "reset_stale" or "rejected".
    ``t_exposure_ns`` is the instant the pose and target describe, on the same clock: the
    frame's stamp, except for a board fitted as rigid through a rolling shutter, which was seen
    at its own rows' exposure (:func:`landing_target.frame_time.exposure_instant_ns`); None
    when there is no pose.
    ``pad`` is the name of the pad the pose was sought for; ``other_pad_ids`` the markers of
    the config's other pads in view (ignored, as ``foreign_ids`` are).
    """

    frame_seq: int
    t_capture_ns: int
    detections: tuple[MarkerDetection, ...]
    board_marker_ids: tuple[int, ...]
    foreign_ids: tuple[int, ...]
    pose: BoardPose | None
    target: TargetObservation | None
    rejected_reason: str | None
    times: StageTimes = field(default_factory=StageTimes)
    pose_filter: str = "off"
    t_exposure_ns: int | None = None
    pad: str = ""
    other_pad_ids: tuple[int, ...] = ()
    logo: LogoDetection | None = None  # the board's logo, when it has one and it was found

    @property
    def observed_ns(self) -> int:
        """The instant the target describes (``t_exposure_ns``, else the capture time)."""
        return self.t_capture_ns if self.t_exposure_ns is None else self.t_exposure_ns
