"""Camera intrinsics and distortion, and the pure projection maths that uses them.

Two lens models: OpenCV's pinhole with 4, 5, 8, 12 or 14 distortion coefficients, and OpenCV's
fisheye (Kannala-Brandt, 4 coefficients). All functions here are pure.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np

from landing_target.types import FloatArray

LensModel = Literal["pinhole", "fisheye"]
PINHOLE_COEFF_COUNTS = (4, 5, 8, 12, 14)


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics for images of ``width_px`` x ``height_px`` (0 when the file did not say)."""

    camera_matrix: FloatArray
    dist_coeffs: FloatArray
    width_px: int
    height_px: int
    lens: LensModel = "pinhole"
    source: str = ""

    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    def scaled_to(self, width_px: int, height_px: int) -> CameraModel:
        """The same lens for a frame resized to ``width_px`` x ``height_px``.

        Uses the pixel-centre convention: a pixel centre u maps to (u + 0.5) * s - 0.5.
        """
        if self.width_px == 0 or self.height_px == 0:
            return replace(self, width_px=width_px, height_px=height_px)
        sx = width_px / self.width_px
        sy = height_px / self.height_px
        k = self.camera_matrix.copy()
        k[0, 0] *= sx
        k[0, 1] *= sx
        k[1, 1] *= sy
        k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
        k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
        return replace(self, camera_matrix=k, width_px=width_px, height_px=height_px)


def project_points(model: CameraModel, points_cam_m: FloatArray) -> FloatArray:
    """Project Nx3 camera-frame points (z > 0) to Nx2 distorted pixel coordinates."""
    pts = np.asarray(points_cam_m, dtype=np.float64).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if model.lens == "fisheye":
        out, _ = cv2.fisheye.projectPoints(pts, zero, zero, model.camera_matrix, model.dist_coeffs)
    else:
        out, _ = cv2.projectPoints(pts, zero, zero, model.camera_matrix, model.dist_coeffs)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def undistort_to_normalized(model: CameraModel, pixels: FloatArray) -> FloatArray:
    """Map Nx2 distorted pixels to Nx2 ideal normalised coordinates (x/z, y/z).

    Uses the iterative solver with a tight criterion: the default 5 iterations of
    ``undistortPoints`` leave errors of tenths of a pixel at the corners of wide lenses.
    """
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2))
    if model.lens == "fisheye":
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        out = cv2.fisheye.undistortPoints(pts, model.camera_matrix, model.dist_coeffs, criteria=crit)
    else:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        out = cv2.undistortPoints(pts, model.camera_matrix, model.dist_coeffs, None, None, None, crit)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)
