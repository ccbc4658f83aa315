"""Tracking without a search: prediction, confirmation, and the OpenCV backend's tracked frames.

The real-photo tests move a corpus photo by known sub-pixel warps, so where every marker's
corners must be in each frame is known exactly (the first frame's detections mapped through
the warp), on real camera imagery rather than rendered markers.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.config.model import DetectorConfig
from landing_target.corpus import image_gray
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.vision.detect_opencv import OpenCvDetector
from landing_target.vision.tracked import (
    confirm_patterns,
    marker_patterns,
    markers_within_image,
    predict_quads,
    within_image,
)

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def _similarity(scale: float, angle_rad: float, t: tuple[float, float]) -> np.ndarray:
    c, s = scale * np.cos(angle_rad), scale * np.sin(angle_rad)
    return np.array([[c, -s, t[0]], [s, c, t[1]]])


def _apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    p = pts.reshape(-1, 2)
    return (p @ m[:, :2].T + m[:, 2]).reshape(pts.shape)


def test_predict_quads_continues_a_similarity_motion_and_knows_when_it_cannot() -> None:
    quads = np.stack([SQUARE * 40 + [300, 200], SQUARE * 25 + [420, 260], SQUARE * 60 + [150, 380]])
    step = _similarity(1.03, 0.02, (4.0, -2.5))  # growth, a turn and a drift per frame
    now = _apply(step, quads)
    # Only the first two markers were seen a frame earlier: their motion predicts all three.
    predicted = predict_quads(now, quads[:2])
    np.testing.assert_allclose(predicted, _apply(step, now), atol=1e-9)
    # Nothing seen before: no motion is assumed.
    np.testing.assert_array_equal(predict_quads(now, None), now)
    np.testing.assert_array_equal(predict_quads(now, quads[:0]), now)


def test_within_image_keeps_a_margin() -> None:
    q = (SQUARE * 30 + [10, 10])[None]
    assert within_image(q, 640, 480, 4.0)
    assert not within_image(q - 7.0, 640, 480, 4.0)
    assert not within_image(q + [600, 0], 640, 480, 4.0)
    both = np.concatenate([q, q + [600, 0]])
    assert markers_within_image(both, 640, 480, 4.0).tolist() == [True, False]


def _marker_scene(dictionary: cv2.aruco.Dictionary, marker_id: int) -> tuple[np.ndarray, np.ndarray]:
    """A marker printed with a white margin, seen obliquely, blurred and noisy; its corners."""
    side = 240
    sheet = np.full((side * 2, side * 2), 255, np.uint8)
    sheet[side // 2 : side // 2 + side, side // 2 : side // 2 + side] = cv2.aruco.generateImageMarker(
        dictionary, marker_id, side
    )
    src = np.array([[side // 2, side // 2], [side * 1.5, side // 2], [side * 1.5, side * 1.5], [side // 2, side * 1.5]])
    dst = np.array([[210.3, 140.8], [372.6, 152.1], [365.2, 301.7], [201.9, 288.4]])
    h = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
    image = cv2.warpPerspective(sheet, h, (640, 480), flags=cv2.INTER_AREA, borderValue=255)
    image = cv2.GaussianBlur(image, (0, 0), 0.8)
    noisy = image + np.random.default_rng(3).normal(0, 3, image.shape)
    # src corners sit on pixel edges of the sheet: their image is half a pixel in.
    corners = cv2.perspectiveTransform((src - 0.5).reshape(-1, 1, 2).astype(np.float64), h).reshape(4, 2)
    return np.clip(noisy, 0, 255).astype(np.uint8), corners


def test_confirm_patterns_accepts_only_the_right_marker_the_right_way_round() -> None:
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    patterns = marker_patterns(d, (3, 7, 21))
    image, corners = _marker_scene(d, 7)
    own = patterns.of((7,))
    other = patterns.of((3,))
    assert own is not None and other is not None
    ok, wrong = confirm_patterns(image, corners[None], own, 20.0, 1, patterns.samples)
    assert ok.tolist() == [True] and wrong.tolist() == [0]
    # Another id's pattern, the marker turned, and the quad half a cell off all fail.
    assert not confirm_patterns(image, corners[None], other, 20.0, 1)[0][0]
    assert not confirm_patterns(image, np.roll(corners, 1, axis=0)[None], own, 20.0, 1)[0][0]
    cell = np.linalg.norm(corners[1] - corners[0]) / 6.0
    assert not confirm_patterns(image, (corners + [0.5 * cell, 0.0])[None], own, 20.0, 1)[0][0]
    # Plain paper has no contrast to read.
    flat = np.full_like(image, 180)
    assert not confirm_patterns(flat, corners[None], own, 20.0, 1)[0][0]
    # Ids outside the board have no pattern.
    assert patterns.of((7, 99)) is None


def _tracker(dictionary: str, ids: list[int], **changes: object) -> OpenCvDetector:
    board = BoardSpec(dictionary, None, tuple(MarkerSpec(i, (0.0, 0.0), 0.1) for i in ids), "markers")
    return OpenCvDetector(replace(DetectorConfig(), **changes), board)  # type: ignore[arg-type]


def _warp(k: int, w: int, h: int) -> np.ndarray:
    """Frame k's motion: a smooth, accelerating drift with a slow turn and growth about the
    image centre (2x3, photo -> frame)."""
    m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), 0.15 * k, 1.0 + 0.004 * k)
    m[:, 2] += [0.9 * k + 0.03 * k * k, -0.6 * k]
    return m


def _follow(photo: np.ndarray, det: OpenCvDetector, frames: int) -> tuple[list[float], list[str], list[set[int]]]:
    """Run ``det`` over the photo moved by :func:`_warp` for frames 1..``frames``; for every
    marker in frames 3 and after, how far its corners lie from frame 2's mapped through the
    known motion (px, the largest of its four), and each frame's path and ids."""
    h, w = photo.shape
    ref: tuple[np.ndarray, dict[int, np.ndarray]] | None = None
    errors: list[float] = []
    paths: list[str] = []
    ids: list[set[int]] = []
    for k in range(1, frames + 1):
        m = _warp(k, w, h)
        frame = cv2.warpAffine(photo, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        found = {d.marker_id: d.corners_px for d in det.detect(frame)}
        paths.append(det.last_path)
        ids.append(set(found))
        if k == 2:
            ref = (cv2.invertAffineTransform(m), found)
        elif ref is not None:
            back, corners = ref
            errors += [float(np.abs(c - _apply(m, _apply(back, corners[i]))).max()) for i, c in found.items()
                       if i in corners]
    return errors, paths, ids


@pytest.mark.parametrize(
    ("file", "dictionary"),
    [
        ("images/ocv_singlemarkers_6x6_250.jpg", "DICT_6X6_250"),
        ("images/ocv_charuco_5x7_6x6_250_calib_00.jpg", "DICT_6X6_250"),
    ],
)
def test_tracked_corners_follow_a_real_photo_moved_by_known_warps(corpus: Path, file: str, dictionary: str) -> None:
    """A real photo moved by known warps: where frame 2's corners must be in every later frame
    is known. Tracked frames must put them there about as consistently as searching every
    frame does, and carry on exactly the markers of the frame before."""
    photo = image_gray(corpus, file)
    board_ids = {d.marker_id for d in _tracker(dictionary, [], track_roi=False).detect(photo)}
    assert len(board_ids) >= 6
    tracked, paths, ids = _follow(photo, _tracker(dictionary, sorted(board_ids)), 18)
    searched, search_paths, _ = _follow(photo, _tracker(dictionary, sorted(board_ids), track_roi=False), 18)
    assert paths[0] == "full" and set(search_paths) == {"full"}
    assert paths.count("corners") >= len(paths) // 2, paths
    for k in range(1, len(paths)):
        assert ids[k] <= board_ids
        if paths[k] == "corners":
            assert ids[k] == ids[k - 1], k
    # Measured: median 0.18 / 0.25 px, p95 0.29 / 0.51 px (searching every frame: p95 0.40 /
    # 0.39 px); a drifting or jumping track would be off by a pixel or more.
    assert float(np.median(tracked)) < 0.3, np.median(tracked)
    assert float(np.percentile(tracked, 95)) < 0.6, np.percentile(tracked, 95)
    assert np.percentile(tracked, 95) <= np.percentile(searched, 95) + 0.15


def test_tracking_is_as_consistent_on_a_board_the_search_cannot_always_fit(corpus: Path) -> None:
    """On this blurred 2011 photo the edge fit moves some corners further than the search
    allows from OpenCV's contour (which lies inside the marker's edge), and the search keeps
    the contour corners there. A frame after such a search is not tracked (it would put those
    corners on the edges: a jump); frames after a search that fitted every marker are. Either
    way the corners must stay as consistent as searching every frame keeps them."""
    photo = image_gray(corpus, "images/aruco1_board_24markers_original.png")
    ids = {d.marker_id for d in _tracker("DICT_ARUCO_ORIGINAL", [], track_roi=False).detect(photo)}
    tracked, paths, found = _follow(photo, _tracker("DICT_ARUCO_ORIGINAL", sorted(ids)), 18)
    searched, _, _ = _follow(photo, _tracker("DICT_ARUCO_ORIGINAL", sorted(ids), track_roi=False), 18)
    assert all(len(f) >= 20 for f in found)
    assert "corners" in paths and paths[0] == "full"
    # Measured: median 0.21 / 0.20 px, p95 1.88 / 1.85 px (tracked / searched every frame).
    assert np.median(tracked) <= np.median(searched) + 0.05
    assert np.percentile(tracked, 95) <= np.percentile(searched, 95) + 0.15


def test_a_jump_between_frames_falls_back_to_the_search(corpus: Path) -> None:
    photo = image_gray(corpus, "images/ocv_singlemarkers_6x6_250.jpg")
    first = {d.marker_id: d.corners_px for d in _tracker("DICT_6X6_250", [], track_roi=False).detect(photo)}
    det = _tracker("DICT_6X6_250", sorted(first))
    det.detect(photo)
    det.detect(photo)
    assert det.last_path == "corners"
    h, w = photo.shape
    m = np.array([[1.0, 0.0, 23.0], [0.0, 1.0, -17.0]])  # far beyond any prediction's reach
    jumped = cv2.warpAffine(photo, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    found = {d.marker_id: d.corners_px for d in det.detect(jumped)}
    assert det.last_path != "corners"
    for i, c in first.items():
        moved = _apply(m, c)
        if within_image(moved[None], w, h, 6.0):
            assert i in found and np.abs(found[i] - moved).max() < 1.0
    # Switched off, tracking never runs.
    off = _tracker("DICT_6X6_250", sorted(first), track_corners=False)
    for _ in range(3):
        off.detect(photo)
        assert off.last_path != "corners"


def test_unit_square_homographies_match_opencv() -> None:
    from landing_target.vision.tracked import unit_square_homographies

    quads = np.array([[[210.3, 140.8], [372.6, 152.1], [365.2, 301.7], [201.9, 288.4]],
                      [[10.0, 10.0], [50.0, 10.0], [50.0, 50.0], [10.0, 50.0]]])
    got = unit_square_homographies(quads)
    for q, h in zip(quads, got, strict=True):
        ref = cv2.getPerspectiveTransform(SQUARE.astype(np.float32), q.astype(np.float32))
        np.testing.assert_allclose(h / h[2, 2], ref / ref[2, 2], rtol=1e-5, atol=1e-6)
