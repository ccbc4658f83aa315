"""SVG writer: one page per file, sizes in millimetres (``width="…mm"``, viewBox in mm)."""

from __future__ import annotations

from xml.sax.saxutils import escape

from landing_target.pads.printing import Circle, Item, Line, Page, Rect, Text


def _n(v: float) -> str:
    # 4 decimals = 0.1 µm: far below the 0.1 mm the print must keep.
    return f"{v:.4f}".rstrip("0").rstrip(".")


def _gray(g: float) -> str:
    v = round(255 * min(max(g, 0.0), 1.0))
    return f"#{v:02x}{v:02x}{v:02x}"


def _item(it: Item) -> str:
    if isinstance(it, Rect):
        crisp = ' shape-rendering="crispEdges"' if it.crisp else ""
        return (
            f'<rect x="{_n(it.x_mm)}" y="{_n(it.y_mm)}" width="{_n(it.w_mm)}" height="{_n(it.h_mm)}" '
            f'fill="{_gray(it.gray)}"{crisp}/>'
        )
    if isinstance(it, Line):
        return (
            f'<line x1="{_n(it.x0_mm)}" y1="{_n(it.y0_mm)}" x2="{_n(it.x1_mm)}" y2="{_n(it.y1_mm)}" '
            f'stroke="{_gray(it.gray)}" stroke-width="{_n(it.width_mm)}"/>'
        )
    if isinstance(it, Circle):
        return (
            f'<circle cx="{_n(it.cx_mm)}" cy="{_n(it.cy_mm)}" r="{_n(it.r_mm)}" fill="none" '
            f'stroke="{_gray(it.gray)}" stroke-width="{_n(it.width_mm)}"/>'
        )
    assert isinstance(it, Text)
    return (
        f'<text x="{_n(it.x_mm)}" y="{_n(it.y_mm)}" font-size="{_n(it.size_mm)}" text-anchor="{it.anchor}" '
        f'font-family="Helvetica, Arial, sans-serif" fill="{_gray(it.gray)}">{escape(it.text)}</text>'
    )


def svg_page(page: Page) -> str:
    d = page.drawing
    wx, wy, ww, wh = page.window_mm
    ax, ay = page.at_mm
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{_n(page.width_mm)}mm" '
        f'height="{_n(page.height_mm)}mm" viewBox="0 0 {_n(page.width_mm)} {_n(page.height_mm)}">',
        f"<title>{escape(d.title)}</title>",
        f'<rect x="0" y="0" width="{_n(page.width_mm)}" height="{_n(page.height_mm)}" fill="#ffffff"/>',
        f'<defs><clipPath id="window"><rect x="{_n(wx)}" y="{_n(wy)}" width="{_n(ww)}" height="{_n(wh)}"/>'
        "</clipPath></defs>",
        f'<g id="board" transform="translate({_n(ax - wx)} {_n(ay - wy)})" clip-path="url(#window)">',
        *(_item(it) for it in d.items),
        "</g>",
        '<g id="marks">',
        *(_item(it) for it in page.overlay),
        "</g>",
        "</svg>",
        "",
    ]
    return "\n".join(out)
