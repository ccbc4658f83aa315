"""Marker detection with ``cv2.aruco.ArucoDetector``, tuned for landing pads.

Why the settings differ from OpenCV's defaults:

* Adaptive thresholding runs once per window size and dominates the cost. The defaults try
  three windows (3, 13, 23 px); landing markers are large, high-contrast squares, and two
  windows (a small one for distant markers, a larger one for near ones) find the same markers.
* Candidates smaller than ``min_marker_side_px`` cannot be decoded reliably and cost time, so
  ``minMarkerPerimeterRate`` is set from it and the searched image's size.
* The board is where it was a frame ago: the search is limited to that region (with a
  full-frame search on a schedule and whenever the board is lost), and done on a downscaled
  image when the markers are large. Corners are then refined at full resolution.
* Corner refinement is what makes distance accurate: OpenCV's default (none) leaves corners on
  the contour's pixel grid. ``lines`` fits a straight line to each edge from sub-pixel edge
  positions and intersects them (:mod:`landing_target.vision.corners`, shared with the native
  backend).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from landing_target.camera.lens_lut import lookup_maps
from landing_target.camera.model import CameraModel
from landing_target.config.model import DetectorConfig
from landing_target.types import FloatArray, ImageU8, MarkerDetection
from landing_target.vision.board import BoardSpec
from landing_target.vision.corners import refine_quads
from landing_target.vision.dictionaries import load_dictionary

_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "lines": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}
MAX_DECIMATION = 4
MAX_REFINE_SHIFT_PX = 1.5


def tuned_parameters(
    config: DetectorConfig, width_px: int, height_px: int, scale: float = 1.0, window_px: int | None = None
) -> Any:
    """Detector parameters for an image of this size; ``scale`` < 1 for a downscaled search.

    ``window_px`` forces one adaptive-threshold window (used while tracking, when the markers'
    size is known) instead of the configured list.
    """
    params = cv2.aruco.DetectorParameters()
    windows = [window_px] if window_px is not None else sorted(config.adaptive_window_px)
    params.adaptiveThreshWinSizeMin = windows[0]
    params.adaptiveThreshWinSizeMax = windows[-1]
    params.adaptiveThreshWinSizeStep = (
        max(1, windows[1] - windows[0]) if len(windows) > 1 else max(1, windows[0])
    )
    min_side = max(4.0, config.min_marker_side_px * scale)
    params.minMarkerPerimeterRate = min(4.0, 4.0 * min_side / max(width_px, height_px))
    params.maxMarkerPerimeterRate = 4.0 * 1.5
    params.cornerRefinementMethod = _REFINE[config.corner_refinement]
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    for name, value in config.opencv_params:
        setattr(params, name, value)
    return params


class OpenCvDetector:
    """``cv2.aruco.ArucoDetector`` behind the :class:`~landing_target.vision.detect.Detector` interface.

    Holds the tracking state (where the board was last frame); call :meth:`reset` after a gap.
    """

    name = "opencv"

    def __init__(self, config: DetectorConfig, board: BoardSpec, camera: CameraModel | None = None) -> None:
        self._config = config
        self._maps = lookup_maps(camera) if camera is not None else (None, None)
        self._dictionary = load_dictionary(
            None if board.dictionary_file else board.dictionary, board.dictionary_file
        )
        self._bits = int(self._dictionary.markerSize) + 2
        self._board_ids = board.ids
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, cv2.aruco.DetectorParameters())
        self._params_key: tuple[int, int, float, int | None] | None = None
        self._prev: FloatArray | None = None  # previous board markers' corners, (M, 4, 2)
        self._confidence: dict[int, float] = {}
        self._since_full = 0
        self.last_search = (0, 0, 0, 0, 1, 0)  # x0, y0, x1, y1, decimation, threshold window (0: all)

    def reset(self) -> None:
        self._prev = None

    def _raw(self, image: ImageU8, scale: float, window_px: int | None = None) -> tuple[list[FloatArray], list[int]]:
        key = (image.shape[1], image.shape[0], scale, window_px)
        if key != self._params_key:
            self._detector.setDetectorParameters(tuned_parameters(self._config, key[0], key[1], scale, window_px))
            self._params_key = key
        corners, ids, confidence, _ = self._detector.detectMarkersWithConfidence(image)
        if ids is None or len(ids) == 0:
            return [], []
        for i, c in zip(ids.ravel(), np.asarray(confidence).ravel(), strict=True):
            self._confidence[int(i)] = float(c)
        return [np.asarray(c, dtype=np.float64).reshape(4, 2) for c in corners], [int(i) for i in ids.ravel()]

    def _search_window(self, h: int, w: int) -> tuple[int, int, int, int, int, int]:
        cfg = self._config
        prev = self._prev
        if not cfg.track_roi or prev is None or self._since_full >= cfg.full_search_interval:
            return 0, 0, w, h, 1, 0
        pts = prev.reshape(-1, 2)
        lo = pts.min(axis=0)
        hi = pts.max(axis=0)
        sides = np.hypot(*(prev - prev[:, [1, 2, 3, 0]]).transpose(2, 0, 1))  # (M, 4)
        # Room for the board to move and for neighbours not seen last frame to come in.
        margin = 0.15 * (hi - lo) + 0.5 * float(sides.max()) + 16.0
        x0 = max(int(lo[0] - margin[0]), 0)
        y0 = max(int(lo[1] - margin[1]), 0)
        x1 = min(int(hi[0] + margin[0]) + 1, w)
        y1 = min(int(hi[1] + margin[1]) + 1, h)
        dec = 1
        if cfg.decimate:
            # Scaled so the median marker stays large enough. Smaller ones may be missed in such
            # a frame: the larger ones carry the pose, and the scheduled full-resolution search
            # (or the fallback when the window finds nothing) picks the small ones up again as
            # they grow. Looking for each at full resolution cost more than it gained.
            median_side = float(np.median(sides.min(axis=1)))
            dec = min(max(int(median_side // cfg.decimated_min_side_px), 1), MAX_DECIMATION)
        # Whole multiples of the decimation, so pixel centres map back exactly.
        x1 = x0 + max(dec, (x1 - x0) // dec * dec)
        y1 = y0 + max(dec, (y1 - y0) // dec * dec)
        # One threshold window sized to the markers expected (about a cell and a half of the
        # smallest), instead of trying every configured size.
        smallest = float(sides.min()) / dec / 6.0
        window = min(max(int(1.5 * smallest) | 1, 5), 31)
        return x0, y0, min(x1, w), min(y1, h), dec, window

    def _detect_in(
        self, image: ImageU8, window: tuple[int, int, int, int, int, int]
    ) -> tuple[list[FloatArray], list[int]]:
        x0, y0, x1, y1, dec, thresh_win = window
        win = thresh_win or None
        crop = image[y0:y1, x0:x1]
        if dec > 1:
            small = np.asarray(
                cv2.resize(crop, ((x1 - x0) // dec, (y1 - y0) // dec), interpolation=cv2.INTER_LINEAR), dtype=np.uint8
            )
            quads, ids = self._raw(small, 1.0 / dec, win)
            quads = [(q + 0.5) * dec - 0.5 for q in quads]
        else:
            quads, ids = self._raw(crop, 1.0, win)
        return [q + [x0, y0] for q in quads], ids

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        h, w = image.shape[:2]
        self._confidence = {}
        window = self._search_window(h, w)
        quads, ids = self._detect_in(image, window)
        full = window == (0, 0, w, h, 1, 0)
        if not full and not any(i in self._board_ids for i in ids):
            # Lost the board inside the window: look at the whole frame before giving up.
            window = (0, 0, w, h, 1, 0)
            quads, ids = self._detect_in(image, window)
            full = True
        self.last_search = window
        self._since_full = 0 if full else self._since_full + 1
        if quads and self._config.corner_refinement == "lines":
            to_ideal, to_pixels = self._maps
            start = np.stack(quads)
            dec = window[4]
            # At full resolution a contour corner is within about a pixel of the true corner, so
            # a refinement that moves a corner further than MAX_REFINE_SHIFT_PX has locked onto
            # something else (blur, a neighbour, glare) and the contour corner is kept. From a
            # downscaled search the corners are up to ``dec`` px off: the profiles reach further.
            refined, _ = refine_quads(
                image,
                start,
                self._bits,
                to_ideal,
                to_pixels,
                max_shift_px=MAX_REFINE_SHIFT_PX if dec == 1 else 1.0 + 2.0 * dec,
                max_reach_px=max(3.0, 1.5 * dec),
            )
            quads = list(refined)
        out = sorted(
            (MarkerDetection(i, q, self._confidence.get(i, 1.0)) for i, q in zip(ids, quads, strict=True)),
            key=lambda d: d.marker_id,
        )
        board = [d for d in out if d.marker_id in self._board_ids]
        self._prev = np.stack([d.corners_px for d in board]) if board else None
        return tuple(out)


def baseline_detector(board: BoardSpec) -> Any:
    """OpenCV with default parameters: the reference the benchmark compares against."""
    dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
    return cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
