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
from landing_target.frame_time import is_gap
from landing_target.model.camera import CameraModel
from landing_target.types import BoardPose, Frame, FrameResult, StageTimes
from landing_target.vision import pose_filter
from landing_target.vision.detect import Detector, make_detector
from landing_target.vision.geometry import observe
from landing_target.vision.pose import PosePrior, estimate_pose


class Pipeline:
    """Runs detection and pose for one configured board and camera."""

    def __init__(self, config: Config, detector: Detector | None = None) -> None:
        self._config = config
        self._base_camera = config.camera.model
        self._camera: CameraModel | None = None
        self._size: tuple[int, int] | None = None
        self._detector_given = detector
        self._detector: Detector | None = detector
        self._prior: PosePrior | None = None
        self._track: pose_filter.FilterState | None = None
        self._filter_params = pose_filter.FilterParams(max_coast_s=max(config.pose.max_prior_age_s, 1e-3))
        self._last_t_ns: int | None = None
        self.foreign_ids_seen = 0
        self.resets = 0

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
            self._detector = make_detector(self._config.detector, self._config.board, cam)
        return cam

    def reset(self) -> None:
        """Forget the previous pose, the filter's track and the detector's tracking."""
        self._prior = None
        self._track = None
        if self._detector is not None:
            self._detector.reset()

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
        t1 = time.perf_counter_ns()
        board_ids = self._config.board.ids
        on_board = tuple(d for d in detections if d.marker_id in board_ids)
        foreign = tuple(d.marker_id for d in detections if d.marker_id not in board_ids)
        self.foreign_ids_seen += len(foreign)
        prior = self._prior
        if prior is not None and frame.t_capture_ns - prior.t_capture_ns > self._config.pose.max_prior_age_s * 1e9:
            prior = None
        outcome = estimate_pose(on_board, self._config.board, camera, self._config.pose, prior)
        target = None
        filter_event = "off"
        if outcome.pose is not None:
            sent = outcome.pose
            if self._config.pose.filter:
                sent, filter_event = self._filtered(outcome.pose, frame.t_capture_ns)
            target = observe(sent, self._config.board, self._config.camera.mount)
            self._prior = PosePrior(outcome.pose.rvec, outcome.pose.tvec_m, frame.t_capture_ns)
        t2 = time.perf_counter_ns()
        return FrameResult(
            frame_seq=frame.seq,
            t_capture_ns=frame.t_capture_ns,
            detections=detections,
            board_marker_ids=tuple(d.marker_id for d in on_board),
            foreign_ids=foreign,
            pose=outcome.pose,
            target=target,
            rejected_reason=outcome.reason if on_board else None,
            times=StageTimes(decode_ns=decode_ns, detect_ns=t1 - t0, pose_ns=t2 - t1),
            pose_filter=filter_event,
        )


def with_encode_time(result: FrameResult, encode_ns: int) -> FrameResult:
    return replace(result, times=replace(result.times, encode_ns=encode_ns))
