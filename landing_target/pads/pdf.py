"""A minimal vector PDF writer (PDF 1.4): filled rectangles, lines, circles and Helvetica text.

Written here rather than pulled in as a dependency because the whole need is ~100 lines: pages
with a MediaBox, one content stream each and the standard Helvetica font (not embedded: every
PDF reader has it). The content stream is set up in millimetres with y down (``cm`` with
72/25.4 points per mm), so the page geometry is the drawing's, unchanged.
"""

from __future__ import annotations

import re

from landing_target.pads.printing import Circle, Item, Line, Page, Rect, Text

PT_PER_MM = 72.0 / 25.4
_K = 0.5522847498  # cubic Bezier handle length for a quarter circle


def _n(v: float) -> str:
    return f"{v:.4f}".rstrip("0").rstrip(".") or "0"


def _esc(text: str) -> str:
    s = text.encode("latin-1", "replace").decode("latin-1")
    return s.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")


def _item(it: Item) -> str:
    if isinstance(it, Rect):
        return f"{_n(it.gray)} g {_n(it.x_mm)} {_n(it.y_mm)} {_n(it.w_mm)} {_n(it.h_mm)} re f"
    if isinstance(it, Line):
        return f"{_n(it.gray)} G {_n(it.width_mm)} w {_n(it.x0_mm)} {_n(it.y0_mm)} m {_n(it.x1_mm)} {_n(it.y1_mm)} l S"
    if isinstance(it, Circle):
        cx, cy, r = it.cx_mm, it.cy_mm, it.r_mm
        k = _K * r
        arcs = [
            (cx + r, cy + k, cx + k, cy + r, cx, cy + r),
            (cx - k, cy + r, cx - r, cy + k, cx - r, cy),
            (cx - r, cy - k, cx - k, cy - r, cx, cy - r),
            (cx + k, cy - r, cx + r, cy - k, cx + r, cy),
        ]
        path = f"{_n(cx + r)} {_n(cy)} m " + " ".join(" ".join(_n(v) for v in a) + " c" for a in arcs)
        return f"{_n(it.gray)} G {_n(it.width_mm)} w {path} S"
    assert isinstance(it, Text)
    # Helvetica's average advance is ~0.55 em: good enough to centre a short label.
    width = 0.55 * it.size_mm * len(it.text)
    x = it.x_mm - (width / 2 if it.anchor == "middle" else width if it.anchor == "end" else 0.0)
    # The CTM flips y; the text matrix flips it back so glyphs stand upright.
    font = f"/F1 {_n(it.size_mm)} Tf"
    return f"{_n(it.gray)} g BT {font} 1 0 0 -1 {_n(x)} {_n(it.y_mm)} Tm ({_esc(it.text)}) Tj ET"


def _content(page: Page) -> bytes:
    wx, wy, ww, wh = page.window_mm
    ax, ay = page.at_mm
    ops = [
        f"q {_n(PT_PER_MM)} 0 0 {_n(-PT_PER_MM)} 0 {_n(page.height_mm * PT_PER_MM)} cm",
        "1 J 0 j",
        "q",
        f"{_n(ax)} {_n(ay)} {_n(ww)} {_n(wh)} re W n",
        f"1 0 0 1 {_n(ax - wx)} {_n(ay - wy)} cm",
        *(_item(it) for it in page.drawing.items),
        "Q",
        *(_item(it) for it in page.overlay),
        "Q",
    ]
    return ("\n".join(ops) + "\n").encode("latin-1")


def pdf_document(pages: list[Page], title: str = "") -> bytes:
    """All pages in one PDF file."""
    objects: list[bytes] = []  # object i + 1
    objects.append(b"<< /Type /Catalog /Pages 2 0 R >>")
    objects.append(b"")  # pages tree, filled below
    objects.append(b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>")
    kids = []
    for page in pages:
        content = _content(page)
        objects.append(b"<< /Length %d >>\nstream\n" % len(content) + content + b"endstream")
        content_id = len(objects)
        w, h = page.width_mm * PT_PER_MM, page.height_mm * PT_PER_MM
        objects.append(
            (
                f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {_n(w)} {_n(h)}] "
                f"/Resources << /Font << /F1 3 0 R >> >> /Contents {content_id} 0 R >>"
            ).encode("latin-1")
        )
        kids.append(f"{len(objects)} 0 R")
    objects[1] = f"<< /Type /Pages /Kids [{' '.join(kids)}] /Count {len(pages)} >>".encode("latin-1")
    objects.append(f"<< /Title ({_esc(title)}) /Producer (landing-target) >>".encode("latin-1"))
    info_id = len(objects)
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    for off in offsets:
        out += f"{off:010d} 00000 n \n".encode()
    trailer = f"<< /Size {len(objects) + 1} /Root 1 0 R /Info {info_id} 0 R >>"
    out += f"trailer\n{trailer}\nstartxref\n{xref}\n%%EOF\n".encode()
    return bytes(out)


def mediabox_mm(data: bytes) -> list[tuple[float, float]]:
    """The (width, height) of every page of a PDF written by :func:`pdf_document`, in mm."""
    out = []
    for m in re.finditer(rb"/MediaBox \[0 0 ([0-9.]+) ([0-9.]+)\]", data):
        out.append((float(m.group(1)) / PT_PER_MM, float(m.group(2)) / PT_PER_MM))
    return out


__all__ = ["PT_PER_MM", "mediabox_mm", "pdf_document"]
