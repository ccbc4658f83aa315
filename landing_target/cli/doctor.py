"""``landing-target doctor --config FILE``: a pass/fail table of what the service needs.

Exit 0 when nothing failed (warnings allowed), 1 when a check failed, 2 for a bad config.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from landing_target.config import load_config


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("doctor", help="check camera, calibration, board, link, autopilot and disk")
    p.add_argument("--config", required=True, type=Path, help="the TOML config file")
    p.add_argument("--seconds", type=float, default=2.0, help="how long to read the camera (default 2)")
    p.add_argument("--link-timeout", type=float, default=5.0, help="seconds to wait for the autopilot")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from landing_target.service.doctor import format_table, run_checks

    config = load_config(args.config)
    checks = run_checks(config, args.seconds, args.link_timeout)
    print(format_table(checks))
    failed = [c for c in checks if c.verdict == "FAIL"]
    print(f"\n{len(failed)} check(s) failed" if failed else "\nall checks passed")
    return 1 if failed else 0
