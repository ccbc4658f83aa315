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

from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.types import FloatArray, ImageU8

PointMap = Callable[[FloatArray], FloatArray]

_STEP_PX = 0.25
# Edge k-1 for each edge k of a quad.
_PREVIOUS_EDGE = np.array([3, 0, 1, 2])


def edge_points(
    image: ImageU8,
    quads: FloatArray,
    cells: int,
    max_reach_px: float = 3.0,
    samples_per_edge: int = 14,
    step_px: float = _STEP_PX,
) -> tuple[FloatArray, np.ndarray]:
    """Sub-pixel points on each quad's four outer edges.

    Returns (Mx4xNx2 points, Mx4xN validity). Edge e runs from corner e to corner e+1. Each
    profile crosses the edge along its outward normal, reaching 0.45 cell to either side (so
    it stays within the black border inside and the quiet zone outside) but no more than
    ``max_reach_px``, which should cover the error of the corners given.
    """
    m = len(quads)
    n = samples_per_edge
    p0 = quads
    p1 = quads[:, [1, 2, 3, 0]]
    vec = p1 - p0  # M x 4 x 2
    length = np.linalg.norm(vec, axis=2)
    d = vec / np.maximum(length, 1e-9)[..., None]
    # Outward normal of a clockwise (image y down) quad: the edge direction turned left.
    normal = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    side = length.min(axis=1)  # M
    reach = np.clip(0.45 * side / cells, 1.0, max(1.0, max_reach_px))  # M
    k = int(np.ceil(float(reach.max()) / step_px))
    steps = np.arange(-k, k + 1) * step_px  # 2k+1 offsets, trimmed per marker by `reach`
    ts = np.linspace(0.1, 0.9, n)
    base = p0[:, :, None, :] + ts[None, None, :, None] * vec[:, :, None, :]  # M x 4 x N x 2
    # Profiles are laid out offset-major (S rows, one column per edge sample, P = M*4*N), so
    # every reduction across a profile is an element-wise operation between whole rows: far
    # cheaper than reducing many short rows.
    st = steps.astype(np.float32)[:, None]
    start = base.reshape(-1, 2).astype(np.float32)
    towards = np.broadcast_to(normal[:, :, None, :], base.shape).reshape(-1, 2).astype(np.float32)
    mapx = start[:, 0] + st * towards[:, 0]  # S x P
    mapy = start[:, 1] + st * towards[:, 1]
    p_total = mapx.shape[1]
    prof = np.empty(mapx.shape, dtype=np.float32)
    cols = 30000  # remap's map size limit is 32767
    for i in range(0, p_total, cols):
        prof[:, i : i + cols] = cv2.remap(
            image,
            np.ascontiguousarray(mapx[:, i : i + cols]),
            np.ascontiguousarray(mapy[:, i : i + cols]),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
    # Offsets beyond this marker's reach are left out, so the black and white levels come from
    # within the border and the quiet zone only.
    within = np.abs(steps)[:, None] <= reach[None, :] + 1e-9  # S x M
    inside = np.repeat(within, 4 * n, axis=1)  # S x P
    big = np.float32(1e6)
    black = np.where(inside[: k + 1], prof[: k + 1], big).min(axis=0)
    white = np.where(inside[k:], prof[k:], -big).max(axis=0)
    mid = 0.5 * (black + white)
    above = prof >= mid
    # A crossing between offset j and j + 1, both within reach.
    cross = ~above[:-1] & above[1:] & inside[:-1] & inside[1:]
    grad = np.diff(prof, axis=0)
    # The crossing with the steepest rise is the edge (noise can add spurious crossings).
    j = np.argmax(np.where(cross, grad, -np.inf), axis=0)
    column = np.arange(p_total)
    a = prof[j, column]
    rise = grad[j, column]
    frac = np.clip((mid - a) / np.maximum(rise, 1e-6), 0.0, 1.0)
    offset = (steps[j] + step_px * frac.astype(np.float64)).reshape(m, 4, n)
    valid = (cross.any(axis=0) & (white - black > 8.0)).reshape(m, 4, n) & (length[..., None] >= 6.0)
    points = base + offset[..., None] * normal[:, :, None, :]
    return points, valid


def fit_lines(points: FloatArray, valid: np.ndarray) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Total-least-squares lines through each edge's valid points, one outlier-rejection pass.

    Returns (centroid ...x2, unit direction ...x2, ok ...) over the leading axes of ``points``.
    """
    w = valid.astype(np.float64)
    for rejection in (True, False):
        sw = np.maximum(w.sum(axis=-1), 1e-9)
        c = np.einsum("...n,...nk->...k", w, points) / sw[..., None]
        r = points - c[..., None, :]
        cov = np.einsum("...n,...ni,...nj->...ij", w, r, r)
        theta = 0.5 * np.arctan2(2 * cov[..., 0, 1], cov[..., 0, 0] - cov[..., 1, 1])  # largest spread
        direction = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        if not rejection:
            break
        # Points farther from the first line than 3 sigma (robust: from the median absolute
        # residual of the points in use, which sort first) are left out of the second fit.
        resid = np.abs(r[..., 0] * direction[..., None, 1] - r[..., 1] * direction[..., None, 0])
        srt = np.sort(np.where(w > 0, resid, np.inf), axis=-1)
        mid_i = np.minimum((sw // 2).astype(int), resid.shape[-1] - 1)[..., None]
        med = np.nan_to_num(np.take_along_axis(srt, mid_i, axis=-1), posinf=0.0)
        w = w * (resid <= np.maximum(3.0 * 1.4826 * med, 0.05))
    ok = w.sum(axis=-1) >= 4
    return c, direction, ok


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
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Refined Mx4x2 corners in the same order (each quad clockwise in the image), and which
    fits succeeded. A quad whose fit fails, or whose corners would move more than
    ``max_shift_px``, is returned unchanged and flagged False."""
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
    return np.where(okq[:, None, None], corners, quads), np.asarray(okq, dtype=bool)
