"""Print-ready landing boards and ChArUco targets, at true physical scale.

A target (markers with their bit cells, plus chessboard squares for ChArUco) is laid out once as
a :class:`Drawing`: plain primitives in millimetres on a sheet whose origin is the top-left
corner, x right, y down (page coordinates). Writers (:mod:`.svg`, :mod:`.pdf`, :mod:`.png`) only
turn primitives into bytes, so all three outputs show exactly the same geometry.

Marker bit cells come from OpenCV's own marker bitmaps
(:func:`landing_target.model.dictionaries.marker_bits`), never from a drawn image, so a printed
marker is the one the detector decodes. Markers are drawn largest first, so a marker embedded in
a larger one is printed over it, as the renderer does.

When the sheet is larger than the paper, :func:`tile_pages` cuts it into page-sized windows that
abut exactly; crop marks and board-coordinate ticks in each page's margin line pages up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.dictionaries import load_dictionary, marker_bits

Anchor = Literal["start", "middle", "end"]
PAPER_MM: dict[str, tuple[float, float]] = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
PAGE_MARGIN_MM = 12.0  # unprintable border plus room for the alignment marks


@dataclass(frozen=True)
class Rect:
    """Filled axis-aligned rectangle; ``gray`` 0 = black, 1 = white."""

    x_mm: float
    y_mm: float
    w_mm: float
    h_mm: float
    gray: float = 0.0
    crisp: bool = True  # marker cells: no anti-aliasing in viewers that honour it


@dataclass(frozen=True)
class Line:
    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float
    width_mm: float = 0.3
    gray: float = 0.0


@dataclass(frozen=True)
class Circle:
    cx_mm: float
    cy_mm: float
    r_mm: float
    width_mm: float = 0.3
    gray: float = 0.0


@dataclass(frozen=True)
class Text:
    """Text with its baseline at ``y_mm``; ``size_mm`` is the font size (em height)."""

    x_mm: float
    y_mm: float
    size_mm: float
    text: str
    anchor: Anchor = "start"
    gray: float = 0.0


Item = Rect | Line | Circle | Text


@dataclass(frozen=True)
class Drawing:
    """A whole sheet in page coordinates (mm, origin top-left, y down)."""

    width_mm: float
    height_mm: float
    items: tuple[Item, ...]
    title: str = ""
    # Where the board frame's origin (the landing point or ChArUco origin) lies on the sheet, and
    # the board-frame direction of page +y (-1: board y up is page y down).
    origin_mm: tuple[float, float] = (0.0, 0.0)
    board_y_sign: float = -1.0
    # page-coordinate boxes (x0, y0, x1, y1) of every marker's black square, id -> box
    marker_boxes_mm: tuple[tuple[int, tuple[float, float, float, float]], ...] = ()


@dataclass(frozen=True)
class Page:
    """One sheet of paper: ``window`` (x, y, w, h of the drawing, mm) placed at ``at_mm``.

    ``overlay`` items are in page coordinates and are drawn outside the window (marks, labels).
    """

    width_mm: float
    height_mm: float
    drawing: Drawing
    window_mm: tuple[float, float, float, float]
    at_mm: tuple[float, float]
    overlay: tuple[Item, ...] = ()


# ------------------------------------------------------------------------------------------
# Targets: what is printed, independent of the sheet layout.


@dataclass(frozen=True)
class PrintMarker:
    """One marker to print; ``bits`` include the black border, 1 = white, row 0 at the top."""

    marker_id: int
    center_m: tuple[float, float]  # board frame (x right, y up)
    size_m: float
    bits: npt.NDArray[np.uint8]
    labelled: bool = True


@dataclass(frozen=True)
class PrintTarget:
    """A printable target in the board frame (x right, y up, metres)."""

    markers: tuple[PrintMarker, ...]
    dictionary: str
    squares_m: tuple[tuple[float, float, float, float], ...] = ()  # black squares x0, y0, x1, y1
    landing_point: bool = True  # mark the board origin as the landing point
    caption: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)


def _inside(small: MarkerSpec, big: MarkerSpec) -> bool:
    return (
        small.size_m < big.size_m
        and abs(small.center_m[0] - big.center_m[0]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
        and abs(small.center_m[1] - big.center_m[1]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
    )


def with_border(inner: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    n = inner.shape[0] + 2
    bits = np.zeros((n, n), dtype=np.uint8)
    bits[1:-1, 1:-1] = inner
    return bits


def board_target(board: BoardSpec) -> PrintTarget:
    """The configured landing board: markers from the dictionary's own bitmaps."""
    dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
    markers = []
    for m in board.markers:
        embedded = any(_inside(m, other) for other in board.markers if other is not m)
        markers.append(
            PrintMarker(
                m.marker_id,
                m.center_m,
                m.size_m,
                with_border(marker_bits(dictionary, m.marker_id)),
                not embedded,
            )
        )
    x0, x1, y0, y1 = board.extent_m()
    name = board.dictionary if board.dictionary_file is None else board.dictionary_file.name
    sizes = sorted({round(m.size_m * 1000, 1) for m in board.markers}, reverse=True)
    caption = (
        f"{name}  {len(board.markers)} markers ({', '.join(f'{s:g}' for s in sizes)} mm)  "
        f"{(x1 - x0) * 1000:.0f} x {(y1 - y0) * 1000:.0f} mm  print at 100 % (no fit-to-page)"
    )
    notes = tuple(
        f"id {m.marker_id} ({m.size_m * 1000:g} mm) embedded at ({m.center_m[0] * 1000:g}, {m.center_m[1] * 1000:g}) mm"
        for m in markers
        if not m.labelled
    )
    return PrintTarget(tuple(markers), name, (), True, caption, notes)


# ------------------------------------------------------------------------------------------
# Layout.

BAND_MM = 24.0  # annotation band under the board: scale bar, axes, caption
EDGE_MM = 8.0  # margin around the white zone holding the landing-point ticks


def _label_size_mm(cell_mm: float) -> float:
    return min(4.0, max(1.8, 0.35 * cell_mm))


def layout(target: PrintTarget) -> Drawing:
    """Lay a target out on one sheet at 1:1 scale."""
    cells = [m.size_m * 1000 / m.bits.shape[0] for m in target.markers]
    max_cell = max(cells)
    xs: list[float] = []
    ys: list[float] = []
    for m in target.markers:
        h = m.size_m / 2
        xs += [m.center_m[0] - h, m.center_m[0] + h]
        ys += [m.center_m[1] - h, m.center_m[1] + h]
    for sq in target.squares_m:
        xs += [sq[0], sq[2]]
        ys += [sq[1], sq[3]]
    bx0, bx1, by0, by1 = min(xs) * 1000, max(xs) * 1000, min(ys) * 1000, max(ys) * 1000
    quiet = max(max_cell, 5.0)  # white around the outermost black: one module of the largest marker
    left = EDGE_MM + quiet
    top = EDGE_MM + quiet
    width = (bx1 - bx0) + 2 * (EDGE_MM + quiet)
    height = (by1 - by0) + 2 * (EDGE_MM + quiet) + BAND_MM

    def page(x_m: float, y_m: float) -> tuple[float, float]:
        return left + (x_m * 1000 - bx0), top + (by1 - y_m * 1000)

    items: list[Item] = []
    boxes: list[tuple[int, tuple[float, float, float, float]]] = []
    for sq in target.squares_m:
        px0, py0 = page(sq[0], sq[3])
        items.append(Rect(px0, py0, (sq[2] - sq[0]) * 1000, (sq[3] - sq[1]) * 1000, 0.0))
    # Largest first: embedded markers are printed over the marker they sit in.
    for m in sorted(target.markers, key=lambda m: -m.size_m):
        size = m.size_m * 1000
        px0, py0 = page(m.center_m[0] - m.size_m / 2, m.center_m[1] + m.size_m / 2)
        boxes.append((m.marker_id, (px0, py0, px0 + size, py0 + size)))
        n = m.bits.shape[0]
        cell = size / n
        items.append(Rect(px0, py0, size, size, 0.0))
        for r in range(n):
            c = 0
            while c < n:
                if m.bits[r, c]:
                    c1 = c
                    while c1 < n and m.bits[r, c1]:
                        c1 += 1
                    # Cell edges from the grid, not accumulated widths: no drift across a marker.
                    items.append(Rect(px0 + c * cell, py0 + r * cell, (c1 - c) * cell, cell, 1.0))
                    c = c1
                else:
                    c += 1
    for m, cell in zip(target.markers, cells, strict=True):
        if not m.labelled:
            continue
        size = m.size_m * 1000
        px0, py0 = page(m.center_m[0] - m.size_m / 2, m.center_m[1] + m.size_m / 2)
        bottom = py0 + size
        gap = _free_below(target, m) * 1000
        offset = min(cell, gap / 2)
        ts = min(_label_size_mm(cell), max(1.2, gap / 2 - 0.5))
        items.append(Text(px0, bottom + offset + 0.8 * ts, ts, f"id {m.marker_id}", "start", 0.45))

    # The landing point: ticks on all four edges at x = 0 and y = 0, and a cross-hair when the
    # point is not under a marker. Axes and scale bar in the band.
    ox, oy = page(0.0, 0.0)
    wx0: float = EDGE_MM
    wy0: float = EDGE_MM
    wx1, wy1 = width - EDGE_MM, height - BAND_MM - EDGE_MM
    if target.landing_point:
        for x in (ox,):
            items.append(Line(x, wy0 - 6, x, wy0 - 1, 0.35))
            items.append(Line(x, wy1 + 1, x, wy1 + 6, 0.35))
        for y in (oy,):
            items.append(Line(wx0 - 6, y, wx0 - 1, y, 0.35))
            items.append(Line(wx1 + 1, y, wx1 + 6, y, 0.35))
        covered = any(
            abs(m.center_m[0]) <= m.size_m / 2 + 0.006 and abs(m.center_m[1]) <= m.size_m / 2 + 0.006
            for m in target.markers
        ) or any(sq[0] - 0.006 <= 0 <= sq[2] + 0.006 and sq[1] - 0.006 <= 0 <= sq[3] + 0.006 for sq in target.squares_m)
        if not covered:
            items.append(Circle(ox, oy, 4.0, 0.3))
            items.append(Line(ox - 6, oy, ox + 6, oy, 0.25))
            items.append(Line(ox, oy - 6, ox, oy + 6, 0.25))
    # Faint outline of the white zone (cut line).
    for a, b, cc, dd in (
        (wx0, wy0, wx1, wy0),
        (wx1, wy0, wx1, wy1),
        (wx1, wy1, wx0, wy1),
        (wx0, wy1, wx0, wy0),
    ):
        items.append(Line(a, b, cc, dd, 0.15, 0.7))
    items += _band(target, width, height)
    return Drawing(width, height, tuple(items), target.caption, (ox, oy), -1.0, tuple(sorted(boxes)))


def _inside_box(small: PrintMarker, big: PrintMarker) -> bool:
    return (
        small.size_m < big.size_m
        and abs(small.center_m[0] - big.center_m[0]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
        and abs(small.center_m[1] - big.center_m[1]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
    )


def _free_below(target: PrintTarget, m: PrintMarker) -> float:
    """Clear space (m) under a marker's bottom edge before the next black thing below it."""
    h = m.size_m / 2
    bottom = m.center_m[1] - h
    best = math.inf
    for o in target.markers:
        if o is m or _inside_box(o, m) or _inside_box(m, o):
            continue
        oh = o.size_m / 2
        if o.center_m[0] + oh > m.center_m[0] - h and o.center_m[0] - oh < m.center_m[0] + h:
            top = o.center_m[1] + oh
            if top <= bottom + 1e-9:
                best = min(best, bottom - top)
    for sq in target.squares_m:
        if sq[2] > m.center_m[0] - h and sq[0] < m.center_m[0] + h and sq[3] <= bottom + 1e-9:
            best = min(best, bottom - sq[3])
    if math.isinf(best):
        cells = max(mm.size_m / mm.bits.shape[0] for mm in target.markers)
        best = 2 * max(cells, 0.005)
    return best


def _band(target: PrintTarget, width: float, height: float) -> list[Item]:
    """Scale bar, board axes and caption in the band under the board."""
    items: list[Item] = []
    base = height - BAND_MM + 8.0
    # Axes: +x to the right, +y up (the board frame), from a small origin circle.
    ax, ay = EDGE_MM + 2.0, base + 10.0
    items += [
        Line(ax, ay, ax + 14, ay, 0.35),
        Line(ax + 14, ay, ax + 11.5, ay - 1.3, 0.35),
        Line(ax + 14, ay, ax + 11.5, ay + 1.3, 0.35),
        Line(ax, ay, ax, ay - 14, 0.35),
        Line(ax, ay - 14, ax - 1.3, ay - 11.5, 0.35),
        Line(ax, ay - 14, ax + 1.3, ay - 11.5, 0.35),
        Text(ax + 15, ay + 1.0, 3.0, "x"),
        Text(ax + 1.5, ay - 13, 3.0, "y"),
    ]
    # Scale bar: 100 mm with 10 mm ticks (50 mm on narrow sheets).
    bar = 100.0 if width >= 170 else 50.0
    sx = ax + 24
    items.append(Line(sx, base + 4, sx + bar, base + 4, 0.4))
    for i in range(int(bar // 10) + 1):
        tick = 3.0 if i % 5 == 0 else 1.8
        items.append(Line(sx + 10 * i, base + 4, sx + 10 * i, base + 4 - tick, 0.3))
    items.append(Text(sx + bar / 2, base + 8.5, 3.0, f"{bar:g} mm", "middle"))
    tx = sx + bar + 6
    lines = [target.caption, *target.notes]
    if target.landing_point:
        lines.insert(1, "landing point: where the edge ticks at x = 0 and y = 0 meet")
    for i, text in enumerate(lines[:4]):
        items.append(Text(tx, base - 3 + 3.6 * i, 2.6, text, "start", 0.2))
    return items


# ------------------------------------------------------------------------------------------
# Pages.


def single_page(drawing: Drawing) -> Page:
    return Page(
        drawing.width_mm,
        drawing.height_mm,
        drawing,
        (0.0, 0.0, drawing.width_mm, drawing.height_mm),
        (0.0, 0.0),
    )


def tile_pages(drawing: Drawing, paper: str) -> list[Page]:
    """Cut the drawing into pages of ``paper`` (a4, letter), in the orientation needing fewer.

    Tiles abut exactly (no overlap): each page carries crop marks at its window's corners and
    ticks every 50 mm of sheet position along its edges, labelled, so neighbours line up.
    A drawing that fits on one sheet is centred on it.
    """
    pw, ph = PAPER_MM[paper]
    best: tuple[int, float, float] | None = None
    for w, h in ((pw, ph), (ph, pw)):
        tw, th = w - 2 * PAGE_MARGIN_MM, h - 2 * PAGE_MARGIN_MM
        n = math.ceil(drawing.width_mm / tw - 1e-9) * math.ceil(drawing.height_mm / th - 1e-9)
        if best is None or n < best[0]:
            best = (n, w, h)
    assert best is not None
    _, w, h = best
    tw, th = w - 2 * PAGE_MARGIN_MM, h - 2 * PAGE_MARGIN_MM
    cols = math.ceil(drawing.width_mm / tw - 1e-9)
    rows = math.ceil(drawing.height_mm / th - 1e-9)
    if cols * rows == 1:
        at = ((w - drawing.width_mm) / 2, (h - drawing.height_mm) / 2)
        return [Page(w, h, drawing, (0.0, 0.0, drawing.width_mm, drawing.height_mm), at)]
    pages = []
    for r in range(rows):
        for c in range(cols):
            wx, wy = c * tw, r * th
            ww, wh = min(tw, drawing.width_mm - wx), min(th, drawing.height_mm - wy)
            at = (PAGE_MARGIN_MM, PAGE_MARGIN_MM)
            pages.append(Page(w, h, drawing, (wx, wy, ww, wh), at, _marks(at, (wx, wy, ww, wh), r, c, rows, cols)))
    return pages


def _marks(
    at: tuple[float, float], window: tuple[float, float, float, float], r: int, c: int, rows: int, cols: int
) -> tuple[Item, ...]:
    x0, y0 = at
    wx, wy, ww, wh = window
    x1, y1 = x0 + ww, y0 + wh
    items: list[Item] = []
    for cx, cy in ((x0, y0), (x1, y0), (x0, y1), (x1, y1)):
        sx = -1 if cx == x0 else 1
        sy = -1 if cy == y0 else 1
        items.append(Line(cx + sx * 1.0, cy, cx + sx * 8.0, cy, 0.2))
        items.append(Line(cx, cy + sy * 1.0, cx, cy + sy * 8.0, 0.2))
    # Ticks at every 50 mm of sheet position: the same sheet position on two pages lines up.
    first = math.ceil(wx / 50.0 - 1e-9) * 50.0
    x = first
    while x <= wx + ww + 1e-9:
        px = x0 + (x - wx)
        items.append(Line(px, y0 - 1.0, px, y0 - 4.0, 0.2))
        items.append(Line(px, y1 + 1.0, px, y1 + 4.0, 0.2))
        x += 50.0
    y = math.ceil(wy / 50.0 - 1e-9) * 50.0
    while y <= wy + wh + 1e-9:
        py = y0 + (y - wy)
        items.append(Line(x0 - 1.0, py, x0 - 4.0, py, 0.2))
        items.append(Line(x1 + 1.0, py, x1 + 4.0, py, 0.2))
        y += 50.0
    items.append(
        Text(
            x0 + 10,
            y0 - 5.0,
            3.0,
            f"page row {r + 1}/{rows}, column {c + 1}/{cols}: trim to the crop marks, butt against the "
            "neighbours so the ticks meet",
            "start",
            0.3,
        )
    )
    return tuple(items)


def pages_for(drawing: Drawing, paper: str) -> list[Page]:
    """``paper`` = "none": one sheet the size of the drawing; "a4"/"letter": tiled pages."""
    if paper == "none":
        return [single_page(drawing)]
    if paper not in PAPER_MM:
        raise ValueError(f"unknown paper {paper!r}; expected a4, letter or none")
    return tile_pages(drawing, paper)


def output_paths(out: Path, n_pages: int) -> list[Path]:
    """``pad.svg`` for one page; ``pad-p1.svg``, ``pad-p2.svg``... for several (PDF: one file)."""
    if n_pages == 1 or out.suffix.lower() == ".pdf":
        return [out]
    return [out.with_name(f"{out.stem}-p{i + 1}{out.suffix}") for i in range(n_pages)]


def write_drawing(drawing: Drawing, out: Path, paper: str = "none", dpi: float = 300.0) -> list[Path]:
    """Write the drawing as SVG, PDF or PNG (chosen by ``out``'s suffix); returns the files."""
    from landing_target.pads.pdf import pdf_document
    from landing_target.pads.png import png_bytes, rasterise
    from landing_target.pads.svg import svg_page

    suffix = out.suffix.lower()
    if suffix not in (".svg", ".pdf", ".png"):
        raise ValueError(f"{out}: expected a .svg, .pdf or .png file name")
    pages = pages_for(drawing, paper)
    paths = output_paths(out, len(pages))
    if suffix == ".pdf":
        out.write_bytes(pdf_document(pages, drawing.title))
        return paths
    for page, path in zip(pages, paths, strict=True):
        if suffix == ".svg":
            path.write_text(svg_page(page), encoding="utf-8")
        else:
            path.write_bytes(png_bytes(rasterise(page, dpi), dpi))
    return paths
