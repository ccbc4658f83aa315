"""Real sequences replayed through the daemon's pipeline: does tracking lose what a search finds?

A *sequence* of the real corpus (``shared/corpus/real``, see its MANIFEST.md) is a video, or an
image series (the files of one scene, in name order: consecutive photos, the camera moving a
lot between them). Each is replayed through :class:`~landing_target.pipeline.Pipeline` twice
with the same detector settings: once as configured (tracking on: the window and corners paths)
and once with a full search of every frame (``track_roi = false``). A marker the full search
reports in a frame and the tracked run does not (same id, every corner within
:data:`MATCH_PX`) is *missed*: tracking lost it.

The board of each sequence is made up, as a new user's first config would be: every id known
in the scene (:func:`landing_target.corpus.scene_ids`) but every fourth, at made-up positions
on a grid (so the printed geometry is wrong), the rest foreign. Used by
``benchmarks/bench_sequences.py`` and the tests.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from landing_target.camera.calibration import load_calibration
from landing_target.camera.sources import VideoFileSource, read_gray
from landing_target.config.model import CameraConfig, Config, DetectorConfig
from landing_target.corpus import load_reference, scene_ids, scene_of
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import CameraModel
from landing_target.pipeline import Pipeline
from landing_target.types import Frame, FrameResult

# A tracked marker matches the full search's when every corner is within this (px).
MATCH_PX = 0.5
# Calibrations that belong to a scene (MANIFEST.md); the others get a made-up pinhole camera.
CALIBRATIONS = {
    "swat_tag36h11_mapping": "calib/swat_mapping_feb_2014_816x612.yml",
    "aruco1_single_6markers": "calib/aruco1_single_intrinsics.yml",
    "aruco1_chessboard_original": "calib/aruco1_chessboard_intrinsics.yml",
    "ocv_charuco_5x7": "calib/ocv_tutorial_camera_charuco.yml",
    "duckie_tag36h11_multiple": "calib/duckie_multiple_640x480_rectified.yml",
}
FRAME_PERIOD_NS = 33_333_333  # image series are played at 30 fps (as `replay` plays a folder)


@dataclass(frozen=True)
class Sequence:
    """One replayable sequence: a video, or image files in order; its dictionary (a predefined
    name or a corpus ``dicts/`` file) and the ids known in its scene."""

    name: str
    files: tuple[Path, ...]
    video: bool
    dictionary: str
    dictionary_file: Path | None
    ids: tuple[int, ...]
    calibration: Path | None

    def frames(self, max_frames: int | None = None) -> Iterator[Frame]:
        """The frames, grey, as the daemon's sources decode them, stamped 1/30 s apart (videos
        at their own rate)."""
        if self.video:
            for frame in VideoFileSource(self.files[0]):
                if max_frames is not None and frame.seq >= max_frames:
                    return
                yield frame
            return
        for seq, path in enumerate(self.files[:max_frames]):
            image, _ = read_gray(path)
            yield Frame(image, seq * FRAME_PERIOD_NS, seq)

    def board(self) -> BoardSpec:
        """Every known id but every fourth, 0.1 m markers on a 0.3 m grid: made-up positions."""
        ids = [i for k, i in enumerate(self.ids) if k % 4 != 3]
        markers = tuple(MarkerSpec(i, (0.3 * (k % 5), 0.3 * (k // 5)), 0.1) for k, i in enumerate(ids))
        return BoardSpec(self.dictionary, self.dictionary_file, markers, "markers")

    def config(self, detector: DetectorConfig) -> Config:
        if self.calibration is not None:
            camera = load_calibration(self.calibration)
            calib = self.calibration
        else:
            # Width 0: the pipeline takes it for frames of any size. Pose is not judged here.
            camera = CameraModel(np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]), np.zeros(5), 0, 0)
            calib = Path("made-up")
        return Config(Path(f"{self.name}.toml"), CameraConfig(calib, camera), self.board(), detector)


def corpus_sequences(corpus: Path) -> list[Sequence]:
    """Every video of the corpus and every scene with two or more images, by name."""
    files = load_reference(corpus)["files"]
    known = scene_ids(corpus)
    groups: dict[str, list[str]] = {}
    for file, entry in files.items():
        key = file if entry.get("kind") == "video" else scene_of(file)
        groups.setdefault(key, []).append(file)
    out = []
    for key, members in sorted(groups.items()):
        video = files[members[0]].get("kind") == "video"
        if not video and len(members) < 2:
            continue
        dictionary = str(files[members[0]]["dictionary"])
        dict_file = corpus / dictionary if dictionary.endswith((".yml", ".yaml", ".json")) else None
        name = Path(key).stem if video else key
        calib = next((corpus / c for s, c in CALIBRATIONS.items() if name.startswith(s)), None)
        ids = tuple(sorted(known.get(scene_of(members[0]), set())))
        paths = tuple(corpus / m for m in sorted(members))
        out.append(Sequence(name, paths, video, dictionary, dict_file, ids, calib))
    return out


@dataclass
class SequenceComparison:
    """One sequence, tracked run against full-search run, per backend."""

    name: str
    backend: str
    frames: int = 0
    found_tracked: int = 0  # markers reported (board and foreign), summed over frames
    found_full: int = 0
    missed: int = 0  # full-search markers the tracked run did not report (or not within MATCH_PX)
    missed_frames: list[tuple[int, int]] = field(default_factory=list)  # (frame, marker id)
    absent: int = 0  # of the missed: not reported at all (the rest: corners beyond MATCH_PX)
    worst_gap_px: float = 0.0  # the largest corner difference of a reported board marker
    tracked_ns: int = 0  # detect + pose CPU time (all threads), summed
    full_ns: int = 0
    paths: dict[str, int] = field(default_factory=dict)

    @property
    def speed_ratio(self) -> float:
        """Tracked time over full-search time (below 1: tracking is faster)."""
        return self.tracked_ns / self.full_ns if self.full_ns else float("nan")


def missed_markers(tracked: FrameResult, full: FrameResult, board_ids: frozenset[int]) -> list[int]:
    """Ids the full search reported in this frame that the tracked run did not: a board marker
    counts as found only with every corner within MATCH_PX of the full search's."""
    out = []
    for d in full.detections:
        same = [t for t in tracked.detections if t.marker_id == d.marker_id]
        if d.marker_id not in board_ids:
            if not same:
                out.append(d.marker_id)
            continue
        if not any(float(np.abs(t.corners_px - d.corners_px).max()) <= MATCH_PX for t in same):
            out.append(d.marker_id)
    return out


def _worst_gap(tracked: FrameResult, full: FrameResult, board_ids: frozenset[int]) -> float:
    """The largest corner difference (px) between a board marker both runs reported."""
    worst = 0.0
    for d in full.detections:
        same = [t for t in tracked.detections if t.marker_id == d.marker_id]
        if d.marker_id in board_ids and same:
            worst = max(worst, min(float(np.abs(t.corners_px - d.corners_px).max()) for t in same))
    return worst


def _path(pipe: Pipeline) -> str:
    det = pipe.detector
    path = getattr(det, "last_path", None) or getattr(det, "last_search", None)
    return path if isinstance(path, str) else "?"


def compare_sequence(seq: Sequence, detector: DetectorConfig, max_frames: int | None = None) -> SequenceComparison:
    """Replay ``seq`` through two pipelines (``detector`` as given, and with a full search per
    frame), frame by frame in turn, and count what the tracked one missed."""
    tracked_cfg = seq.config(detector)
    full_cfg = seq.config(replace(detector, track_roi=False))
    tracked, full = Pipeline(tracked_cfg), Pipeline(full_cfg)
    board_ids = tracked_cfg.board.ids
    out = SequenceComparison(seq.name, detector.backend)
    for frame in seq.frames(max_frames):
        t0 = time.process_time_ns()
        a = tracked.process(frame)
        t1 = time.process_time_ns()
        b = full.process(frame)
        t2 = time.process_time_ns()
        out.tracked_ns += t1 - t0
        out.full_ns += t2 - t1
        path = _path(tracked)
        out.paths[path] = out.paths.get(path, 0) + 1
        out.frames += 1
        out.found_tracked += len(a.detections)
        out.found_full += len(b.detections)
        reported = {d.marker_id for d in a.detections}
        for marker_id in missed_markers(a, b, board_ids):
            out.missed += 1
            out.absent += marker_id not in reported
            out.missed_frames.append((frame.seq, marker_id))
        out.worst_gap_px = max(out.worst_gap_px, _worst_gap(a, b, board_ids))
    return out
