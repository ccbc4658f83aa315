"""``landing-target sim``: fly a scenario in the closed-loop simulator (or a real SITL).

Prints the touchdown error, time to land, frames with a target, message rate and latency; with
``--json`` the last line is one JSON object (touchdown_error_m, time_to_land_s, frames,
frames_with_target, messages_sent, landed, and more).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Literal

from landing_target.errors import InputError


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sim",
        help="land a simulated drone on the pad (closed loop, no hardware)",
        description="Fly a scenario file (sitl/scenarios/*.toml) with the daemon's pipeline and "
        "MAVLink sender in the loop, on simulated time.",
    )
    p.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    p.add_argument("--seed", type=int, default=0, help="random seed (wind, noise, exposure); default 0")
    p.add_argument("--json", action="store_true", help="end with one JSON line of the results")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the trajectory into this PNG")
    p.add_argument("--record", type=Path, metavar="DIR", help="keep the flight as a recording (replay reads it)")
    sitl = p.add_mutually_exclusive_group()
    sitl.add_argument("--ardupilot-sitl", type=Path, metavar="PATH", help="fly a real ArduCopter SITL binary")
    sitl.add_argument("--px4-sitl", type=Path, metavar="PATH", help="fly a real PX4 SITL (SIH) binary")
    p.add_argument(
        "--sitl-trace", type=Path, metavar="FILE",
        help="with --px4-sitl: write the landing's truth, estimate, setpoint and targets sent to FILE (JSON)",
    )  # fmt: skip
    p.add_argument(
        "--sitl-hold", type=float, default=0.0, metavar="S",
        help="with a SITL: hold S seconds before the landing and report how well the autopilot holds its own "
        "setpoint (the floor under any precision landing on it)",
    )  # fmt: skip
    p.add_argument(
        "--sitl-param", action="append", default=[], metavar="NAME=VALUE",
        help="with a SITL: set this autopilot parameter too (read back like the bridge's own); repeatable",
    )
    p.add_argument(
        "--sitl-blank-below", type=float, default=0.0, metavar="M",
        help="with a SITL: the camera sees nothing below M metres over the pad during the landing (a target "
        "lost near the ground)",
    )  # fmt: skip
    p.add_argument(
        "--sitl-signing-key", type=Path, metavar="FILE",
        help="with --ardupilot-sitl: put this MAVLink 2 signing key (a [mavlink] signing_key_file: 0600, "
        "yours) on the SITL with SETUP_SIGNING before arming, and sign the daemon's stream with it",
    )  # fmt: skip
    p.add_argument(
        "--sitl-unsigned-targets", action="store_true",
        help="with --sitl-signing-key: the SITL gets the key but the daemon's stream stays unsigned (the SITL "
        "should ignore it: no 'PrecLand: Target Found')",
    )  # fmt: skip
    p.set_defaults(run=run)


def _line(label: str, value: str) -> str:
    return f"{label:<24}{value}"


def _run_sitl(args: argparse.Namespace, scenario: Any) -> int:
    """Fly a real SITL: the pad is placed so that the vehicle, climbing over its takeoff point
    to the scenario's altitude, starts at the scenario's offset from it (sitl/bridge_nominal.toml:
    4 m at 15 m)."""
    import sys

    from landing_target.sim import netns
    from landing_target.sim.sitl_bridge import ENV_ARDUPILOT, ENV_PX4, SitlBridge, resolve_binary

    kind: Literal["ardupilot", "px4"] = "ardupilot" if args.ardupilot_sitl is not None else "px4"
    binary = resolve_binary(args.ardupilot_sitl or args.px4_sitl, ENV_ARDUPILOT if kind == "ardupilot" else ENV_PX4)
    if not netns.in_private_netns():
        # Everything (this process, the SITL) goes into a loopback-only network namespace.
        return netns.reexec_in_private_netns(sys.argv[1:])
    netns.bring_up_loopback()
    pad = _sitl_pad(scenario.start_ne_m, args.seed)
    alt = scenario.start_altitude_m
    result = SitlBridge(
        kind, binary, scenario, pad_ne_m=pad, altitude_m=alt, hold_s=args.sitl_hold, seed=args.seed,
        blank_below_m=args.sitl_blank_below, extra_params=_sitl_params(args.sitl_param),
        signing_key=args.sitl_signing_key, sign_targets=not args.sitl_unsigned_targets,
        trace_path=args.sitl_trace,
    ).fly()  # fmt: skip
    s = result.summary()
    err = result.touchdown_error_m
    print(_line("autopilot", f"{kind} SITL {binary} (seed {args.seed}, pad at {pad[0]:.2f} N {pad[1]:.2f} E)"))
    print(_line("landed", "yes" if result.landed else f"no: {result.failure}"))
    print(_line("touchdown error", f"{err * 100:.1f} cm (simulator truth)" if err is not None else "-"))
    est = result.touchdown_estimate_error_m
    if est is not None:
        print(_line("  autopilot's estimate", f"{est * 100:.1f} cm"))
    if result.hold_rms_m is not None and result.hold_axis_sd_m is not None:
        n, e = result.hold_axis_sd_m
        vs = result.hold_setpoint_rms_m
        print(
            _line(
                "autopilot's own hold",
                f"{result.hold_rms_m * 100:.1f} cm RMS about its own mean before the landing "
                f"(north {n * 100:.1f}, east {e * 100:.1f} cm SD)"
                + (f"; {vs * 100:.1f} cm RMS from its own setpoint" if vs is not None else ""),
            )
        )
    print(_line("frames with a target", f"{result.frames_with_target} of {result.frames}"))
    print(_line("messages sent", str(result.messages_sent)))
    h = s["last_target_height_m"]
    print(_line("last target sent", f"{h:.2f} m above the pad" if h is not None else "-"))
    bands = ", ".join(f"{k} m: {v:g}" for k, v in s["landing_fps_by_height_m"].items() if v is not None)
    print(_line("frames/s landing", f"{bands or '-'} (camera {result.camera_fps:g})"))
    if s["target_gaps_over_1s"]:
        print(_line("target gaps", f"{s['target_gaps_over_1s']} over 1 s, longest {s['max_target_gap_s']:.2f} s"))
    if result.signing is not None:
        print(_line("signing", result.signing))
    g = s["gimbal"]
    if g is not None:
        print(_line("gimbal reports", f"{g['reports']} used, {g['unusable']} unusable; targets turned through one "
                    f"{g['corrected']}, nadir assumed {g['nominal']}"))  # fmt: skip
    found = s["target_found_after_in_view_s"]
    print(_line("target found", f"{found:.2f} s after the pad came into view" if found is not None else "-"))
    for why in result.sitl_restarts:
        print(_line("  SITL restarted", why))
    for line in result.commands:
        print(_line("  command", line))
    for t, text in result.status:
        print(_line(f"  t={t:6.2f} s", text))
    if args.json:
        print(json.dumps(s), flush=True)
    return 0 if result.landed else 1


def _sitl_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip() or not name.strip().replace("_", "").isalnum():
                raise ValueError
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise InputError(f"--sitl-param {item!r}: expected NAME=VALUE, e.g. PLD_FAPPR_ALT=1.3") from None
    return out


def _sitl_pad(start_ne_m: tuple[float, float], seed: int) -> tuple[float, float]:
    """Where the pad is, north/east of the takeoff point: the scenario's start offset turned
    around (sitl/bridge_nominal.toml: 4 m), moved up to 0.5 m on each axis by a seed other
    than 0 (seed 0 is the scenario as written)."""
    pad = (-start_ne_m[0], -start_ne_m[1])
    if seed == 0:
        return pad
    import numpy as np

    jitter = np.random.default_rng(seed).uniform(-0.5, 0.5, 2)
    return (round(pad[0] + float(jitter[0]), 3), round(pad[1] + float(jitter[1]), 3))


def run(args: argparse.Namespace) -> int:
    from landing_target.sim.runner import OSCILLATION_HIGH_ALT_M, ROCKING_ALARM, run_scenario
    from landing_target.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if scenario.gimbal is not None and scenario.gimbal.sitl_mount and args.ardupilot_sitl is None:
        raise InputError(f"{args.scenario}: [gimbal] sitl_mount = true needs --ardupilot-sitl (the ArduCopter SITL's "
                         "mount commands the gimbal and reports it)")
    if args.ardupilot_sitl is not None or args.px4_sitl is not None:
        if not 0.0 <= args.sitl_hold <= 600.0:
            raise InputError(f"--sitl-hold {args.sitl_hold:g}: expected 0 to 600 seconds")
        _sitl_params(args.sitl_param)  # a bad one is one line before anything starts
        if not 0.0 <= args.sitl_blank_below <= 20.0:
            raise InputError(f"--sitl-blank-below {args.sitl_blank_below:g}: expected 0 to 20 metres")
        if args.sitl_signing_key is not None:
            if args.px4_sitl is not None:
                raise InputError("--sitl-signing-key: ArduCopter SITL only (PX4 v1.16's signing: see the README)")
            from landing_target.config.signing_key import load_signing_key

            load_signing_key(args.sitl_signing_key)  # a bad key file is one line before anything starts
        elif args.sitl_unsigned_targets:
            raise InputError("--sitl-unsigned-targets: only with --sitl-signing-key")
        return _run_sitl(args, scenario)
    if args.sitl_signing_key is not None or args.sitl_unsigned_targets:
        raise InputError("--sitl-signing-key / --sitl-unsigned-targets: only with --ardupilot-sitl")
    if args.sitl_param:
        raise InputError("--sitl-param: only with --ardupilot-sitl or --px4-sitl")
    if args.sitl_blank_below:
        raise InputError("--sitl-blank-below: only with --ardupilot-sitl or --px4-sitl")
    if args.sitl_hold:
        raise InputError("--sitl-hold: only with --ardupilot-sitl or --px4-sitl (the built-in loop has no hold)")
    if args.record is not None and args.record.exists() and any(args.record.iterdir()):
        raise InputError(f"--record {args.record}: folder exists and is not empty")
    result = run_scenario(scenario, seed=args.seed, record_dir=args.record)
    s = result.summary()
    err = result.touchdown_error_m
    print(_line("scenario", f"{scenario.name} (seed {args.seed}): {scenario.description}"))
    print(_line("landed", "yes" if result.landed else f"no (stopped after {result.sim_s:.1f} s)"))
    print(_line("touchdown error", f"{err * 100:.1f} cm" if err is not None else "-"))
    print(_line("time to land", f"{result.time_to_land_s:.1f} s" if result.time_to_land_s else "-"))
    print(_line("frames with a target", f"{result.frames_with_target} of {result.frames}"))
    print(
        _line(
            "messages",
            f"{result.messages_sent} sent, {result.messages_received} received, {result.message_rate_hz:.1f} Hz",
        )
    )
    lat = f"{result.latency_ms:.0f} ms capture to autopilot" if result.latency_ms is not None else "-"
    pipe = f", pipeline {result.pipeline_ms:.1f} ms wall per frame" if result.pipeline_ms is not None else ""
    print(_line("latency", lat + pipe))
    if result.settled_rms_m is not None:
        print(
            _line(
                "wobble over the pad",
                f"{result.settled_rms_m * 100:.1f} cm RMS ({(result.settled_high_rms_m or 0.0) * 100:.1f} above "
                f"{OSCILLATION_HIGH_ALT_M:.0f} m), "
                f"swinging up to {(result.swing_max_m or 0.0) * 100:.1f} cm, tilt {result.tilt_rms_deg:.1f} deg RMS, "
                f"target estimate off by {(result.estimate_rms_m or 0.0) * 100:.1f} cm RMS",
            )
        )
    if result.rocking is not None and result.rocking_period_s is not None:
        back = f"{result.rocking:.2f} of the way" + (
            f" every {result.rocking_period_s:.1f} s" if result.rocking >= 0.1 else ""
        )
        verdict = "ROCKING, the control loop oscillates" if result.rocking >= ROCKING_ALARM else "no rocking"
        print(_line("tilt swings back", f"{back}: {verdict} (from {ROCKING_ALARM:.1f})"))
    print(_line("speed", f"{result.sim_s:.1f} s simulated in {result.wall_s:.1f} s"))
    for t, text in result.status:
        print(_line(f"  t={t:6.2f} s", text))
    for line in result.advice:
        print(_line("  daemon advice", line))
    if args.plot is not None:
        from landing_target.sim.plot import write_plot

        write_plot(result, args.plot)
        print(_line("plot", str(args.plot)))
    if args.record is not None:
        print(_line("recording", str(args.record)))
    if args.json:
        print(json.dumps(s))
    return 0
