"""The native detector's stages, one by one, on images whose answer is known exactly."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.calibration import load_calibration
from landing_target.camera.lens_lut import iterative_maps as ideal_maps
from landing_target.camera.lens_lut import lookup_maps
from landing_target.model.dictionaries import load_dictionary, marker_bits, predefined_names
from landing_target.vision.corners import refine_quads
from landing_target.vision.native.codebook import build_codebook, decode, pack_bits
from landing_target.vision.native.stages import (
    QuadFilter,
    adaptive_threshold,
    border_contrast,
    border_errors,
    confirm_markers,
    find_quads,
    gaussian_blur,
    make_clockwise,
    order_corners,
    otsu_thresholds,
    read_bits,
    remove_duplicates,
    square_to_quad,
    threshold_window_px,
    warp_cells,
)

WHITE, BLACK = 220.0, 35.0


def render_marker(bits: np.ndarray, corners: np.ndarray, size: tuple[int, int] = (320, 240), ss: int = 8) -> np.ndarray:
    """A marker (bits without border, 1 = white) drawn with its black border onto a white page,
    its outer corners at ``corners`` (TL, TR, BR, BL, pixel centres), anti-aliased by
    rendering ``ss`` times larger and averaging."""
    n = bits.shape[0] + 2
    cells = np.zeros((n, n), dtype=np.float32)
    cells[1:-1, 1:-1] = bits
    tex_px = 40
    tex = np.kron(cells, np.ones((tex_px, tex_px), dtype=np.float32)) * (WHITE - BLACK) + BLACK
    side = n * tex_px
    src = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=np.float32) - 0.5
    # Big image pixel centre (u + 0.5) * ss - 0.5 <-> small pixel centre u.
    dst = ((np.asarray(corners, dtype=np.float64) + 0.5) * ss - 0.5).astype(np.float32)
    h = cv2.getPerspectiveTransform(src, dst)
    w, hh = size[0] * ss, size[1] * ss
    big = cv2.warpPerspective(tex, h, (w, hh), flags=cv2.INTER_LINEAR, borderValue=WHITE)
    small = cv2.resize(big, size, interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(small), 0, 255).astype(np.uint8)


def dict_bits(name: str, marker_id: int) -> np.ndarray:
    return marker_bits(load_dictionary(name, None), marker_id)


QUAD = np.array([[100.3, 60.7], [212.1, 71.2], [205.6, 181.9], [93.8, 170.4]])


def test_blur_is_optional_and_smooths_noise() -> None:
    rng = np.random.default_rng(1)
    img = np.clip(128 + rng.normal(0, 10, (100, 100)), 0, 255).astype(np.uint8)
    assert gaussian_blur(img, 0.0) is img
    assert gaussian_blur(img, 0.7).std() < 0.7 * img.std()
    assert gaussian_blur(img, 2.0).std() < gaussian_blur(img, 0.7).std()


def test_threshold_window_follows_expected_marker_size() -> None:
    windows = [threshold_window_px(s, 6) for s in (12, 30, 60, 120, 10000)]
    assert all(w % 2 == 1 for w in windows)
    assert windows[0] == 7  # never below 7: thin rings along soft edges break
    assert windows == sorted(windows) and windows[2] > windows[0]
    assert windows[-1] <= 61


def test_adaptive_threshold_marks_dark_border_of_a_marker() -> None:
    img = render_marker(dict_bits("DICT_4X4_50", 3), QUAD)
    binary = adaptive_threshold(img, 7)
    assert set(np.unique(binary)) <= {0, 255}
    # Just inside the outer edge is dark, the white page far away is not.
    assert binary[int(QUAD[0, 1] + 4), int(QUAD[0, 0] + 6)] == 255
    assert binary[10, 10] == 0


def test_find_quads_keeps_the_marker_and_rejects_other_shapes() -> None:
    img = np.full((240, 320), 220, dtype=np.uint8)
    cv2.fillConvexPoly(img, np.rint(QUAD).astype(np.int32), 30)
    cv2.circle(img, (270, 60), 25, 30, -1)  # round: not a quad
    cv2.rectangle(img, (250, 150), (310, 160), 30, -1)  # sliver: side ratio 1:6
    quads = find_quads(adaptive_threshold(img, 15), QuadFilter(12, 320, min_side_ratio=0.2))
    outer = [q for q in quads if np.abs(q.mean(axis=0) - QUAD.mean(axis=0)).max() < 3]
    assert outer, quads
    assert all(np.abs(q.mean(axis=0) - QUAD.mean(axis=0)).max() < 3 for q in quads)  # only the square
    # A solid square thresholds to a ring: its outer contour is the square's edge.
    q = max(outer, key=lambda c: float(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1).sum()))
    # Clockwise in the image (x right, y down): positive cross product.
    d1, d2 = q[1] - q[0], q[2] - q[0]
    assert d1[0] * d2[1] - d1[1] * d2[0] > 0
    err = np.min([np.abs(np.roll(q, k, axis=0) - QUAD).max() for k in range(4)])
    assert err < 2.0


def test_make_clockwise_reverses_counter_clockwise_quads() -> None:
    ccw = QUAD[[0, 3, 2, 1]][None]
    cw = make_clockwise(ccw)[0]
    assert np.allclose(cw, QUAD)


def test_square_to_quad_maps_unit_corners_onto_the_quad() -> None:
    hm = square_to_quad(QUAD[None])[0]
    unit = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    p = unit @ hm.T
    assert np.allclose(p[:, :2] / p[:, 2:], QUAD, atol=1e-9)


def test_otsu_splits_two_clusters() -> None:
    rng = np.random.default_rng(2)
    v = np.concatenate([rng.normal(40, 5, 20), rng.normal(200, 5, 16)]).astype(np.float32)[None]
    t = otsu_thresholds(v)[0]
    assert 60 < t < 180


@pytest.mark.parametrize("name", ["DICT_4X4_50", "DICT_6X6_250", "DICT_APRILTAG_36h11", "DICT_7X7_1000"])
def test_warp_and_bits_read_a_rendered_marker(name: str) -> None:
    d = load_dictionary(name, None)
    bits = marker_bits(d, 7)
    img = render_marker(bits, QUAD)
    cells = int(d.markerSize) + 2
    means = warp_cells(img, QUAD[None], cells)
    assert means.shape == (1, cells + 2, cells + 2)
    got, valid = read_bits(means)
    assert valid[0]
    assert np.array_equal(got[0, 1:-1, 1:-1], bits.astype(bool))
    assert border_errors(got)[0] == 0
    assert border_contrast(means)[0] > 0.8 * (WHITE - BLACK)
    # A plain grey patch holds nothing.
    flat = np.full_like(img, 128)
    _, valid_flat = read_bits(warp_cells(flat, QUAD[None], cells))
    assert not valid_flat[0]


def test_codebook_decodes_every_rotation_and_corrects_errors() -> None:
    d = load_dictionary("DICT_5X5_100", None)
    book = build_codebook(d)
    assert book.codes.shape == (100, 4) and book.max_correction_bits == int(d.maxCorrectionBits * 0.6)
    bits = marker_bits(d, 42).astype(bool)
    for r in range(4):
        ids, rot, dist = decode(book, np.rot90(bits, r)[None])
        assert (ids[0], rot[0], dist[0]) == (42, r, 0)
    noisy = bits.copy()
    noisy[0, 0] ^= True
    ids, _, dist = decode(book, noisy[None])
    assert book.max_correction_bits >= 1 and (ids[0], dist[0]) == (42, 1)
    # Far from every marker: rejected rather than forced onto the nearest.
    rng = np.random.default_rng(3)
    junk = rng.random((50, 5, 5)) > 0.5
    ids, _, dist = decode(book, junk)
    assert np.all((ids == -1) | (dist <= book.max_correction_bits))
    # Restricted to a board's ids, other markers are not accepted.
    board_book = build_codebook(d, [1, 2, 3])
    assert decode(board_book, bits[None])[0][0] == -1


def test_every_predefined_dictionary_decodes_its_own_markers() -> None:
    names = predefined_names()
    assert any("APRILTAG" in n for n in names) and "DICT_ARUCO_ORIGINAL" in names
    for name in names:
        d = load_dictionary(name, None)
        book = build_codebook(d)
        n = len(book.ids)
        sample = sorted({0, n // 2, n - 1})
        stack = np.stack([np.rot90(marker_bits(d, i).astype(bool), i % 4) for i in sample])
        ids, rot, _ = decode(book, stack)
        assert ids.tolist() == sample, name
        # The rotation found reproduces what was read (a symmetric marker may match twice).
        for k, i in enumerate(sample):
            assert np.array_equal(np.rot90(marker_bits(d, i).astype(bool), int(rot[k])), stack[k]), name


def test_custom_dictionary_file(tmp_path: Path) -> None:
    base = load_dictionary("DICT_4X4_50", None)
    lines = ["%YAML:1.0", "---", "nmarkers: 5", "markersize: 4", "maxCorrectionBits: 1"]
    for i in range(5):
        lines.append(f'marker_{i}: "{"".join(str(int(b)) for b in marker_bits(base, i + 10).ravel())}"')
    f = tmp_path / "custom.yml"
    f.write_text("\n".join(lines) + "\n")
    book = build_codebook(load_dictionary(None, f))
    assert len(book.ids) == 5
    ids, _, _ = decode(book, marker_bits(base, 13).astype(bool)[None])
    assert ids[0] == 3  # marker_3 of the file


def test_pack_bits_is_row_major_first_cell_lowest() -> None:
    b = np.zeros((4, 4), dtype=bool)
    b[0, 1] = True
    b[3, 3] = True
    assert int(pack_bits(b[None])[0]) == (1 << 1) | (1 << 15)


def test_order_corners_puts_the_markers_own_top_left_first() -> None:
    """A marker rendered turned by a quarter turn reads as np.rot90 of its bits; the corners
    then come back in the marker's own order."""
    d = load_dictionary("DICT_4X4_50", None)
    book = build_codebook(d)
    bits = marker_bits(d, 5)
    for k in range(4):
        # The marker's own corners TL, TR, BR, BL placed at QUAD rolled by k.
        own = np.roll(QUAD, -k, axis=0)
        img = render_marker(bits, own)
        means = warp_cells(img, QUAD[None], book.cells)  # QUAD's corner 0 is not the marker's TL
        got, _ = read_bits(means)
        ids, rot, _ = decode(book, got[:, 1:-1, 1:-1])
        assert ids[0] == 5
        assert np.allclose(order_corners(QUAD, int(rot[0])), own)


def test_remove_duplicates_keeps_outer_contours_and_embedded_markers() -> None:
    outer = QUAD
    inner = QUAD.mean(axis=0) + 0.85 * (QUAD - QUAD.mean(axis=0))  # inner contour of the ring
    embedded = QUAD.mean(axis=0) + 0.12 * (QUAD - QUAD.mean(axis=0))  # printed in a cell
    other = QUAD + np.array([150.0, 0.0])
    quads = np.stack([inner, outer, embedded, other])
    keep = remove_duplicates(np.array([1, 1, 9, 2]), quads)
    assert keep.tolist() == [1, 2, 3]
    # Between passes, the finer one (lower rank) wins.
    keep = remove_duplicates(np.array([1, 1]), np.stack([outer, outer * 1.001]), np.array([0, 1]))
    assert keep.tolist() == [0]


def test_edge_fit_corners_are_sub_pixel_accurate() -> None:
    img = render_marker(dict_bits("DICT_4X4_50", 0), QUAD)
    rng = np.random.default_rng(4)
    start = QUAD + rng.uniform(-1.2, 1.2, QUAD.shape)
    refined, ok = refine_quads(img, start[None], 6)
    assert ok[0]
    assert np.abs(refined[0] - QUAD).max() < 0.05
    assert np.abs(start - QUAD).max() > 0.5
    # A quad the fit cannot confirm (no edges there) comes back unchanged and flagged.
    flat = np.full_like(img, 200)
    same, ok_flat = refine_quads(flat, start[None], 6)
    assert not ok_flat[0] and np.array_equal(same[0], start)


def test_lens_lookup_matches_the_iterative_undistortion(configs: Path) -> None:
    cam = load_calibration(configs / "camera_1280x720.yaml")
    fast_ideal, fast_pixels = lookup_maps(cam)
    slow_ideal, _ = ideal_maps(cam)
    assert fast_ideal is not None and slow_ideal is not None and fast_pixels is not None
    pts = np.random.default_rng(5).uniform([0, 0], [1279, 719], (500, 2))
    assert np.abs(fast_ideal(pts) - slow_ideal(pts)).max() < 0.002
    assert np.abs(fast_pixels(fast_ideal(pts)) - pts).max() < 0.002


def test_confirm_markers_takes_only_the_right_id_the_right_way_round() -> None:
    name = "DICT_4X4_50"
    book = build_codebook(load_dictionary(name, None))
    img = render_marker(dict_bits(name, 7), QUAD)
    quads = np.stack([QUAD, QUAD, order_corners(QUAD, 1), QUAD + [60.0, 0.0]])
    ok, dist = confirm_markers(img, quads, np.array([7, 8, 7, 7]), book, 8.0, 5)
    # Right; another id; the right one a quarter turn off; half off the marker.
    assert ok.tolist() == [True, False, False, False]
    assert dist[0] == 0
    empty_ok, _ = confirm_markers(img, np.zeros((0, 4, 2)), np.zeros(0, dtype=np.int64), book, 8.0, 5)
    assert empty_ok.shape == (0,)
