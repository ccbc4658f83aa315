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
from typing import Any

from landing_target.config import Config, load_config
from landing_target.errors import InputError, LinkError
from landing_target.mavlink.params import Expectations, param_names
from landing_target.mavlink.sender import open_sender


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "check-autopilot",
        help="check the autopilot's precision-landing parameters against the config",
        description=__doc__,
    )
    p.add_argument("--config", type=Path, required=True, help="config TOML (its [mavlink] section)")
    p.add_argument("--mavlink", metavar="URL", help="connection string, overrides [mavlink] url")
    p.add_argument("--autopilot", choices=("auto", "ardupilot", "px4"), help="overrides [mavlink] autopilot")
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
        if latency_s is None and kind == "ardupilot":
            print("  (PLND_LAG not checked: give --latency-ms)")
        for advice in comp.advice:
            print(f"WARNING: {advice.line()}")
        notes, contradictions = landing_feature_lines(config, kind)
        if config.camera.mount.stabilised and kind == "ardupilot":
            line, old = _local_frd_check(sender, min(3.0, args.timeout))
            notes.append(line)
            contradictions += old
        for line in notes:
            print(line)
        if comp.advice or contradictions:
            print(f"{len(comp.advice) + contradictions} setting(s) contradict the config")
            return 1
        print("OK: the autopilot's precision-landing parameters agree with the config")
        return 0
    finally:
        sender.close()


def landing_feature_lines(config: Config, kind: str) -> tuple[list[str], int]:
    """What ``[landing]``'s link features need of this autopilot (docs/landing.md), and how many
    of them it cannot do (each a WARNING line)."""
    landing = config.landing
    if landing is None:
        return [], 0
    out: list[str] = []
    bad = 0
    if landing.align is not None:
        if kind == "px4":
            bad += 1
            out.append("WARNING: [landing] align_yaw: PX4 honours no heading command during precision landing "
                       "(navigator/precland.cpp sets no yaw; nothing handles MAV_CMD_CONDITION_YAW): the vehicle "
                       "lands at the heading it arrives with; set align_yaw = false")  # fmt: skip
        else:
            out.append("align_yaw: turns are asked with MAV_CMD_CONDITION_YAW during "
                       f"{', '.join(landing.align.modes)} (ArduCopter takes it in every mode; pilot yaw input "
                       "takes the heading back)")  # fmt: skip
    if landing.distance_sensor:
        if kind == "px4":
            out.append("distance_sensor: DISTANCE_SENSOR (down) is sent; PX4's use of it has not been "
                       "checked by this project")  # fmt: skip
        else:
            from landing_target.mavlink.distance_sensor import distance_range_for

            rng = distance_range_for(config)
            hi = f"{rng[1]:.0f}" if rng is not None else "?"
            out.append(f"distance_sensor: set RNGFND1_TYPE = 10 (MAVLink), RNGFND1_ORIENT = 25 (down), "
                       f"RNGFND1_MAX = {hi} m or less (the pad's readable range); on the ground there is no "
                       "pose, so ArduPilot's rangefinder pre-arm check fails: clear bit 15 of ARMING_CHECK"
                       )  # fmt: skip
    return out, bad


def _local_frd_check(sender: Any, timeout_s: float) -> tuple[str, int]:
    """``[camera.mount] stabilised`` on ArduPilot: LANDING_TARGET in MAV_FRAME_LOCAL_FRD needs
    4.7 or later (AC_PrecLand_MAVLink: "support LOCAL_FRD frame"); older firmware drops it with
    "Plnd: Frame not supported". The version from AUTOPILOT_VERSION (asked for once)."""
    from pymavlink.dialects.v20 import common as mavlink2

    comp = sender.component
    ap = comp.autopilot
    comp.send(mavlink2.MAVLink_command_long_message(ap.system_id, ap.component_id, 512, 0, 148, 0, 0, 0, 0, 0, 0),
              time.monotonic_ns())  # fmt: skip
    deadline = time.monotonic() + timeout_s
    version = None
    while time.monotonic() < deadline and version is None:
        for m in comp.poll():
            if m.get_type() == "AUTOPILOT_VERSION" and m.get_srcSystem() == ap.system_id:
                version = int(m.flight_sw_version)
        time.sleep(0.01)
    if version is None:
        return ("WARNING: [camera.mount] stabilised sends MAV_FRAME_LOCAL_FRD, which ArduPilot takes from 4.7 on; "
                "the autopilot did not say its version (AUTOPILOT_VERSION): check it"), 1  # fmt: skip
    major, minor, patch = (version >> 24) & 0xFF, (version >> 16) & 0xFF, (version >> 8) & 0xFF
    if (major, minor) < (4, 7):
        return (f"WARNING: [camera.mount] stabilised sends MAV_FRAME_LOCAL_FRD, which ArduPilot takes from 4.7 on; "
                f"this one is {major}.{minor}.{patch} and drops it (\"Plnd: Frame not supported\"): update the "
                "firmware or set stabilised = false"), 1  # fmt: skip
    return (f"stabilised: ArduPilot {major}.{minor}.{patch} takes MAV_FRAME_LOCAL_FRD (4.7 and later); but builds "
            "without the fix of ArduPilot issue #31651 turn it by minus the heading (AC_PrecLand.cpp rotate_xy(-yaw)): "
            "landings diverge whenever the nose is not north (a SITL landing here at heading 60 ended 15 m off). "
            "Check that your build has the fix"), 0  # fmt: skip
