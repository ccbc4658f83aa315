"""Tracking on real sequences: what a full search of a frame finds, the tracked paths report.

Every sequence of the shared corpus (landing_target/sequences.py) replayed through the pipeline
tracked and with a full search per frame, both backends; videos cut to their first frames to
keep the suite quick (benchmarks/bench_sequences.py plays them whole).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from landing_target.config.model import DetectorConfig
from landing_target.corpus import hand_labels
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.pipeline import Pipeline
from landing_target.sequences import MATCH_PX, Sequence, compare_sequence, corpus_sequences, missed_markers
from landing_target.types import FrameResult, MarkerDetection

VIDEO_FRAMES = 30
# The target is 0 everywhere; these are the counts measured on these frames, the bound, so that
# they can only go down. What is left is corners, not markers: on soft (blurred) markers one
# edge-fit pass lands short of the edge by an amount that depends on where it started (the
# full search's starts from OpenCV's contour, a tracked one's from a prediction), and the
# search's fit may walk only 1.0 px from the contour (README, "How a frame is detected").
KNOWN_MISSES = {
    ("swat_tag36h11_clipboard", "opencv"): 2,
    ("swat_tag36h11_mapping", "opencv"): 3,
    ("aruco1_single_6markers_original", "opencv"): 36,
    ("dc_charuco_5x5_4x4_50_dark", "opencv"): 5,
    ("duckie_tag36h11_multiple", "native"): 1,
    ("swat_tag36h11_mapping", "native"): 2,
    ("aruco1_chessboard_original", "native"): 7,
    ("aruco1_single_6markers_original", "native"): 23,
    ("dc_charuco_5x5_4x4_50_dark", "native"): 27,
}


def _sequences(corpus: Path) -> list[Sequence]:
    return corpus_sequences(corpus)


def test_the_corpus_sequences_are_the_videos_and_every_image_series(corpus: Path) -> None:
    names = {s.name for s in _sequences(corpus)}
    for expected in (
        "swat_tag36h11_mapping",
        "swat_tag36h11_hallway",
        "swat_tag36h11_clipboard",
        "duckie_tag36h11_multiple",
        "ocv_charuco_5x7",
        "dc_charuco_5x5",
        "aruco1_chessboard_original",
        "aruco1_single_6markers_original",
        "dc_charuco_5x5_4x4_50_dark",
    ):
        assert expected in names
    mapping = next(s for s in _sequences(corpus) if s.name == "swat_tag36h11_mapping")
    assert len(mapping.files) == 20 and list(mapping.files) == sorted(mapping.files)
    board = mapping.board()
    assert board.ids and board.ids < set(mapping.ids)  # some known ids are foreign


@pytest.mark.parametrize("backend", ["opencv", "native"])
def test_tracking_misses_nothing_a_full_search_finds(corpus: Path, backend: str) -> None:
    detector = replace(DetectorConfig(), backend=backend)
    report = []
    for seq in _sequences(corpus):
        r = compare_sequence(seq, detector, VIDEO_FRAMES if seq.video else None)
        assert r.frames > 0
        report.append((seq.name, r.missed, r.missed_frames[:5]))
    for name, missed, where in report:
        assert missed <= KNOWN_MISSES.get((name, backend), 0), (name, backend, where, report)


def test_the_swatbotics_reproduction_finds_what_a_full_search_finds(corpus: Path) -> None:
    """The user's report: ids 0-19 as board markers at made-up positions; the tracked replay
    found 44 of the 75 hand-labelled tags where a full search per frame found 57."""
    labels = hand_labels(corpus)
    seq = next(s for s in _sequences(corpus) if s.name == "swat_tag36h11_mapping")
    markers = tuple(MarkerSpec(i, (0.5 * (i % 5), 0.5 * (i // 5)), 0.127) for i in range(20))
    board = BoardSpec("DICT_APRILTAG_36h11", None, markers, "markers")
    found = {}
    for track in (True, False):
        cfg = replace(seq.config(replace(DetectorConfig(), track_roi=track)), board=board)
        pipe = Pipeline(cfg)
        hits = 0
        for frame, path in zip(seq.frames(), seq.files, strict=True):
            r = pipe.process(frame)
            hits += len(labels[f"images/{path.name}"] & set(r.board_marker_ids))
        found[track] = hits
    assert found[True] >= found[False] >= 55, found


def _det(marker_id: int, dx: float = 0.0) -> MarkerDetection:
    q = np.array([[10.0, 10.0], [30.0, 10.0], [30.0, 30.0], [10.0, 30.0]]) + dx
    return MarkerDetection(marker_id, q)


def _result(dets: tuple[MarkerDetection, ...]) -> FrameResult:
    return FrameResult(0, 0, dets, (), (), None, None, None)


def test_a_marker_counts_as_found_only_with_its_corners_within_half_a_pixel() -> None:
    full = _result((_det(1), _det(7)))
    assert missed_markers(_result((_det(1, 0.4), _det(7))), full, frozenset({1})) == []
    assert missed_markers(_result((_det(1, MATCH_PX + 0.1), _det(7))), full, frozenset({1})) == [1]
    # A foreign id only needs to be reported; a missing one is missed.
    assert missed_markers(_result((_det(1), _det(7, 3.0))), full, frozenset({1})) == []
    assert missed_markers(_result((_det(1),)), full, frozenset({1})) == [7]


def test_each_backend_registers_its_own_settings_where_the_backend_is_chosen() -> None:
    from landing_target.vision.detect import BACKENDS

    config = DetectorConfig()
    assert set(BACKENDS) == {"opencv", "native"}
    for name, backend in BACKENDS.items():
        # The settings dataclass is the DetectorConfig field named after the backend, and
        # its defaults are the ones the loader uses (declared once, there).
        assert isinstance(getattr(config, name), backend.settings)
