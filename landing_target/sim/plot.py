"""A landing's trajectory as a PNG, drawn with OpenCV (no plotting library needed): from above
(north up, east right) and from the side (horizontal distance to the pad against altitude), with
the pad, its path when it moves, the autopilot's target estimate and the touchdown point.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from landing_target.errors import InputError
from landing_target.sim.runner import SimResult
from landing_target.types import FloatArray

_W, _H, _M = 560, 560, 50
_WHITE = (255, 255, 255)
_GREY = (200, 200, 200)
_DARK = (60, 60, 60)
_BLUE = (200, 90, 20)
_RED = (30, 30, 220)
_GREEN = (40, 160, 40)
_ORANGE = (0, 140, 255)


def _panel(title: str) -> np.ndarray:
    img = np.full((_H, _W, 3), 255, dtype=np.uint8)
    cv2.putText(img, title, (_M, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.6, _DARK, 1, cv2.LINE_AA)
    cv2.rectangle(img, (_M, _M), (_W - _M, _H - _M), _DARK, 1)
    return img


def _ticks(img: np.ndarray, lo: float, hi: float, axis: str, to_px: float, origin: float, label: str) -> None:
    span = hi - lo
    step = 10 ** math.floor(math.log10(max(span, 1e-3) / 2))
    for mult in (1, 2, 5):
        if span / (step * mult) <= 8:
            step *= mult
            break
    v = math.ceil(lo / step) * step
    while v <= hi + 1e-9:
        p = round(origin + (v - lo) * to_px) if axis == "x" else round(origin - (v - lo) * to_px)
        if axis == "x":
            cv2.line(img, (p, _M), (p, _H - _M), _GREY, 1)
            cv2.putText(img, f"{v:g}", (p - 10, _H - _M + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _DARK, 1, cv2.LINE_AA)
        else:
            cv2.line(img, (_M, p), (_W - _M, p), _GREY, 1)
            cv2.putText(img, f"{v:g}", (5, p + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _DARK, 1, cv2.LINE_AA)
        v += step
    pos = (_W // 2 - 40, _H - 12) if axis == "x" else (5, _M - 8)
    cv2.putText(img, label, pos, cv2.FONT_HERSHEY_SIMPLEX, 0.45, _DARK, 1, cv2.LINE_AA)


def _polyline(img: np.ndarray, pts: FloatArray, colour: tuple[int, int, int], thickness: int = 1) -> None:
    if len(pts) >= 2:
        cv2.polylines(img, [np.round(pts).astype(np.int32).reshape(-1, 1, 2)], False, colour, thickness, cv2.LINE_AA)


def render_plot(result: SimResult) -> np.ndarray:
    """The two panels side by side (BGR image)."""
    traj = result.trajectory
    pos = np.array([s.position_ned_m for s in traj]) if traj else np.zeros((1, 3))
    pad = np.array([s.pad_ned_m for s in traj]) if traj else np.zeros((1, 3))
    est = np.array([s.estimate_ne_m for s in traj if s.estimate_ne_m is not None])
    # Top view: east right, north up, equal scales.
    east = np.concatenate([pos[:, 1], pad[:, 1]])
    north = np.concatenate([pos[:, 0], pad[:, 0]])
    cx, cy = (east.min() + east.max()) / 2, (north.min() + north.max()) / 2
    half = max(east.max() - east.min(), north.max() - north.min(), 1.0) / 2 * 1.15
    scale = (_W - 2 * _M) / (2 * half)

    def top(ne: FloatArray) -> FloatArray:
        return np.column_stack([_M + (ne[:, 1] - (cx - half)) * scale, _H - _M - (ne[:, 0] - (cy - half)) * scale])

    a = _panel(f"{result.scenario} (seed {result.seed}): from above")
    _ticks(a, cx - half, cx + half, "x", scale, _M, "east (m)")
    _ticks(a, cy - half, cy + half, "y", scale, _H - _M, "north (m)")
    _polyline(a, top(pad[:, :2]), _GREEN, 2)
    pad_px = top(pad[-1:, :2])[0]
    cv2.circle(a, (int(pad_px[0]), int(pad_px[1])), max(int(0.535 * scale), 3), _GREEN, 2, cv2.LINE_AA)
    if len(est):
        for p in top(est)[::4]:
            cv2.circle(a, (int(p[0]), int(p[1])), 1, _ORANGE, -1)
    _polyline(a, top(pos[:, :2]), _BLUE, 1)
    start = top(pos[:1, :2])[0]
    cv2.circle(a, (int(start[0]), int(start[1])), 5, _BLUE, 1, cv2.LINE_AA)
    # Side view: horizontal distance from the pad (signed along the approach) against altitude.
    rel = pos[:, :2] - pad[:, :2]
    d0 = rel[0] / max(float(np.linalg.norm(rel[0])), 1e-6)
    along = rel @ d0
    alt = -pos[:, 2]
    b = _panel("from the side")
    x_lo, x_hi = min(float(along.min()), -0.5) - 0.3, max(float(along.max()), 0.5) + 0.3
    z_hi = max(float(alt.max()), 1.0) * 1.05
    sx, sz = (_W - 2 * _M) / (x_hi - x_lo), (_H - 2 * _M) / z_hi
    _ticks(b, x_lo, x_hi, "x", sx, _M, "distance from pad along the start offset (m)")
    _ticks(b, 0.0, z_hi, "y", sz, _H - _M, "altitude (m)")
    side = np.column_stack([_M + (along - x_lo) * sx, _H - _M - alt * sz])
    pad_l = int(_M + (-0.535 - x_lo) * sx), int(_M + (0.535 - x_lo) * sx)
    cv2.line(b, (pad_l[0], _H - _M), (pad_l[1], _H - _M), _GREEN, 5)
    _polyline(b, side, _BLUE, 1)
    if result.touchdown_ne_m is not None:
        td = top(np.asarray(result.touchdown_ne_m, dtype=np.float64).reshape(1, 2))[0]
        cv2.drawMarker(a, (int(td[0]), int(td[1])), _RED, cv2.MARKER_CROSS, 14, 2)
        cv2.drawMarker(b, (int(side[-1, 0]), int(side[-1, 1])), _RED, cv2.MARKER_CROSS, 14, 2)
    text = (
        f"touchdown {result.touchdown_error_m * 100:.1f} cm from the pad centre"
        if result.touchdown_error_m is not None
        else "did not land"
    )
    out = np.hstack([a, b])
    (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.putText(out, text, (_W - 10 - tw, 45), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _RED, 1, cv2.LINE_AA)
    legend = [("vehicle", _BLUE), ("pad", _GREEN), ("autopilot's estimate", _ORANGE), ("touchdown", _RED)]
    # Right-aligned along the side panel's top, clear of its axis label on the left.
    x = 2 * _W - 10
    for name, col in reversed(legend):
        (tw, _), _ = cv2.getTextSize(name, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        x -= tw
        cv2.putText(out, name, (x, 45), cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1, cv2.LINE_AA)
        x -= 18
    return out


def write_plot(result: SimResult, path: Path) -> None:
    img = render_plot(result)
    ok, buf = cv2.imencode(path.suffix or ".png", img)
    if not ok:
        raise InputError(f"{path}: cannot encode a {path.suffix or '.png'} image")
    try:
        path.write_bytes(buf.tobytes())
    except OSError as exc:
        raise InputError(f"{path}: cannot write ({exc.strerror})") from exc
