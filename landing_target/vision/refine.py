"""Sub-pixel corner refinement by fitting straight lines to a marker's four edges.

A corner found from a contour sits on the pixel grid, and ``cornerSubPix`` looks only at a small
window around it, where the marker's inner bits disturb the gradient. The outer edges of the
black border, on the other hand, are long straight lines between a white quiet zone and black:
sampling many sub-pixel edge positions along each edge, fitting a line through them and
intersecting neighbouring lines uses the whole edge (the approach of AprilTag's quad fitting).

With a camera model the edge points are undistorted before the fit (a straight edge is straight
only in the ideal image) and the intersections are distorted back, so the result stays in
pixels of the image given.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from landing_target.camera.model import CameraModel, project_points, undistort_to_normalized
from landing_target.types import FloatArray, ImageU8

PointMap = Callable[[FloatArray], FloatArray]


def _edge_points(
    image: ImageU8, quad: FloatArray, edge: int, cell_px: float
) -> FloatArray | None:
    p0 = quad[edge]
    p1 = quad[(edge + 1) % 4]
    vec = p1 - p0
    length = float(np.hypot(*vec))
    if length < 6.0:
        return None
    d = vec / length
    n = np.array([-d[1], d[0]])
    centre = quad.mean(axis=0)
    if np.dot(n, (p0 + p1) / 2 - centre) < 0:
        n = -n  # point outward, toward the white quiet zone
    # The search must stay within the black border (one cell wide) on the inside.
    reach = float(np.clip(0.45 * cell_px, 1.2, 6.0))
    step = 0.25
    offsets = np.arange(-reach, reach + 1e-9, step)
    n_samples = int(np.clip(length / 2.0, 6, 48))
    ts = np.linspace(0.12, 0.88, n_samples)
    base = p0[None, :] + ts[:, None] * vec[None, :]
    pts = base[:, None, :] + offsets[None, :, None] * n[None, None, :]
    mapx = pts[..., 0].astype(np.float32)
    mapy = pts[..., 1].astype(np.float32)
    prof = cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    # Intensity rises from the black border (inside, negative offset) to white (outside).
    grad = np.diff(prof, axis=1)
    k = np.argmax(grad, axis=1)
    rows = np.arange(n_samples)
    good = (k > 0) & (k < grad.shape[1] - 1)
    contrast = prof[:, -1] - prof[:, 0]
    good &= contrast > 8.0
    if good.sum() < 4:
        return None
    g0 = grad[rows[good], k[good] - 1]
    g1 = grad[rows[good], k[good]]
    g2 = grad[rows[good], k[good] + 1]
    denom = g0 - 2 * g1 + g2
    frac = np.where(np.abs(denom) > 1e-9, 0.5 * (g0 - g2) / np.where(denom == 0, 1, denom), 0.0)
    frac = np.clip(frac, -0.5, 0.5)
    # grad[j] lies between offsets[j] and offsets[j+1].
    pos = offsets[k[good]] + step * (0.5 + frac)
    return np.asarray(base[good] + pos[:, None] * n[None, :], dtype=np.float64)


def _fit_line(points: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Total-least-squares line (point, unit direction) with one pass of outlier removal."""
    pts = points
    for _ in range(2):
        if len(pts) < 3:
            return None
        c = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - c)
        direction = vt[0]
        normal = vt[1]
        resid = np.abs((pts - c) @ normal)
        scale = max(1e-6, 2.5 * float(np.median(resid)) * 1.4826)
        keep = resid <= max(scale, 1e-9)
        if keep.all():
            break
        pts = pts[keep]
    return c, direction


def _intersect(a: tuple[FloatArray, FloatArray], b: tuple[FloatArray, FloatArray]) -> FloatArray | None:
    (pa, da), (pb, db) = a, b
    m = np.array([[da[0], -db[0]], [da[1], -db[1]]])
    if abs(np.linalg.det(m)) < 1e-6:
        return None
    t = np.linalg.solve(m, pb - pa)
    return np.asarray(pa + t[0] * da, dtype=np.float64)


def refine_corners_lines(
    image: ImageU8,
    quad_px: FloatArray,
    bits_per_side: int = 6,
    to_ideal: PointMap | None = None,
    to_pixels: PointMap | None = None,
    max_shift_px: float = 3.0,
) -> FloatArray:
    """Refined 4x2 corners in the same order; the input is returned where a fit fails.

    ``bits_per_side`` is the marker's cells across including the border (marker size + 2); it
    bounds how far inward an edge search may look. ``to_ideal``/``to_pixels`` map Nx2 pixel
    points to an undistorted plane and back.
    """
    quad = np.asarray(quad_px, dtype=np.float64).reshape(4, 2)
    side = float(np.min(np.linalg.norm(quad - np.roll(quad, -1, axis=0), axis=1)))
    cell = side / max(3, bits_per_side)
    lines = []
    for edge in range(4):
        pts = _edge_points(image, quad, edge, cell)
        if pts is None:
            return quad
        if to_ideal is not None:
            pts = to_ideal(pts)
        line = _fit_line(pts)
        if line is None:
            return quad
        lines.append(line)
    out = np.empty((4, 2))
    for corner in range(4):
        # Corner k is where edge k-1 (from corner k-1 to k) meets edge k (from k to k+1).
        p = _intersect(lines[(corner - 1) % 4], lines[corner])
        if p is None:
            return quad
        out[corner] = p
    if to_pixels is not None:
        out = to_pixels(out)
    if not np.all(np.isfinite(out)) or np.max(np.linalg.norm(out - quad, axis=1)) > max_shift_px:
        return quad
    return out


def ideal_maps(camera: CameraModel) -> tuple[PointMap | None, PointMap | None]:
    """Pixel <-> ideal-pixel maps for ``camera`` (None, None when it has no distortion).

    The ideal plane is scaled by the camera matrix so that fitting tolerances stay in pixels.
    """
    if camera.lens == "pinhole" and not np.any(camera.dist_coeffs):
        return None, None
    k = camera.camera_matrix

    def to_ideal(px: FloatArray) -> FloatArray:
        xy = undistort_to_normalized(camera, px)
        return np.asarray(xy * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]], dtype=np.float64)

    def to_pixels(ideal: FloatArray) -> FloatArray:
        xy = (ideal - [k[0, 2], k[1, 2]]) / [k[0, 0], k[1, 1]]
        return project_points(camera, np.column_stack([xy, np.ones(len(xy))]))

    return to_ideal, to_pixels
