"""The native detector: the stages of :mod:`.stages` run over a search window of the frame.

Per frame it chooses where to look (the whole frame, or a window around the board seen in the
previous frame), at what resolution (a decimated image when every marker expected is large),
runs blur -> adaptive threshold -> quads -> warp -> bits -> decode -> duplicate removal ->
sub-pixel corners, and falls back to a full-resolution full-frame search whenever the window
loses the board. While tracking (``track_corners``), the window search itself is skipped when
every marker that should be seen is confirmed at the corners predicted for it (the board's
measured image translation, then an edge fit and the id read there). The only state is that
prediction, the previous frame (for the translation) and the frame counter of the schedule.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.camera.lens_lut import lookup_maps
from landing_target.config.model import DetectorConfig
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.model.dictionaries import load_dictionary
from landing_target.types import FloatArray, ImageU8, MarkerDetection
from landing_target.vision.corners import refine_quads
from landing_target.vision.native.codebook import Codebook, build_codebook, decode
from landing_target.vision.native.stages import (
    BoolArray,
    QuadFilter,
    adaptive_threshold,
    border_contrast,
    border_errors,
    confirm_markers,
    find_quads,
    gaussian_blur,
    order_corners,
    read_bits,
    remove_duplicates,
    sample_grid,
    threshold_window_px,
    warp_cells,
)
from landing_target.vision.native.tracking import (
    SURE_SIDE_PX,
    BoardPrediction,
    Region,
    board_geometry,
    choose_decimation,
    image_shift,
    predict_board,
)

log = logging.getLogger(__name__)

STAGES = ("corners", "blur", "threshold", "quads", "warp", "bits", "decode", "dedupe", "refine", "track")
# OpenCV's maxErroneousBitsInBorderRate: white cells tolerated in the border, per bit cell.
BORDER_ERROR_RATE = 0.35
# Tracking at the predicted corners: how far (px) the board's translation may differ from the
# last one (the image-shift search); the least correlation of that match (the board grows and
# turns between frames, so even the right match is imperfect: the markers' ids read at the
# fitted corners are the real check); how far (px) the corners may be off after it (the first
# edge fit's reach and largest shift) and that fit's sampling step.
TRACK_SEARCH_PX = 12
TRACK_MIN_CORRELATION = 0.5
TRACK_REACH_PX = 5.0
TRACK_STEP_PX = 0.5
# The second fit's reach and step: with them the corners are as precise as the search's.
SETTLE_REACH_PX = 1.5
SETTLE_STEP_PX = 1.0 / 3.0
# A first fit moving the corners more than this fraction of its reach is fitted again, and
# kept only if the second fit moves them at most TRACK_SETTLED_PX.
TRACK_CONVERGED = 0.4
TRACK_SETTLED_PX = 0.5
# A marker predicted this far (px) inside the image must be confirmed for the tracked corners
# to stand (nearer the edge, the prediction's error may put a cut marker inside).
CLEAR_OF_EDGES_PX = 6.0
# Tracked corners must lie this far (px) inside the image, as a search's quads must (its
# contours keep off the edge; a marker there may be cut).
IMAGE_MARGIN_PX = 4.0


class NativeDetector:
    """ArUco/AprilTag-family detection from OpenCV's core image operations only.

    After each :meth:`detect`, ``last_stage_times_ns`` holds the wall time of every stage
    (summed over the passes of that frame, plus ``total``) and ``last_search`` says how the
    frame was searched ("full", "window", "full/2", "window/4", "window+full", ...).
    """

    name = "native"

    def __init__(self, config: DetectorConfig, board: BoardSpec, camera: CameraModel | None = None) -> None:
        self._config = config
        self._cfg = config.native
        self._board = board
        name = None if board.dictionary_file else board.dictionary
        dictionary = load_dictionary(name, board.dictionary_file)
        ids = board.ids if self._cfg.board_ids_only else None
        self._book: Codebook = build_codebook(dictionary, ids, self._cfg.error_correction_rate)
        self._maps = lookup_maps(camera) if camera is not None else (None, None)
        self._geometry = board_geometry(board)
        self._grid = sample_grid(self._book.cells)
        self._prediction: BoardPrediction | None = None
        self._last_image: ImageU8 | None = None
        self._since_full = 0
        self.last_stage_times_ns: dict[str, int] = dict.fromkeys((*STAGES, "total"), 0)
        self.last_search = ""

    @property
    def codebook(self) -> Codebook:
        return self._book

    def reset(self) -> None:
        """Forget the tracked board: the next frame is searched in full."""
        self._prediction = None
        self._last_image = None
        self._since_full = 0

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        t0 = time.perf_counter_ns()
        times = dict.fromkeys(STAGES, 0)
        if image.ndim == 3:
            image = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        h, w = image.shape[:2]
        cfg = self._cfg
        det = self._config
        pred = self._prediction if det.track_roi else None
        full_due = pred is None or self._since_full >= det.full_search_interval
        dets: tuple[MarkerDetection, ...] = ()
        kind = "full"
        tracked = None
        if pred is not None and not full_due and cfg.track_corners and cfg.refine == "lines":
            tracked = self._at_predicted_corners(image, pred, times)
        if tracked is not None:
            dets = tracked
            kind = "corners"
        elif pred is not None and not full_due:
            expected = pred.min_expected_side_px
            factor = 1
            if det.decimate:
                factor = choose_decimation(expected, det.decimated_min_side_px, cfg.max_decimation)
            side = (expected if expected is not None else self._config.min_marker_side_px) / factor
            window = threshold_window_px(side, self._book.cells, cfg.window_cells)
            found = self._candidates(image, pred.region, factor, window, times)
            dets = self._finish(image, [found], times)
            kind = "window" + (f"/{factor}" if factor > 1 else "")
            if not pred.expected_ids.issubset(d.marker_id for d in dets):
                # Lost in the window, or part of the board that should be seen is not: the
                # board moved more than the window allowed for. Search everything.
                kind += "+full"
                full_due = True
        if full_due:
            dets = self._full_search(image, times)
        self.last_search = kind
        self._since_full = 0 if full_due else self._since_full + 1
        t1 = time.perf_counter_ns()
        if det.track_roi:
            self._prediction = predict_board(
                self._geometry, dets, w, h, self._config.min_marker_side_px, cfg.roi_margin, self._prediction
            )
        self._last_image = image if det.track_roi else None
        times["track"] += time.perf_counter_ns() - t1
        times["total"] = time.perf_counter_ns() - t0
        self.last_stage_times_ns = times
        return dets

    def _full_search(self, image: ImageU8, times: dict[str, int]) -> tuple[MarkerDetection, ...]:
        """The whole frame, for markers of every size.

        With ``decimate``, one pass per pyramid level (decimation 1, 2, 4, ...): each level's
        smallest window suits markers a few times its own minimum size, and larger markers are
        found on the coarser levels, at a quarter of the cost each. Without it, one
        full-resolution pass per configured window (``adaptive_window_px``), as OpenCV does.
        """
        h, w = image.shape[:2]
        full = Region(0, 0, w, h)
        min_side = self._config.min_marker_side_px
        cells = self._book.cells
        passes = []
        if self._config.decimate:
            factor = 1
            while factor <= self._cfg.max_decimation and min(h, w) / factor >= 3.0 * min_side:
                window = threshold_window_px(min_side, cells, self._cfg.window_cells)
                passes.append(self._candidates(image, full, factor, window, times))
                factor *= 2
        else:
            for window in sorted(set(self._config.adaptive_window_px)):
                passes.append(self._candidates(image, full, 1, max(3, window), times))
        return self._finish(image, passes, times)

    def _at_predicted_corners(
        self, image: ImageU8, pred: BoardPrediction, times: dict[str, int]
    ) -> tuple[MarkerDetection, ...] | None:
        """The board markers confirmed where ``pred`` says they will be, or None (then the
        window is searched) when one that should be seen is not confirmed: one expected, one
        found last frame at 20 px or more, or one predicted wholly in view at that size, each
        clear of the image's edges.

        The board's translation since the last frame is measured (:func:`image_shift`), the
        predicted corners moved by it, the edges fitted from them (again, with short profiles,
        where the first fit moved far) and each marker's id read at the fitted corners: no
        threshold, contours or search.
        """
        t = time.perf_counter_ns()
        try:
            before = self._last_image
            ids = pred.quad_ids
            # Every marker that should certainly be seen, and every one found last frame at a
            # size that cannot just fade out (a smaller one may come and go in a search too).
            sides = np.linalg.norm(pred.found_px - pred.found_px[:, [1, 2, 3, 0]], axis=2).min(axis=1)
            big = [m for m, side in zip(pred.found_ids, sides.tolist(), strict=True) if side >= SURE_SIDE_PX]
            need = pred.expected_ids | set(big)
            if before is None or before.shape != image.shape or not ids or not need.issubset(ids):
                return None
            guess = (round(pred.motion_px[0]), round(pred.motion_px[1]))
            shift = image_shift(before, image, pred.board_box, guess, TRACK_SEARCH_PX)
            if shift is None or shift[2] < TRACK_MIN_CORRELATION:
                return None
            start = pred.quads_px + np.array([shift[0], shift[1]])
            # Needed are the markers predicted in view, clear of the image's edges: one at an
            # edge may be leaving the view (and the search would drop it there too).
            clear = set(_clear_of_edges(ids, start, image.shape[1], image.shape[0]))
            need = (need & set(_clear_of_edges(ids, start, image.shape[1], image.shape[0], 0.0))) | clear
            to_ideal, to_pixels = self._maps
            book = self._book
            reach = TRACK_REACH_PX
            quads, fitted = refine_quads(image, start, book.cells, to_ideal, to_pixels, reach, reach, TRACK_STEP_PX)
            # A fit whose corners moved most of its profiles' reach may have found an edge only
            # partly (or at their end): fitted again from there, with short profiles that now
            # cross the edges where they are, it must then hardly move.
            moved = np.abs(quads - start).max(axis=(1, 2))
            side = np.linalg.norm(start - start[:, [1, 2, 3, 0]], axis=2).min(axis=1)
            own_reach = np.clip(0.45 * side / book.cells, 1.0, reach)
            again = np.flatnonzero(fitted & (moved > TRACK_CONVERGED * own_reach))
            if len(again):
                q2, ok2 = refine_quads(
                    image,
                    quads[again],
                    book.cells,
                    to_ideal,
                    to_pixels,
                    SETTLE_REACH_PX,
                    SETTLE_REACH_PX,
                    SETTLE_STEP_PX,
                )
                settled = ok2 & (np.abs(q2 - quads[again]).max(axis=(1, 2)) <= TRACK_SETTLED_PX)
                quads[again] = q2
                fitted[again] = settled
            max_errors = int(BORDER_ERROR_RATE * book.marker_size**2)
            ok, dist = confirm_markers(
                image,
                quads,
                np.asarray(ids, dtype=np.int64),
                book,
                self._cfg.min_border_contrast,
                max_errors,
                self._grid,
            )
            # A marker cut by the image's edge can still fit and read (the image is extended
            # by its border pixels): its corners are not where the marker's are. The search
            # drops such quads too.
            h, w = image.shape[:2]
            m = IMAGE_MARGIN_PX
            within = (quads.min(axis=1) >= m).all(axis=1) & (quads.max(axis=1) <= [w - 1 - m, h - 1 - m]).all(axis=1)
            good = np.flatnonzero(ok & fitted & within).tolist()
            if not need.issubset(ids[k] for k in good):
                return None
            scale = book.max_correction_bits + 1
            out = [MarkerDetection(ids[k], quads[k], 1.0 - float(dist[k]) / scale) for k in good]
            out.sort(key=lambda d: d.marker_id)
            return tuple(out)
        finally:
            times["corners"] += time.perf_counter_ns() - t

    def _has_board_marker(self, dets: tuple[MarkerDetection, ...]) -> bool:
        ids = self._board.ids
        return any(d.marker_id in ids for d in dets)

    def _candidates(
        self, image: ImageU8, region: Region, factor: int, window: int, times: dict[str, int]
    ) -> _Candidates:
        """One pass over ``region`` decimated by ``factor``: the decoded candidates, with their
        corners in full-frame pixels, clockwise, not yet in the marker's own order."""
        cfg = self._cfg
        book = self._book
        cells = book.cells
        crop = image[region.y0 : region.y1, region.x0 : region.x1]
        if crop.shape[0] < 8 or crop.shape[1] < 8:
            return _Candidates.empty(region, factor)
        t = time.perf_counter_ns()
        if factor > 1:
            small = cv2.resize(crop, (crop.shape[1] // factor, crop.shape[0] // factor), interpolation=cv2.INTER_AREA)
            crop = np.asarray(small, dtype=np.uint8)
        work = gaussian_blur(crop, cfg.blur_sigma_px)
        t, times["blur"] = _lap(t, times["blur"])
        binary = adaptive_threshold(work, window)
        t, times["threshold"] = _lap(t, times["threshold"])
        # Decimated, a pixel of border is already several: keep quads one pixel off the edge.
        border = 2.0 if factor == 1 else 1.0
        min_side = self._config.min_marker_side_px
        qf = QuadFilter(min_side, float(max(crop.shape)), cfg.min_side_ratio, 0.03, border)
        quads = find_quads(binary, qf)
        t, times["quads"] = _lap(t, times["quads"])
        means = warp_cells(crop, quads, cells, grid=self._grid)
        t, times["warp"] = _lap(t, times["warp"])
        bits, valid = read_bits(means)
        ok = valid & (border_contrast(means) >= cfg.min_border_contrast)
        ok &= border_errors(bits) <= int(BORDER_ERROR_RATE * book.marker_size**2)
        t, times["bits"] = _lap(t, times["bits"])
        ids, rotation, dist = decode(book, bits[ok][:, 1:-1, 1:-1])
        found = ids >= 0
        quads = quads[ok][found]
        offset = np.array([region.x0, region.y0], dtype=np.float64)
        # A decimated pixel centre u lies at (u + 0.5) * factor - 0.5 in the full frame.
        quads = (quads + 0.5) * factor - 0.5 + offset
        t, times["decode"] = _lap(t, times["decode"])
        return _Candidates(ids[found], rotation[found], dist[found], quads, region, factor)

    def _finish(self, image: ImageU8, passes: list[_Candidates], times: dict[str, int]) -> tuple[MarkerDetection, ...]:
        """Merge the passes' candidates: duplicates out, corners refined, marker order."""
        t = time.perf_counter_ns()
        if not passes:  # an image too small for any pass
            return ()
        ids = np.concatenate([p.ids for p in passes])
        if len(ids) == 0:
            return ()
        quads = np.concatenate([p.quads for p in passes])
        rotation = np.concatenate([p.rotation for p in passes])
        dist = np.concatenate([p.dist for p in passes])
        factor = np.concatenate([np.full(len(p.ids), p.factor) for p in passes])
        region = [p.region for p in passes for _ in range(len(p.ids))]
        keep = remove_duplicates(ids, quads, factor)
        t, times["dedupe"] = _lap(t, times["dedupe"])
        cells = self._book.cells
        out = []
        for f in sorted(set(factor[keep].tolist())):
            sel = keep[factor[keep] == f]
            refined, fitted = self._refine(image, quads[sel], int(f))
            for n, k in enumerate(sel):
                if not fitted[n] and _near_edge(quads[k], region[k], cells, int(f)):
                    # A marker cut by the edge of the image (or window) can still decode, but
                    # its contour follows the cut: unconfirmed by the edge fit, it is dropped
                    # rather than handed to the pose with wrong corners.
                    continue
                q = order_corners(refined[n], int(rotation[k]))
                quality = 1.0 - float(dist[k]) / (self._book.max_correction_bits + 1)
                out.append(MarkerDetection(int(ids[k]), q, quality))
        t, times["refine"] = _lap(t, times["refine"])
        out.sort(key=lambda d: d.marker_id)
        return tuple(out)

    def _refine(self, image: ImageU8, quads: FloatArray, factor: int) -> tuple[FloatArray, BoolArray]:
        """Sub-pixel corners of Mx4x2 clockwise quads on the full-resolution image, and which
        of them an edge fit confirmed (always True for "subpix" and "none")."""
        method = self._cfg.refine
        if method == "none" or len(quads) == 0:
            return quads, np.ones(len(quads), dtype=bool)
        if method == "subpix":
            pts = quads.astype(np.float32).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.01)
            win = 2 + 2 * factor
            cv2.cornerSubPix(image, pts, (win, win), (-1, -1), crit)
            return np.asarray(pts.reshape(-1, 4, 2), dtype=np.float64), np.ones(len(quads), dtype=bool)
        to_ideal, to_pixels = self._maps
        cells = self._book.cells
        q, ok = refine_quads(image, quads, cells, to_ideal, to_pixels, 1.5 + 1.5 * factor, 2.0 + factor)
        if factor == 1:
            return q, ok
        # From a decimated image the corners can be several pixels off: a second fit starts
        # from the first one's, so its profiles cross the edges squarely and where they are.
        q2, ok2 = refine_quads(image, q, cells, to_ideal, to_pixels, 1.5, 2.0)
        return q2, ok & ok2


@dataclass(frozen=True)
class _Candidates:
    """Decoded candidates of one pass: ids, rotations, Hamming distances, full-frame quads."""

    ids: npt.NDArray[np.int64]
    rotation: npt.NDArray[np.int64]
    dist: npt.NDArray[np.int64]
    quads: FloatArray
    region: Region
    factor: int

    @staticmethod
    def empty(region: Region, factor: int) -> _Candidates:
        z = np.zeros(0, dtype=np.int64)
        return _Candidates(z, z, z, np.zeros((0, 4, 2)), region, factor)


def _clear_of_edges(
    ids: tuple[int, ...], q: FloatArray, width_px: int, height_px: int, min_side_px: float = SURE_SIDE_PX
) -> list[int]:
    """The markers ``ids`` predicted at ``q`` (Kx4x2) at least ``min_side_px`` across and
    CLEAR_OF_EDGES_PX inside the image: in view, so a search would find them even if none was
    found before (one just come into view is then found by the window search, and tracked from
    the next frame on)."""
    if len(q) == 0:
        return []
    side = np.linalg.norm(q - q[:, [1, 2, 3, 0]], axis=2).min(axis=1)
    m = CLEAR_OF_EDGES_PX
    lo = q.min(axis=1)
    hi = q.max(axis=1)
    clear = (side >= min_side_px) & (lo >= m).all(axis=1) & (hi < np.array([width_px, height_px]) - m).all(axis=1)
    return [ids[k] for k in np.flatnonzero(clear).tolist()]


def _near_edge(quad: FloatArray, region: Region, cells: int, factor: int) -> bool:
    """Whether a quad comes within a cell (or a few pixels) of its search region's edge."""
    cell = float(np.linalg.norm(quad - np.roll(quad, -1, axis=0), axis=1).min()) / cells
    d = min(
        quad[:, 0].min() - region.x0,
        region.x1 - 1 - quad[:, 0].max(),
        quad[:, 1].min() - region.y0,
        region.y1 - 1 - quad[:, 1].max(),
    )
    return bool(d <= max(cell, 3.0 * factor))


def _lap(t: int, acc: int) -> tuple[int, int]:
    now = time.perf_counter_ns()
    return now, acc + (now - t)
