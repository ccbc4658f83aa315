"""The native detector: the stages of :mod:`.stages` run over a search window of the frame.

Per frame it chooses where to look (the whole frame, or a window around the board seen in the
previous frame), at what resolution (a decimated image when every marker expected is large),
runs blur -> adaptive threshold -> quads -> warp -> bits -> decode -> duplicate removal ->
sub-pixel corners, and falls back to a full-resolution full-frame search whenever the window
loses the board. The only state is that prediction and the frame counter of the schedule.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from landing_target.camera.model import CameraModel
from landing_target.config.model import DetectorConfig
from landing_target.types import FloatArray, ImageU8, MarkerDetection
from landing_target.vision.board import BoardSpec
from landing_target.vision.dictionaries import load_dictionary
from landing_target.vision.native.corners import refine_quads
from landing_target.vision.native.codebook import Codebook, build_codebook, decode
from landing_target.vision.native.stages import (
    BoolArray,
    QuadFilter,
    adaptive_threshold,
    border_contrast,
    border_errors,
    find_quads,
    gaussian_blur,
    order_corners,
    read_bits,
    remove_duplicates,
    threshold_window_px,
    warp_cells,
)
from landing_target.vision.native.tracking import BoardPrediction, Region, choose_decimation, predict_board
from landing_target.vision.refine import ideal_maps

log = logging.getLogger(__name__)

STAGES = ("blur", "threshold", "quads", "warp", "bits", "decode", "dedupe", "refine", "track")
# OpenCV's maxErroneousBitsInBorderRate: white cells tolerated in the border, per bit cell.
BORDER_ERROR_RATE = 0.35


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
        dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
        ids = board.ids if self._cfg.board_ids_only else None
        self._book: Codebook = build_codebook(dictionary, ids, self._cfg.error_correction_rate)
        self._maps = ideal_maps(camera) if camera is not None else (None, None)
        self._prediction: BoardPrediction | None = None
        self._since_full = 0
        self.last_stage_times_ns: dict[str, int] = dict.fromkeys((*STAGES, "total"), 0)
        self.last_search = ""

    @property
    def codebook(self) -> Codebook:
        return self._book

    def reset(self) -> None:
        """Forget the tracked board: the next frame is searched in full."""
        self._prediction = None
        self._since_full = 0

    def detect(self, image: ImageU8) -> tuple[MarkerDetection, ...]:
        t0 = time.perf_counter_ns()
        times = dict.fromkeys(STAGES, 0)
        if image.ndim == 3:
            image = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        h, w = image.shape[:2]
        cfg = self._cfg
        full = Region(0, 0, w, h)
        pred = self._prediction if cfg.tracking else None
        full_due = pred is None or self._since_full + 1 >= cfg.full_search_every
        expected = pred.min_expected_side_px if pred is not None else None
        factor = choose_decimation(expected, cfg.decimate_min_side_px, cfg.max_decimation) if cfg.decimate else 1
        region = full if full_due or pred is None else pred.region
        kind = "full" if region == full else "window"
        dets = self._search(image, region, factor, expected, times)
        if not self._has_board_marker(dets) and (region != full or factor > 1):
            # Lost in the window (or by the decimated pass): search everything at full resolution.
            dets = self._search(image, full, 1, None, times)
            kind += "+full"
            full_due = True
        self.last_search = kind + (f"/{factor}" if factor > 1 else "")
        self._since_full = 0 if full_due else self._since_full + 1
        t1 = time.perf_counter_ns()
        if cfg.tracking:
            self._prediction = predict_board(
                self._board, dets, w, h, self._config.min_marker_side_px, cfg.roi_margin
            )
        times["track"] += time.perf_counter_ns() - t1
        times["total"] = time.perf_counter_ns() - t0
        self.last_stage_times_ns = times
        return dets

    def _has_board_marker(self, dets: tuple[MarkerDetection, ...]) -> bool:
        ids = self._board.ids
        return any(d.marker_id in ids for d in dets)

    def _search(
        self,
        image: ImageU8,
        region: Region,
        factor: int,
        expected_side_px: float | None,
        times: dict[str, int],
    ) -> tuple[MarkerDetection, ...]:
        cfg = self._cfg
        book = self._book
        cells = book.cells
        crop = image[region.y0 : region.y1, region.x0 : region.x1]
        if crop.shape[0] < 8 or crop.shape[1] < 8:
            return ()
        t = time.perf_counter_ns()
        if factor > 1:
            small = cv2.resize(
                crop, (crop.shape[1] // factor, crop.shape[0] // factor), interpolation=cv2.INTER_AREA
            )
            crop = np.asarray(small, dtype=np.uint8)
        work = gaussian_blur(crop, cfg.blur_sigma_px)
        t, times["blur"] = _lap(t, times["blur"])
        min_side = self._config.min_marker_side_px
        side_for_window = (expected_side_px if expected_side_px is not None else min_side) / factor
        window = threshold_window_px(max(side_for_window, min_side), cells, cfg.window_cells)
        binary = adaptive_threshold(work, window)
        t, times["threshold"] = _lap(t, times["threshold"])
        qf = QuadFilter(min_side, float(max(crop.shape)), cfg.min_side_ratio)
        quads = find_quads(binary, qf)
        t, times["quads"] = _lap(t, times["quads"])
        means = warp_cells(crop, quads, cells)
        t, times["warp"] = _lap(t, times["warp"])
        bits, valid = read_bits(means)
        ok = valid & (border_contrast(means) >= cfg.min_border_contrast)
        ok &= border_errors(bits) <= int(BORDER_ERROR_RATE * book.marker_size**2)
        t, times["bits"] = _lap(t, times["bits"])
        ids, rotation, dist = decode(book, bits[ok][:, 1:-1, 1:-1])
        quads_ok = quads[ok]
        found = ids >= 0
        ids, rotation, dist, quads_ok = ids[found], rotation[found], dist[found], quads_ok[found]
        t, times["decode"] = _lap(t, times["decode"])
        keep = remove_duplicates(ids, quads_ok)
        t, times["dedupe"] = _lap(t, times["dedupe"])
        offset = np.array([region.x0, region.y0], dtype=np.float64)
        # Corners in full-frame pixels (a decimated pixel centre u is at (u + 0.5) * f - 0.5).
        full_quads = (quads_ok[keep] + 0.5) * factor - 0.5 + offset
        refined, fitted = self._refine(image, full_quads, factor)
        # A marker cut by the edge of the image (or of the window) can still decode, but its
        # contour follows the cut, not the marker: where the edge fit could not confirm its
        # corners, one that close to the edge is dropped rather than given a wrong pose.
        cell = np.linalg.norm(full_quads - np.roll(full_quads, -1, axis=1), axis=2).min(axis=1) / cells
        edge_dist = np.minimum(
            np.minimum(full_quads[..., 0].min(axis=1) - region.x0, region.x1 - 1 - full_quads[..., 0].max(axis=1)),
            np.minimum(full_quads[..., 1].min(axis=1) - region.y0, region.y1 - 1 - full_quads[..., 1].max(axis=1)),
        )
        trusted = fitted | (edge_dist > np.maximum(cell, 3.0 * factor))
        out = []
        for n, k in enumerate(keep):
            if not trusted[n]:
                continue
            q = order_corners(refined[n], int(rotation[k]))
            quality = 1.0 - float(dist[k]) / (book.max_correction_bits + 1)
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


def _lap(t: int, acc: int) -> tuple[int, int]:
    now = time.perf_counter_ns()
    return now, acc + (now - t)
