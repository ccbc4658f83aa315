"""Landing boards: which marker ids, where, and how large.

A board is a set of square markers lying in the board plane (z = 0 in the board frame: origin
at the landing point, x right, y up as the printed board is seen from above, z toward the sky).
Two ways to describe one:

* ``grid`` (OpenCV's "GridBoard", the combined layout): markers_x by markers_y markers of one
  size with a gap, centred on the landing point, ids row by row from the top-left.
* ``markers``: an explicit list of (id, centre, side), so nested pads with markers of several
  sizes are first-class.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np

from landing_target.types import FloatArray


@dataclass(frozen=True)
class MarkerSpec:
    """One marker: its id, the centre of its black square on the board, and its side."""

    marker_id: int
    center_m: tuple[float, float]
    size_m: float

    def corners_board_m(self) -> FloatArray:
        """4x3 corners in OpenCV's order (top-left, top-right, bottom-right, bottom-left).

        "Top" is +y of the board frame, so this matches the order ``ArucoDetector`` reports
        and the order IPPE_SQUARE expects.
        """
        cx, cy = self.center_m
        h = self.size_m / 2.0
        return np.array(
            [[cx - h, cy + h, 0.0], [cx + h, cy + h, 0.0], [cx + h, cy - h, 0.0], [cx - h, cy - h, 0.0]]
        )


@dataclass(frozen=True)
class GridLayout:
    markers_x: int
    markers_y: int
    marker_size_m: float
    gap_m: float
    first_id: int


@dataclass(frozen=True)
class BoardSpec:
    """A board and its dictionary (by predefined name or custom file)."""

    dictionary: str
    dictionary_file: Path | None
    markers: tuple[MarkerSpec, ...]
    kind: Literal["grid", "markers"]
    grid: GridLayout | None = None

    # The board never changes, and pose needs these every frame: each is computed once, on
    # first use (cached_property writes the instance's __dict__, which a frozen dataclass allows).
    @cached_property
    def _by_id(self) -> dict[int, MarkerSpec]:
        return {m.marker_id: m for m in self.markers}

    @cached_property
    def corners_by_id_m(self) -> dict[int, FloatArray]:
        """Every marker's :meth:`MarkerSpec.corners_board_m` (4x3), by id; not to be written to."""
        return {m.marker_id: m.corners_board_m() for m in self.markers}

    def marker(self, marker_id: int) -> MarkerSpec | None:
        return self._by_id.get(marker_id)

    @cached_property
    def ids(self) -> frozenset[int]:
        return frozenset(m.marker_id for m in self.markers)

    @cached_property
    def _extent(self) -> tuple[float, float, float, float]:
        c = np.concatenate([m.corners_board_m() for m in self.markers])
        return float(c[:, 0].min()), float(c[:, 0].max()), float(c[:, 1].min()), float(c[:, 1].max())

    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of all markers' black squares."""
        return self._extent


def grid_markers(layout: GridLayout) -> tuple[MarkerSpec, ...]:
    """Markers of a grid board, centred on the origin, ids row-major from the top-left."""
    pitch = layout.marker_size_m + layout.gap_m
    out = []
    for row in range(layout.markers_y):
        for col in range(layout.markers_x):
            x = (col - (layout.markers_x - 1) / 2.0) * pitch
            y = ((layout.markers_y - 1) / 2.0 - row) * pitch
            out.append(
                MarkerSpec(layout.first_id + row * layout.markers_x + col, (x, y), layout.marker_size_m)
            )
    return tuple(out)


def overlapping_pair(markers: tuple[MarkerSpec, ...]) -> tuple[int, int] | None:
    """The ids of the first two markers whose squares partly overlap (a layout error).

    A marker lying wholly inside a larger one is allowed: that is an embedded (nested) marker,
    printed over the larger one's cell.
    """
    for i, a in enumerate(markers):
        for b in markers[i + 1 :]:
            dx = abs(a.center_m[0] - b.center_m[0])
            dy = abs(a.center_m[1] - b.center_m[1])
            half = (a.size_m + b.size_m) / 2 - 1e-9
            if dx < half and dy < half:
                small, big = sorted((a, b), key=lambda m: m.size_m)
                inside = (
                    abs(small.center_m[0] - big.center_m[0]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
                    and abs(small.center_m[1] - big.center_m[1]) + small.size_m / 2 <= big.size_m / 2 + 1e-9
                )
                if not inside or small.size_m == big.size_m:
                    return a.marker_id, b.marker_id
    return None
