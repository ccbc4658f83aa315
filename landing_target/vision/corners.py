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


def edge_points(
    image: ImageU8, quads: FloatArray, cells: int, max_reach_px: float = 3.0, samples_per_edge: int = 14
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
    k = int(np.ceil(float(reach.max()) / _STEP_PX))
    steps = np.arange(-k, k + 1) * _STEP_PX  # 2k+1 offsets, trimmed per marker by `reach`
    ts = np.linspace(0.1, 0.9, n)
    base = p0[:, :, None, :] + ts[None, None, :, None] * vec[:, :, None, :]  # M x 4 x N x 2
    st = steps.astype(np.float32)
    nx = normal[..., 0].astype(np.float32)[:, :, None, None]
    ny = normal[..., 1].astype(np.float32)[:, :, None, None]
    mapx = (base[..., 0].astype(np.float32)[..., None] + st * nx).reshape(m * 4 * n, -1)
    mapy = (base[..., 1].astype(np.float32)[..., None] + st * ny).reshape(m * 4 * n, -1)
    prof = np.empty(mapx.shape, dtype=np.float32)
    rows = 30000  # remap's map height limit is 32767
    for i in range(0, len(mapx), rows):
        prof[i : i + rows] = cv2.remap(
            image, mapx[i : i + rows], mapy[i : i + rows], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    profiles = prof.reshape(m, 4, n, -1)
    # Offsets beyond this marker's reach are left out, so the black and white levels come from
    # within the border and the quiet zone only.
    inside = (np.abs(steps)[None, :] <= reach[:, None] + 1e-9)[:, None, None, :]  # M x 1 x 1 x S
    big = np.float32(1e6)
    black = np.where(inside, profiles, big)[..., : k + 1].min(axis=3)
    white = np.where(inside, profiles, -big)[..., k:].max(axis=3)
    mid = 0.5 * (black + white)
    above = profiles >= mid[..., None]
    # A crossing between offset j and j + 1, both within reach.
    cross = ~above[..., :-1] & above[..., 1:] & inside[..., :-1] & inside[..., 1:]
    grad = np.diff(profiles, axis=3)
    # The crossing with the steepest rise is the edge (noise can add spurious crossings).
    j = np.argmax(np.where(cross, grad, -np.inf), axis=3)[..., None]
    a = np.take_along_axis(profiles, j, axis=3)[..., 0]
    rise = np.take_along_axis(grad, j, axis=3)[..., 0]
    frac = np.clip((mid - a) / np.maximum(rise, 1e-6), 0.0, 1.0)
    offset = steps[j[..., 0]] + _STEP_PX * frac.astype(np.float64)
    valid = cross.any(axis=3) & (white - black > 8.0) & (length[..., None] >= 6.0)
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
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Refined Mx4x2 corners in the same order (each quad clockwise in the image), and which
    fits succeeded. A quad whose fit fails, or whose corners would move more than
    ``max_shift_px``, is returned unchanged and flagged False."""
    quads = np.asarray(quads_px, dtype=np.float64).reshape(-1, 4, 2)
    if len(quads) == 0:
        return quads.copy(), np.zeros(0, dtype=bool)
    pts, valid = edge_points(image, quads, cells, max_reach_px)
    if to_ideal is not None:
        pts = to_ideal(pts.reshape(-1, 2)).reshape(pts.shape)
    c, d, ok = fit_lines(pts, valid)
    # Corner k is where edge k-1 meets edge k.
    ca, da = c[:, [3, 0, 1, 2]], d[:, [3, 0, 1, 2]]
    cb, db = c, d
    det = da[..., 0] * (-db[..., 1]) - (-db[..., 0]) * da[..., 1]
    rhs = cb - ca
    good_det = np.abs(det) > 1e-6
    safe = np.where(good_det, det, 1.0)
    t = (rhs[..., 0] * (-db[..., 1]) - (-db[..., 0]) * rhs[..., 1]) / safe
    corners = ca + t[..., None] * da
    if to_pixels is not None:
        corners = to_pixels(corners.reshape(-1, 2)).reshape(corners.shape)
    okq = ok.all(axis=1) & good_det.all(axis=1) & np.all(np.isfinite(corners), axis=(1, 2))
    shift = np.linalg.norm(np.where(np.isfinite(corners), corners, 1e9) - quads, axis=2)
    okq &= shift.max(axis=1) <= max_shift_px
    return np.where(okq[:, None, None], corners, quads), np.asarray(okq, dtype=bool)
