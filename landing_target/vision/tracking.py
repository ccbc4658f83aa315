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


# Where the scan looks. A whole scan, then in each following frame only: where the last scan
# saw anything like a marker (a quad no reported marker explains, or a contour of a marker's
# size outside the reported markers; read or not: on real footage a marker that fails to read
# in one frame reads in the next with hardly a change), where a marker reported in the
# previous frame is no longer reported, and the image's border (a marker coming into view),
# one tile (SCAN_TILE_PX, full resolution) around each, all moved as the reported markers
# moved since (a homography fitted to their corners). Everywhere else that scan saw nothing
# like a marker: a marker there now must have come in from elsewhere (through the border or
# from a place that is scanned) or have been too small or too blurred to be a shape at all.
# For those, and whenever that motion is not known (no marker in both frames, a corner more
# than SCAN_MOTION_MAX_RESIDUAL_PX from where it puts it: the scene is not one plane, a jump),
# the scan is whole again: at least every SCAN_WHOLE_EVERY frames, a full search's cost spread
# over them.
SCAN_TILE_PX = 16
SCAN_MOTION_MAX_RESIDUAL_PX = 1.5
SCAN_WHOLE_EVERY = 3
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
    # Where the next scan looks (see SCAN_WHOLE_EVERY): this frame's decimated image; the
    # boxes (x0, y0, x1, y1, full-resolution px) of the markers reported in the frame the state
    # was brought up to, and of what looked like markers in the last scan (None: not known,
    # the next scan is whole); those markers' corners (id -> 4x2: how the image moved since);
    # that frame's image (identity only: the motion is applied once per frame however often it
    # is scanned); frames since the last whole scan; and how much of the image the last scan
    # covered (for tests and the benchmark).
    _small: npt.NDArray[np.uint8] | None = None
    _last_boxes: FloatArray = field(default_factory=lambda: np.zeros((0, 4)))
    _hot: FloatArray | None = None
    _hot_boxes: list[FloatArray] = field(default_factory=list)
    _ref_quads: dict[int, FloatArray] = field(default_factory=dict)
    _ref_frame: object = None
    _since_whole: int = 0
    last_scanned_fraction: float = 1.0
    _factor: int = 1

    def __post_init__(self) -> None:
        self._grid = sample_grid(self.book.cells)

    def forget(self) -> None:
        """Drop what the last frames said (after a gap, a reset): the next scan is whole."""
        self._last_boxes = np.zeros((0, 4))
        self._ref_quads = {}
        self._ref_frame = None
        self._hot = None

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
            # Nothing unaccounted for: what was reported is what the next frame must still
            # report, and what tells the next scan how the image moved.
            self._keep_reported(reported)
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
        self._since_whole = 0
        # A search leaves no candidates behind: what looks like a marker is not known.
        self._hot = None
        self._ref_frame = image
        self._keep_reported(found)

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
        self._keep_reported(found)

    def _keep_reported(self, found: tuple[MarkerDetection, ...]) -> None:
        """What this frame reported: where the next frame's scan looks for vanished markers,
        and what tells it how the image moved."""
        self._last_boxes = _boxes(found)
        ids = [d.marker_id for d in found]
        # An id reported twice cannot say which of the two moved where.
        self._ref_quads = {d.marker_id: d.corners_px for d in found if ids.count(d.marker_id) == 1}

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

    def _follow_motion(self, image: ImageU8, reported: tuple[MarkerDetection, ...]) -> bool:
        """Move the boxes kept from the frame the state was brought up to as the image moved
        since (once per frame); False when that motion is not known."""
        if image is self._ref_frame:
            return True
        self._ref_frame = image
        motion = _motion(self._ref_quads, reported)
        if motion is None:
            return False
        for name in ("_last_boxes", "_hot"):
            boxes = getattr(self, name)
            if boxes is None or not len(boxes):
                continue
            x0, y0, x1, y1 = boxes.T
            box = np.stack([np.stack(c, axis=1) for c in ((x0, y0), (x1, y0), (x0, y1), (x1, y1))], axis=1)
            z = cv2.perspectiveTransform(box.reshape(-1, 1, 2), motion).reshape(-1, 4, 2)
            setattr(self, name, np.concatenate([z.min(axis=1), z.max(axis=1)], axis=1))
        return True

    @property
    def _grid_shape(self) -> tuple[int, int]:
        """Rows and columns of tiles over the scanned (decimated) image."""
        small = self._small
        assert small is not None
        tile = self._tile
        return -(-small.shape[0] // tile), -(-small.shape[1] // tile)

    def _to_scan(self, image: ImageU8, factor: int, reported: tuple[MarkerDetection, ...]) -> BoolArray | None:
        """The tiles to scan (rows x columns of the decimated image's tiles), None for all."""
        if image is not self._ref_frame:
            self._since_whole += 1
        moved = self._follow_motion(image, reported)
        if not moved or self._hot is None or self._since_whole >= SCAN_WHOLE_EVERY:
            return None
        rows, cols = self._grid_shape
        dirty = np.zeros((rows, cols), dtype=np.uint8)
        # The image's border: a marker coming into view.
        dirty[[0, -1], :] = 1
        dirty[:, [0, -1]] = 1
        span = float(self._tile * factor)

        def mark(boxes: FloatArray) -> None:
            # Every box's tiles at once: +1/-1 at its corners of a (rows+1)x(cols+1) array,
            # summed along both axes, is the count of boxes over each tile.
            if not len(boxes):
                return
            lo = np.clip((boxes[:, :2] // span).astype(np.int64), 0, [cols - 1, rows - 1])
            hi = np.clip((boxes[:, 2:] // span).astype(np.int64), 0, [cols - 1, rows - 1]) + 1
            count = np.zeros((rows + 1, cols + 1), dtype=np.int32)
            np.add.at(count, (lo[:, 1], lo[:, 0]), 1)
            np.add.at(count, (lo[:, 1], hi[:, 0]), -1)
            np.add.at(count, (hi[:, 1], lo[:, 0]), -1)
            np.add.at(count, (hi[:, 1], hi[:, 0]), 1)
            dirty[count.cumsum(axis=0).cumsum(axis=1)[:rows, :cols] > 0] = 1

        # What looked like a marker in the last scan, moved with the image.
        mark(self._hot)
        # Markers reported last frame that no path reports now: look again where they are.
        now = _boxes(reported)
        if len(self._last_boxes):
            cx = 0.5 * (self._last_boxes[:, 0] + self._last_boxes[:, 2])
            cy = 0.5 * (self._last_boxes[:, 1] + self._last_boxes[:, 3])
            covered = (
                (now[None, :, 0] <= cx[:, None]) & (now[None, :, 2] >= cx[:, None])
                & (now[None, :, 1] <= cy[:, None]) & (now[None, :, 3] >= cy[:, None])
            ).any(axis=1)
            mark(self._last_boxes[~covered])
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
        tiles = self._to_scan(image, factor, reported)
        sh, sw = small.shape[:2]
        regions: list[tuple[int, int, int, int]] = []
        if tiles is None or tiles.mean() > SCAN_WHOLE_FRACTION:
            regions = [(0, 0, sw, sh)]
            tiles = None
            self._since_whole = 0
            self.last_scanned_fraction = 1.0
        else:
            self.last_scanned_fraction = float(tiles.mean())
            n, _, stats, _ = cv2.connectedComponentsWithStats(tiles.astype(np.uint8), connectivity=8)
            tile = self._tile
            for x, y, cw, ch, _area in stats[1:n].tolist():
                regions.append((x * tile, y * tile, min((x + cw) * tile, sw), min((y + ch) * tile, sh)))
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
        quads = (quads + 0.5) * factor - 0.5
        if reported and len(quads):
            quads = quads[~_same_as(quads, known)]
        self._mark_hot(quads)
        if len(quads) == 0:
            return np.zeros(0, dtype=np.int64), quads
        means = warp_cells(image, quads, self.book.cells, grid=self._grid)
        bits, valid = read_bits(means)
        ok = valid & (border_contrast(means) >= SCAN_MIN_CONTRAST)
        ok &= border_errors(bits) <= int(0.35 * self.book.marker_size**2)
        ids, _, _ = decode(self.book, bits[ok][:, 1:-1, 1:-1])
        found = ids >= 0
        return ids[found], quads[ok][found]

    def _mark_hot(self, quads: FloatArray) -> None:
        """Keep the boxes of the quads no reported marker explains (``quads``, full-resolution
        px) and of other shapes of a marker's size outside the reported markers: read or not,
        they may be markers, and on real footage a marker that failed to read (or to be a
        quad) in one frame reads in the next with hardly a change. Those places are scanned in
        every frame. Everything else this scan looked at held nothing like a marker."""
        boxes = list(self._hot_boxes)
        self._hot_boxes = []
        if len(quads):
            boxes.append(np.concatenate([quads.min(axis=1), quads.max(axis=1)], axis=1))
        self._hot = np.concatenate(boxes) if boxes else np.zeros((0, 4))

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
        shapes: list[tuple[int, int, int, int]] = []
        ox, oy = offset
        candidates = [find_quads(binary, quad_filter, blobs, shapes) + [ox, oy]]
        # Markers that touch at their corners (a chessboard-like layout, ChArUco's squares)
        # are one dark blob that is no quad: thinned by about two full-resolution pixels, it
        # comes apart into its markers.
        bh, bw = binary.shape[:2]
        known_lo = (known.min(axis=1) + 0.5) / factor - 0.5 - 2.0 - [ox, oy]  # this crop's px, with a margin
        known_hi = (known.max(axis=1) + 0.5) / factor - 0.5 + 2.0 - [ox, oy]
        if shapes:
            # Marker-sized shapes that are no quads, outside the known markers: see _mark_hot.
            box = np.asarray(shapes, dtype=np.float64)
            lo, hi = box[:, :2], box[:, :2] + box[:, 2:]
            inside = (
                (known_lo[None, :, :] <= lo[:, None, :]) & (known_hi[None, :, :] >= hi[:, None, :])
            ).all(axis=2).any(axis=1)
            if (~inside).any():
                at = np.concatenate([lo[~inside], hi[~inside]], axis=1) + [ox, oy, ox, oy]
                self._hot_boxes.append((at + 0.5) * factor - 0.5)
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


def _motion(before: dict[int, FloatArray], now: tuple[MarkerDetection, ...]) -> FloatArray | None:
    """How the image moved: the 3x3 homography that takes the corners of the markers in
    ``before`` to those of the same ids in ``now`` (a similarity when only one marker is in
    both: four corners would fit any homography exactly); None when no id is in both once, or
    a corner lies further than SCAN_MOTION_MAX_RESIDUAL_PX from where the motion puts it (the
    scene is not one plane)."""
    ids = [d.marker_id for d in now]
    pairs = [(before[d.marker_id], d.corners_px) for d in now if d.marker_id in before and ids.count(d.marker_id) == 1]
    if not pairs:
        return None
    p0 = np.concatenate([p for p, _ in pairs]).astype(np.float64)
    p1 = np.concatenate([q for _, q in pairs]).astype(np.float64)
    spread0 = float(np.sum((p0 - p0.mean(axis=0)) ** 2))
    if spread0 < 1e-9:
        return None
    if len(pairs) >= 2:
        # Direct linear least squares about the points' centroids and spread (h33 = 1): a
        # tenth of cv2.findHomography's cost, which refines iteratively.
        c0, c1 = p0.mean(axis=0), p1.mean(axis=0)
        s0 = math.sqrt(2.0) / max(float(np.sqrt(((p0 - c0) ** 2).sum(axis=1)).mean()), 1e-9)
        s1 = math.sqrt(2.0) / max(float(np.sqrt(((p1 - c1) ** 2).sum(axis=1)).mean()), 1e-9)
        n0 = np.array([[s0, 0.0, -s0 * c0[0]], [0.0, s0, -s0 * c0[1]], [0.0, 0.0, 1.0]])
        n1 = np.array([[s1, 0.0, -s1 * c1[0]], [0.0, s1, -s1 * c1[1]], [0.0, 0.0, 1.0]])
        x, y = ((p0 - c0) * s0).T
        u, v = ((p1 - c1) * s1).T
        one, zero = np.ones_like(x), np.zeros_like(x)
        a = np.concatenate([
            np.stack([x, y, one, zero, zero, zero, -u * x, -u * y], axis=1),
            np.stack([zero, zero, zero, x, y, one, -v * x, -v * y], axis=1),
        ])
        try:
            sol = np.linalg.solve(a.T @ a, a.T @ np.concatenate([u, v]))  # normalised: well conditioned
        except np.linalg.LinAlgError:
            return None
        motion = np.linalg.inv(n1) @ np.append(sol, 1.0).reshape(3, 3) @ n0
    else:
        # As complex numbers a similarity is z -> a z + b: least squares in closed form.
        z0, z1 = p0 @ np.array([1.0, 1.0j]), p1 @ np.array([1.0, 1.0j])
        m0, m1 = z0.mean(), z1.mean()
        k = complex(np.sum((z1 - m1) * np.conj(z0 - m0)) / np.sum(np.abs(z0 - m0) ** 2))
        t = complex(m1 - k * m0)
        motion = np.array([[k.real, -k.imag, t.real], [k.imag, k.real, t.imag], [0.0, 0.0, 1.0]])
    moved = cv2.perspectiveTransform(p0.reshape(-1, 1, 2), motion).reshape(-1, 2)
    if not np.isfinite(moved).all() or float(np.abs(moved - p1).max()) > SCAN_MOTION_MAX_RESIDUAL_PX:
        return None
    return np.asarray(motion, dtype=np.float64)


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
