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

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8

BoolArray = npt.NDArray[np.bool_]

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


def unit_square_homographies(quads_px: FloatArray) -> FloatArray:
    """Mx3x3 homographies taking the unit square's (0,0), (1,0), (1,1), (0,1) to each quad's
    corners 0..3, in closed form for all quads at once (Heckbert's square-to-quad mapping)."""
    x = quads_px[:, :, 0]
    y = quads_px[:, :, 1]
    dx1, dx2, dx3 = x[:, 1] - x[:, 2], x[:, 3] - x[:, 2], x[:, 0] - x[:, 1] + x[:, 2] - x[:, 3]
    dy1, dy2, dy3 = y[:, 1] - y[:, 2], y[:, 3] - y[:, 2], y[:, 0] - y[:, 1] + y[:, 2] - y[:, 3]
    den = dx1 * dy2 - dx2 * dy1
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)  # a degenerate quad reads as garbage, and fails
    g = (dx3 * dy2 - dx2 * dy3) / den
    h = (dx1 * dy3 - dx3 * dy1) / den
    out = np.empty((len(quads_px), 3, 3))
    out[:, 0, 0] = x[:, 1] - x[:, 0] + g * x[:, 1]
    out[:, 0, 1] = x[:, 3] - x[:, 0] + h * x[:, 3]
    out[:, 0, 2] = x[:, 0]
    out[:, 1, 0] = y[:, 1] - y[:, 0] + g * y[:, 1]
    out[:, 1, 1] = y[:, 3] - y[:, 0] + h * y[:, 3]
    out[:, 1, 2] = y[:, 0]
    out[:, 2, 0] = g
    out[:, 2, 1] = h
    out[:, 2, 2] = 1.0
    return out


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
