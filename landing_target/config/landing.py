"""``[landing]``: which pad to land on, and the other pads a config may describe.

    [landing]
    board_name = "home"          # the name of the [board] pad (default "board")
    pad = "dock2"                # the pad to land on at start-up (default: the [board] pad)
    pad_file = "/run/landing-target/pad"   # optional: a file holding a pad name, watched
    align_yaw = false            # land with the nose along the pad's heading (ArduPilot only)
    align_heading_deg = 0.0      # that heading, clockwise from the board's +y seen from above
    align_rate_deg_s = 20.0      # the turn rate asked for
    align_tolerance_deg = 2.0    # no turn asked while the pad is within this
    align_modes = ["LAND", "RTL"]  # the flight modes in which turns are asked for
    distance_sensor = false      # also send DISTANCE_SENSOR (down) from the pose, beside LANDING_TARGET

    [[landing.pads]]             # more pads: each a board as [board] describes one, with a name;
    name = "dock2"               # the dictionary is [board]'s (one detector finds them all) and
    [[landing.pads.markers]]     # no id may be on two pads
    id = 10
    center_m = [0.0, 0.0]
    size_m = 0.3

Checked here, up front; every error names the key and what was expected.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from landing_target.config.model import LandingConfig, YawAlignConfig
from landing_target.config.reader import Table
from landing_target.model.board import BoardSpec
from landing_target.model.pads import NamedPad, PadSet

# Pad names travel in a file and in log lines: short, no spaces, nothing to quote.
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,32}")
_NAME_RULE = "1-32 letters, digits, '_', '-' or '.'"


def _name(t: Table, key: str, default: str | None = None) -> str:
    name: str = t.str(key) if default is None else t.str(key, default)
    if not _NAME.fullmatch(name):
        raise t.error(key, f"{name!r} is not a pad name: expected {_NAME_RULE}")
    return name


def parse_landing(t: Table, board: BoardSpec, parse_board: Callable[[Table], BoardSpec]) -> LandingConfig:
    """``[landing]`` against the already parsed ``[board]``; ``parse_board`` reads one board
    table (the loader's own, so every pad is checked exactly as ``[board]`` is)."""
    board_name = _name(t, "board_name", "board")
    pads = [NamedPad(board_name, board)]
    owner = {i: board_name for i in board.ids}
    for p in t.tables("pads"):
        name = _name(p, "name")
        if any(q.name == name for q in pads):
            raise p.error("name", f"pad name {name!r} is used twice")
        for key in ("dictionary", "dictionary_file"):
            if p.has(key):
                raise p.error(key, "every pad uses [board]'s dictionary (one detector finds them all): remove it")
        rest = p.take_rest()
        if board.dictionary_file is not None:
            rest["dictionary_file"] = str(board.dictionary_file)
        else:
            rest["dictionary"] = board.dictionary
        spec = parse_board(Table(rest, p.file, p.prefix))
        for marker_id in sorted(spec.ids):
            if marker_id in owner:
                raise p.error("markers", f"id {marker_id} is also on pad {owner[marker_id]!r}: ids must be distinct")
            owner[marker_id] = name
        pads.append(NamedPad(name, spec))
    names = [q.name for q in pads]
    pad = _name(t, "pad", board_name)
    if pad not in names:
        raise t.error("pad", f"{pad!r} is not one of the pads: {', '.join(names)}")
    pad_file = t.path("pad_file", None, must_exist=False)
    if pad_file is not None and not pad_file.parent.is_dir():
        raise t.error("pad_file", f"its folder {pad_file.parent} does not exist")
    align = _align(t)
    distance = t.bool("distance_sensor", False)
    t.finish()
    return LandingConfig(pads=PadSet(tuple(pads), pad), pad_file=pad_file, align=align, distance_sensor=distance)


def _align(t: Table) -> YawAlignConfig | None:
    on = t.bool("align_yaw", False)
    d = YawAlignConfig()
    cfg = YawAlignConfig(
        heading_deg=t.float("align_heading_deg", d.heading_deg, -180.0, 180.0),
        rate_deg_s=t.float("align_rate_deg_s", d.rate_deg_s, 1.0, 90.0),
        tolerance_deg=t.float("align_tolerance_deg", d.tolerance_deg, 0.5, 20.0),
        modes=tuple(m.strip().upper() for m in t.strs("align_modes", d.modes)),
    )
    if not cfg.modes or any(not m for m in cfg.modes):
        raise t.error("align_modes", f"expected a non-empty list of flight mode names, got {list(cfg.modes)}")
    if cfg.tolerance_deg >= cfg.override_deg:
        raise t.error("align_tolerance_deg", f"{cfg.tolerance_deg:g} must be below {cfg.override_deg:g} deg")
    return cfg if on else None
