"""Fast pixel -> ideal-pixel mapping for many points: a lookup table built once per camera.

Undistorting points iteratively costs tens of microseconds per hundred points; the corner fit
needs it for every edge sample of every marker in every frame. The distortion field is smooth,
so it is tabulated once on a coarse grid (every ``step_px`` pixels, with the same tight
iterative solver as :func:`~landing_target.model.camera.undistort_to_normalized`) and
interpolated bilinearly by ``cv2.remap``; the interpolation error is far below a thousandth of
a pixel for real lenses. The ideal plane is scaled by the camera matrix, so tolerances stay
in pixels. :func:`iterative_maps` is the slow exact reference it is tested against.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from landing_target.model.camera import CameraModel, project_points, undistort_to_normalized
from landing_target.types import FloatArray

PointMap = Callable[[FloatArray], FloatArray]


def lookup_maps(camera: CameraModel, step_px: float = 4.0) -> tuple[PointMap | None, PointMap | None]:
    """(to_ideal, to_pixels) for Nx2 points; (None, None) for a lens without distortion."""
    if camera.lens == "pinhole" and not np.any(camera.dist_coeffs):
        return None, None
    w = camera.width_px if camera.width_px > 0 else int(2 * camera.cx + 1)
    h = camera.height_px if camera.height_px > 0 else int(2 * camera.cy + 1)
    # Grid nodes from one step outside the image to one step beyond it, so every point a
    # profile may sample (just off the image too) interpolates instead of extrapolating.
    xs = np.arange(-step_px, w + 2 * step_px, step_px)
    ys = np.arange(-step_px, h + 2 * step_px, step_px)
    gx, gy = np.meshgrid(xs, ys)
    k = camera.camera_matrix
    xy = undistort_to_normalized(camera, np.column_stack([gx.ravel(), gy.ravel()]))
    ideal = xy * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]
    # The smooth field tabulated is the shift ideal - pixel, which float32 holds precisely.
    off_x = (ideal[:, 0] - gx.ravel()).reshape(gx.shape).astype(np.float32)
    off_y = (ideal[:, 1] - gy.ravel()).reshape(gx.shape).astype(np.float32)
    x0, y0 = float(xs[0]), float(ys[0])

    def to_ideal(px: FloatArray) -> FloatArray:
        p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        u = ((p[:, 0] - x0) / step_px).astype(np.float32).reshape(1, -1)
        v = ((p[:, 1] - y0) / step_px).astype(np.float32).reshape(1, -1)
        dx = cv2.remap(off_x, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        dy = cv2.remap(off_y, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return np.column_stack([p[:, 0] + dx.ravel(), p[:, 1] + dy.ravel()])

    def to_pixels(ideal_px: FloatArray) -> FloatArray:
        q = np.asarray(ideal_px, dtype=np.float64).reshape(-1, 2)
        n = (q - [k[0, 2], k[1, 2]]) / [k[0, 0], k[1, 1]]
        return project_points(camera, np.column_stack([n, np.ones(len(n))]))

    return to_ideal, to_pixels



def iterative_maps(camera: CameraModel) -> tuple[PointMap | None, PointMap | None]:
    """The same maps computed exactly, point by point (the reference for :func:`lookup_maps`)."""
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
