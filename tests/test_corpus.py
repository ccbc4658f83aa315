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
