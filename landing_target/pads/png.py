"""PNG writer: the drawing rasterised at a chosen DPI, with the DPI stored in the file (pHYs).

Every rectangle edge is rounded to the nearest pixel edge from its absolute position, so a
marker's cells are whole pixels (cell widths differ by at most one pixel when the DPI does not
divide the cell) and no cell is ever grey: the printed bits are exactly OpenCV's.
"""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np

from landing_target.pads.printing import Circle, Item, Line, Page, Rect, Text
from landing_target.types import ImageU8

MM_PER_INCH = 25.4


def _v(g: float) -> int:
    return round(255 * min(max(g, 0.0), 1.0))


def _draw(img: ImageU8, it: Item, ppmm: float, dx_mm: float, dy_mm: float, clip: tuple[int, int, int, int]) -> None:
    cx0, cy0, cx1, cy1 = clip
    if isinstance(it, Rect):
        x0 = max(round((it.x_mm + dx_mm) * ppmm), cx0)
        x1 = min(round((it.x_mm + it.w_mm + dx_mm) * ppmm), cx1)
        y0 = max(round((it.y_mm + dy_mm) * ppmm), cy0)
        y1 = min(round((it.y_mm + it.h_mm + dy_mm) * ppmm), cy1)
        if x1 > x0 and y1 > y0:
            img[y0:y1, x0:x1] = _v(it.gray)
        return
    view = img[cy0:cy1, cx0:cx1]
    ox, oy = cx0, cy0
    if isinstance(it, Line):
        t = max(1, round(it.width_mm * ppmm))
        p0 = (round((it.x0_mm + dx_mm) * ppmm) - ox, round((it.y0_mm + dy_mm) * ppmm) - oy)
        p1 = (round((it.x1_mm + dx_mm) * ppmm) - ox, round((it.y1_mm + dy_mm) * ppmm) - oy)
        cv2.line(view, p0, p1, _v(it.gray), t, cv2.LINE_AA)
    elif isinstance(it, Circle):
        t = max(1, round(it.width_mm * ppmm))
        c = (round((it.cx_mm + dx_mm) * ppmm) - ox, round((it.cy_mm + dy_mm) * ppmm) - oy)
        cv2.circle(view, c, max(1, round(it.r_mm * ppmm)), _v(it.gray), t, cv2.LINE_AA)
    elif isinstance(it, Text):
        font = cv2.FONT_HERSHEY_SIMPLEX
        (w1, h1), _ = cv2.getTextSize(it.text, font, 1.0, 1)
        # Cap height is ~0.7 em.
        scale = 0.7 * it.size_mm * ppmm / max(h1, 1)
        thick = max(1, round(scale * 1.6))
        width = w1 * scale
        x = (it.x_mm + dx_mm) * ppmm - (width / 2 if it.anchor == "middle" else width if it.anchor == "end" else 0)
        y = (it.y_mm + dy_mm) * ppmm
        cv2.putText(view, it.text, (round(x) - ox, round(y) - oy), font, scale, _v(it.gray), thick, cv2.LINE_AA)


def rasterise(page: Page, dpi: float) -> ImageU8:
    """The page as an 8-bit gray image at ``dpi``."""
    ppmm = dpi / MM_PER_INCH
    w = max(1, round(page.width_mm * ppmm))
    h = max(1, round(page.height_mm * ppmm))
    img = np.full((h, w), 255, dtype=np.uint8)
    wx, wy, ww, wh = page.window_mm
    ax, ay = page.at_mm
    dx, dy = ax - wx, ay - wy
    clip = (
        max(0, round(ax * ppmm)),
        max(0, round(ay * ppmm)),
        min(w, round((ax + ww) * ppmm)),
        min(h, round((ay + wh) * ppmm)),
    )
    for it in page.drawing.items:
        _draw(img, it, ppmm, dx, dy, clip)
    for it in page.overlay:
        _draw(img, it, ppmm, 0.0, 0.0, (0, 0, w, h))
    return img


def png_bytes(img: ImageU8, dpi: float) -> bytes:
    """Encode with OpenCV and add a pHYs chunk so print dialogs know the physical size."""
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise ValueError("PNG encoding failed")
    data = bytes(buf)
    ppm = round(dpi / MM_PER_INCH * 1000)
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    # IHDR is always first: 8-byte signature + 4 length + 4 type + 13 data + 4 crc = 33 bytes.
    return data[:33] + chunk + data[33:]


def png_dpi(data: bytes) -> float | None:
    """The DPI recorded in a PNG's pHYs chunk (None when absent)."""
    i = data.find(b"pHYs")
    if i < 0:
        return None
    ppm_x, _, unit = struct.unpack(">IIB", data[i + 4 : i + 13])
    return ppm_x / 1000 * MM_PER_INCH if unit == 1 else None


__all__ = ["png_bytes", "png_dpi", "rasterise"]
