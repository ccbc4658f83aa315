"""The per-frame pipeline: frame -> detections -> board pose -> pose filter -> target observation.

The stages are pure (see :mod:`landing_target.vision`); this thin orchestrator owns the only
state they need (the previous pose, for disambiguating a lone marker; the pose filter's track)
and times every stage. It also owns the gap rule (:func:`landing_target.frame_time.is_gap`):
every caller (the daemon's loop, replay, the simulation) hands it frames in capture order and
it resets itself where the sequence breaks.

``FrameResult.pose`` is the pose step's own output (both planar solutions, their errors);
``FrameResult.target`` is built from the filtered landing point when ``pose.filter`` is on.
"""

from __future__ import annotations

import time
from dataclasses import replace

from landing_target.config.model import Config
from landing_target.errors import FrameSizeError
from landing_target.frame_time import exposure_instant_ns, is_gap
from landing_target.model.camera import CameraModel
from landing_target.types import BoardPose, Frame, FrameResult, StageTimes
from landing_target.vision import pose_filter, pose_rolling, pose_vibration
from landing_target.vision.detect import Detector, make_detector, make_logo_detector
from landing_target.vision.geometry import observe
from landing_target.vision.logo_pose import estimate_pose_with_logo
from landing_target.vision.pads import PadSelector
from landing_target.vision.pose import PosePrior


class Pipeline:
    """Runs detection and pose for one configured board and camera.

    With several pads (``[landing]``), the detector looks for all of them and the pose is
    fitted to the one :attr:`pads` says now; the other pads' markers are ignored and counted
    (``other_pad_ids``). A switch of pad forgets the previous pose and the filter's track (they
    were another pad's)."""

    def __init__(self, config: Config, detector: Detector | None = None) -> None:
        self._config = config
        self._base_camera = config.camera.model
        self._camera: CameraModel | None = None
        self._size: tuple[int, int] | None = None
        self._detector_given = detector
        self._detector: Detector | None = detector
        logo = config.board.logo
        self._logo_detector = make_logo_detector(logo) if logo is not None else None
        self._prior: PosePrior | None = None
        self._motion: pose_rolling.BoardMotion | None = None  # between the last two poses
        self._jitter: tuple[int, float] | None = None  # (t_capture_ns, px): the camera's jitter, measured
        self._track: pose_filter.FilterState | None = None
        self._filter_params = pose_filter.FilterParams(max_coast_s=max(config.pose.max_prior_age_s, 1e-3))
        self._last_t_ns: int | None = None
        self.foreign_ids_seen = 0
        self.other_pad_ids_seen = 0
        self.resets = 0
        self.pads = PadSelector(config.pad_set)
        self._pad_name = self.pads.current.name

    @property
    def detector(self) -> Detector | None:
        return self._detector

    def camera_for(self, width_px: int, height_px: int) -> CameraModel:
        """The camera model for frames of this size (scaled if the config allows)."""
        if self._size == (width_px, height_px) and self._camera is not None:
            return self._camera
        base = self._base_camera
        if base.width_px == 0 or (base.width_px, base.height_px) == (width_px, height_px):
            cam = base
        elif self._config.camera.scale_intrinsics:
            cam = base.scaled_to(width_px, height_px)
        else:
            raise FrameSizeError(
                f"frame is {width_px}x{height_px} but {self._config.camera.calibration_file.name} is "
                f"for {base.width_px}x{base.height_px}; recalibrate or set camera.scale_intrinsics = true"
            )
        self._camera, self._size = cam, (width_px, height_px)
        if self._detector_given is None:
            self._detector = make_detector(self._config.detector, self.pads.pads.detection_board, cam)
        return cam

    def reset(self) -> None:
        """Forget the previous pose, the filter's track and the detector's tracking."""
        self._prior = None
        self._motion = None
        self._jitter = None
        self._track = None
        if self._detector is not None:
            self._detector.reset()
        if self._logo_detector is not None:
            self._logo_detector.reset()

    def _filtered(self, pose: BoardPose, t_ns: int) -> tuple[BoardPose, str]:
        """The pose with its landing point replaced by the filter's, and what the filter did."""
        sol = pose.solution
        try:
            out = pose_filter.step(self._track, t_ns, sol.tvec_m, sol.cov_tvec_m2, self._filter_params)
        except pose_filter.FilterInputError:
            self._track = None
            return pose, "rejected"
        self._track = out.state
        return replace(pose, solution=replace(sol, tvec_m=out.position_m, cov_tvec_m2=out.cov_m2)), out.event

    def process(self, frame: Frame, decode_ns: int = 0) -> FrameResult:
        camera = self.camera_for(frame.width_px, frame.height_px)
        assert self._detector is not None
        if is_gap(self._last_t_ns, frame.t_capture_ns, self._config.pose.max_prior_age_s):
            self.reset()
            self.resets += 1
        self._last_t_ns = frame.t_capture_ns
        t0 = time.perf_counter_ns()
        detections = self._detector.detect(frame.image)
        logos = self._logo_detector.detect(frame.image) if self._logo_detector is not None else ()
        logo = logos[0] if logos else None
        t1 = time.perf_counter_ns()
        pad = self.pads.current
        if pad.name != self._pad_name:
            self._pad_name = pad.name
            self._prior = None
            self._track = None
        board = pad.board
        board_ids = board.ids
        all_ids = self.pads.pads.all_ids
        on_board = tuple(d for d in detections if d.marker_id in board_ids)
        other_pads = tuple(d.marker_id for d in detections if d.marker_id in all_ids and d.marker_id not in board_ids)
        foreign = tuple(d.marker_id for d in detections if d.marker_id not in all_ids)
        self.foreign_ids_seen += len(foreign)
        self.other_pad_ids_seen += len(other_pads)
        prior = self._prior
        if prior is not None and frame.t_capture_ns - prior.t_capture_ns > self._config.pose.max_prior_age_s * 1e9:
            prior = None
        rolling = None
        if self._config.camera.readout_ms > 0:
            motion = self._motion if prior is not None else None
            jitter = 0.0
            if self._jitter is not None and frame.t_capture_ns - self._jitter[0] < pose_vibration.JITTER_MEMORY_S * 1e9:
                jitter = self._jitter[1]
            rolling = pose_rolling.RollingShutter(frame.height_px, self._config.camera.readout_ms / 1e3, motion,
                                                  jitter)
        outcome = estimate_pose_with_logo(on_board, logo, board, camera, self._config.pose, prior, rolling)
        if outcome.jitter_peak_px is not None:
            self._jitter = (frame.t_capture_ns, outcome.jitter_peak_px)
        target = None
        filter_event = "off"
        t_exposure_ns = None
        if outcome.pose is not None:
            t_exposure_ns = frame.t_capture_ns
            if rolling is not None and "+rs" not in outcome.pose.method:
                # A rigid fit of a rolling-shutter frame describes the board when its rows were read.
                rows = [c[1] for d in on_board if d.marker_id in outcome.pose.marker_ids for c in d.corners_px]
                t_exposure_ns = exposure_instant_ns(frame.t_capture_ns, rows, frame.height_px,
                                                    self._config.camera.readout_ms)
            sent = outcome.pose
            if self._config.pose.filter:
                sent, filter_event = self._filtered(outcome.pose, frame.t_capture_ns)
            target = observe(sent, board, self._config.camera.mount)
            if rolling is not None and prior is not None:
                p = outcome.pose
                self._motion = pose_rolling.motion_between(
                    prior.rvec, prior.tvec_m, prior.t_capture_ns, p.rvec, p.tvec_m, frame.t_capture_ns
                )
            self._prior = PosePrior(outcome.pose.rvec, outcome.pose.tvec_m, frame.t_capture_ns,
                                    outcome.pose.reproj_rms_px)
        t2 = time.perf_counter_ns()
        return FrameResult(
            frame_seq=frame.seq,
            t_capture_ns=frame.t_capture_ns,
            detections=detections,
            board_marker_ids=tuple(d.marker_id for d in on_board),
            foreign_ids=foreign,
            pose=outcome.pose,
            target=target,
            rejected_reason=outcome.reason if on_board or logo is not None else None,
            times=StageTimes(decode_ns=decode_ns, detect_ns=t1 - t0, pose_ns=t2 - t1),
            pose_filter=filter_event,
            t_exposure_ns=t_exposure_ns,
            pad=pad.name,
            other_pad_ids=other_pads,
            logo=logo,
        )


def with_encode_time(result: FrameResult, encode_ns: int) -> FrameResult:
    return replace(result, times=replace(result.times, encode_ns=encode_ns))
