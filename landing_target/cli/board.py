"""``landing-target board``: print the configured landing board, or a ChArUco target.

SVG and PDF are vector files in millimetres at 1:1 scale; PNG is rasterised at ``--dpi`` with the
DPI stored in the file. ``--page a4|letter`` tiles a board larger than the paper onto pages with
crop marks and alignment ticks; ``none`` (the default) writes one sheet the board's size.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.pads.charuco import charuco_target, parse_charuco
from landing_target.pads.printing import board_target, layout, pages_for, write_drawing


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("board", help="write a print-ready board (SVG, PDF or PNG)", description=__doc__)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", type=Path, help="config file whose [board] to print")
    src.add_argument("--board", help="a ChArUco calibration target instead, e.g. charuco:7x5:40:30:DICT_5X5_100")
    p.add_argument("--out", type=Path, required=True, help="output file: .svg, .pdf or .png")
    p.add_argument("--dpi", type=float, default=300.0, help="PNG resolution (default 300)")
    p.add_argument("--page", choices=("none", "a4", "letter"), default="none", help="paper to tile onto")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    suffix = args.out.suffix.lower()
    if suffix not in (".svg", ".pdf", ".png"):
        raise ConfigError("--out", "", f"{args.out}: expected a file name ending in .svg, .pdf or .png")
    if not 50 <= args.dpi <= 2400:
        raise ConfigError("--dpi", "", f"{args.dpi:g} is out of range [50, 2400]")
    if args.config is not None:
        target = board_target(load_config(args.config).board)
    else:
        target = charuco_target(parse_charuco(args.board))
    drawing = layout(target)
    n_pages = len(pages_for(drawing, args.page))
    try:
        paths = write_drawing(drawing, args.out, args.page, args.dpi)
    except OSError as exc:
        raise ConfigError("--out", "", f"cannot write {args.out}: {exc.strerror}") from exc
    size = f"{drawing.width_mm:.1f} x {drawing.height_mm:.1f} mm"
    where = f"on {n_pages} {args.page.upper()} page(s)" if args.page != "none" else "on one sheet"
    extra = f" at {args.dpi:g} dpi" if suffix == ".png" else ""
    print(f"{target.caption}")
    print(f"sheet {size} {where}{extra}: {', '.join(str(p) for p in paths)}")
    return 0
