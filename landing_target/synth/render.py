"""Render a board as a calibrated camera sees it, with ground truth.

Each output pixel is split into ``supersample`` x ``supersample`` sub-pixel rays. Rays are the
camera's true (distorted) rays: the sub-pixel positions are undistorted once per camera, so
the image carries the lens's real distortion. Each ray is intersected with the board plane
and the markers' bit cells are looked up exactly (no texture resampling), then sub-pixels are
averaged: edges are anti-aliased to 1/supersample^2 of a grey level.

Then, in image space: a lighting gradient, exposure (brightness), an occluding or shadowing
patch, Gaussian and motion blur and sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel, project_points, undistort_to_normalized
from landing_target.model.dictionaries import load_dictionary, marker_bits
from landing_target.types import FloatArray, ImageU8

F32 = npt.NDArray[np.float32]
GROUND_REFLECTANCE = 0.45  # the plain ground away from the sheet (textured near it)


@dataclass(frozen=True)
class Appearance:
    """How a frame looks. Intensities are on a 0-255 scale before exposure."""

    brightness: float = 1.0  # exposure gain; 0.25 is a dim, low-light frame
    gradient: float = 0.25  # relative lighting change across the image
    gradient_angle_rad: float = 0.0
    noise_sigma: float = 2.0
    blur_sigma_px: float = 0.6
    motion_blur_px: float = 0.0
    motion_angle_rad: float = 0.0
    occlusion: float = 0.0  # fraction of the board's extent covered by a patch
    occlusion_is_shadow: bool = True
    white: float = 225.0
    black: float = 30.0


@dataclass(frozen=True)
class _MarkerTexture:
    x0: float
    y1: float
    cell_m: float
    cells: int
    bits: npt.NDArray[np.uint8]  # with border, 1 = white
    corners: FloatArray


@dataclass(frozen=True)
class Glare:
    """A specular reflection of the sun on the (laminated) pad sheet.

    ``sun_dir_board`` is the unit vector from the pad toward the sun in the board frame (z up);
    a ray from the camera whose mirror image about the pad plane points within a few
    ``spread_rad`` of the sun sees the highlight, ``intensity`` times the pad's white-black
    contrast at its peak (a Gaussian lobe of the angle: a rough, not mirror-flat, surface).
    """

    sun_dir_board: FloatArray
    spread_rad: float
    intensity: float


class BoardRenderer:
    """Renders one board for one camera; per-camera work is done once, in the constructor."""

    def __init__(self, camera: CameraModel, board: BoardSpec, supersample: int = 3, margin_cells: float = 1.5) -> None:
        if camera.width_px <= 0 or camera.height_px <= 0:
            raise ValueError("rendering needs a calibration with image_width and image_height")
        self.camera = camera
        self.board = board
        self.s = supersample
        dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
        n = int(dictionary.markerSize) + 2
        self._markers = []
        # Largest first, so embedded (nested) markers are drawn over the marker they sit in.
        for m in sorted(board.markers, key=lambda m: -m.size_m):
            bits = np.zeros((n, n), dtype=np.uint8)
            bits[1:-1, 1:-1] = marker_bits(dictionary, m.marker_id)
            h = m.size_m / 2
            self._markers.append(
                _MarkerTexture(m.center_m[0] - h, m.center_m[1] + h, m.size_m / n, n, bits, m.corners_board_m())
            )
        max_cell = max(t.cell_m for t in self._markers)
        x0, x1, y0, y1 = board.extent_m()
        pad = margin_cells * max_cell
        self.sheet_m = (x0 - pad, x1 + pad, y0 - pad, y1 + pad)
        sx0, sx1, sy0, sy1 = self.sheet_m
        sheet = np.array([[sx0, sy1, 0], [sx1, sy1, 0], [sx1, sy0, 0], [sx0, sy0, 0]], dtype=np.float64)
        # Each quad's outline, densified (under distortion its edges bow outward past the
        # corners): the sheet's first, then each marker's, projected in one call per render.
        quads = [sheet] + [t.corners for t in self._markers]
        self._outlines = np.stack(
            [np.concatenate([np.linspace(q[i], q[(i + 1) % 4], 9) for i in range(4)]) for q in quads]
        )
        self._rays = self._sub_rays()
        # The lighting gradient's coordinates, once per camera (building them per frame cost a
        # third of a closed-loop frame's rendering).
        hh, ww = camera.height_px, camera.width_px
        self._grad_x = (np.arange(ww, dtype=np.float32) / ww - 0.5)[None, :]
        self._grad_y = (np.arange(hh, dtype=np.float32) / hh - 0.5)[:, None]

    def _sub_rays(self) -> tuple[F32, F32]:
        w, h, s = self.camera.width_px, self.camera.height_px, self.s
        offs = (np.arange(s) + 0.5) / s - 0.5
        xs = (np.arange(w)[:, None] + offs[None, :]).ravel()
        ys = (np.arange(h)[:, None] + offs[None, :]).ravel()
        cam = self.camera
        if cam.lens == "pinhole" and not np.any(cam.dist_coeffs):
            k = cam.camera_matrix
            yn = (ys - k[1, 2]) / k[1, 1]
            xn = (xs[None, :] - k[0, 2] - k[0, 1] * yn[:, None]) / k[0, 0]
            return xn.astype(np.float32), np.broadcast_to(yn[:, None], xn.shape).astype(np.float32)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        xy = undistort_to_normalized(cam, pts)
        return (
            xy[:, 0].reshape(gx.shape).astype(np.float32),
            xy[:, 1].reshape(gx.shape).astype(np.float32),
        )

    def _boxes(self, r: FloatArray, t: FloatArray, row_lo: int, row_hi: int) -> list[tuple[int, int, int, int] | None]:
        """Sub-pixel bounding boxes (row0, row1, col0, col1) of the sheet and of each marker
        within sub-pixel rows [row_lo, row_hi), None where off-image."""
        pts = self._outlines @ r.T + t
        n, k = pts.shape[:2]
        behind = np.any(pts[:, :, 2] <= 1e-6, axis=1)
        front = np.where(behind[:, None, None], np.array([0.0, 0.0, 1.0]), pts)
        px = project_points(self.camera, front.reshape(-1, 3)).reshape(n, k, 2)
        return [
            # Part of the quad behind the camera: fall back to the whole band.
            (row_lo, row_hi, 0, self.camera.width_px * self.s) if behind[i] else self._clip_box(px[i], row_lo, row_hi)
            for i in range(n)
        ]

    def sheet_rows(self, rvec: FloatArray, tvec_m: FloatArray) -> tuple[float, float] | None:
        """Output rows (first, last) the pad's sheet spans at this pose; None when it is out of
        the picture; the whole image when part of it is behind the camera."""
        r = np.asarray(cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0], dtype=np.float64)
        pts = self._outlines[0] @ r.T + np.asarray(tvec_m, dtype=np.float64).reshape(3)
        if np.any(pts[:, 2] <= 1e-6):
            return 0.0, float(self.camera.height_px)
        px = project_points(self.camera, pts)
        w, h = self.camera.width_px, self.camera.height_px
        if px[:, 0].max() < -2 or px[:, 0].min() > w + 2 or px[:, 1].max() < -2 or px[:, 1].min() > h + 2:
            return None
        return float(px[:, 1].min()), float(px[:, 1].max())

    def _clip_box(self, px: FloatArray, row_lo: int, hh: int) -> tuple[int, int, int, int] | None:
        s = self.s
        c0 = int(math.floor((px[:, 0].min() + 0.5) * s)) - 2 * s
        c1 = int(math.ceil((px[:, 0].max() + 0.5) * s)) + 2 * s
        r0 = int(math.floor((px[:, 1].min() + 0.5) * s)) - 2 * s
        r1 = int(math.ceil((px[:, 1].max() + 0.5) * s)) + 2 * s
        ww = self.camera.width_px * s
        c0, c1, r0, r1 = max(c0, 0), min(c1, ww), max(r0, row_lo), min(r1, hh)
        if c0 >= c1 or r0 >= r1:
            return None
        return r0, r1, c0, c1

    def _plane_uv(self, hinv: FloatArray, r0: int, r1: int, c0: int, c1: int) -> tuple[F32, F32, npt.NDArray[np.bool_]]:
        xn = self._rays[0][r0:r1, c0:c1]
        yn = self._rays[1][r0:r1, c0:c1]
        w = hinv[2, 0] * xn + hinv[2, 1] * yn + hinv[2, 2]
        front = w > 1e-9
        wsafe = np.where(front, w, 1.0).astype(np.float32)
        u = (hinv[0, 0] * xn + hinv[0, 1] * yn + hinv[0, 2]) / wsafe
        v = (hinv[1, 0] * xn + hinv[1, 1] * yn + hinv[1, 2]) / wsafe
        return u.astype(np.float32), v.astype(np.float32), front

    def render_linear(
        self,
        rvec: FloatArray,
        tvec_m: FloatArray,
        white: float = 1.0,
        black: float = 0.0,
        rows: tuple[int, int] | None = None,
        glare: Glare | None = None,
    ) -> F32:
        """Reflectance image in [black, white] (float32, full resolution, before lighting).

        ``rows`` = (first, end) renders only that band of output rows (a rolling shutter's rows
        at one instant); ``glare`` adds a specular highlight on the sheet (values above white).
        """
        r = np.asarray(cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0], dtype=np.float64)
        t = np.asarray(tvec_m, dtype=np.float64).reshape(3)
        s = self.s
        band0, band1 = (0, self.camera.height_px) if rows is None else rows
        top = band0 * s
        hh, ww = (band1 - band0) * s, self.camera.width_px * s
        ground = GROUND_REFLECTANCE
        big = np.full((hh, ww), ground, dtype=np.float32)
        sx0, sx1, sy0, sy1 = self.sheet_m
        # The camera centre's height over the pad plane: in the plane (a vehicle sitting on the
        # pad, its camera at the pad's level) the plane-to-image map is singular and the plane
        # is seen edge-on, as nothing: plain ground.
        edge_on = abs(float((r.T @ t)[2])) < 1e-6
        boxes = [None] if edge_on else self._boxes(r, t, top, top + hh)
        box = boxes[0]
        if box is not None:
            hinv = np.linalg.inv(np.column_stack([r[:, 0], r[:, 1], t]))
            r0, r1, c0, c1 = box
            u, v, front = self._plane_uv(hinv, r0, r1, c0, c1)
            # Ground: a fixed pattern on the plane so it moves with the scene (texture, not noise).
            tex = ground + 0.08 * np.sin(7.0 * u) * np.cos(5.0 * v) + 0.05 * np.sin(23.0 * u + 17.0 * v)
            on_sheet = front & (u >= sx0) & (u <= sx1) & (v >= sy0) & (v <= sy1)
            big[r0 - top : r1 - top, c0:c1] = np.where(on_sheet, np.float32(white), tex.astype(np.float32))
            for m, mb in zip(self._markers, boxes[1:], strict=True):
                if mb is None:
                    continue
                q0, q1, p0, p1 = mb
                mu, mv, mfront = self._plane_uv(hinv, q0, q1, p0, p1)
                col = np.floor((mu - m.x0) / m.cell_m).astype(np.int32)
                row = np.floor((m.y1 - mv) / m.cell_m).astype(np.int32)
                inside = mfront & (col >= 0) & (col < m.cells) & (row >= 0) & (row < m.cells)
                if not inside.any():
                    continue
                vals = m.bits[np.clip(row, 0, m.cells - 1), np.clip(col, 0, m.cells - 1)]
                patch = big[q0 - top : q1 - top, p0:p1]
                patch[inside] = np.where(vals[inside] > 0, np.float32(white), np.float32(black))
            if glare is not None and glare.intensity > 0:
                centre = -r.T @ t  # the camera centre in the board frame
                if centre[2] > 0:
                    dx, dy = u - np.float32(centre[0]), v - np.float32(centre[1])
                    dz = np.float32(centre[2])
                    sun = glare.sun_dir_board
                    # The ray's mirror image about the pad plane, against the sun direction.
                    cos = (dx * sun[0] + dy * sun[1] + dz * sun[2]) / np.sqrt(dx * dx + dy * dy + dz * dz)
                    lobe = np.exp((cos - 1.0) / np.float32(glare.spread_rad**2))  # ~exp(-angle^2 / 2 s^2)
                    big[r0 - top : r1 - top, c0:c1] += np.where(
                        on_sheet, np.float32(glare.intensity * (white - black)) * lobe, np.float32(0.0)
                    ).astype(np.float32)
        if s == 1:
            return big
        out = big.reshape(band1 - band0, s, self.camera.width_px, s).mean(axis=(1, 3))
        return np.asarray(out, dtype=np.float32)

    def render(self, rvec: FloatArray, tvec_m: FloatArray, look: Appearance, rng: np.random.Generator) -> ImageU8:
        return self.shade(self.render_linear(rvec, tvec_m), rvec, tvec_m, look, rng)

    def shade(
        self, refl: F32, rvec: FloatArray, tvec_m: FloatArray, look: Appearance, rng: np.random.Generator
    ) -> ImageU8:
        """Light, blur and add noise to a reflectance image from :meth:`render_linear`.

        Split from :meth:`render` so repeated frames of one pose (differing only in noise) reuse
        the expensive geometric rendering.
        """
        img = self.light(refl, rvec, tvec_m, look, rng)
        if look.noise_sigma > 0:
            img = img + rng.normal(0.0, look.noise_sigma, img.shape).astype(np.float32)
        return np.asarray(np.clip(np.rint(img), 0, 255), dtype=np.uint8)

    def light(
        self, refl: F32, rvec: FloatArray, tvec_m: FloatArray, look: Appearance, rng: np.random.Generator
    ) -> F32:
        """Grey levels before sensor noise and quantization: lighting, occlusion, blur."""
        img = look.black + (look.white - look.black) * refl
        if look.occlusion > 0:
            img = self._occlude(img, rvec, tvec_m, look, rng)
        if look.gradient:
            ca, sa = math.cos(look.gradient_angle_rad), math.sin(look.gradient_angle_rad)
            d = self._grad_x * np.float32(ca) + self._grad_y * np.float32(sa)
            img = img * (np.float32(1.0) + np.float32(look.gradient) * d)
        img = img * look.brightness
        if look.blur_sigma_px > 0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), look.blur_sigma_px), dtype=np.float32)
        if look.motion_blur_px >= 1.0:
            n = int(math.ceil(look.motion_blur_px)) | 1
            kernel = np.zeros((n, n), dtype=np.float32)
            c = n // 2
            for i in range(n):
                a = (i - c) * look.motion_blur_px / max(n - 1, 1)
                row = int(round(c + a * math.sin(look.motion_angle_rad)))
                col = int(round(c + a * math.cos(look.motion_angle_rad)))
                kernel[row, col] = 1
            img = np.asarray(cv2.filter2D(img, -1, kernel / kernel.sum()), dtype=np.float32)
        return np.asarray(img, dtype=np.float32)

    def _occlude(self, img: F32, rvec: FloatArray, tvec: FloatArray, look: Appearance, rng: np.random.Generator) -> F32:
        """Cover part of the board with a shadow (darker) or an object (flat grey)."""
        x0, x1, y0, y1 = self.board.extent_m()
        frac = math.sqrt(look.occlusion)
        w = (x1 - x0) * frac
        h = (y1 - y0) * frac
        ox = rng.uniform(x0, x1 - w) if x1 - w > x0 else x0
        oy = rng.uniform(y0, y1 - h) if y1 - h > y0 else y0
        quad = np.array([[ox, oy + h, 0], [ox + w, oy + h, 0], [ox + w, oy, 0], [ox, oy, 0]], dtype=np.float64)
        r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
        pts = quad @ r.T + np.asarray(tvec).reshape(3)
        if np.any(pts[:, 2] <= 0):
            return img
        px = project_points(self.camera, pts).astype(np.int32)
        mask = np.zeros(img.shape, dtype=np.uint8)
        cv2.fillConvexPoly(mask, px, 255)
        mask_f = cv2.GaussianBlur(mask.astype(np.float32) / 255.0, (0, 0), 2.0)
        if look.occlusion_is_shadow:
            return np.asarray(img * (1.0 - 0.6 * mask_f), dtype=np.float32)
        return np.asarray(img * (1.0 - mask_f) + 90.0 * mask_f, dtype=np.float32)


def marker_visibility(camera: CameraModel, board: BoardSpec, rvec: FloatArray, tvec_m: FloatArray) -> dict[int, float]:
    """Shortest projected side (px) of each marker fully inside the image and in front."""
    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    t = np.asarray(tvec_m, dtype=np.float64).reshape(3)
    out = {}
    for m in board.markers:
        pts = m.corners_board_m() @ r.T + t
        if np.any(pts[:, 2] <= 0):
            continue
        px = project_points(camera, pts)
        if (
            (px[:, 0] < 1).any()
            or (px[:, 1] < 1).any()
            or (px[:, 0] > camera.width_px - 2).any()
            or (px[:, 1] > camera.height_px - 2).any()
        ):
            continue
        out[m.marker_id] = float(np.linalg.norm(px - np.roll(px, -1, axis=0), axis=1).min())
    return out
