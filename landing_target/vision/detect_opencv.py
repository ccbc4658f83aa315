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
* While the board is tracked, the markers found last frame are first fitted and confirmed
  where they are predicted to be (:mod:`landing_target.vision.tracked`): no threshold,
  contours or decoding at all. Any doubt there sends the frame to the search above.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from landing_target.camera.lens_lut import lookup_maps
from landing_target.config.model import DetectorConfig
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.dictionaries import load_dictionary
from landing_target.types import FloatArray, ImageU8, MarkerDetection
from landing_target.vision.corners import refine_quads
from landing_target.vision.native.tracking import Region, image_shift
from landing_target.vision.tracked import (
    confirm_patterns,
    marker_patterns,
    markers_within_image,
    predict_quads,
    within_image,
)

_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "lines": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}
MAX_DECIMATION = 4
# Tracked corners: profiles reach this far across each predicted edge, so a prediction may be
# off by up to TRACK_MAX_SHIFT_PX (a few pixels of unexpected motion at 30 fps)...
TRACK_REACH_PX = 3.0
TRACK_MAX_SHIFT_PX = 2.5
# ... every edge must cross at least this fraction of its profiles, a fit that moved nearly
# its whole reach is fitted again from where it landed and must then have settled (moved less
# than TRACK_SETTLED_PX) ...
TRACK_MIN_VALID = 0.75
TRACK_SETTLED_PX = 0.3
# ... and every marker must read as its own pattern, its cells this distinct (grey levels),
# with at most this many cells wrong of the (bits + 2)^2.
TRACK_MIN_CONTRAST = 20.0
TRACK_MAX_WRONG_CELLS = 1
# Markers this close to the image's edge are not tracked (they may be leaving the view), nor
# markers smaller than this: with cells of 2-3 px the edges' profiles are too short to absorb
# a prediction's error, and the search does these well.
TRACK_EDGE_MARGIN_PX = 4.0
TRACK_MIN_SIDE_PX = 20.0
# The board's translation since the last frame is measured (image content matched within this
# many pixels of the predicted one): a wobbling camera's image accelerates by a few pixels per
# frame, more than a prediction from motion alone can know.
TRACK_SEARCH_PX = 8
TRACK_MIN_CORRELATION = 0.5
TRACK_PATCH_PX = 256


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
        self._prev_ids: tuple[int, ...] = ()
        self._before: FloatArray | None = None  # the first markers of _prev, a frame earlier
        self._patterns = marker_patterns(self._dictionary, tuple(sorted(board.ids)))
        self._last_image: ImageU8 | None = None
        self._trackable = False  # every marker of the last frame had its edges fitted
        self._confidence: dict[int, float] = {}
        self._since_full = 0
        self.last_search = (0, 0, 0, 0, 1, 0)  # x0, y0, x1, y1, decimation, threshold window (0: all)
        self.last_path = "full"  # how the last frame was done: "corners", "window" or "full"

    def reset(self) -> None:
        self._prev = None
        self._before = None
        self._prev_ids = ()
        self._last_image = None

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

    def _tracked(self, image: ImageU8) -> tuple[MarkerDetection, ...] | None:
        """Last frame's board markers fitted and confirmed at their predicted corners, or None
        (then the frame is searched) when any of them is not."""
        prev = self._prev
        cfg = self._config
        if (
            prev is None
            or not self._trackable
            or not (cfg.track_roi and cfg.track_corners and cfg.corner_refinement == "lines")
            or self._since_full >= cfg.full_search_interval
        ):
            return None
        h, w = image.shape[:2]
        start = predict_quads(prev, self._before)
        before_image = self._last_image
        if before_image is not None and before_image.shape == image.shape:
            # The prediction's shape change (growth, rotation) about the board's centre is kept,
            # its translation replaced by the one measured between the two images.
            moved = (start - prev).reshape(-1, 2).mean(axis=0)
            lo = prev.reshape(-1, 2).min(axis=0)
            hi = prev.reshape(-1, 2).max(axis=0)
            # At most TRACK_PATCH_PX square about the board's centre: enough texture to match,
            # and the cost stays flat however large the board has grown.
            mid = 0.5 * (lo + hi)
            lo = np.maximum(lo, mid - TRACK_PATCH_PX / 2)
            hi = np.minimum(hi, mid + TRACK_PATCH_PX / 2)
            box = Region(int(lo[0]), int(lo[1]), int(hi[0]) + 1, int(hi[1]) + 1)
            guess = (round(float(moved[0])), round(float(moved[1])))
            shift = image_shift(before_image, image, box, guess, TRACK_SEARCH_PX)
            if shift is None or shift[2] < TRACK_MIN_CORRELATION:
                return None
            start = start + (np.array(shift[:2]) - moved)
        patterns = self._patterns.of(self._prev_ids)
        if patterns is None or not within_image(start, w, h, TRACK_EDGE_MARGIN_PX):
            return None
        side = np.hypot(*(start - start[:, [1, 2, 3, 0]]).transpose(2, 0, 1)).min(axis=1)
        if float(side.min()) < TRACK_MIN_SIDE_PX:
            return None
        to_ideal, to_pixels = self._maps
        # Every edge must have crossed most of its profiles: an edge that lay partly beyond
        # their reach (a poor prediction) could have been fitted to what it did reach.
        quads, ok = refine_quads(
            image,
            start,
            self._bits,
            to_ideal,
            to_pixels,
            TRACK_MAX_SHIFT_PX,
            TRACK_REACH_PX,
            min_valid_fraction=TRACK_MIN_VALID,
        )
        if not ok.all():
            return None
        # A marker that moved nearly its profiles' whole reach (shorter than TRACK_REACH_PX on a
        # small marker) is fitted again from where it landed, and must then hardly move.
        own_reach = np.clip(0.45 * side / self._bits, 1.0, TRACK_REACH_PX)
        moved = np.abs(quads - start).max(axis=(1, 2))
        again = np.flatnonzero(moved > 0.8 * own_reach)
        if len(again):
            settled, ok2 = refine_quads(
                image, quads[again], self._bits, to_ideal, to_pixels, TRACK_SETTLED_PX, TRACK_REACH_PX
            )
            if not ok2.all():
                return None
            quads[again] = settled
        if not within_image(quads, w, h, TRACK_EDGE_MARGIN_PX):
            return None
        good, wrong = confirm_patterns(
            image, quads, patterns, TRACK_MIN_CONTRAST, TRACK_MAX_WRONG_CELLS, self._patterns.samples
        )
        if not good.all():
            return None
        n_cells = float(self._patterns.cells**2)
        found = (
            MarkerDetection(i, q, 1.0 - float(e) / n_cells)
            for i, q, e in zip(self._prev_ids, quads, wrong.tolist(), strict=True)
        )
        return tuple(sorted(found, key=lambda d: d.marker_id))

    def _fewer_than_before(self, ids: list[int], width_px: int, height_px: int) -> bool:
        """Whether a search found fewer board markers than last frame did well inside the image."""
        prev = self._prev
        if prev is None:
            return False
        inside = markers_within_image(prev, width_px, height_px, TRACK_EDGE_MARGIN_PX)
        found = {i for i in ids if i in self._board_ids}
        return any(ok and i not in found for i, ok in zip(self._prev_ids, inside.tolist(), strict=True))

    def _remember(self, board: list[MarkerDetection], unfitted: set[int] | None = None) -> None:
        """Keep this frame's board markers, ordered so that those also seen last frame come
        first, paired with their corners then (what :func:`predict_quads` needs).

        ``unfitted`` are markers the search kept at their contour corners (the edge fit failed
        or moved them further than it may): the next frame is not tracked then, because a
        tracked fit has no contour to fall back on and would put those corners somewhere else.
        (On blurred real footage OpenCV's contour lies 1.5-3 px inside the marker's edge; see
        DetectorConfig.max_refine_shift_px.)"""
        self._trackable = not unfitted
        if not board:
            self._prev, self._before, self._prev_ids = None, None, ()
            return
        ids = tuple(d.marker_id for d in board)
        if ids == self._prev_ids:  # the same markers as last frame (every tracked frame): in order
            self._before = self._prev
            self._prev = np.stack([d.corners_px for d in board])
            return
        last = dict(zip(self._prev_ids, self._prev if self._prev is not None else [], strict=False))
        board = sorted(board, key=lambda d: (d.marker_id not in last, d.marker_id))
        common = [last[d.marker_id] for d in board if d.marker_id in last]
        self._before = np.stack(common) if common else None
        self._prev = np.stack([d.corners_px for d in board])
        self._prev_ids = tuple(d.marker_id for d in board)

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        found = self._detect(image)
        # Kept for the next frame's shift measurement (frames are not written to once made).
        self._last_image = image if self._prev is not None else None
        return found

    def _detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        h, w = image.shape[:2]
        self._confidence = {}
        tracked = self._tracked(image)
        if tracked is not None:
            self.last_path = "corners"
            self._since_full += 1
            self._remember(list(tracked))
            return tracked
        window = self._search_window(h, w)
        quads, ids = self._detect_in(image, window)
        full = window == (0, 0, w, h, 1, 0)
        if not full and window[5] and self._fewer_than_before(ids, w, h):
            # The one threshold window chosen for the markers' size missed some found last
            # frame (real footage: a chessboard-like layout, uneven light): every configured
            # window, in the same region at full resolution (from a downscaled image the
            # smallest windows find contours too coarse for the edge fit to start from).
            # Only the markers the first pass missed are taken from it: on the others the
            # smallest windows' contours are coarser than the one chosen.
            x0, y0, x1, y1 = window[:4]
            more_quads, more_ids = self._detect_in(image, (x0, y0, x1, y1, 1, 0))
            extra = [(q, i) for q, i in zip(more_quads, more_ids, strict=True) if i not in ids]
            quads = quads + [q for q, _ in extra]
            ids = ids + [i for _, i in extra]
        if not full and not any(i in self._board_ids for i in ids):
            # Lost the board inside the window: look at the whole frame before giving up.
            window = (0, 0, w, h, 1, 0)
            quads, ids = self._detect_in(image, window)
            full = True
        self.last_search = window
        self.last_path = "full" if full else "window"
        self._since_full = 0 if full else self._since_full + 1
        if quads and self._config.corner_refinement == "lines":
            to_ideal, to_pixels = self._maps
            start = np.stack(quads)
            dec = window[4]
            # At full resolution a contour corner is within about a pixel of the true corner, so
            # a refinement that moves a corner further than max_refine_shift_px has locked onto
            # something else (blur, a neighbour, glare) and the contour corner is kept. From a
            # downscaled search the corners are up to ``dec`` px off: the profiles reach further.
            refined, fitted = refine_quads(
                image,
                start,
                self._bits,
                to_ideal,
                to_pixels,
                max_shift_px=self._config.max_refine_shift_px if dec == 1 else 1.0 + 2.0 * dec,
                max_reach_px=max(3.0, 1.5 * dec),
            )
            quads = list(refined)
            unfitted = {i for i, ok in zip(ids, fitted.tolist(), strict=True) if not ok}
        else:
            unfitted = set(ids)
        out = sorted(
            (MarkerDetection(i, q, self._confidence.get(i, 1.0)) for i, q in zip(ids, quads, strict=True)),
            key=lambda d: d.marker_id,
        )
        self._remember([d for d in out if d.marker_id in self._board_ids], unfitted)
        return tuple(out)


def baseline_detector(board: BoardSpec) -> Any:
    """OpenCV with default parameters: the reference the benchmark compares against."""
    dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
    return cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
