"""Several pads on the simulated ground (a scenario's ``[pads]`` table).

The chosen pad (the config's ``[landing] pad``) lies at the scenario's origin, as the one pad
always has; every other pad of the config that the scenario places lies ``[n, e]`` metres from
it, turned as the chosen one is. The renderer draws them all as one sheet (its world is the
chosen pad's board frame: x east, y north), so the daemon sees the other pads exactly where
they are and has to tell them apart by their ids.
"""

from __future__ import annotations

from dataclasses import replace

from landing_target.config.model import Config
from landing_target.model.board import BoardSpec


def scene_board(config: Config, others_ne_m: tuple[tuple[str, tuple[float, float]], ...]) -> BoardSpec:
    """The chosen pad plus each named other pad shifted to its place, as one board to render."""
    pads = config.pad_set
    chosen = pads.pad(pads.initial)
    assert chosen is not None
    if not others_ne_m:
        return chosen.board
    markers = list(chosen.board.markers)
    for name, (north, east) in others_ne_m:
        pad = pads.pad(name)
        assert pad is not None  # the scenario loader checked the names
        markers += [replace(m, center_m=(m.center_m[0] + east, m.center_m[1] + north)) for m in pad.board.markers]
    return BoardSpec(chosen.board.dictionary, chosen.board.dictionary_file, tuple(markers), "markers")
