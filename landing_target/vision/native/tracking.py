"""Where the board will be in the next frame: the search window and the marker sizes expected.

Pure functions. The board plane (z = 0 of the board frame, metres) maps to the image by a
homography fitted to the corners of the board markers found in the previous frame; projecting
every board marker through it predicts which markers are in view and how large they are.
Lens distortion bends that map a little; the window's margin absorbs it and the motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from landing_target.types import FloatArray, MarkerDetection
from landing_target.vision.board import BoardSpec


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
    (those fully in the image and at least the detectable size), None when none is."""

    region: Region
    min_expected_side_px: float | None


def board_homography(board: BoardSpec, detections: tuple[MarkerDetection, ...]) -> FloatArray | None:
    """Board plane (x, y in metres) -> image homography from the detected board markers."""
    obj = []
    img = []
    for d in detections:
        m = board.marker(d.marker_id)
        if m is None:
            continue
        obj.append(m.corners_board_m()[:, :2])
        img.append(d.corners_px)
    if not obj:
        return None
    src = np.concatenate(obj).astype(np.float64)
    dst = np.concatenate(img).astype(np.float64)
    h, _ = cv2.findHomography(src, dst, 0)
    if h is None or not np.all(np.isfinite(h)):
        return None
    return np.asarray(h, dtype=np.float64)


def _project(h: FloatArray, xy: FloatArray) -> FloatArray:
    p = np.column_stack([xy, np.ones(len(xy))]) @ h.T
    z = p[:, 2:3]
    if np.any(z <= 1e-9):  # behind the camera: the map is meaningless there
        return np.full((len(xy), 2), np.nan)
    return np.asarray(p[:, :2] / z, dtype=np.float64)


def predict_board(
    board: BoardSpec,
    detections: tuple[MarkerDetection, ...],
    width_px: int,
    height_px: int,
    min_side_px: float,
    margin: float,
) -> BoardPrediction | None:
    """The next search window around the board seen in ``detections`` (None if not seen).

    The window covers the whole board as projected (so markers not found this frame are still
    searched for) plus ``margin`` times its size on each side, clipped to the image.
    """
    on_board = tuple(d for d in detections if board.marker(d.marker_id) is not None)
    if not on_board:
        return None
    found = np.concatenate([d.corners_px for d in on_board])
    h = board_homography(board, on_board)
    pts = [found]
    min_side: float | None = None
    if h is not None:
        for m in board.markers:
            q = _project(h, m.corners_board_m()[:, :2])
            if not np.all(np.isfinite(q)):
                continue
            inside = (q[:, 0] >= 0).all() and (q[:, 1] >= 0).all() and (q[:, 0] < width_px).all() and (
                q[:, 1] < height_px
            ).all()
            side = float(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1).min())
            if inside and side >= min_side_px:
                min_side = side if min_side is None else min(min_side, side)
            # Wildly extrapolated corners (a tiny marker predicting a far corner of a big board)
            # are clipped to the image below; they only widen the window.
            pts.append(q)
    allp = np.concatenate(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo = allp.min(axis=0)
    hi = allp.max(axis=0)
    size = float(max(hi - lo))
    pad = margin * size + 16.0
    region = Region(
        int(np.clip(np.floor(lo[0] - pad), 0, width_px)),
        int(np.clip(np.floor(lo[1] - pad), 0, height_px)),
        int(np.clip(np.ceil(hi[0] + pad) + 1, 0, width_px)),
        int(np.clip(np.ceil(hi[1] + pad) + 1, 0, height_px)),
    )
    if min_side is None:
        # Only markers found this frame to go by.
        min_side = min(d.side_px for d in on_board)
    return BoardPrediction(region, min_side)


def choose_decimation(min_expected_side_px: float | None, min_side_after_px: float, max_factor: int) -> int:
    """The largest power of two (up to ``max_factor``) that keeps every expected marker at
    least ``min_side_after_px`` across in the decimated image; 1 when nothing is expected."""
    if min_expected_side_px is None:
        return 1
    f = 1
    while f * 2 <= max_factor and min_expected_side_px / (f * 2) >= min_side_after_px:
        f *= 2
    return f
