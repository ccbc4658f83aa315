"""``landing-target check-autopilot --config FILE``: read the autopilot's precision-landing
parameters and say, per parameter, what to set when they contradict the config; and whether
the autopilot signs its messages (MAVLink 2 signing) and whether our key matches.

Exit 0 when everything agrees, 1 when a parameter should change (or no autopilot answered),
2 for a bad config or argument.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from landing_target.config import load_config
from landing_target.errors import InputError, LinkError
from landing_target.mavlink.params import Expectations, param_names
from landing_target.mavlink.sender import open_sender
from landing_target.model.autopilots import AUTOPILOT_CHOICES


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "check-autopilot",
        help="check the autopilot's precision-landing parameters against the config",
        description=__doc__,
    )
    p.add_argument("--config", type=Path, required=True, help="config TOML (its [mavlink] section)")
    p.add_argument("--mavlink", metavar="URL", help="connection string, overrides [mavlink] url")
    p.add_argument("--autopilot", choices=AUTOPILOT_CHOICES, help="overrides [mavlink] autopilot")
    p.add_argument(
        "--timeout", type=float, default=10.0, help="seconds to wait for the autopilot (default 10)"
    )
    p.add_argument(
        "--latency-ms",
        type=float,
        help="the pipeline's capture-to-send latency (from `landing-target bench`), to check PLND_LAG",
    )
    p.add_argument(
        "--target-lost-below", type=float, default=1.0, metavar="M",
        help="the height above the pad under which the camera may lose it (default 1 m): advise the settings "
        "under which a target lost that low still ends in a normal landing (0: do not check)",
    )  # fmt: skip
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    mount = config.camera.mount
    sender = open_sender(config.mavlink, args.mavlink, args.autopilot, camera_offset_frd_m=mount.offset_frd_m)
    comp = sender.component
    latency_s = None if args.latency_ms is None else args.latency_ms / 1e3
    if not 0.0 <= args.target_lost_below <= 10.0:
        raise InputError(f"--target-lost-below {args.target_lost_below:g}: expected 0 to 10 metres")
    lost_below = args.target_lost_below or None
    comp.expectations = Expectations(
        mount.offset_frd_m, latency_s, config.mavlink.max_frame_age_ms / 1e3, target_lost_below_m=lost_below
    )
    try:
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline and not comp.params_done:
            sender.poll()
            time.sleep(0.01)
        ap = comp.autopilot
        for line in comp.signing_report():
            print(f"signing: {line}")
        if ap is None:
            raise LinkError(f"no autopilot heartbeat on {sender.link.url} within {args.timeout:g} s")
        kind = comp.encoder_kind or ap.kind
        print(
            f"autopilot: {ap.kind} (system {ap.system_id}, component {ap.component_id}) on {sender.link.url}"
        )
        print(f"encoder: {kind}")
        for name in param_names(kind):
            value = comp.params.get(name)
            print(f"  {name} = {'not reported' if value is None else f'{value:g}'}")
        if not comp.params_done:
            print("  (parameters incomplete: the autopilot did not answer every request in time)")
        if latency_s is None and "PLND_LAG" in param_names(kind):
            print("  (PLND_LAG not checked: give --latency-ms)")
        for advice in comp.advice:
            print(f"WARNING: {advice.line()}")
        if comp.advice:
            print(f"{len(comp.advice)} parameter(s) contradict the config")
            return 1
        print("OK: the autopilot's precision-landing parameters agree with the config")
        return 0
    finally:
        sender.close()
