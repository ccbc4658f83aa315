"""The core benchmark: our pipeline against a plain OpenCV baseline on the same frames.

Baseline = ``cv2.aruco.ArucoDetector`` with default parameters plus ``cv2.solvePnP`` with
``SOLVEPNP_SQPNP`` (distortion passed in) over every detected board corner: the reference as
issue 12 defines it. Both run over the same decoded frames, in the same process, taking turns in
blocks of ``block_frames`` frames (decoded first, then ours over the block, then the
baseline, which goes first in the next block), so that machine load affects both alike on a
sub-second scale. Within a block each runs frame after frame as it would in a replay or the
daemon. ``block_frames=1`` alternates every frame: each frame of ours then follows a
full-image baseline run (and a decode), which leaves the caches cold for a pipeline of many
small steps; that figure is printed too, as the cold-cache case.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource
from landing_target.config.model import Config
from landing_target.evaluate import AccuracySummary, summarize
from landing_target.pipeline import Pipeline
from landing_target.types import BoardPose, Frame, FrameResult, MarkerDetection, PoseSolution, StageTimes
from landing_target.vision.detect_opencv import baseline_detector


@dataclass(frozen=True)
class StageMedians:
    decode_ms: float
    detect_ms: float
    pose_ms: float

    @property
    def detect_pose_ms(self) -> float:
        return self.detect_ms + self.pose_ms


@dataclass(frozen=True)
class BenchResult:
    frames: int
    ours: StageMedians
    baseline: StageMedians
    ours_accuracy: AccuracySummary
    baseline_accuracy: AccuracySummary
    detect_pose_ratio: float  # ours / baseline, median per-frame detect+pose (wall clock)
    ours_cpu_ms: float  # median per-frame detect+pose CPU time of the process (all threads)
    baseline_cpu_ms: float
    ours_paths: dict[str, int]  # frames per detection path ("corners", "window", "full"), when the detector says

    @property
    def cpu_ratio(self) -> float:
        return self.ours_cpu_ms / self.baseline_cpu_ms


def baseline_frame(det: object, config: Config, image: np.ndarray, seq: int, t_ns: int) -> FrameResult:
    t0 = time.perf_counter_ns()
    corners, ids, _ = det.detectMarkers(image)  # type: ignore[attr-defined]
    t1 = time.perf_counter_ns()
    board = config.board
    found = []
    obj, img = [], []
    if ids is not None:
        for c, i in zip(corners, ids.ravel(), strict=True):
            m = board.marker(int(i))
            found.append(MarkerDetection(int(i), np.asarray(c, dtype=np.float64).reshape(4, 2)))
            if m is not None:
                obj.append(m.corners_board_m())
                img.append(np.asarray(c, dtype=np.float64).reshape(4, 2))
    pose = None
    if obj:
        o = np.concatenate(obj)
        p = np.concatenate(img)
        cam = config.camera.model
        ok, rvec, tvec = cv2.solvePnP(o, p, cam.camera_matrix, cam.dist_coeffs, flags=cv2.SOLVEPNP_SQPNP)
        if ok and float(tvec[2, 0]) > 0:
            sol = PoseSolution(np.asarray(rvec, dtype=np.float64).reshape(3),
                               np.asarray(tvec, dtype=np.float64).reshape(3), 0.0)
            pose = BoardPose(sol, None, 0.0, tuple(f.marker_id for f in found), len(p), "baseline")
    t2 = time.perf_counter_ns()
    on_board = tuple(f.marker_id for f in found if f.marker_id in board.ids)
    foreign = tuple(f.marker_id for f in found if f.marker_id not in board.ids)
    return FrameResult(seq, t_ns, tuple(found), on_board, foreign, pose, None, None,
                       StageTimes(detect_ns=t1 - t0, pose_ns=t2 - t1))


def run_bench(config: Config, recording: Path, block_frames: int = 20) -> BenchResult:
    source = RecordingSource(recording)
    truth = read_truth(recording)
    pipe = Pipeline(config)
    base = baseline_detector(config.board)
    ours: list[FrameResult] = []
    theirs: list[FrameResult] = []
    decode: list[int] = []
    cpu_ours: list[int] = []
    cpu_base: list[int] = []
    paths: dict[str, int] = {}

    def run_ours(frame: Frame) -> None:
        t = time.process_time_ns()
        ours.append(pipe.process(frame))
        cpu_ours.append(time.process_time_ns() - t)
        path = getattr(pipe.detector, "last_path", None)
        if isinstance(path, str):
            paths[path] = paths.get(path, 0) + 1

    def run_base(frame: Frame) -> None:
        t = time.process_time_ns()
        theirs.append(baseline_frame(base, config, frame.image, frame.seq, frame.t_capture_ns))
        cpu_base.append(time.process_time_ns() - t)

    block: list[Frame] = []
    turn = 0

    def run_block() -> None:
        nonlocal turn
        # Which runs first alternates from block to block.
        first, second = (run_base, run_ours) if turn % 2 else (run_ours, run_base)
        for fn in (first, second):
            for f in block:
                fn(f)
        block.clear()
        turn += 1

    for frame in source:
        decode.append(source.decode_ns)
        block.append(frame)
        if len(block) >= max(1, block_frames):
            run_block()
    if block:
        run_block()

    def med(rs: list[FrameResult]) -> StageMedians:
        return StageMedians(
            float(np.median(decode)) / 1e6,
            float(np.median([r.times.detect_ns for r in rs])) / 1e6,
            float(np.median([r.times.pose_ns for r in rs])) / 1e6,
        )

    cam = config.camera.model
    ratio = float(np.median([(a.times.detect_ns + a.times.pose_ns) for a in ours])) / float(
        np.median([(b.times.detect_ns + b.times.pose_ns) for b in theirs])
    )
    return BenchResult(
        frames=len(ours),
        ours=med(ours),
        baseline=med(theirs),
        ours_accuracy=summarize(ours, truth, cam, config.board),
        baseline_accuracy=summarize(theirs, truth, cam, config.board),
        detect_pose_ratio=ratio,
        ours_cpu_ms=float(np.median(cpu_ours)) / 1e6,
        baseline_cpu_ms=float(np.median(cpu_base)) / 1e6,
        ours_paths=paths,
    )
