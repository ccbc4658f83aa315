"""ChArUco calibration targets: the ``charuco:...`` spec, the OpenCV board, and its print.

Spec: ``charuco:SXxSY:SQUARE_MM:MARKER_MM:DICTIONARY``, e.g. ``charuco:7x5:40:30:DICT_5X5_100``
(7 x 5 squares of 40 mm with 30 mm markers). The board frame is OpenCV's ChArUco frame: origin
at the board's top-left corner, x right, y down (as ``CharucoBoard.getChessboardCorners``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from landing_target.errors import ConfigError
from landing_target.model.dictionaries import dictionary_size, load_dictionary, marker_bits
from landing_target.pads.printing import PrintMarker, PrintTarget, with_border


@dataclass(frozen=True)
class CharucoSpec:
    squares_x: int
    squares_y: int
    square_m: float
    marker_m: float
    dictionary: str

    @property
    def text(self) -> str:
        return (
            f"charuco:{self.squares_x}x{self.squares_y}:{self.square_m * 1000:g}:"
            f"{self.marker_m * 1000:g}:{self.dictionary}"
        )

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)


def parse_charuco(text: str, where: str = "--board") -> CharucoSpec:
    """Parse ``charuco:7x5:40:30:DICT_5X5_100``; a bad spec is a ConfigError naming the part."""
    parts = text.split(":")
    expected = "charuco:SXxSY:SQUARE_MM:MARKER_MM:DICTIONARY, e.g. charuco:7x5:40:30:DICT_5X5_100"
    if len(parts) != 5 or parts[0].lower() != "charuco":
        raise ConfigError(where, "", f"{text!r} is not a ChArUco spec; expected {expected}")
    try:
        sx, sy = (int(v) for v in parts[1].lower().split("x"))
        square_mm, marker_mm = float(parts[2]), float(parts[3])
    except ValueError as exc:
        raise ConfigError(where, "", f"{text!r}: bad numbers; expected {expected}") from exc
    if sx < 3 or sy < 3 or sx > 64 or sy > 64:
        raise ConfigError(where, "", f"{text!r}: needs 3 to 64 squares each way, got {sx}x{sy}")
    if not 0 < marker_mm < square_mm:
        raise ConfigError(where, "", f"{text!r}: the marker ({marker_mm:g} mm) must be smaller than the square")
    dictionary = load_dictionary(parts[4], None, where)
    spec = CharucoSpec(sx, sy, square_mm / 1000, marker_mm / 1000, parts[4].upper())
    needed = (sx * sy) // 2
    if needed > dictionary_size(dictionary):
        raise ConfigError(where, "", f"{text!r}: {needed} markers needed, {parts[4]} has {dictionary_size(dictionary)}")
    return spec


def make_board(spec: CharucoSpec) -> Any:
    """The ``cv2.aruco.CharucoBoard`` (built per call: OpenCV boards are not shareable values)."""
    dictionary = load_dictionary(spec.dictionary, None)
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m, dictionary)


def charuco_target(spec: CharucoSpec) -> PrintTarget:
    """The board as a print target (board frame flipped to y up for the printer).

    Markers sit in the white squares, so the black squares are the ones holding no marker:
    taken from OpenCV's own board, this follows whatever pattern convention it uses.
    """
    board = make_board(spec)
    dictionary = load_dictionary(spec.dictionary, None)
    height = spec.squares_y * spec.square_m
    occupied: set[tuple[int, int]] = set()
    markers = []
    for mid, pts in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints(), strict=True):
        p = np.asarray(pts, dtype=np.float64).reshape(4, 3)
        cx, cy = float(p[:, 0].mean()), float(p[:, 1].mean())
        occupied.add((int(cx // spec.square_m), int(cy // spec.square_m)))
        bits = with_border(marker_bits(dictionary, int(mid)))
        markers.append(PrintMarker(int(mid), (cx, height - cy), spec.marker_m, bits, False))
    squares = []
    for j in range(spec.squares_y):
        for i in range(spec.squares_x):
            if (i, j) not in occupied:
                x0, y1 = i * spec.square_m, height - j * spec.square_m
                squares.append((x0, y1 - spec.square_m, x0 + spec.square_m, y1))
    caption = (
        f"ChArUco {spec.squares_x} x {spec.squares_y}, squares {spec.square_m * 1000:g} mm, markers "
        f"{spec.marker_m * 1000:g} mm, {spec.dictionary}  ({spec.text})  print at 100 %, keep it flat"
    )
    return PrintTarget(tuple(markers), spec.dictionary, tuple(squares), False, caption)
