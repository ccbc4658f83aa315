"""Tracking without a search: the board's markers confirmed where they are predicted to be.

Between two frames a landing board moves a few pixels. Thresholding, contours and decoding
(what a search costs) only re-find markers whose place and id are already known, so while the
board is tracked the OpenCV backend first tries a cheaper path, the way a video tracker does:

1. predict each marker's corners from the last two frames (constant velocity in the image);
2. fit the edges there (:func:`~landing_target.vision.corners.refine_quads`), with profiles
   long enough to cover the prediction's error;
3. read the marker's cells at the fitted corners and compare them with the id's own pattern.

Only when every marker found last frame passes all three is the result used; anything else (a
fit that failed or moved too far, a cell that reads wrong, a marker near the image's edge)
sends the frame to the normal search, so this path can lose speed, never markers. All
functions here are pure; pixels are image pixels (x right, y down), quads are 4x2 in OpenCV's
corner order (the marker's own top-left first, clockwise in the image).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8, MarkerDetection
from landing_target.vision.codebook import Codebook, decode
from landing_target.vision.corners import PointMap, refine_quads
from landing_target.vision.stages import (
    QuadFilter,
    adaptive_threshold,
    border_contrast,
    border_errors,
    find_quads,
    read_bits,
    sample_grid,
    threshold_window_px,
    unit_square_homographies,
    warp_cells,
)

BoolArray = npt.NDArray[np.bool_]
F32 = npt.NDArray[np.float32]

# Where in each cell the samples are taken (0..1 across the cell): four per cell, clear of the
# cell's edges, where blur mixes neighbouring cells.
_CELL_OFFSETS = (0.3, 0.7)


@dataclass(frozen=True)
class MarkerPatterns:
    """Each board marker's cells as printed: ``white`` is KxCxC (True = white), C = bits + 2,
    the black border ring included, rows from the marker's top (its corner 0 to corner 3)."""

    ids: tuple[int, ...]
    white: BoolArray
    samples: FloatArray  # 3xP unit-square sample points, see :func:`sample_points`

    @property
    def cells(self) -> int:
        return int(self.white.shape[1])

    def white_of(self, marker_ids: tuple[int, ...]) -> BoolArray:
        """The patterns of ``marker_ids``, every one of which must be known."""
        found = self.of(marker_ids)
        if found is None:
            raise KeyError(f"no pattern for some of {marker_ids}")
        return found

    def of(self, marker_ids: tuple[int, ...]) -> BoolArray | None:
        """The patterns of ``marker_ids`` in that order, None if one is not a board marker."""
        try:
            return self.white[[self.ids.index(i) for i in marker_ids]]
        except ValueError:
            return None


def marker_patterns(dictionary: cv2.aruco.Dictionary, ids: tuple[int, ...]) -> MarkerPatterns:
    """The printed pattern of every id in ``ids`` (drawn by OpenCV itself, one pixel per cell)."""
    cells = int(dictionary.markerSize) + 2
    n_total = int(dictionary.bytesList.shape[0])
    kept = tuple(i for i in ids if 0 <= i < n_total)
    white = np.zeros((len(kept), cells, cells), dtype=bool)
    for k, marker_id in enumerate(kept):
        white[k] = cv2.aruco.generateImageMarker(dictionary, marker_id, cells, borderBits=1) > 127
    return MarkerPatterns(kept, white, sample_points(cells))


def predict_quads(now_px: FloatArray, before_px: FloatArray | None) -> FloatArray:
    """Each marker's corners next frame if the board keeps its last frame-to-frame motion.

    ``now_px`` (Mx4x2) are this frame's markers; ``before_px`` (Kx4x2) the corners of some of
    them a frame earlier, paired point by point with ``now_px[:K]``'s (None or K = 0: no
    motion known). The motion is the similarity (scale, rotation, translation) that took
    those corners from the earlier frame to this one, applied once more: a descending camera
    sees the board grow by a constant factor per frame, which a constant pixel velocity would
    under-predict on large markers. What it leaves out (perspective change, acceleration) is
    what the caller's shift measurement and the edge fit's reach absorb.
    """
    if before_px is None or len(before_px) == 0:
        return now_px.copy()
    # As complex numbers a similarity is z -> a z + b: least squares in closed form.
    to_c = np.array([1.0, 1.0j])
    z0 = before_px.reshape(-1, 2) @ to_c
    z1 = now_px[: len(before_px)].reshape(-1, 2) @ to_c
    m0, m1 = z0.mean(), z1.mean()
    spread = float(np.sum(np.abs(z0 - m0) ** 2))
    if spread < 1e-9:
        return now_px.copy()
    a = np.sum((z1 - m1) * np.conj(z0 - m0)) / spread
    z = now_px.reshape(-1, 2) @ to_c
    nxt = a * z + (m1 - a * m0)
    return np.stack([nxt.real, nxt.imag], axis=-1).reshape(now_px.shape)


def markers_within_image(quads_px: FloatArray, width_px: int, height_px: int, margin_px: float) -> BoolArray:
    """Per quad (Mx4x2): whether all its corners lie ``margin_px`` or more inside the image. A
    marker at the edge may be leaving the view; its edges' profiles would read the image's
    replicated border."""
    lo_ok = (quads_px.min(axis=1) >= margin_px).all(axis=1)
    hi_ok = (quads_px.max(axis=1) <= [width_px - 1 - margin_px, height_px - 1 - margin_px]).all(axis=1)
    return np.asarray(lo_ok & hi_ok, dtype=bool)


def within_image(quads_px: FloatArray, width_px: int, height_px: int, margin_px: float) -> bool:
    """Whether every corner of every quad lies ``margin_px`` or more inside the image."""
    return bool(markers_within_image(quads_px, width_px, height_px, margin_px).all())


def sample_points(cells: int) -> FloatArray:
    """3xP homogeneous unit-square coordinates of every sample, cell by cell (row-major), the
    samples of one cell consecutive."""
    off = np.asarray(_CELL_OFFSETS)
    s = len(off)
    row, col, sv, su = np.meshgrid(np.arange(cells), np.arange(cells), np.arange(s), np.arange(s), indexing="ij")
    u = (col + off[su]) / cells
    v = (row + off[sv]) / cells
    return np.stack([u.ravel(), v.ravel(), np.ones(u.size)])


def cell_means(image: ImageU8, quads_px: FloatArray, cells: int, samples: FloatArray | None = None) -> FloatArray:
    """MxCxC mean grey level of every cell of every quad (C = ``cells``, the quad spanning all
    of them), sampled through each quad's homography by one ``cv2.remap``. ``samples`` is
    :func:`sample_points` of ``cells``, when the caller keeps it."""
    m = len(quads_px)
    pts = sample_points(cells) if samples is None else samples
    img = unit_square_homographies(np.asarray(quads_px, dtype=np.float64)) @ pts  # M x 3 x P
    w = img[:, 2, :]
    w = np.where(np.abs(w) < 1e-9, 1e-9, w)
    mapx = (img[:, 0, :] / w).astype(np.float32)
    mapy = (img[:, 1, :] / w).astype(np.float32)
    vals = cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    per_cell = len(_CELL_OFFSETS) ** 2
    means = np.asarray(vals, dtype=np.float64).reshape(m, cells, cells, per_cell).mean(axis=3)
    return np.asarray(means, dtype=np.float64)


def confirm_patterns(
    image: ImageU8,
    quads_px: FloatArray,
    white: BoolArray,
    min_contrast: float,
    max_wrong_cells: int,
    samples: FloatArray | None = None,
) -> tuple[BoolArray, npt.NDArray[np.int64]]:
    """Which quads show their expected pattern (``white``, MxCxC) the right way round, and how
    many cells of each read wrong.

    Each quad is judged by its own levels: the threshold is halfway between the means of the
    cells that should be black and of those that should be white, and those means must differ
    by ``min_contrast`` grey levels (a quad on plain floor, or half off its marker, does not).
    """
    means = cell_means(image, quads_px, white.shape[1], samples)
    m = len(means)
    flat = means.reshape(m, -1)
    expect = white.reshape(m, -1)
    n_white = np.maximum(expect.sum(axis=1), 1)
    n_black = np.maximum((~expect).sum(axis=1), 1)
    mean_white = np.where(expect, flat, 0.0).sum(axis=1) / n_white
    mean_black = np.where(expect, 0.0, flat).sum(axis=1) / n_black
    threshold = 0.5 * (mean_white + mean_black)
    wrong = ((flat > threshold[:, None]) != expect).sum(axis=1)
    ok = (mean_white - mean_black >= min_contrast) & (wrong <= max_wrong_cells)
    return np.asarray(ok, dtype=bool), np.asarray(wrong, dtype=np.int64)


@dataclass(frozen=True)
class Region:
    """A search window in image pixels: columns x0..x1-1, rows y0..y1-1."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def area_px(self) -> int:
        return max(0, self.x1 - self.x0) * max(0, self.y1 - self.y0)


def image_shift(
    before: ImageU8, after: ImageU8, box: Region, guess_px: tuple[int, int], search_px: int
) -> tuple[float, float, float] | None:
    """How far (dx, dy, px) the content of ``box`` in ``before`` moved in ``after``, searched
    within ``search_px`` of ``guess_px``, and the lower of the two peak correlations (-1..1);
    None when the box is too small or the search leaves the image.

    The box's column and row sums are matched by normalised cross-correlation, one axis at a
    time, the peak refined by a parabola: a few whole-array operations, where a 2-D phase
    correlation costs several times more. The board's growth between frames is symmetric about
    its centre, so it widens the peak without moving it.
    """
    h, w = after.shape[:2]
    gx, gy = guess_px
    s = search_px
    # The part of the box whose every searched position lies in the image (the board may be
    # partly out of view).
    x0, y0 = max(box.x0, s - gx, 0), max(box.y0, s - gy, 0)
    x1, y1 = min(box.x1, w - gx - s, before.shape[1]), min(box.y1, h - gy - s, before.shape[0])
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    patch = before[y0:y1, x0:x1]
    cols_b = _sums(patch, 0)
    rows_b = _sums(patch, 1)
    # For the column sums, the rows the board is guessed to cover now (and vice versa).
    wide = after[y0 + gy : y1 + gy, x0 + gx - s : x1 + gx + s]
    tall = after[y0 + gy - s : y1 + gy + s, x0 + gx : x1 + gx]
    cols_a = _sums(wide, 0)
    rows_a = _sums(tall, 1)
    dx, cx = _best_shift(cols_b, cols_a)
    dy, cy = _best_shift(rows_b, rows_a)
    return gx - s + dx, gy - s + dy, min(cx, cy)


def _sums(image: ImageU8, axis: int) -> F32:
    """Column (axis 0) or row (axis 1) sums of an image, as one row."""
    return np.asarray(cv2.reduce(image, axis, cv2.REDUCE_SUM, dtype=cv2.CV_32F), dtype=np.float32).reshape(1, -1)


def _best_shift(ref: F32, seq: F32) -> tuple[float, float]:
    """Offset (sub-sample) of the row ``ref`` within the longer row ``seq`` by normalised
    cross-correlation (means removed: OpenCV's TM_CCOEFF_NORMED), and the peak's correlation."""
    ncc = np.asarray(cv2.matchTemplate(seq, ref, cv2.TM_CCOEFF_NORMED), dtype=np.float64).ravel()
    k = int(np.argmax(ncc))
    if k == 0 or k == len(ncc) - 1:
        # The best match at the end of the search: the true one may lie beyond it.
        return float(k), -1.0
    a, b, c = float(ncc[k - 1]), float(ncc[k]), float(ncc[k + 1])
    curv = a - 2.0 * b + c
    frac = min(max(0.5 * (a - c) / curv, -0.5), 0.5) if curv < 0.0 else 0.0
    return k + frac, b


# --- What no tracked path may lose -------------------------------------------------------------
#
# The window and corners paths only look where the board was. A marker elsewhere (after a jump,
# sliding in at the image's edge, a nested pad's inner marker growing readable, a foreign id)
# would wait for the next full search. So every tracked frame is also scanned, cheaply, for
# markers it did not report: one decimated threshold pass over the whole image, its quads read
# at full resolution against the whole dictionary. Any marker read there that no path reported
# sends the frame to a full search. The board's geometry plays no part, so a board printed
# differently from its config (or not described at all) is covered as well as a real pad.

# The smallest marker (side, full-resolution px) the scan is sure to see; a full search rarely
# reads smaller ones. The scan's decimation keeps it at least SCAN_MIN_SIDE_DECIMATED_PX.
SCAN_MIN_SIDE_PX = 12.0
SCAN_MIN_SIDE_DECIMATED_PX = 6.0
SCAN_MAX_DECIMATION = 2
SCAN_MIN_DECIMATED_FRAME_PX = 300
# A scanned marker is one a path reported when a reported marker of its id has its centre
# within this fraction of its side.
SCAN_SAME_MARKER = 0.5
# Corners of every path end with the same edge fit (SETTLE_*), so they agree whichever path
# started them; a tracked path's corners must already sit where that fit puts them (within
# SETTLED_PX), or the frame is searched.
SETTLE_REACH_PX = 3.0
SETTLE_MAX_SHIFT_PX = 1.0
SETTLED_PX = 0.2
SETTLE_AGAIN_CELL_PX = 4.0


def settle_quads(
    image: ImageU8,
    quads_px: FloatArray,
    cells: int,
    to_ideal: PointMap | None,
    to_pixels: PointMap | None,
) -> tuple[FloatArray, BoolArray, FloatArray]:
    """The common last edge fit of every path: (Mx4x2 corners, fitted, how far each moved, px).

    Every backend and path runs its corners through this, so that the corners a marker gets do
    not depend on which path found it (a tracked fit starts from a prediction, a search's from
    a contour, and on a soft marker the two can settle half a pixel apart)."""
    q = np.asarray(quads_px, dtype=np.float64).reshape(-1, 4, 2)
    out, ok = refine_quads(image, q, cells, to_ideal, to_pixels, SETTLE_MAX_SHIFT_PX, SETTLE_REACH_PX)
    moved = np.abs(out - q).max(axis=(1, 2)) if len(q) else np.zeros(0)
    return out, ok, np.asarray(moved, dtype=np.float64)


def settled_where_searches_end(
    image: ImageU8,
    quads_px: FloatArray,
    cells: int,
    to_ideal: PointMap | None,
    to_pixels: PointMap | None,
) -> tuple[FloatArray, BoolArray]:
    """A tracked path's corners run through the common last fit (:func:`settle_quads`), and
    whether each already sat where it puts them: moved at most SETTLED_PX, at once or after a
    second pass (a prediction's fit can stop a few tenths short of where the fit settles)."""
    quads, ok, moved = settle_quads(image, quads_px, cells, to_ideal, to_pixels)
    # Only markers with cells of SETTLE_AGAIN_CELL_PX or more: on smaller ones the fit's short
    # profiles settle less surely, and a second pass ends elsewhere than a search's.
    side = np.linalg.norm(quads - quads[:, [1, 2, 3, 0]], axis=2).min(axis=1)
    again = np.flatnonzero(ok & (moved > SETTLED_PX) & (side >= SETTLE_AGAIN_CELL_PX * cells))
    ok &= (moved <= SETTLED_PX) | (side >= SETTLE_AGAIN_CELL_PX * cells)
    if len(again):
        q2, ok2, moved2 = settle_quads(image, quads[again], cells, to_ideal, to_pixels)
        quads[again] = q2
        ok[again] = ok2 & (moved2 <= SETTLED_PX)
    return quads, ok


# The scan is gated by an image-change test: a scan that read nothing unreported in a part of
# the image (or a full search that covered it) leaves that part's decimated pixels as its
# reference, and later frames scan only the tiles (SCAN_TILE_PX square, full resolution) whose
# mean absolute difference from that reference exceeds SCAN_CHANGE_GREY, one tile around them,
# and where a marker reported in the previous frame is no longer reported. An unchanged tile
# would be read the same again: nothing there that the last scan or search did not account for.
# A new marker, one sliding in, a jump, a change of light or a camera that moves over texture
# all change the tiles they touch, so the test costs speed there, never markers. A marker of
# SCAN_MIN_SIDE_PX covers more than half a tile, so even one whose border contrasts by the
# scan's minimum (SCAN_MIN_CONTRAST) with what it covered changes its tile by more than the
# threshold; sensor noise (sigma 3 grey levels) changes a tile's mean by about 0.4.
SCAN_TILE_PX = 16
SCAN_CHANGE_GREY = 2.5
# When more than this fraction of the tiles is to be scanned, the whole image is (one pass
# costs less than many crops).
SCAN_WHOLE_FRACTION = 0.5


@dataclass
class MarkerScan:
    """The scan for markers the tracked paths did not report (see above).

    ``book`` is what a full search decodes against (the whole dictionary, or the board's ids
    for a backend that decodes only those). A marker the scan read that the full search it
    caused did not confirm is passed over at that place (within a side of it) until the next
    full search not caused by the scan: a scan sees a little more than a search in some
    places, and must not make every frame a full one.
    """

    book: Codebook
    # The largest threshold window (full-resolution px) of a full search, also scanned with
    # (0: only the smallest marker's). The native backend's search thresholds with windows
    # sized to its markers, so its scan keeps to one.
    large_window_px: int = 0
    # Whether a full search has seen markers touching at their corners (a chessboard-like
    # layout): only then are dark blobs thinned apart, which costs about a third of the scan.
    touching: bool = False
    ignored: list[tuple[int, float, float, float]] = field(default_factory=list)  # id, x, y, side
    last_found: list[tuple[int, float, float, float]] = field(default_factory=list)
    # Per entry of last_found: half the larger side of its bounding box (px), what a search
    # about it must cover (an oblique marker is much longer than its shortest side).
    last_found_reach: list[float] = field(default_factory=list)
    # The change gate's state: the decimated reference image, this frame's decimated image and
    # the tiles scanned in it, the boxes (x0, y0, x1, y1, full-resolution px) of the markers
    # reported in the previous frame, and how many tiles the last scan covered (for tests and
    # the benchmark).
    _ref: npt.NDArray[np.uint8] | None = None
    _small: npt.NDArray[np.uint8] | None = None
    _scanned: BoolArray | None = None
    _last_boxes: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    last_scanned_fraction: float = 1.0
    _factor: int = 1

    def __post_init__(self) -> None:
        self._grid = sample_grid(self.book.cells)

    def forget(self) -> None:
        """Drop the change gate's reference (after a gap, a reset): the next scan is whole."""
        self._ref = None
        self._last_boxes = np.zeros((0, 4))

    def unreported(self, image: ImageU8, reported: tuple[MarkerDetection, ...]) -> list[int]:
        """Ids read in ``image`` that no marker of ``reported`` accounts for (none: the
        tracked result stands)."""
        ids, quads = self.scan(image, reported)
        self.last_found = []
        self.last_found_reach = []
        centre = quads.mean(axis=1) if len(ids) else np.zeros((0, 2))
        side = np.linalg.norm(quads - quads[:, [1, 2, 3, 0]], axis=2).min(axis=1) if len(ids) else np.zeros(0)
        for k, marker_id in enumerate(ids.tolist()):
            x, y, s = float(centre[k, 0]), float(centre[k, 1]), float(side[k])
            if any(i == marker_id and math.hypot(x - ix, y - iy) <= max(s, si) for i, ix, iy, si in self.ignored):
                continue
            near = [
                d for d in reported
                if d.marker_id == marker_id
                and math.hypot(*(d.corners_px.mean(axis=0) - centre[k]).tolist()) <= SCAN_SAME_MARKER * s
            ]
            if not near:
                self.last_found.append((int(marker_id), x, y, s))
                self.last_found_reach.append(float((quads[k].max(axis=0) - quads[k].min(axis=0)).max()) / 2.0)
        if not self.last_found:
            # Nothing unaccounted for: the tiles scanned become the reference, and what was
            # reported is what the next frame must still report.
            self._adopt(self._scanned)
            self._last_boxes = _boxes(reported)
        return [f[0] for f in self.last_found]

    def searched(self, image: ImageU8, found: tuple[MarkerDetection, ...], scheduled: bool) -> None:
        """After a full search: forget what was passed over (a scheduled or lost-board search),
        or pass over what the scan read, at its place, that this search (which the scan caused)
        did not find there. The search covered the whole image: all of it becomes the change
        gate's reference."""
        self.touching = self.touching or _touching(found)
        if scheduled:
            self.ignored.clear()
        else:
            for f in self.last_found:
                marker_id, x, y, s = f
                if not any(
                    d.marker_id == marker_id and math.hypot(*(d.corners_px.mean(axis=0) - (x, y)).tolist()) <= s
                    for d in found
                ):
                    self.ignored.append(f)
        self.last_found = []
        self._small, self._factor = self._decimated(image)
        self._adopt(None)
        self._last_boxes = _boxes(found)

    def searched_patches(self, found: tuple[MarkerDetection, ...]) -> None:
        """After a search about each marker the scan read (not a full one): what it did not
        confirm there is passed over at that place, as after a full search the scan caused,
        and the tiles scanned become the change gate's reference (everything read in them is
        now accounted for)."""
        for f in self.last_found:
            marker_id, x, y, s = f
            if not any(
                d.marker_id == marker_id and math.hypot(*(d.corners_px.mean(axis=0) - (x, y)).tolist()) <= s
                for d in found
            ):
                self.ignored.append(f)
        self.last_found = []
        self._adopt(self._scanned)
        self._last_boxes = _boxes(found)

    def _decimated(self, image: ImageU8) -> tuple[npt.NDArray[np.uint8], int]:
        h, w = image.shape[:2]
        factor = 1
        # Frames up to VGA are scanned whole: cheap there, and their markers are small.
        while (
            factor * 2 <= SCAN_MAX_DECIMATION
            and min(h, w) // (factor * 2) >= SCAN_MIN_DECIMATED_FRAME_PX
            and SCAN_MIN_SIDE_PX / (factor * 2) >= SCAN_MIN_SIDE_DECIMATED_PX
        ):
            factor *= 2
        if factor == 1:
            return np.asarray(image, np.uint8), 1
        return np.asarray(cv2.resize(image, (w // factor, h // factor), interpolation=cv2.INTER_AREA), np.uint8), factor

    def _adopt(self, tiles: BoolArray | None) -> None:
        """This frame's decimated pixels become the reference in ``tiles`` (None: everywhere)."""
        small = self._small
        if small is None:
            return
        if tiles is None or self._ref is None or self._ref.shape != small.shape:
            self._ref = small.copy()
            return
        h, w = small.shape
        tile = self._tile
        mask = np.repeat(np.repeat(tiles, tile, axis=0), tile, axis=1)[:h, :w]
        np.copyto(self._ref, small, where=mask)

    def _to_scan(
        self, small: npt.NDArray[np.uint8], factor: int, reported: tuple[MarkerDetection, ...]
    ) -> BoolArray | None:
        """The tiles to scan (rows x columns of the decimated image's tiles), None for all."""
        ref = self._ref
        if ref is None or ref.shape != small.shape:
            return None
        tile = self._tile
        h, w = small.shape
        rows, cols = -(-h // tile), -(-w // tile)
        diff = cv2.absdiff(small, ref)
        if rows * tile != h or cols * tile != w:
            diff = cv2.copyMakeBorder(diff, 0, rows * tile - h, 0, cols * tile - w, cv2.BORDER_REPLICATE)
        means = cv2.resize(diff, (cols, rows), interpolation=cv2.INTER_AREA)
        dirty = np.asarray(means > SCAN_CHANGE_GREY, dtype=np.uint8)
        # Markers reported last frame that no path reports now: look again where they were.
        now = _boxes(reported)
        for x0, y0, x1, y1 in self._last_boxes:
            cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            if len(now) and bool(((now[:, 0] <= cx) & (now[:, 2] >= cx) & (now[:, 1] <= cy) & (now[:, 3] >= cy)).any()):
                continue
            c0, r0 = int(max(x0, 0) / factor) // tile, int(max(y0, 0) / factor) // tile
            c1, r1 = int(max(x1, 0) / factor) // tile, int(max(y1, 0) / factor) // tile
            dirty[min(r0, rows - 1) : min(r1, rows - 1) + 1, min(c0, cols - 1) : min(c1, cols - 1) + 1] = 1
        dirty = np.asarray(cv2.dilate(dirty, np.ones((3, 3), np.uint8)), dtype=np.uint8)
        return np.asarray(dirty > 0, dtype=bool)

    @property
    def _tile(self) -> int:
        return max(SCAN_TILE_PX // self._factor, 1)

    def scan(
        self, image: ImageU8, reported: tuple[MarkerDetection, ...] = ()
    ) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """Markers read in one decimated threshold pass over the parts of the image that changed
        (see SCAN_TILE_PX): ids and full-resolution corners (clockwise, in no particular
        corner order). Quads that are one of ``reported`` (about its centre and size) are not
        read: that marker is known."""
        small, factor = self._decimated(image)
        self._small, self._factor = small, factor
        tiles = self._to_scan(small, factor, reported)
        sh, sw = small.shape[:2]
        regions: list[tuple[int, int, int, int]] = []
        if tiles is None or tiles.mean() > SCAN_WHOLE_FRACTION:
            regions = [(0, 0, sw, sh)]
            tiles = None
            self.last_scanned_fraction = 1.0
        else:
            self.last_scanned_fraction = float(tiles.mean())
            n, _, stats, _ = cv2.connectedComponentsWithStats(tiles.astype(np.uint8), connectivity=8)
            tile = self._tile
            for x, y, cw, ch, _area in stats[1:n].tolist():
                regions.append((x * tile, y * tile, min((x + cw) * tile, sw), min((y + ch) * tile, sh)))
        self._scanned = tiles
        side = SCAN_MIN_SIDE_PX / factor
        # The window for the smallest marker, and where markers touch (a chessboard-like
        # layout) also the largest a full search uses (decimated): with only a small window a
        # chessboard's touching squares break up into parts that are no quads (6 of the 18
        # markers of aruco1_chessboard read, against 18 with both).
        windows = {threshold_window_px(side, self.book.cells)}
        if self.large_window_px and self.touching:
            windows.add(max(3, (self.large_window_px // factor) | 1))
        known = np.stack([d.corners_px for d in reported]) if reported else np.zeros((0, 4, 2))
        candidates: list[FloatArray] = [np.zeros((0, 4, 2))]
        for x0, y0, x1, y1 in regions:
            crop = small[y0:y1, x0:x1]
            for window in sorted(windows):
                candidates.extend(self._quads_in(crop, (x0, y0), side, float(max(sh, sw)), window, known, factor))
        quads = np.concatenate(candidates)
        if len(quads) == 0:
            return np.zeros(0, dtype=np.int64), quads
        quads = (quads + 0.5) * factor - 0.5
        if reported:
            quads = quads[~_same_as(quads, known)]
        means = warp_cells(image, quads, self.book.cells, grid=self._grid)
        bits, valid = read_bits(means)
        ok = valid & (border_contrast(means) >= SCAN_MIN_CONTRAST)
        ok &= border_errors(bits) <= int(0.35 * self.book.marker_size**2)
        ids, _, _ = decode(self.book, bits[ok][:, 1:-1, 1:-1])
        found = ids >= 0
        return ids[found], quads[ok][found]

    def _quads_in(
        self,
        crop: npt.NDArray[np.uint8],
        offset: tuple[int, int],
        side: float,
        max_side: float,
        window: int,
        known: FloatArray,
        factor: int,
    ) -> list[FloatArray]:
        """Candidate quads in one region of the decimated image (its pixels, offset added)."""
        if min(crop.shape[:2]) < 3:
            return []
        binary = adaptive_threshold(crop, window)
        quad_filter = QuadFilter(side, max_side, 0.2, 0.03, 1.0)
        blobs: list[tuple[int, int, int, int]] = []
        ox, oy = offset
        candidates = [find_quads(binary, quad_filter, blobs) + [ox, oy]]
        # Markers that touch at their corners (a chessboard-like layout, ChArUco's squares)
        # are one dark blob that is no quad: thinned by about two full-resolution pixels, it
        # comes apart into its markers.
        bh, bw = binary.shape[:2]
        known_lo = (known.min(axis=1) + 0.5) / factor - 0.5 - 2.0 - [ox, oy]  # this crop's px, with a margin
        known_hi = (known.max(axis=1) + 0.5) / factor - 0.5 + 2.0 - [ox, oy]
        for x, y, rw, rh in blobs if self.touching else ():
            # Two markers touching at a corner span two sides each way; a blob inside a known
            # marker is its own cells.
            if min(rw, rh) < 2.0 * side or (
                (known_lo[:, 0] <= x) & (known_lo[:, 1] <= y) & (known_hi[:, 0] >= x + rw) & (known_hi[:, 1] >= y + rh)
            ).any():
                continue
            x0, y0, x1, y1 = max(x - 2, 0), max(y - 2, 0), min(x + rw + 2, bw), min(y + rh + 2, bh)
            thin = np.asarray(cv2.erode(binary[y0:y1, x0:x1], _CROSS, iterations=3 - factor), dtype=np.uint8)
            parts = find_quads(thin, replace(quad_filter, min_border_px=0.0))
            if len(parts):
                candidates.append(parts + [x0 + ox, y0 + oy])
        return candidates


def _boxes(found: tuple[MarkerDetection, ...]) -> FloatArray:
    """Each marker's bounding box, Mx4 (x0, y0, x1, y1), full-resolution px."""
    if not found:
        return np.zeros((0, 4))
    c = np.stack([d.corners_px for d in found])
    return np.concatenate([c.min(axis=1), c.max(axis=1)], axis=1)


SCAN_MIN_CONTRAST = 8.0


def _touching(found: tuple[MarkerDetection, ...]) -> bool:
    """Whether two of ``found`` have corners within a fifth of a side of each other."""
    if len(found) < 2:
        return False
    corners = np.stack([d.corners_px for d in found])  # M x 4 x 2
    side = np.linalg.norm(corners - corners[:, [1, 2, 3, 0]], axis=2).mean(axis=1)
    pts = corners.reshape(-1, 2)
    owner = np.repeat(np.arange(len(found)), 4)
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    near = (dist <= 0.2 * np.minimum(side[owner][:, None], side[owner][None, :])) & (owner[:, None] != owner[None, :])
    return bool(near.any())


def _same_as(quads: FloatArray, known: FloatArray) -> BoolArray:
    """Per quad (Qx4x2): whether it is one of ``known`` (Mx4x2): centres within a quarter of
    its side, sides within 30 %. A marker nested in a known one is much smaller: not the same."""
    c = quads.mean(axis=1)
    side = np.linalg.norm(quads - quads[:, [1, 2, 3, 0]], axis=2).mean(axis=1)
    kc = known.mean(axis=1)
    kside = np.linalg.norm(known - known[:, [1, 2, 3, 0]], axis=2).mean(axis=1)
    dist = np.linalg.norm(c[:, None, :] - kc[None, :, :], axis=2)
    ratio = side[:, None] / np.maximum(kside[None, :], 1e-9)
    same = (dist <= 0.25 * side[:, None]) & (ratio > 0.7) & (ratio < 1.0 / 0.7)
    return np.asarray(same.any(axis=1), dtype=bool)
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
