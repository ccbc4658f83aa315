"""The SITL bridges' camera: a renderer whose cost is bounded at every height, a camera that can
be blanked below a height, and the frame and target statistics the bridge reports.

The bridges render in real time beside a SITL that does not wait for them, so a frame that
costs more than the camera period lowers the frame rate the pipeline sees, and the frame rate
fell most where the target matters most: close to the pad, where the pad fills the view and
every pixel is ray-cast (0.4 s a 1280x720 frame at 0.6 m, 0.13 s at 15 m, on the shared 2-core
machine). Two bounds, neither of which changes what the detector can read:

- near the pad the geometry is ray-cast on a coarser grid (a camera model scaled down by
  ``k``) and resized back to the full frame; ``k`` is chosen so that a cell of the pad's
  *smallest* marker still spans :data:`MIN_CELL_PX` coarse pixels, i.e. the marker the
  detector needs at that height is never coarser than it would be at full resolution from
  ``k`` times as far;
- the sensor noise is drawn once into a bank and each frame takes a random window of it
  (drawing 0.9 M normal samples a frame was half of a frame's cost at altitude).

Frames: ``tvec_m`` is the board origin in the camera frame (z forward, metres), as the
renderer takes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import FloatArray, ImageU8

MIN_CELL_PX = 4.0  # coarse pixels per cell of the smallest marker, at the least
MAX_COARSE = 4
_NOISE_MARGIN_PX = 64
# Height bands (metres above the pad) in which the bridge reports the camera's frame rate.
HEIGHT_BANDS_M: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0)


class BoundedRenderer:
    """A :class:`BoardRenderer` with the cost bounds above (same ``render`` call)."""

    def __init__(self, full: BoardRenderer, rng: np.random.Generator) -> None:
        self.full = full
        cam = full.camera
        self._coarse: dict[int, BoardRenderer] = {}
        logo = full.board.logo
        # 4x4 bits + border; a logo's finest detail taken as a twentieth of it
        self._min_cell_m = min([m.size_m / 6.0 for m in full.board.markers] + ([logo.size_m / 20] if logo else []))
        self._f_px = 0.5 * (cam.fx + cam.fy)
        h, w = cam.height_px, cam.width_px
        self._noise = rng.standard_normal((h + _NOISE_MARGIN_PX, w + _NOISE_MARGIN_PX), dtype=np.float32)
        self.last_k = 1

    def coarse_factor(self, distance_m: float) -> int:
        """How much coarser than the frame the geometry may be cast at this distance."""
        if distance_m <= 0:
            return MAX_COARSE
        cell_px = self._f_px * self._min_cell_m / distance_m
        return int(max(1, min(MAX_COARSE, math.floor(cell_px / MIN_CELL_PX))))

    def _renderer(self, k: int) -> BoardRenderer:
        if k == 1:
            return self.full
        if k not in self._coarse:
            cam = self.full.camera
            small = cam.scaled_to(max(1, cam.width_px // k), max(1, cam.height_px // k))
            self._coarse[k] = BoardRenderer(small, self.full.board, supersample=self.full.s)
        return self._coarse[k]

    def render(self, rvec: FloatArray, tvec_m: FloatArray, look: Appearance, rng: np.random.Generator) -> ImageU8:
        cam = self.full.camera
        k = self.coarse_factor(float(np.asarray(tvec_m, dtype=np.float64).reshape(3)[2]))
        self.last_k = k
        refl = self._renderer(k).render_linear(rvec, tvec_m)
        if refl.shape != (cam.height_px, cam.width_px):
            refl = np.asarray(cv2.resize(refl, (cam.width_px, cam.height_px), interpolation=cv2.INTER_LINEAR))
        img = self.full.shade(refl, rvec, tvec_m, replace(look, noise_sigma=0.0), rng)
        if look.noise_sigma <= 0:
            return img
        dy, dx = (int(v) for v in rng.integers(0, _NOISE_MARGIN_PX, 2))
        noise = self._noise[dy : dy + cam.height_px, dx : dx + cam.width_px]
        out = img.astype(np.float32) + np.float32(look.noise_sigma) * noise
        return np.asarray(np.clip(np.rint(out), 0, 255), dtype=np.uint8)


def band_label(lo: float, hi: float | None) -> str:
    return f"{lo:g}-{hi:g}" if hi is not None else f">{lo:g}"


@dataclass
class FrameStats:
    """Frames and LANDING_TARGETs of one phase (the landing), by the height above the pad.

    ``add_time`` is called every loop with the wall time that passed at the current height, so
    a band's frame rate is its frames over the time the vehicle really spent in it.
    """

    bands_m: tuple[float, ...] = HEIGHT_BANDS_M
    frames: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    sent_t_s: list[float] = field(default_factory=list)
    last_target_height_m: float | None = None

    def __post_init__(self) -> None:
        self.frames = [0] * len(self.bands_m)
        self.seconds = [0.0] * len(self.bands_m)

    def _band(self, height_m: float) -> int:
        i = int(np.searchsorted(np.asarray(self.bands_m), max(height_m, 0.0), side="right")) - 1
        return max(0, min(i, len(self.bands_m) - 1))

    def add_time(self, height_m: float, dt_s: float) -> None:
        self.seconds[self._band(height_m)] += dt_s

    def add_frame(self, height_m: float) -> None:
        self.frames[self._band(height_m)] += 1

    def add_sent(self, t_s: float, height_m: float) -> None:
        self.sent_t_s.append(t_s)
        self.last_target_height_m = height_m

    def fps_by_height(self) -> dict[str, float | None]:
        """Frames per second in each band the vehicle spent at least 0.5 s in (None otherwise)."""
        out: dict[str, float | None] = {}
        for i, lo in enumerate(self.bands_m):
            hi = self.bands_m[i + 1] if i + 1 < len(self.bands_m) else None
            s = self.seconds[i]
            out[band_label(lo, hi)] = round(self.frames[i] / s, 2) if s >= 0.5 else None
        return out

    def target_gaps(self, over_s: float = 1.0) -> tuple[float | None, int]:
        """(the longest gap between two LANDING_TARGETs, how many gaps exceeded ``over_s``)."""
        if len(self.sent_t_s) < 2:
            return None, 0
        gaps = np.diff(np.asarray(self.sent_t_s))
        return float(gaps.max()), int(np.sum(gaps > over_s))


def blank_frame(shape: tuple[int, ...], level: int = 40) -> ImageU8:
    """A camera that shows nothing (a lens in the pad's shadow, a dead sensor): flat grey."""
    return np.full(shape, level, dtype=np.uint8)
