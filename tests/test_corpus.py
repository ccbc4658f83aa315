"""The detector against OpenCV's reference detections on real photos and videos.

Every marker the reference lists is found with the same id and corners within 1.5 px, and no
id is reported that is not in the image (reference ids, hand labels, documented sheets and
boards). Skips where ../shared is absent.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from landing_target.config.model import DetectorConfig
from landing_target.corpus import (
    compare,
    detector_for,
    hand_labels,
    image_gray,
    iter_video_gray,
    known_ids,
    reference_frames,
)
from landing_target.vision.detect import Detector


def test_every_reference_marker_found_within_1_5_px_and_no_false_ids(corpus: Path) -> None:
    config = DetectorConfig()
    allowed = known_ids(corpus)
    detectors: dict[str, Detector] = {}
    videos: dict[str, Iterator[np.ndarray]] = {}
    problems = []
    n_ref = 0
    for ref in reference_frames(corpus):
        det = detectors.get(ref.dictionary) or detectors.setdefault(
            ref.dictionary, detector_for(corpus, ref.dictionary, config)
        )
        if ref.frame is None:
            det.reset()
            image = image_gray(corpus, ref.file)
        else:
            if ref.file not in videos:
                det.reset()
                videos[ref.file] = iter_video_gray(corpus / ref.file)
            image = next(videos[ref.file])
        c = compare(ref, det.detect(image), allowed.get(ref.file))
        n_ref += len(ref.markers)
        bad = {i: e for i, e in c.corner_errors_px.items() if e > 1.5}
        if c.missed or bad or c.extra_ids:
            problems.append((ref.file, ref.frame, c.missed, bad, c.extra_ids))
    assert n_ref > 6000
    assert not problems, problems[:10]


def test_hand_labelled_swatbotics_tags_at_least_opencv_default(corpus: Path) -> None:
    import cv2

    labels = hand_labels(corpus)
    d36 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    default = cv2.aruco.ArucoDetector(d36, cv2.aruco.DetectorParameters())
    ours = detector_for(corpus, "DICT_APRILTAG_36h11", DetectorConfig())
    n_ours = n_default = 0
    for file, ids in labels.items():
        if not (corpus / file).exists():
            continue
        img = image_gray(corpus, file)
        ours.reset()
        got = {d.marker_id for d in ours.detect(img)}
        _, did, _ = default.detectMarkers(img)
        got_default = set() if did is None else {int(i) for i in did.ravel()}
        assert got <= ids, (file, got - ids)  # nothing that is not on the wall
        n_ours += len(got & ids)
        n_default += len(got_default & ids)
    assert n_default > 40
    assert n_ours >= n_default


def test_corners_fit_real_calibrated_boards_better_than_opencv_and_the_shift_limit_matters(corpus: Path) -> None:
    """Judged without taking any detector's corners as the truth: one board pose through all
    corners, with the photo's published calibration (benchmarks/corpus_geometry.py)."""
    from landing_target.camera.calibration import load_calibration
    from landing_target.corpus import aruco1_board, board_rms_px, charuco_board, reference_frames

    refs = {r.file: r for r in reference_frames(corpus, videos=False)}

    def rms(
        file: str, dictionary: str, board: dict[int, np.ndarray], calib: str, config: DetectorConfig | None
    ) -> float:
        cam = load_calibration(corpus / calib)
        if config is None:
            found = {m.marker_id: m.corners_px for m in refs[file].markers}
        else:
            found = {d.marker_id: d.corners_px for d in detector_for(corpus, dictionary, config).detect(
                image_gray(corpus, file))}
        value = board_rms_px(found, board, cam)
        assert value is not None
        return value

    charuco = ("images/ocv_charuco_5x7_6x6_250_calib_00.jpg", "DICT_6X6_250", charuco_board(),
               "calib/ocv_tutorial_camera_charuco.yml")
    chess = ("images/aruco1_chessboard_frame_original.png", "DICT_ARUCO_ORIGINAL",
             aruco1_board(corpus / "boards/aruco1_chessboardinfo_meters.yml"), "calib/aruco1_chessboard_intrinsics.yml")
    # Measured: ChArUco 0.99 (OpenCV) / 0.39 px (ours); chessboard 1.55 / 1.45 / 0.64 px (limit 3 px).
    assert rms(*charuco, DetectorConfig()) < 0.6 * rms(*charuco, None)
    assert rms(*chess, DetectorConfig()) < rms(*chess, None)
    assert rms(*chess, DetectorConfig(max_refine_shift_px=3.0)) < 0.6 * rms(*chess, DetectorConfig())
