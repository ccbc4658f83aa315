"""Render a ChArUco board as a calibrated camera sees it (for calibration tests and benchmarks).

OpenCV draws the board (``CharucoBoard.generateImage``); each output sub-pixel is then traced
back through the true, distorted camera: its ray (undistorted once per camera) meets the board
plane, and the board image is sampled there (``cv2.remap``). Sub-pixels are averaged, so edges
are anti-aliased, then blur and noise are added. Board frame: OpenCV's ChArUco frame (origin at
the top-left corner, x right, y down, z into the board).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from landing_target.model.camera import CameraModel, undistort_to_normalized
from landing_target.types import FloatArray, ImageU8


class CharucoRenderer:
    """Per-camera work (the undistorted rays) is done once, in the constructor."""

    def __init__(
        self,
        camera: CameraModel,
        board: Any,
        texels_per_square: int = 120,
        supersample: int = 3,
        background: float = 110.0,
    ) -> None:
        self.camera = camera
        self.board = board
        self.s = supersample
        sx, sy = board.getChessboardSize()
        self.square_m = float(board.getSquareLength())
        self.margin_px = texels_per_square // 2  # white border of half a square
        w = sx * texels_per_square + 2 * self.margin_px
        h = sy * texels_per_square + 2 * self.margin_px
        tex = board.generateImage((w, h), marginSize=self.margin_px, borderBits=1)
        self.texture = np.asarray(tex, dtype=np.float32)
        self.m_per_texel = self.square_m / texels_per_square
        self.background = background
        ww, hh, s = camera.width_px, camera.height_px, supersample
        offs = (np.arange(s) + 0.5) / s - 0.5
        xs = (np.arange(ww)[:, None] + offs[None, :]).ravel()
        ys = (np.arange(hh)[:, None] + offs[None, :]).ravel()
        gx, gy = np.meshgrid(xs, ys)
        xy = undistort_to_normalized(camera, np.column_stack([gx.ravel(), gy.ravel()]))
        self._xn = xy[:, 0].reshape(gx.shape)
        self._yn = xy[:, 1].reshape(gx.shape)

    def render(
        self,
        rvec: FloatArray,
        tvec_m: FloatArray,
        rng: np.random.Generator,
        blur_sigma_px: float = 0.5,
        noise_sigma: float = 1.5,
        white: float = 220.0,
        black: float = 25.0,
    ) -> ImageU8:
        r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        t = np.asarray(tvec_m, dtype=np.float64).reshape(3)
        hinv = np.linalg.inv(np.column_stack([r[:, 0], r[:, 1], t]))
        w = hinv[2, 0] * self._xn + hinv[2, 1] * self._yn + hinv[2, 2]
        front = w > 1e-9
        w = np.where(front, w, 1.0)
        bx = (hinv[0, 0] * self._xn + hinv[0, 1] * self._yn + hinv[0, 2]) / w
        by = (hinv[1, 0] * self._xn + hinv[1, 1] * self._yn + hinv[1, 2]) / w
        # Texel centres: board x = (u - margin + 0.5) * m_per_texel.
        u = (bx / self.m_per_texel + self.margin_px - 0.5).astype(np.float32)
        v = (by / self.m_per_texel + self.margin_px - 0.5).astype(np.float32)
        u[~front] = -1e6
        refl = cv2.remap(self.texture, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
        # Outside the board image (and behind the camera) the remap returns -1: background.
        img = np.where(refl >= 0, black + (white - black) * (refl / 255.0), self.background).astype(np.float32)
        hh, ww = self.camera.height_px, self.camera.width_px
        img = img.reshape(hh, self.s, ww, self.s).mean(axis=(1, 3))
        if blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
        if noise_sigma > 0:
            img = img + rng.normal(0.0, noise_sigma, img.shape).astype(np.float32)
        return np.asarray(np.clip(np.rint(img), 0, 255), dtype=np.uint8)


def view_poses(
    camera: CameraModel, board: Any, n: int, seed: int = 0, max_tilt_deg: float = 45.0, fill: float = 0.75
) -> list[tuple[FloatArray, FloatArray]]:
    """``n`` board poses (rvec, tvec) spread over the image and over tilts, as a careful person
    calibrating would hold the board: centres on a jittered grid of image positions, tilts in
    every direction, the board filling about ``fill`` of the shorter image side."""
    rng = np.random.default_rng(seed)
    sx, sy = board.getChessboardSize()
    sq = float(board.getSquareLength())
    bw, bh = sx * sq, sy * sq
    k = camera.camera_matrix
    out = []
    for i in range(n):
        # Image position of the board centre: cycle through a 3x3 grid, jittered.
        gx, gy = (i % 3), (i // 3) % 3
        px = camera.width_px * (0.25 + 0.25 * gx + rng.uniform(-0.06, 0.06))
        py = camera.height_px * (0.25 + 0.25 * gy + rng.uniform(-0.06, 0.06))
        size_px = fill * min(camera.width_px, camera.height_px) * rng.uniform(0.8, 1.15)
        dist = k[0, 0] * max(bw, bh) / size_px
        tilt = math.radians(max_tilt_deg) * (0.25 + 0.75 * ((i * 0.618) % 1.0))
        azim = 2 * math.pi * ((i * 0.381) % 1.0)
        axis = np.array([math.cos(azim), math.sin(azim), 0.0])
        r_tilt, _ = cv2.Rodrigues(axis * tilt)
        r_roll, _ = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)]))
        r = r_tilt @ r_roll
        ray = np.array([(px - k[0, 2]) / k[0, 0], (py - k[1, 2]) / k[1, 1], 1.0])
        centre_cam = ray / np.linalg.norm(ray) * dist
        t = centre_cam - r @ np.array([bw / 2, bh / 2, 0.0])
        rvec, _ = cv2.Rodrigues(r)
        out.append((np.asarray(rvec, dtype=np.float64).reshape(3), t))
    return out
