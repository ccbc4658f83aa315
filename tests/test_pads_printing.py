"""Printed pads: true physical size in SVG/PDF, pixel-exact markers in PNG that detect back."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from pads_helpers import run_cli

from landing_target.config import load_config
from landing_target.model.dictionaries import load_dictionary, marker_bits
from landing_target.pads.charuco import charuco_target, make_board, parse_charuco
from landing_target.pads.pdf import mediabox_mm
from landing_target.pads.png import png_dpi
from landing_target.pads.printing import board_target, layout, pages_for, write_drawing

SMALL_PAD = """
[camera]
calibration = "{calib}"

[board]
dictionary = "DICT_4X4_50"
{markers}
"""


def _small_pad(tmp_path: Path, configs: Path) -> Path:
    # The shipped nested pad at a quarter of its size: big enough to tile onto A4, small
    # enough to rasterise at 300 dpi in a test.
    base = load_config(configs / "nested_pad.toml").board
    entries = "".join(
        f"\n[[board.markers]]\nid = {m.marker_id}\ncenter_m = [{m.center_m[0] / 4}, {m.center_m[1] / 4}]\n"
        f"size_m = {m.size_m / 4}\n"
        for m in base.markers
    )
    path = tmp_path / "small.toml"
    path.write_text(SMALL_PAD.format(calib=configs / "camera_1280x720.yaml", markers=entries))
    return path


@pytest.mark.parametrize("name", ["nested_pad.toml", "grid_pad.toml"])
def test_svg_is_true_size_and_markers_exact(tmp_path: Path, configs: Path, name: str) -> None:
    board = load_config(configs / name).board
    drawing = layout(board_target(board))
    out = tmp_path / "pad.svg"
    write_drawing(drawing, out)
    text = out.read_text()
    w = float(re.search(r'width="([0-9.]+)mm"', text).group(1))  # type: ignore[union-attr]
    h = float(re.search(r'height="([0-9.]+)mm"', text).group(1))  # type: ignore[union-attr]
    assert abs(w - drawing.width_mm) < 0.01 and abs(h - drawing.height_mm) < 0.01
    vb = [float(v) for v in re.search(r'viewBox="([^"]+)"', text).group(1).split()]  # type: ignore[union-attr]
    assert vb == pytest.approx([0, 0, w, h], abs=1e-3)  # 1 user unit = 1 mm
    rects = {
        (round(float(a), 3), round(float(b), 3), round(float(c), 3))
        for a, b, c in re.findall(
            r'<rect x="([0-9.]+)" y="([0-9.]+)" width="([0-9.]+)" height="[0-9.]+" fill="#000000"', text
        )
    }
    ox, oy = drawing.origin_mm
    for m in board.markers:
        # The black square of every marker: its size and its place relative to the landing point.
        x = ox + (m.center_m[0] - m.size_m / 2) * 1000
        y = oy - (m.center_m[1] + m.size_m / 2) * 1000
        assert any(
            abs(rx - x) < 0.1 and abs(ry - y) < 0.1 and abs(rw - m.size_m * 1000) < 0.1 for rx, ry, rw in rects
        ), f"marker {m.marker_id} not at its true size and place"


def test_pdf_pages_true_size_and_tiled(tmp_path: Path, configs: Path) -> None:
    drawing = layout(board_target(load_config(configs / "nested_pad.toml").board))
    one = tmp_path / "pad.pdf"
    write_drawing(drawing, one)
    data = one.read_bytes()
    assert data.startswith(b"%PDF-1.4")
    [(w, h)] = mediabox_mm(data)
    assert abs(w - drawing.width_mm) < 0.1 and abs(h - drawing.height_mm) < 0.1
    # xref offsets point at their objects (a reader relies on them).
    xref = int(re.search(rb"startxref\n(\d+)", data).group(1))  # type: ignore[union-attr]
    offsets = [int(v) for v in re.findall(rb"(\d{10}) 00000 n", data[xref:])]
    for i, off in enumerate(offsets, start=1):
        assert data[off:].startswith(f"{i} 0 obj".encode())
    tiled = tmp_path / "tiled.pdf"
    write_drawing(drawing, tiled, paper="a4")
    boxes = mediabox_mm(tiled.read_bytes())
    assert len(boxes) == len(pages_for(drawing, "a4")) > 1
    for pw, ph in boxes:
        assert sorted((round(pw, 1), round(ph, 1))) == [210.0, 297.0]
    letter = mediabox_mm((lambda p: (write_drawing(drawing, p, paper="letter"), p.read_bytes())[1])(tmp_path / "l.pdf"))
    assert all(sorted((round(a, 1), round(b, 1))) == [215.9, 279.4] for a, b in letter)


@pytest.mark.parametrize("dpi", [150, 217, 300])
def test_png_cells_pixel_exact_and_detect_back(tmp_path: Path, configs: Path, dpi: int) -> None:
    board = load_config(_small_pad(tmp_path, configs)).board
    drawing = layout(board_target(board))
    out = tmp_path / "pad.png"
    write_drawing(drawing, out, dpi=dpi)
    assert png_dpi(out.read_bytes()) == pytest.approx(dpi, rel=1e-3)
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    ppmm = dpi / 25.4
    assert img.shape == (round(drawing.height_mm * ppmm), round(drawing.width_mm * ppmm))
    dictionary = load_dictionary("DICT_4X4_50", None)
    boxes = dict(drawing.marker_boxes_mm)
    for m in board.markers:
        # Every cell's centre pixel is pure black or white and equals OpenCV's bit.
        x0, y0, x1, _ = boxes[m.marker_id]
        n = dictionary.markerSize + 2
        bits = np.zeros((n, n), dtype=np.uint8)
        bits[1:-1, 1:-1] = marker_bits(dictionary, m.marker_id)
        cell = (x1 - x0) / n
        for r in range(n):
            for c in range(n):
                px = img[int((y0 + (r + 0.5) * cell) * ppmm), int((x0 + (c + 0.5) * cell) * ppmm)]
                assert px == 255 * bits[r, c], (m.marker_id, r, c)
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(img)
    assert ids is not None and sorted(ids.ravel().tolist()) == sorted(m.marker_id for m in board.markers)
    for c, i in zip(corners, ids.ravel(), strict=True):
        x0, y0, x1, y1 = boxes[int(i)]
        expected = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * ppmm - 0.5
        assert np.abs(c.reshape(4, 2) - expected).max() < 1.0


def test_png_tiles_reassemble_into_the_sheet(tmp_path: Path, configs: Path) -> None:
    drawing = layout(board_target(load_config(_small_pad(tmp_path, configs)).board))
    dpi = 100
    ppmm = dpi / 25.4
    whole_path = tmp_path / "whole.png"
    write_drawing(drawing, whole_path, dpi=dpi)
    whole = cv2.imread(str(whole_path), cv2.IMREAD_GRAYSCALE)
    pages = pages_for(drawing, "a4")
    paths = write_drawing(drawing, tmp_path / "tile.png", paper="a4", dpi=dpi)
    assert len(paths) == len(pages) > 1
    canvas = np.full_like(whole, 128)
    for page, path in zip(pages, paths, strict=True):
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert sorted(img.shape) == sorted((round(210 * ppmm), round(297 * ppmm)))
        wx, wy, ww, wh = page.window_mm
        ax, ay = page.at_mm
        src = img[round(ay * ppmm) : round((ay + wh) * ppmm), round(ax * ppmm) : round((ax + ww) * ppmm)]
        dst = canvas[
            round(wy * ppmm) : round(wy * ppmm) + src.shape[0],
            round(wx * ppmm) : round(wx * ppmm) + src.shape[1],
        ]
        dst[...] = src[: dst.shape[0], : dst.shape[1]]
    differs = np.mean(np.abs(canvas.astype(int) - whole.astype(int)) > 60)
    assert differs < 0.005


def test_charuco_print_detects_every_corner(tmp_path: Path) -> None:
    spec = parse_charuco("charuco:6x4:30:22:DICT_5X5_100")
    drawing = layout(charuco_target(spec))
    out = tmp_path / "charuco.png"
    write_drawing(drawing, out, dpi=150)
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(make_board(spec)).detectBoard(img)
    assert ids is not None and len(ids) == spec.n_corners
    # Neighbouring corners are one square apart on paper.
    pts = corners.reshape(-1, 2)[np.argsort(ids.ravel())]
    assert np.linalg.norm(pts[1] - pts[0]) / (150 / 25.4) == pytest.approx(30.0, abs=0.2)


def test_board_cli(
    tmp_path: Path, configs: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "pad.pdf"
    assert (
        run_cli(
            monkeypatch,
            "board",
            ["--config", str(configs / "grid_pad.toml"), "--out", str(out), "--page", "a4"],
        )
        == 0
    )
    assert len(mediabox_mm(out.read_bytes())) > 1
    assert "A4 page" in capsys.readouterr().out
    svg = tmp_path / "target.svg"
    assert run_cli(monkeypatch, "board", ["--board", "charuco:7x5:40:30:DICT_5X5_100", "--out", str(svg)]) == 0
    assert svg.read_text().count("<rect") > 35
    assert (
        run_cli(
            monkeypatch,
            "board",
            ["--config", str(configs / "grid_pad.toml"), "--out", str(tmp_path / "x.jpg")],
        )
        == 2
    )
    assert run_cli(monkeypatch, "board", ["--board", "charuco:7x5:30:40:DICT_5X5_100", "--out", str(svg)]) == 2
    err = capsys.readouterr().err
    assert "must be smaller than the square" in err and "Traceback" not in err
