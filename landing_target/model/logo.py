"""A logo on a landing pad (a helipad "H", a company logo): its artwork and where it lies.

The artwork is a PNG, black on white; the image's square is the logo's extent: ``size_m`` is the
side of that square on the pad, ``center_m`` its centre and ``rotation_deg`` its turn on the
board (board frame: x right, y up seen from above, z toward the sky; positive = counter-clockwise
seen from above, so the logo's own "up" then points ``rotation_deg`` left of the board's +y).

The logo's corners are those of its square in OpenCV's marker order (the logo's own top-left,
top-right, bottom-right, bottom-left), so a detected logo is a square target like a marker.

``symmetry`` is how many quarter-turn orientations of the artwork look alike (1: none, 2: a turn
by 180 degrees, as an H, 4: every quarter turn). A detection then cannot tell those orientations
apart; the pose step says so (see :mod:`landing_target.vision.logo_pose`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from landing_target.fileio import MB, read_regular_file
from landing_target.types import FloatArray, ImageU8

MAX_LOGO_FILE_BYTES = 16 * MB
MIN_LOGO_SIDE_PX = 32
MAX_LOGO_SIDE_PX = 8192
# The artwork is kept at most this large (rendering and printing sample it; detection uses a
# much smaller copy).
ARTWORK_SIDE_PX = 1024
# Two orientations "look alike" when this fraction of the artwork's pixels agree.
SYMMETRY_AGREEMENT = 0.985


class MarkerLike(Protocol):
    @property
    def marker_id(self) -> int: ...
    @property
    def center_m(self) -> tuple[float, float]: ...
    @property
    def size_m(self) -> float: ...


class LogoImageError(ValueError):
    """The logo PNG cannot be used; the message says why (one line)."""


@dataclass(frozen=True)
class LogoSpec:
    """A logo on the board. ``artwork`` is the binary artwork (0 black, 255 white), square."""

    image_file: Path
    size_m: float
    center_m: tuple[float, float]
    rotation_deg: float
    artwork: ImageU8 = field(compare=False, repr=False)
    symmetry: int = 1

    def corners_board_m(self) -> FloatArray:
        """4x3 corners of the logo's square (its own top-left, top-right, bottom-right,
        bottom-left) in the board frame."""
        h = self.size_m / 2.0
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        a = math.radians(self.rotation_deg)
        c, s = math.cos(a), math.sin(a)
        rot = np.array([[c, -s], [s, c]])
        xy = local @ rot.T + np.asarray(self.center_m)
        return np.column_stack([xy, np.zeros(4)])

    def board_to_logo_uv(
        self, x_m: npt.NDArray[Any], y_m: npt.NDArray[Any]
    ) -> tuple[npt.NDArray[Any], npt.NDArray[Any]]:
        """Board-plane points -> artwork coordinates in [0, 1) (u right, v down the artwork)."""
        a = math.radians(self.rotation_deg)
        c, s = math.cos(a), math.sin(a)
        dx, dy = x_m - self.center_m[0], y_m - self.center_m[1]
        lx = c * dx + s * dy
        ly = -s * dx + c * dy
        return lx / self.size_m + 0.5, 0.5 - ly / self.size_m


def binarize_artwork(gray: ImageU8) -> ImageU8:
    """Black-on-white artwork as 0/255 (Otsu's threshold: a scanned or anti-aliased PNG too)."""
    _, out = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return np.asarray(out, dtype=np.uint8)


def artwork_symmetry(artwork: ImageU8) -> int:
    """How many quarter-turn orientations of the artwork look alike (1, 2 or 4)."""
    small = cv2.resize(artwork, (128, 128), interpolation=cv2.INTER_AREA) < 128
    alike = [float(np.mean(np.rot90(small, k) == small)) >= SYMMETRY_AGREEMENT for k in (1, 2)]
    if alike[0]:
        return 4
    return 2 if alike[1] else 1


def load_artwork(path: Path) -> ImageU8:
    """Read and check a logo PNG; :class:`LogoImageError` (one line) or OSError when unusable."""
    raw = read_regular_file(path, MAX_LOGO_FILE_BYTES)
    if not raw.startswith(b"\x89PNG\r\n\x1a\n"):
        raise LogoImageError("not a PNG file")
    img = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise LogoImageError("not a readable PNG image")
    h, w = img.shape[:2]
    if h != w:
        raise LogoImageError(f"is {w}x{h} px: the logo's image must be square (its square is the logo's extent)")
    if not MIN_LOGO_SIDE_PX <= w <= MAX_LOGO_SIDE_PX:
        raise LogoImageError(f"is {w}x{h} px: expected a side of {MIN_LOGO_SIDE_PX} to {MAX_LOGO_SIDE_PX} px")
    gray = np.asarray(img, dtype=np.uint8)
    if int(gray.max()) - int(gray.min()) < 64:
        raise LogoImageError("has no contrast: expected a black logo on white")
    art = binarize_artwork(gray)
    if w > ARTWORK_SIDE_PX:
        art = binarize_artwork(np.asarray(cv2.resize(gray, (ARTWORK_SIDE_PX,) * 2, interpolation=cv2.INTER_AREA)))
    black = float(np.mean(art == 0))
    if not 0.05 <= black <= 0.7:
        raise LogoImageError(
            f"is {black:.0%} black: expected a black logo on white covering 5% to 70% of the square"
        )
    border = np.concatenate([art[0], art[-1], art[:, 0], art[:, -1]])
    if float(np.mean(border == 0)) > 0.5:
        raise LogoImageError("is mostly black along its edges: expected a black logo on white (white around it)")
    return art


def make_logo(image_file: Path, size_m: float, center_m: tuple[float, float], rotation_deg: float) -> LogoSpec:
    art = load_artwork(image_file)
    return LogoSpec(image_file, size_m, center_m, rotation_deg, art, artwork_symmetry(art))


def draw_h_artwork(side_px: int = 512) -> ImageU8:
    """A helipad "H" (ICAO proportions: 3 high, 1.8 wide, strokes 0.4) in a square, black on white."""
    img = np.full((side_px, side_px), 255, dtype=np.uint8)
    unit = side_px * 0.8 / 3.0  # the H's height is 0.8 of the square
    hh, ww, st = 3.0 * unit, 1.8 * unit, 0.4 * unit
    x0, y0 = (side_px - ww) / 2, (side_px - hh) / 2

    def box(xa: float, ya: float, xb: float, yb: float) -> None:
        img[int(round(ya)) : int(round(yb)), int(round(xa)) : int(round(xb))] = 0

    box(x0, y0, x0 + st, y0 + hh)
    box(x0 + ww - st, y0, x0 + ww, y0 + hh)
    box(x0, y0 + (hh - st) / 2, x0 + ww, y0 + (hh + st) / 2)
    return img


QUIET_ZONE = 0.2  # white around a marker printed on the logo, as a fraction of its side (each way)
MAX_INSIDE_FRACTION = 0.2  # of the logo's square that markers printed on it may take
MAX_BLACK_CLEARED = 0.1  # of the logo's black that their quiet zones may clear


def _quad(m: MarkerLike, grow: float) -> FloatArray:
    h = m.size_m * (0.5 + grow)
    cx, cy = m.center_m
    return np.array([[cx - h, cy + h], [cx + h, cy + h], [cx + h, cy - h], [cx - h, cy - h]], dtype=np.float32)


def place_markers(logo: LogoSpec, markers: tuple[MarkerLike, ...]) -> LogoSpec:
    """The logo with a white quiet zone cleared in its artwork for each marker printed on it.

    A marker either lies wholly off the logo's square or, with its quiet zone, wholly on it (a
    centre marker inside an "H", say): then the artwork is white there, in what is rendered,
    printed and matched alike, so the detector's template is the pad as printed. Markers on the
    logo may take at most a fifth of its square. Raises ValueError (one line) otherwise.
    """
    sq = logo.corners_board_m()[:, :2].astype(np.float32)
    inside = []
    for m in markers:
        zone = _quad(m, QUIET_ZONE)
        area, _ = cv2.intersectConvexConvex(sq, zone)
        if area <= 1e-12:
            continue
        if area < float(cv2.contourArea(zone)) * (1 - 1e-6):
            raise ValueError(
                f"marker {m.marker_id} (with its quiet zone of {QUIET_ZONE:g} of its side) lies partly on the "
                "logo's square: put it wholly beside the logo or wholly on it"
            )
        inside.append(m)
    if not inside:
        return logo
    taken = sum((m.size_m * (1 + 2 * QUIET_ZONE)) ** 2 for m in inside)
    if taken > MAX_INSIDE_FRACTION * logo.size_m**2:
        raise ValueError(
            f"markers on the logo take {taken / logo.size_m**2:.0%} of its square: at most "
            f"{MAX_INSIDE_FRACTION:.0%}, or the logo is no longer the logo the detector looks for"
        )
    art = logo.artwork.copy()
    n = art.shape[0]
    for m in inside:
        zone = _quad(m, QUIET_ZONE).astype(np.float64)
        u, v = logo.board_to_logo_uv(zone[:, 0], zone[:, 1])
        cv2.fillConvexPoly(art, np.round(np.column_stack([u, v]) * n - 0.5).astype(np.int32), 255)
    lost = 1.0 - float(np.count_nonzero(art < 128)) / max(float(np.count_nonzero(logo.artwork < 128)), 1.0)
    if lost > MAX_BLACK_CLEARED:
        raise ValueError(
            f"the quiet zones of the markers on the logo clear {lost:.0%} of its black: at most "
            f"{MAX_BLACK_CLEARED:.0%}, or the logo is no longer the shape the detector looks for"
        )
    return replace(logo, artwork=art, symmetry=artwork_symmetry(art))


def paint_logo(sheet: ImageU8, logo: LogoSpec, px_per_m: float, x0_m: float, y1_m: float, black: int) -> None:
    """Paint the logo's black into a flat top-down image of the board whose pixel (col, row)
    centre is the board point (x0_m + (col + 0.5) / px_per_m, y1_m - (row + 0.5) / px_per_m)."""
    c = logo.corners_board_m()
    c0 = max(int(math.floor((float(c[:, 0].min()) - x0_m) * px_per_m)), 0)
    c1 = min(int(math.ceil((float(c[:, 0].max()) - x0_m) * px_per_m)), sheet.shape[1])
    r0 = max(int(math.floor((y1_m - float(c[:, 1].max())) * px_per_m)), 0)
    r1 = min(int(math.ceil((y1_m - float(c[:, 1].min())) * px_per_m)), sheet.shape[0])
    if c0 >= c1 or r0 >= r1:
        return
    gx, gy = np.meshgrid(x0_m + (np.arange(c0, c1) + 0.5) / px_per_m, y1_m - (np.arange(r0, r1) + 0.5) / px_per_m)
    lu, lv = logo.board_to_logo_uv(gx, gy)
    n = logo.artwork.shape[0]
    col, row = np.floor(lu * n).astype(np.int64), np.floor(lv * n).astype(np.int64)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
    dark = inside & (logo.artwork[np.clip(row, 0, n - 1), np.clip(col, 0, n - 1)] < 128)
    sheet[r0:r1, c0:c1][dark] = black
