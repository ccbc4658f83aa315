"""Small line plots drawn with OpenCV, so the study needs no plotting library.

One figure = panels stacked vertically sharing the x axis; each panel has one or more named
series. Axes are linear in x and, for values spanning more than a factor 20, logarithmic in y.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

COLOURS = ((200, 90, 30), (40, 40, 200), (40, 150, 40), (150, 40, 150))  # BGR
FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Panel:
    ylabel: str
    series: Mapping[str, Sequence[float]]  # name -> y values, one per x


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    span = hi - lo
    if span <= 0:
        return [lo]
    step = 10 ** math.floor(math.log10(span / n))
    for m in (1, 2, 5, 10):
        if span / (step * m) <= n:
            step *= m
            break
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step + 1e-9) + 1)]


def _fmt(v: float) -> str:
    return f"{v:.3g}"


def write_plot(path: Path, title: str, xlabel: str, xs: Sequence[float], panels: Sequence[Panel]) -> None:
    w, ph = 760, 230
    left, right, top, gap = 90, 150, 40, 40
    h = top + len(panels) * (ph + gap) + 20
    img = np.full((h, w, 3), 255, np.uint8)
    cv2.putText(img, title, (left, 26), FONT, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    x_lo, x_hi = min(xs), max(xs)
    if x_hi == x_lo:
        x_hi = x_lo + 1
    pw = w - left - right
    for pi, panel in enumerate(panels):
        y0 = top + pi * (ph + gap)
        vals = [v for ys in panel.series.values() for v in ys if math.isfinite(v)]
        if not vals:
            continue
        lo, hi = min(vals), max(vals)
        log = lo > 0 and hi / lo > 20
        if log:
            tlo, thi = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
            ticks = [10.0**e for e in range(tlo, thi + 1)]
            fy_lo, fy_hi = float(tlo), float(thi)
        else:
            pad = 0.08 * (hi - lo or abs(hi) or 1.0)
            fy_lo, fy_hi = min(0.0, lo - pad) if lo >= 0 else lo - pad, hi + pad
            ticks = _ticks(fy_lo, fy_hi)

        def py(v: float, y0: int = y0, log: bool = log, fy_lo: float = fy_lo, fy_hi: float = fy_hi) -> int:
            f = math.log10(v) if log else v
            return round(y0 + ph - (f - fy_lo) / (fy_hi - fy_lo) * ph)

        def px(v: float) -> int:
            return round(left + (v - x_lo) / (x_hi - x_lo) * pw)

        cv2.rectangle(img, (left, y0), (left + pw, y0 + ph), (0, 0, 0), 1)
        for t in ticks:
            yy = py(t)
            if y0 <= yy <= y0 + ph:
                cv2.line(img, (left, yy), (left + pw, yy), (225, 225, 225), 1)
                cv2.putText(img, _fmt(t), (8, yy + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for x in xs:
            cv2.line(img, (px(x), y0 + ph), (px(x), y0 + ph + 4), (0, 0, 0), 1)
            cv2.putText(img, f"{x:g}", (px(x) - 10, y0 + ph + 17), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(
            img,
            panel.ylabel + (" (log)" if log else ""),
            (left, y0 - 6),
            FONT,
            0.45,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
        for si, (name, ys) in enumerate(panel.series.items()):
            colour = COLOURS[si % len(COLOURS)]
            pts = [(px(x), py(y)) for x, y in zip(xs, ys, strict=True) if math.isfinite(y) and (y > 0 or not log)]
            for a, b in itertools.pairwise(pts):
                cv2.line(img, a, b, colour, 2, cv2.LINE_AA)
            for p in pts:
                cv2.circle(img, p, 4, colour, -1, cv2.LINE_AA)
            cv2.putText(img, name, (left + pw + 10, y0 + 18 + 18 * si), FONT, 0.45, colour, 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (left + pw // 2 - 60, h - 6), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"cannot write {path}")
