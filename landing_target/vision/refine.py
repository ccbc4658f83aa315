"""Sub-pixel corner refinement by fitting straight lines to the markers' four edges.

A corner found from a contour sits on the pixel grid, and ``cornerSubPix`` looks only at a small
window around it, where the marker's inner bits disturb the gradient. The outer edges of the
black border, on the other hand, are long straight lines between the white quiet zone and black:
sampling many sub-pixel edge positions along each edge, fitting a line through them and
intersecting neighbouring lines uses the whole edge (the approach of AprilTag's quad fitting).

With a camera model the edge points are undistorted before the fit (a straight edge is straight
only in the ideal image) and the intersections are distorted back, so the result stays in
pixels of the image given. All markers of a frame are refined in one vectorised pass.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from landing_target.camera.model import CameraModel, project_points, undistort_to_normalized
from landing_target.types import FloatArray, ImageU8

PointMap = Callable[[FloatArray], FloatArray]

SAMPLES_PER_EDGE = 16
OFFSETS_PER_SAMPLE = 13
MIN_CONTRAST = 8.0


def _edge_points(
    image: ImageU8, quads: FloatArray, bits_per_side: int, initial_error_px: float = 1.0
) -> tuple[FloatArray, np.ndarray]:
    """Sub-pixel edge positions: (M, 4, S, 2) points and an (M, 4, S) validity mask."""
    p0 = quads
    p1 = np.roll(quads, -1, axis=1)
    vec = p1 - p0
    length = np.linalg.norm(vec, axis=2)  # (M, 4)
    d = vec / np.maximum(length, 1e-9)[..., None]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    centre = quads.mean(axis=1, keepdims=True)
    outward = np.sum(n * ((p0 + p1) / 2 - centre), axis=2) < 0
    n = np.where(outward[..., None], -n, n)  # point toward the white quiet zone
    side = length.min(axis=1)
    # The search must stay within the black border (one cell wide) on the inside.
    # ... but must also cover the initial corners' error.
    reach = np.clip(np.maximum(0.45 * side / bits_per_side, 1.5 * initial_error_px), 1.2, 8.0)  # (M,)
    unit = np.linspace(-1.0, 1.0, OFFSETS_PER_SAMPLE)
    offsets = reach[:, None] * unit[None, :]  # (M, K)
    step = 2.0 * reach / (OFFSETS_PER_SAMPLE - 1)
    ts = np.linspace(0.12, 0.88, SAMPLES_PER_EDGE)
    base = p0[:, :, None, :] + ts[None, None, :, None] * vec[:, :, None, :]  # (M,4,S,2)
    m = quads.shape[0]
    rows = m * 4 * SAMPLES_PER_EDGE
    off = np.repeat(offsets.astype(np.float32), 4 * SAMPLES_PER_EDGE, axis=0)  # (rows, K)
    nx = np.repeat(n[..., 0].astype(np.float32).ravel(), SAMPLES_PER_EDGE)[:, None]
    ny = np.repeat(n[..., 1].astype(np.float32).ravel(), SAMPLES_PER_EDGE)[:, None]
    bx = base[..., 0].astype(np.float32).reshape(rows, 1)
    by = base[..., 1].astype(np.float32).reshape(rows, 1)
    mapx = bx + off * nx
    mapy = by + off * ny
    prof = cv2.remap(image, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    # Intensity rises from the black border (inside, negative offset) to white (outside).
    grad = prof[:, 1:] - prof[:, :-1]
    k = np.argmax(grad, axis=1)
    kk = np.clip(k, 1, grad.shape[1] - 2)
    r = np.arange(rows)
    g0 = grad[r, kk - 1]
    g1 = grad[r, kk]
    g2 = grad[r, kk + 1]
    denom = g0 - 2 * g1 + g2
    big = np.abs(denom) > 1e-6
    frac = np.clip(np.where(big, 0.5 * (g0 - g2) / np.where(big, denom, 1.0), 0.0), -0.5, 0.5)
    valid = (k > 0) & (k < grad.shape[1] - 1) & ((prof[:, -1] - prof[:, 0]) > MIN_CONTRAST)
    # grad[j] lies between offsets[j] and offsets[j + 1].
    step_r = np.repeat(step, 4 * SAMPLES_PER_EDGE)
    pos = off[:, 0] + step_r * (kk + 0.5 + frac)
    edge = np.stack([bx[:, 0] + pos * nx[:, 0], by[:, 0] + pos * ny[:, 0]], axis=1).astype(np.float64)
    edge = edge.reshape(m, 4, SAMPLES_PER_EDGE, 2)
    valid = valid.reshape(m, 4, SAMPLES_PER_EDGE)
    return edge, valid


def _fit_lines(points: FloatArray, valid: np.ndarray) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Weighted total-least-squares lines for (E, S, 2) points: centre, direction, ok mask.

    Closed form for 2-D (the principal axis of the scatter). A second pass drops points more
    than three mean absolute residuals (at least 0.1 px) from the first line: edge samples that
    caught a neighbouring marker or a specular patch.
    """
    w = valid.astype(np.float64)
    x = points[..., 0]
    y = points[..., 1]
    for _ in range(2):
        sw = w.sum(axis=1)
        ok = sw >= 4
        inv = 1.0 / np.maximum(sw, 1.0)
        cx = (w * x).sum(axis=1) * inv
        cy = (w * y).sum(axis=1) * inv
        dx = x - cx[:, None]
        dy = y - cy[:, None]
        sxx = (w * dx * dx).sum(axis=1)
        syy = (w * dy * dy).sum(axis=1)
        sxy = (w * dx * dy).sum(axis=1)
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        ux, uy = np.cos(theta), np.sin(theta)
        resid = np.abs(dx * uy[:, None] - dy * ux[:, None])
        mean_abs = (w * resid).sum(axis=1) * inv
        w = w * (resid <= np.maximum(3.0 * mean_abs, 0.1)[:, None])
    return np.stack([cx, cy], axis=1), np.stack([ux, uy], axis=1), ok


def refine_quads_lines(
    image: ImageU8,
    quads_px: FloatArray,
    bits_per_side: int = 6,
    to_ideal: PointMap | None = None,
    to_pixels: PointMap | None = None,
    max_shift_px: float = 4.0,
    initial_error_px: float = 1.0,
) -> FloatArray:
    """Refine (M, 4, 2) quads (corners in OpenCV order); a quad whose fit fails is kept as given.

    ``bits_per_side`` is the marker's cells across including the border (marker size + 2); it
    bounds how far inward an edge search may look. ``to_ideal``/``to_pixels`` map Nx2 pixel
    points to an undistorted plane and back. ``initial_error_px`` is how far off the given
    corners may be (more than a pixel after a downscaled search).
    """
    quads = np.asarray(quads_px, dtype=np.float64).reshape(-1, 4, 2)
    m = quads.shape[0]
    if m == 0:
        return quads
    edge, valid = _edge_points(image, quads, bits_per_side, initial_error_px)
    if to_ideal is not None:
        edge = to_ideal(edge.reshape(-1, 2)).reshape(edge.shape)
    c, direction, ok = _fit_lines(edge.reshape(m * 4, SAMPLES_PER_EDGE, 2), valid.reshape(m * 4, SAMPLES_PER_EDGE))
    c = c.reshape(m, 4, 2)
    direction = direction.reshape(m, 4, 2)
    ok = np.asarray(ok.reshape(m, 4).all(axis=1))
    # Corner k is where edge k-1 (corner k-1 -> k) meets edge k (corner k -> k+1).
    ca, da = np.roll(c, 1, axis=1), np.roll(direction, 1, axis=1)
    cb, db = c, direction
    det = da[..., 0] * (-db[..., 1]) - (-db[..., 0]) * da[..., 1]
    rhs = cb - ca
    safe = np.abs(det) > 1e-6
    t = (rhs[..., 0] * (-db[..., 1]) - (-db[..., 0]) * rhs[..., 1]) / np.where(safe, det, 1.0)
    corners = ca + t[..., None] * da
    ok &= safe.all(axis=1)
    if to_pixels is not None:
        corners = to_pixels(corners.reshape(-1, 2)).reshape(m, 4, 2)
    shift = np.linalg.norm(corners - quads, axis=2).max(axis=1)
    ok &= np.isfinite(corners).all(axis=(1, 2)) & (shift <= max_shift_px)
    return np.where(ok[:, None, None], corners, quads)


def refine_corners_lines(
    image: ImageU8,
    quad_px: FloatArray,
    bits_per_side: int = 6,
    to_ideal: PointMap | None = None,
    to_pixels: PointMap | None = None,
    max_shift_px: float = 4.0,
) -> FloatArray:
    """One quad's refined 4x2 corners (see :func:`refine_quads_lines`)."""
    out = refine_quads_lines(image, quad_px, bits_per_side, to_ideal, to_pixels, max_shift_px)
    return np.asarray(out[0], dtype=np.float64)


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
