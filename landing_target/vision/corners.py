"""Sub-pixel corners from straight-line fits to the four outer edges, every marker at once.

A corner from a contour sits on the pixel grid, and ``cornerSubPix`` looks only at a small
window around it, where the marker's inner bits disturb the gradient. The whole outer edge,
black border against the white quiet zone, says far more about where the corner is (the
approach of AprilTag's quad fitting). Shared by both detector backends. Two choices matter:

* The edge position along each profile across the edge is where the intensity crosses halfway
  between the local black and white levels. Under any symmetric blur that is exactly the edge
  (a gradient maximum found on a bilinearly interpolated profile is biased toward pixel
  centres), and it does not depend on the blur's width.
* All profiles of all markers are sampled by one ``cv2.remap`` and all lines are fitted by
  closed-form weighted total least squares in numpy, so refining ten markers costs about as
  much as refining one.

With lens distortion the edge points are undistorted before the fit (an edge is straight only
in the ideal image) and the intersections distorted back, so corners stay in image pixels.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8

PointMap = Callable[[FloatArray], FloatArray]

_STEP_PX = 0.25
# Edge k-1 for each edge k of a quad, and corner k+1 for each corner k.
_PREVIOUS_EDGE = np.array([3, 0, 1, 2])
_NEXT_CORNER = np.array([1, 2, 3, 0])
# (dy, dx) * this = (dy, -dx): an edge direction turned to its outward normal.
_TURN_LEFT = np.array([1.0, -1.0])


def edge_points(
    image: ImageU8,
    quads: FloatArray,
    cells: int,
    max_reach_px: float = 3.0,
    samples_per_edge: int = 14,
    step_px: float = _STEP_PX,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Sub-pixel points on each quad's four outer edges.

    Returns (Mx4xNx2 points, Mx4xN validity). Edge e runs from corner e to corner e+1. Each
    profile crosses the edge along its outward normal, reaching 0.45 cell to either side (so
    it stays within the black border inside and the quiet zone outside) but no more than
    ``max_reach_px``, which should cover the error of the corners given. Every profile has the
    same number of samples, spread over its own marker's reach (at most ``step_px`` apart), so
    all of them are reduced together without masks. (Written for few numpy calls: on a few
    markers their fixed cost, not the arithmetic, is what the refinement costs.)
    """
    m = len(quads)
    n = samples_per_edge
    vec = quads[:, _NEXT_CORNER] - quads  # M x 4 x 2
    length = np.hypot(vec[..., 0], vec[..., 1])  # M x 4
    reach = np.minimum(np.maximum(length.min(axis=1) * (0.45 / cells), 1.0), max(1.0, max_reach_px))  # M
    k = max(1, math.ceil(float(reach.max()) / step_px))
    # Outward normal of a clockwise (image y down) quad, the edge direction turned left, scaled
    # to the marker's reach: offset j of 2k+1 lies at (j - k) / k of it.
    along = vec[..., ::-1] * (reach[:, None] / np.maximum(length, 1e-9))[..., None] * _TURN_LEFT  # M x 4 x 2
    ts = np.linspace(0.1, 0.9, n)[:, None]
    base = quads[:, :, None, :] + ts * vec[:, :, None, :]  # M x 4 x N x 2
    # Profiles are laid out offset-major (S rows, one column per edge sample, P = M*4*N), so
    # every reduction across a profile is an element-wise operation between whole rows.
    unit = np.arange(-k, k + 1, dtype=np.float64)[:, None, None] / k  # S x 1 x 1
    maps = (base.reshape(1, -1, 2) + unit * np.repeat(along.reshape(-1, 2), n, axis=0)).astype(np.float32)
    p_total = maps.shape[1]
    cols = 30000  # remap's map size limit is 32767
    if p_total <= cols:
        prof = cv2.remap(image, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    else:
        prof = np.empty(maps.shape[:2], dtype=np.float32)
        for i in range(0, p_total, cols):
            part = np.ascontiguousarray(maps[:, i : i + cols])
            prof[:, i : i + cols] = cv2.remap(image, part, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    black = prof[: k + 1].min(axis=0)
    white = prof[k:].max(axis=0)
    mid = (black + white) * 0.5
    above = prof >= mid
    # A crossing from below to above halfway between offset j and j + 1; the one with the
    # steepest rise is the edge (noise can add spurious crossings).
    cross = above[1:] > above[:-1]
    grad = prof[1:] - prof[:-1]
    j = np.where(cross, grad, -np.inf).argmax(axis=0)
    column = np.arange(p_total)
    rise = grad[j, column]
    frac = np.minimum(np.maximum((mid - prof[j, column]) / np.maximum(rise, 1e-6), 0.0), 1.0)
    offset = (j + frac.astype(np.float64) - k) * (1.0 / k)  # in units of the marker's reach
    valid = (cross[j, column] & (white - black > 8.0)).reshape(m, 4, n) & (length >= 6.0)[..., None]
    points = base + offset.reshape(m, 4, n, 1) * along[:, :, None, :]
    return points, valid


def fit_lines(points: FloatArray, valid: npt.NDArray[np.bool_]) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """Total-least-squares lines through each edge's valid points, one outlier-rejection pass.

    Returns (centroid ...x2, unit direction ...x2, ok ...) over the leading axes of ``points``.
    The line's direction is that of the points' largest spread, from their weighted second
    moments (all six sums in one batched product), taken about each edge's first point to
    keep them well conditioned.
    """
    lead = points.shape[:-2]
    n = points.shape[-2]
    rel = points - points[..., :1, :]
    x = rel[..., 0]
    y = rel[..., 1]
    feats = np.empty(lead + (n, 6))
    feats[..., 0] = 1.0
    feats[..., 1:3] = rel
    feats[..., 3] = x * x
    feats[..., 4] = y * y
    feats[..., 5] = x * y
    w = valid.astype(np.float64)
    for rejection in (True, False):
        mom = np.matmul(w[..., None, :], feats)[..., 0, :]  # ... x 6
        sw = np.maximum(mom[..., 0], 1e-9)
        mean = mom[..., 1:] / sw[..., None]
        cx, cy = mean[..., 0], mean[..., 1]
        theta = 0.5 * np.arctan2(2.0 * (mean[..., 4] - cx * cy), (mean[..., 2] - cx * cx) - (mean[..., 3] - cy * cy))
        cos, sin = np.cos(theta), np.sin(theta)
        if not rejection:
            break
        # Points farther from the first line than 3 sigma (robust: from the median absolute
        # residual of the points in use, which sort first) are left out of the second fit.
        resid = np.abs((x - cx[..., None]) * sin[..., None] - (y - cy[..., None]) * cos[..., None])
        srt = np.sort(np.where(w > 0, resid, np.inf), axis=-1).reshape(-1, n)
        mid_i = np.minimum(sw.reshape(-1).astype(np.intp) // 2, n - 1)
        med = srt[np.arange(len(srt)), mid_i].reshape(lead)
        limit = np.maximum(np.where(np.isfinite(med), med, 0.0) * (3.0 * 1.4826), 0.05)
        w = w * (resid <= limit[..., None])
    ok = w.sum(axis=-1) >= 4
    centre = points[..., 0, :] + mean[..., :2]
    return centre, np.stack([cos, sin], axis=-1), np.asarray(ok, dtype=bool)


def refine_quads(
    image: ImageU8,
    quads_px: FloatArray,
    cells: int,
    to_ideal: PointMap | None = None,
    to_pixels: PointMap | None = None,
    max_shift_px: float = 3.0,
    max_reach_px: float = 3.0,
    step_px: float = _STEP_PX,
    samples_per_edge: int = 14,
    min_valid_fraction: float = 0.0,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Refined Mx4x2 corners in the same order (each quad clockwise in the image), and which
    fits succeeded. A quad whose fit fails, whose corners would move more than
    ``max_shift_px``, or one of whose edges crossed fewer than ``min_valid_fraction`` of its
    profiles (the edge lay partly beyond their reach), is returned unchanged and flagged
    False."""
    quads = np.asarray(quads_px, dtype=np.float64).reshape(-1, 4, 2)
    if len(quads) == 0:
        return quads.copy(), np.zeros(0, dtype=bool)
    pts, valid = edge_points(image, quads, cells, max_reach_px, samples_per_edge, step_px)
    if to_ideal is not None:
        pts = to_ideal(pts.reshape(-1, 2)).reshape(pts.shape)
    c, d, ok = fit_lines(pts, valid)
    # Corner k is where edge k-1 meets edge k: ca + t da = c + s d, t = ((c - ca) x d) / (da x d).
    ca, da = c[:, _PREVIOUS_EDGE], d[:, _PREVIOUS_EDGE]
    rhs = c - ca
    det = da[..., 0] * d[..., 1] - da[..., 1] * d[..., 0]
    good_det = np.abs(det) > 1e-6
    t = (rhs[..., 0] * d[..., 1] - rhs[..., 1] * d[..., 0]) / np.where(good_det, det, 1.0)
    corners = ca + t[..., None] * da
    if to_pixels is not None:
        corners = to_pixels(corners.reshape(-1, 2)).reshape(corners.shape)
    # A corner that is not finite gives a NaN or infinite shift, which fails the comparison.
    moved = corners - quads
    shift2 = (moved * moved).sum(axis=2).max(axis=1)
    okq = ok.all(axis=1) & good_det.all(axis=1) & (shift2 <= max_shift_px * max_shift_px)
    if min_valid_fraction > 0.0:
        okq &= valid.mean(axis=2).min(axis=1) >= min_valid_fraction
    return np.where(okq[:, None, None], corners, quads), np.asarray(okq, dtype=bool)
