"""Marker detection with ``cv2.aruco.ArucoDetector``, tuned for landing pads.

Why the tuning differs from OpenCV's defaults:

* Adaptive thresholding runs once per window size and dominates the cost. The defaults try
  three windows (3, 13, 23 px); landing markers are large, high-contrast squares, and two
  windows (a small one for distant markers, a larger one for near ones) find the same markers.
* Candidates smaller than ``min_marker_side_px`` cannot be decoded reliably and cost time, so
  ``minMarkerPerimeterRate`` is set from it and the frame size.
* Corner refinement is what makes distance accurate: OpenCV's default (none) leaves corners on
  the contour's pixel grid. ``lines`` fits a straight line to each edge with sub-pixel edge
  positions and intersects them (see :mod:`landing_target.vision.refine`).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from landing_target.camera.model import CameraModel
from landing_target.config.model import DetectorConfig
from landing_target.types import ImageU8, MarkerDetection
from landing_target.vision.board import BoardSpec
from landing_target.vision.dictionaries import load_dictionary
from landing_target.vision.refine import ideal_maps, refine_corners_lines

_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "lines": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


def tuned_parameters(config: DetectorConfig, width_px: int, height_px: int) -> Any:
    params = cv2.aruco.DetectorParameters()
    windows = sorted(config.adaptive_window_px)
    params.adaptiveThreshWinSizeMin = windows[0]
    params.adaptiveThreshWinSizeMax = windows[-1]
    params.adaptiveThreshWinSizeStep = (
        max(1, windows[1] - windows[0]) if len(windows) > 1 else max(1, windows[0])
    )
    params.minMarkerPerimeterRate = 4.0 * config.min_marker_side_px / max(width_px, height_px)
    params.cornerRefinementMethod = _REFINE[config.corner_refinement]
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    for name, value in config.opencv_params:
        setattr(params, name, value)
    return params


class OpenCvDetector:
    """``cv2.aruco.ArucoDetector`` behind the :class:`~landing_target.vision.detect.Detector` interface."""

    name = "opencv"

    def __init__(self, config: DetectorConfig, board: BoardSpec, camera: CameraModel | None = None) -> None:
        self._config = config
        self._maps = ideal_maps(camera) if camera is not None else (None, None)
        self._dictionary = load_dictionary(
            None if board.dictionary_file else board.dictionary, board.dictionary_file
        )
        self._bits = int(self._dictionary.markerSize) + 2
        self._board_ids = board.ids
        self._size: tuple[int, int] | None = None
        self._detector: Any = None

    def _ensure(self, width_px: int, height_px: int) -> Any:
        # Parameters depend on the frame size; built once per size, not per frame.
        if self._size != (width_px, height_px):
            params = tuned_parameters(self._config, width_px, height_px)
            self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)
            self._size = (width_px, height_px)
        return self._detector

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        detector = self._ensure(image.shape[1], image.shape[0])
        corners, ids, _ = detector.detectMarkers(image)
        if ids is None:
            return ()
        quads = [np.asarray(c, dtype=np.float64).reshape(4, 2) for c in corners]
        if self._config.corner_refinement == "lines":
            to_ideal, to_pixels = self._maps
            quads = [refine_corners_lines(image, q, self._bits, to_ideal, to_pixels) for q in quads]
        out = [
            MarkerDetection(int(i), q, 1.0)
            for i, q in zip(ids.ravel(), quads, strict=True)
        ]
        out.sort(key=lambda d: d.marker_id)
        return tuple(out)


def baseline_detector(board: BoardSpec) -> Any:
    """OpenCV with default parameters: the reference the benchmark compares against."""
    dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
    return cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
