"""The logo detector: finds a pad's logo (an "H", a company logo) in a grayscale image.

Pixels only, as the marker detectors: it is built from the logo's artwork (as they are from
their dictionary) and takes no camera model and reads no config. Per frame, on each level of an
image pyramid (so that every logo size is looked for at a level where it spans 36-72 px, the
size the threshold window and the fit are made for; the full-resolution level takes 12-72 px):

1. **threshold**: adaptive mean threshold, black parts of the image;
2. **contours**: connected components, filtered by size and fill, then each one's outline;
3. **shape filter**: the outline's solidity (area over its convex hull's) against the artwork's
   main part, then a Hu-moment shape match (``cv2.matchShapes``);
4. **binary hash**: the artwork's high-contrast cells (wholly black or wholly white on a 16x16
   grid) are read in the thresholded image under a similarity placed by the component's centroid
   and area, at every orientation 5 degrees apart; the best orientation must agree on most cells.
   Cheap, and what rejects most false candidates;
5. **fit**: a homography from the artwork's square to the image, fitted to the whole logo (its
   outline and inside) by ECC (``cv2.findTransformECC``) from the hash's placement, checked by
   its correlation and the hash read again through it;
6. the four corners of the logo's square, in full-resolution pixels.

An artwork with ``symmetry`` alike orientations (2 for an "H") gives corners in one of them; the
detection says so and the pose step chooses (:mod:`landing_target.vision.logo_pose`).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8, LogoDetection

_TPL_PX = 64  # the artwork's square for the fit
_HASH_CELLS = 16
_LEVEL_MIN_PX = 36.0  # levels above the first look for logos of 36-72 px
_LEVEL_MAX_PX = 72.0
_THRESH_WINDOW_PX = 41
_THRESH_C = 8.0
_MAX_CANDIDATES = 40  # per level, largest first: a bound on the time a cluttered frame costs
# Loose on purpose: a logo of 20 px, blurred, has lost its corners (Hu distance 0.7 for an "H");
# the hash and the fit are what reject, these only spare them the obvious non-candidates.
_MAX_SOLIDITY_DIFF = 0.25
_MAX_SHAPE_DISTANCE = 1.0
_ANGLES = np.deg2rad(np.arange(0.0, 360.0, 5.0))


def _outer_contour(mask: npt.NDArray[np.uint8]) -> npt.NDArray[np.int32] | None:
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    return np.asarray(max(contours, key=cv2.contourArea), dtype=np.int32)


@dataclass(frozen=True)
class _Part:
    """A black part of the artwork a candidate component is compared with: its outline (256 px
    artwork), solidity, centroid and area (fit-template pixels) and fraction of the square."""

    contour: npt.NDArray[np.int32]
    solidity: float
    cent: FloatArray
    area: float
    fraction: float


def _parts(big: npt.NDArray[np.bool_]) -> list[_Part]:
    """The artwork's large black parts (at least a quarter of the largest), and the same after
    closings of an eighth and a fifth of the square: far away, blur joins parts a narrow white gap
    separates (a marker's quiet zone across an "H"), and the image then shows one part."""
    out: list[_Part] = []
    layers = [big] + [
        cv2.morphologyEx(big.astype(np.uint8), cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))) > 0
        for k in (33, 51)
    ]
    f = _TPL_PX / 256.0
    for layer in layers:
        n, labels, stats, cents = cv2.connectedComponentsWithStats(layer.astype(np.uint8), connectivity=8)
        if n < 2:
            continue
        areas = stats[1:, cv2.CC_STAT_AREA]
        for k in np.flatnonzero(areas >= 0.25 * areas.max())[:4] + 1:
            area = float(stats[k, cv2.CC_STAT_AREA])
            cent = (np.asarray(cents[k], dtype=np.float64) + 0.5) * f - 0.5
            if any(abs(p.area - area * f * f) < 1e-6 * area and np.allclose(p.cent, cent) for p in out):
                continue  # the same part again (a closing that joined nothing)
            contour = _outer_contour(np.asarray(labels == k, dtype=np.uint8))
            if contour is None:
                continue
            out.append(_Part(contour, _solidity(contour), cent, area * f * f, area / (256.0 * 256.0)))
    if not out:
        raise ValueError("the artwork has no black part")
    return out


def _solidity(contour: npt.NDArray[np.int32]) -> float:
    hull = cv2.convexHull(contour)
    ha = float(cv2.contourArea(hull))
    return float(cv2.contourArea(contour)) / ha if ha > 0 else 0.0


class LogoDetector:
    """Finds one artwork in grayscale images. ``min_side_px``: the smallest logo square looked
    for, in full-resolution pixels. ``min_hash`` and ``min_correlation`` are the acceptance
    thresholds of the hash and of the fit."""

    name = "logo"

    def __init__(
        self,
        artwork: ImageU8,
        symmetry: int = 1,
        min_side_px: float = 12.0,
        min_hash: float = 0.85,
        min_correlation: float = 0.8,
    ) -> None:
        self.symmetry = symmetry
        self.min_side_px = min_side_px
        self.min_hash = min_hash
        self.min_correlation = min_correlation
        big = cv2.resize(artwork, (256, 256), interpolation=cv2.INTER_AREA) < 128
        self._parts = _parts(big)
        self._black_fraction = float(np.mean(big))
        tpl = cv2.resize(artwork, (_TPL_PX, _TPL_PX), interpolation=cv2.INTER_AREA).astype(np.float32)
        self._tpl = np.asarray(tpl, dtype=np.float32)
        cells = cv2.resize((big * 1.0).astype(np.float32), (_HASH_CELLS,) * 2, interpolation=cv2.INTER_AREA)
        pure = (cells < 0.1) | (cells > 0.9)
        cell = _TPL_PX / _HASH_CELLS
        jj, ii = np.nonzero(pure)
        self._hash_pts = np.column_stack([(ii + 0.5) * cell - 0.5, (jj + 0.5) * cell - 0.5])  # x, y
        self._hash_bits = cells[jj, ii] > 0.5  # True = black
        self.last_times_ms: dict[str, float] = {}
        # Candidates stopped at each check since construction (what rejects false ones, and how early).
        self.rejected: Counter[str] = Counter()

    def _reject(self, stage: str) -> LogoDetection | None:
        """Count a candidate stopped at ``stage``; no detection."""
        self.rejected[stage] += 1
        return None

    def reset(self) -> None:
        """No frame-to-frame state: every frame is searched in full."""

    def detect(self, image: ImageU8) -> tuple[LogoDetection, ...]:
        """Every instance of the logo found, best first (corners in full-resolution pixels)."""
        t0 = time.perf_counter()
        found: list[LogoDetection] = []
        level_img = image
        level = 0
        while True:
            lo = self.min_side_px if level == 0 else _LEVEL_MIN_PX
            last = min(level_img.shape[:2]) < 2 * _LEVEL_MAX_PX or level >= 6
            # The coarsest level takes every larger logo too (one filling the view).
            found.extend(self._search_level(level_img, level, lo, math.inf if last else _LEVEL_MAX_PX))
            if last:
                break
            level_img = np.asarray(cv2.pyrDown(level_img), dtype=np.uint8)
            level += 1
        out = self._distinct(found)
        self.last_times_ms = {"total": (time.perf_counter() - t0) * 1e3}
        return out

    @staticmethod
    def _distinct(found: list[LogoDetection]) -> tuple[LogoDetection, ...]:
        """One detection per logo (a size near a level boundary can be found at two levels)."""
        found.sort(key=lambda d: -d.score)
        kept: list[LogoDetection] = []
        for d in found:
            c = d.corners_px.mean(axis=0)
            if all(float(np.linalg.norm(c - k.corners_px.mean(axis=0))) > 0.3 * k.side_px for k in kept):
                kept.append(d)
        return tuple(kept)

    def _search_level(self, img: ImageU8, level: int, lo_px: float, hi_px: float) -> list[LogoDetection]:
        window = min(_THRESH_WINDOW_PX, (min(img.shape[:2]) // 2) * 2 - 1)
        if window < 3:
            return []
        binary = np.asarray(
            cv2.adaptiveThreshold(img, 1, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, window, _THRESH_C),
            dtype=np.uint8,
        )
        n, labels_, stats, cents = cv2.connectedComponentsWithStats(binary, connectivity=8)
        labels = np.asarray(labels_, dtype=np.int32)
        if n < 2:
            return []
        st = stats[1:]
        area = st[:, cv2.CC_STAT_AREA].astype(np.float64)
        bw, bh = st[:, cv2.CC_STAT_WIDTH], st[:, cv2.CC_STAT_HEIGHT]
        extent = np.maximum(bw, bh).astype(np.float64)
        ok = np.zeros(len(st), dtype=bool)
        for part in self._parts:
            # The side of the logo's square that a component of this area implies, were it this part.
            side = np.sqrt(area / part.fraction)
            ok |= (side >= lo_px) & (side < hi_px) & (extent <= 1.5 * side) & (extent >= 0.25 * side)
        # Away from the image's edge: a logo cut by it cannot be fitted.
        x, y = st[:, cv2.CC_STAT_LEFT], st[:, cv2.CC_STAT_TOP]
        ok &= (x > 1) & (y > 1) & (x + bw < img.shape[1] - 1) & (y + bh < img.shape[0] - 1)
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(-area[idx])][:_MAX_CANDIDATES]
        out = []
        for i in idx:
            for part in self._parts:
                det = self._candidate(img, binary, labels, int(i) + 1, st[i], cents[i + 1], float(area[i]), level, part)
                if det is not None:
                    out.append(det)
                    break
        return out

    def _candidate(
        self,
        img: ImageU8,
        binary: npt.NDArray[np.uint8],
        labels: npt.NDArray[np.int32],
        label: int,
        stat: npt.NDArray[np.int32],
        centroid: FloatArray,
        area: float,
        level: int,
        part: _Part,
    ) -> LogoDetection | None:
        x, y, w, h = (int(v) for v in stat[:4])
        mask = np.asarray(labels[y : y + h, x : x + w] == label, dtype=np.uint8)
        contour = _outer_contour(np.pad(mask, 1))
        if contour is None or len(contour) < 8:
            return self._reject("contour")
        # Shape filter: solidity, then a Hu-moment match (scale and rotation invariant).
        side = math.sqrt(area / part.fraction)
        if side < (self.min_side_px if level == 0 else _LEVEL_MIN_PX) * 0.9:
            return self._reject("size")
        if abs(_solidity(contour) - part.solidity) > _MAX_SOLIDITY_DIFF:
            return self._reject("solidity")
        if cv2.matchShapes(contour, part.contour, cv2.CONTOURS_MATCH_I2, 0.0) > _MAX_SHAPE_DISTANCE:
            return self._reject("shape")
        # Binary hash at the best of the orientations, under a similarity from the centroid and area.
        scale = math.sqrt(area / part.area)
        c = np.asarray(centroid, dtype=np.float64)
        p = self._hash_pts - part.cent
        cos, sin = np.cos(_ANGLES)[:, None], np.sin(_ANGLES)[:, None]
        u = c[0] + scale * (cos * p[:, 0] - sin * p[:, 1])
        v = c[1] + scale * (sin * p[:, 0] + cos * p[:, 1])
        hh, ww = binary.shape
        ui = np.clip(np.rint(u).astype(np.int64), 0, ww - 1)
        vi = np.clip(np.rint(v).astype(np.int64), 0, hh - 1)
        agree = np.mean((binary[vi, ui] > 0) == self._hash_bits[None, :], axis=1)
        best = int(np.argmax(agree))
        if agree[best] < self.min_hash - 0.1:  # the fit below can still straighten a tilted view
            return self._reject("hash")
        a = float(_ANGLES[best])
        ca, sa = math.cos(a), math.sin(a)
        warp = np.array(
            [
                [scale * ca, -scale * sa, c[0] - scale * (ca * part.cent[0] - sa * part.cent[1])],
                [scale * sa, scale * ca, c[1] - scale * (sa * part.cent[0] + ca * part.cent[1])],
                [0.0, 0.0, 1.0],
            ],
            dtype=np.float32,
        )
        # Fit a homography to the whole logo (ECC) in a window around it.
        margin = int(math.ceil(0.6 * scale * _TPL_PX)) + 4
        cx, cy = int(c[0]), int(c[1])
        x0, y0 = max(cx - margin, 0), max(cy - margin, 0)
        x1, y1 = min(cx + margin, ww), min(cy + margin, hh)
        roi = img[y0:y1, x0:x1].astype(np.float32)
        shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], dtype=np.float32)
        warp_roi = shift @ warp
        try:
            # (the stubs lack the overload with no mask and a filter size)
            rho, warp_roi = cv2.findTransformECC(  # type: ignore[call-overload]
                self._tpl,
                roi,
                warp_roi,
                cv2.MOTION_HOMOGRAPHY,
                (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-4),
                None,
                3,
            )
        except cv2.error:
            return self._reject("fit")
        if not math.isfinite(rho) or rho < self.min_correlation:
            return self._reject("correlation")
        hom = np.linalg.inv(shift.astype(np.float64)) @ warp_roi.astype(np.float64)
        # The pad is seen from its printed side: a mirrored fit is not the logo.
        if np.linalg.det(hom[:2, :2]) <= 0:
            return self._reject("mirrored")
        hp = np.column_stack([self._hash_pts, np.ones(len(self._hash_pts))]) @ hom.T
        if np.any(hp[:, 2] <= 0):
            return None
        hu = np.clip(np.rint(hp[:, 0] / hp[:, 2]).astype(np.int64), 0, ww - 1)
        hv = np.clip(np.rint(hp[:, 1] / hp[:, 2]).astype(np.int64), 0, hh - 1)
        agreement = float(np.mean((binary[hv, hu] > 0) == self._hash_bits))
        if agreement < self.min_hash:
            return self._reject("hash_fit")
        e = _TPL_PX - 0.5
        sq = np.array([[-0.5, -0.5, 1.0], [e, -0.5, 1.0], [e, e, 1.0], [-0.5, e, 1.0]]) @ hom.T
        if np.any(sq[:, 2] <= 0):
            return None
        corners = sq[:, :2] / sq[:, 2:3]
        f = float(2**level)
        corners = corners * f  # pyrDown's pixel i is centred on its input's pixel 2i
        if not np.all(np.isfinite(corners)):
            return None
        return LogoDetection(corners, float(rho), self.symmetry)
