"""Where the board will be in the next frame: the search window and the marker sizes expected.

Pure functions. The board plane (z = 0 of the board frame, metres) maps to the image by a
homography fitted to the corners of the board markers found in the previous frame; projecting
every board marker through it predicts which markers are in view and how large they are.
Lens distortion bends that map a little; the window's margin absorbs it and the motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.model.board import BoardSpec
from landing_target.types import FloatArray, ImageU8, MarkerDetection

F32 = npt.NDArray[np.float32]

# A marker predicted at least this large (and well inside the image) is certain to be found;
# missing it means the window was wrong. Smaller ones may be lost to blur without that meaning.
SURE_SIDE_PX = 20.0
# How far outside the image a marker's homography-predicted corners may lie for it still to be
# tried at them: lens distortion moves corners near the image's edges by a few pixels.
NEAR_EDGE_PX = 8.0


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


@dataclass(frozen=True)
class BoardPrediction:
    """The window to search next and the shortest side (px) of the markers expected in it
    (those fully in the image and at least the detectable size), None when none is.
    ``expected_ids`` are the markers that should certainly be found (well inside the image
    and at least SURE_SIDE_PX and half as large again as the detectable size); the board's image centre gives the
    motion to the next frame.

    ``quad_ids`` and ``quads_px`` (Kx4x2, image pixels, each marker's own corner order, which
    is clockwise in the image) are the board markers wholly in the image, as they will look
    next frame *before* the board's image translation (which the next image tells, see
    :func:`image_shift`): one found in this frame and the one before keeps changing shape
    about the board's centre as it did (growth, rotation), one found only now keeps its
    shape, one not found is the board homography's projection. ``found_ids``/``found_px``
    are this frame's board markers; ``board_box`` is the box around them.
    """

    region: Region
    min_expected_side_px: float | None
    centre_px: tuple[float, float] = (0.0, 0.0)
    expected_ids: frozenset[int] = frozenset()
    quad_ids: tuple[int, ...] = ()
    quads_px: FloatArray = field(default_factory=lambda: np.zeros((0, 4, 2)), compare=False)
    found_ids: tuple[int, ...] = ()
    found_px: FloatArray = field(default_factory=lambda: np.zeros((0, 4, 2)), compare=False)
    board_box: Region = Region(0, 0, 0, 0)
    motion_px: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class BoardGeometry:
    """A board's markers as arrays (built once): ids (K) and corners on the board plane
    (Kx4x2, metres, OpenCV's corner order)."""

    ids: npt.NDArray[np.int64]
    corners_xy_m: FloatArray
    id_list: tuple[int, ...] = ()

    def index(self, marker_id: int) -> int | None:
        return self.id_list.index(marker_id) if marker_id in self.id_list else None


def board_geometry(board: BoardSpec) -> BoardGeometry:
    ids = np.array([m.marker_id for m in board.markers], dtype=np.int64)
    corners = np.stack([m.corners_board_m()[:, :2] for m in board.markers])
    return BoardGeometry(ids, corners, tuple(int(i) for i in ids))


def board_homography(geom: BoardGeometry, detections: tuple[MarkerDetection, ...]) -> FloatArray | None:
    """Board plane (x, y in metres) -> image homography from the detected board markers."""
    obj = []
    img = []
    for d in detections:
        k = geom.index(d.marker_id)
        if k is None:
            continue
        obj.append(geom.corners_xy_m[k])
        img.append(d.corners_px)
    if not obj:
        return None
    src = np.concatenate(obj).astype(np.float64)
    dst = np.concatenate(img).astype(np.float64)
    h, _ = cv2.findHomography(src, dst, 0)
    if h is None or not np.all(np.isfinite(h)):
        return None
    return np.asarray(h, dtype=np.float64)


def predict_board(
    geom: BoardGeometry,
    detections: tuple[MarkerDetection, ...],
    width_px: int,
    height_px: int,
    min_side_px: float,
    margin: float,
    previous: BoardPrediction | None = None,
) -> BoardPrediction | None:
    """The next search window around the board seen in ``detections`` (None if not seen).

    The window covers the whole board as projected (so markers not found this frame are still
    searched for), moved on by the board's image motion since ``previous`` (constant
    velocity), plus ``margin`` times its size and that motion on each side, clipped to the
    image.
    """
    on_board = tuple(d for d in detections if geom.index(d.marker_id) is not None)
    if not on_board:
        return None
    found = np.concatenate([d.corners_px for d in on_board])
    h = board_homography(geom, on_board)
    pts = found
    min_side: float | None = None
    expected: frozenset[int] = frozenset()
    q = np.zeros((0, 4, 2))
    near = np.zeros(0, dtype=bool)
    if h is not None:
        k = len(geom.ids)
        xy = geom.corners_xy_m.reshape(-1, 2)
        p = np.column_stack([xy, np.ones(len(xy))]) @ h.T
        in_front = p[:, 2] > 1e-9
        q = (p[:, :2] / np.where(in_front, p[:, 2], 1.0)[:, None]).reshape(k, 4, 2)
        front = in_front.reshape(k, 4).all(axis=1)
        # Per marker, its corners' extent: "wholly inside" tests on 2 numbers, not 4 corners.
        q_lo = q.min(axis=1)  # K x 2
        q_hi = q.max(axis=1)
        frame_px = np.array([width_px, height_px], dtype=np.float64)
        inside = front & (q_lo >= 0).all(axis=1) & (q_hi < frame_px).all(axis=1)
        # To be tried at their predicted corners: markers that may be wholly in view, the
        # homography (no lens distortion) allowed a few pixels' error at the image's edges.
        near = front & (q_lo >= -NEAR_EDGE_PX).all(axis=1) & (q_hi < frame_px + NEAR_EDGE_PX).all(axis=1)
        sides = np.linalg.norm(q - q[:, [1, 2, 3, 0]], axis=2).min(axis=1)
        wanted = inside & (sides >= min_side_px)
        if wanted.any():
            min_side = float(sides[wanted].min())
        margin_px = 0.5 * sides[:, None]
        well_inside = front & (q_lo >= margin_px).all(axis=1) & (q_hi < frame_px - margin_px).all(axis=1)
        sure = well_inside & (sides >= max(1.5 * min_side_px, SURE_SIDE_PX))
        expected = frozenset(int(i) for i in geom.ids[sure])
        # Markers behind the camera say nothing; wildly extrapolated corners (a tiny marker
        # predicting a far corner of a big board) only widen the window, clipped below.
        pts = np.concatenate([found, q[front].reshape(-1, 2)])
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    # The board origin's image is the same point whichever markers were found; the mean of
    # the corners found is the fallback when there is no homography.
    centre = found.mean(axis=0)
    if h is not None and abs(h[2, 2]) > 1e-12:
        centre = h[:2, 2] / h[2, 2]
    motion = np.zeros(2)
    if previous is not None:
        motion = centre - np.asarray(previous.centre_px)
        if not np.all(np.isfinite(motion)) or float(np.abs(motion).max()) > max(width_px, height_px) / 4:
            motion = np.zeros(2)
    lo = lo + np.minimum(motion, 0.0) * 2.0
    hi = hi + np.maximum(motion, 0.0) * 2.0
    size = float(max(hi - lo))
    # Without a previous window the motion is unknown: twice the margin.
    pad = (margin if previous is not None else 2.0 * margin) * size + 16.0 + float(np.abs(motion).max())
    lo_x, lo_y, hi_x, hi_y = (float(v) for v in (lo[0], lo[1], hi[0], hi[1]))
    region = Region(
        min(max(math.floor(lo_x - pad), 0), width_px),
        min(max(math.floor(lo_y - pad), 0), height_px),
        min(max(math.ceil(hi_x + pad) + 1, 0), width_px),
        min(max(math.ceil(hi_y + pad) + 1, 0), height_px),
    )
    if min_side is None:
        # Only markers found this frame to go by.
        min_side = min(d.side_px for d in on_board)
    found_ids = tuple(d.marker_id for d in on_board)
    now = found.reshape(-1, 4, 2)
    quad_ids, quads = predict_shapes(geom, found_ids, now, centre, q, near, previous)
    f_lo = np.floor(found.min(axis=0)).astype(int)
    f_hi = np.ceil(found.max(axis=0)).astype(int) + 1
    box = Region(max(0, int(f_lo[0])), max(0, int(f_lo[1])), min(width_px, int(f_hi[0])), min(height_px, int(f_hi[1])))
    return BoardPrediction(
        region,
        min_side,
        (float(centre[0]), float(centre[1])),
        expected,
        quad_ids,
        quads,
        found_ids,
        now,
        box,
        (float(motion[0]), float(motion[1])),
    )


def predict_shapes(
    geom: BoardGeometry,
    found_ids: tuple[int, ...],
    found_px: FloatArray,
    centre_px: FloatArray,
    projected_px: FloatArray,
    inside: npt.NDArray[np.bool_],
    previous: BoardPrediction | None,
) -> tuple[tuple[int, ...], FloatArray]:
    """The markers' next corners up to the board's translation (see :class:`BoardPrediction`).

    ``found_px`` (Fx4x2) are the corners of ``found_ids`` this frame, ``centre_px`` the
    board's image centre, ``projected_px`` (Kx4x2, may be empty) every board marker through
    the board homography and ``inside`` which of those may lie wholly in the image.
    """
    quads = np.array(found_px, dtype=np.float64)
    if previous is not None and previous.found_ids:
        before = {m: k for k, m in enumerate(previous.found_ids)}
        c_now = np.asarray(centre_px, dtype=np.float64)
        c_before = np.asarray(previous.centre_px, dtype=np.float64)
        for n, m in enumerate(found_ids):
            k = before.get(m)
            if k is not None:
                quads[n] += (found_px[n] - c_now) - (previous.found_px[k] - c_before)
    ids = list(found_ids)
    extra = [k for k in range(len(projected_px)) if inside[k] and geom.id_list[k] not in found_ids]
    if extra:
        ids.extend(geom.id_list[k] for k in extra)
        quads = np.concatenate([quads, projected_px[extra]])
    return tuple(ids), quads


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


def choose_decimation(min_expected_side_px: float | None, min_side_after_px: float, max_factor: int) -> int:
    """The largest power of two (up to ``max_factor``) that keeps every expected marker at
    least ``min_side_after_px`` across in the decimated image; 1 when nothing is expected."""
    if min_expected_side_px is None:
        return 1
    f = 1
    while f * 2 <= max_factor and min_expected_side_px / (f * 2) >= min_side_after_px:
        f *= 2
    return f
