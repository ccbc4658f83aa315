"""A campaign of real-SITL landings: N flights per autopilot, one table per SITL.

    .venv/bin/python benchmarks/bench_sitl_campaign.py [--flights 20] [--ardupilot-sitl PATH]
        [--px4-sitl PATH] [--seed0 1] [--sitl-blank-below M] [--sitl-hold S] [--sitl-param N=V]
        [--nice N] [--json-out FILE] [--lock FILE]

(or LANDING_TARGET_ARDUPILOT_SITL / LANDING_TARGET_PX4_SITL). Each flight is one
``landing-target sim --scenario sitl/bridge_nominal.toml --ardupilot-sitl|--px4-sitl PATH --json
--seed K`` (seeds seed0, seed0+1, ...: each moves the pad up to 0.5 m and seeds the camera),
run one after another at normal priority (the SITL runs in real time: two at once, or one under
``nice`` beside a loaded machine, starve the pipeline; ``--nice N`` lowers it anyway). The load
average is recorded before each flight (``load_1min``): the machine is shared. ``--lock FILE``
holds an exclusive ``flock`` on FILE through each flight (one SITL at a time on a machine where
others fly SITLs too); it is taken per flight, so their flights can come in between, and the
load and the timeout count from when it is held.
Per flight: landed, the failure, touchdown error, time to land, pad in view to target
found, the height of the last LANDING_TARGET, restarts and their reasons. Totals: landed of N,
touchdown median / p95 / worst over the landed flights, and the target's pass counts (ArduCopter
within 3 cm, PX4 within 15 cm). A flight that timed out or failed is never a landing: it counts
against "landed" and has no touchdown figure.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "sitl" / "bridge_nominal.toml"
WITHIN_M = {"ardupilot": 0.03, "px4": 0.15}
ENV = {"ardupilot": "LANDING_TARGET_ARDUPILOT_SITL", "px4": "LANDING_TARGET_PX4_SITL"}


@contextlib.contextmanager
def held(lock: Path | None) -> Iterator[None]:
    if lock is None:
        yield
        return
    with lock.open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # released when the file closes
        yield


def fly(kind: str, binary: str, seed: int, extra: list[str], timeout_s: float, nice: int = 0,
        lock: Path | None = None) -> dict[str, Any]:
    with held(lock):
        return _fly(kind, binary, seed, extra, timeout_s, nice)


def _fly(kind: str, binary: str, seed: int, extra: list[str], timeout_s: float, nice: int) -> dict[str, Any]:
    cmd = [*(["nice", "-n", str(nice)] if nice else []), sys.executable, "-m", "landing_target", "sim",
           "--scenario", str(SCENARIO), f"--{kind}-sitl", binary, "--json", "--seed", str(seed), *extra]  # fmt: skip
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"landed": False, "failure": f"the bridge did not end within {timeout_s:.0f} s", "seed": seed,
                "load_1min": round(load, 2)}
    lines = out.stdout.strip().splitlines()
    try:
        r: dict[str, Any] = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        tail = (out.stderr.strip().splitlines() or ["no output"])[-1]
        return {"landed": False, "failure": f"no JSON line (exit {out.returncode}): {tail}", "seed": seed,
                "load_1min": round(load, 2)}
    r["exit_code"] = out.returncode
    r["load_1min"] = round(load, 2)
    r["wall_s"] = time.monotonic() - t0
    if r.get("landed") and out.returncode != 0:
        r["landed"] = False
        r["failure"] = f"exit {out.returncode} on a landed flight"
    return r


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def cm(v: Any) -> str:
    return f"{v * 100:.1f}" if isinstance(v, float) else "-"


def sec(v: Any) -> str:
    return f"{v:.1f}" if isinstance(v, float) else "-"


def table(kind: str, flights: list[dict[str, Any]]) -> None:
    print(f"\n{kind} SITL: {len(flights)} flights")
    print("| seed | landed | touchdown cm | time to land s | found after in view s | last target m | "
          "landing frames/s | longest target gap s | load | restarts | failure / restart reasons |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in flights:
        why = r.get("failure") or "; ".join(r.get("sitl_restart_reasons") or []) or ""
        last = r.get("last_target_height_m")
        print(
            f"| {r.get('seed')} | {'yes' if r.get('landed') else 'NO'} | {cm(r.get('touchdown_error_m'))} | "
            f"{sec(r.get('time_to_land_s'))} | {sec(r.get('target_found_after_in_view_s'))} | "
            f"{f'{last:.2f}' if isinstance(last, float) else '-'} | {sec(r.get('landing_fps'))} | "
            f"{f'{gap:.2f}' if isinstance(gap := r.get('max_target_gap_s'), float) else '-'} | "
            f"{sec(r.get('load_1min'))} | {r.get('sitl_restarts', 0)} | {why[:160]} |"
        )
    landed = [r for r in flights if r.get("landed")]
    errs = [float(r["touchdown_error_m"]) for r in landed if isinstance(r.get("touchdown_error_m"), float)]
    print(f"landed: {len(landed)} of {len(flights)}")
    if errs:
        within = WITHIN_M[kind]
        print(
            f"touchdown (landed flights): median {statistics.median(errs) * 100:.1f} cm, "
            f"p95 {pct(errs, 0.95) * 100:.1f} cm, worst {max(errs) * 100:.1f} cm; "
            f"within {within * 100:.0f} cm: {sum(e <= within for e in errs)} of {len(flights)}"
        )
        rest = [float(v) for r in landed if isinstance(v := r.get("touchdown_rest_error_m"), float)]
        if rest:
            print(f"where SIH let it rest (below the pad's plane): median {statistics.median(rest) * 100:.1f} cm, "
                  f"p95 {pct(rest, 0.95) * 100:.1f} cm, worst {max(rest) * 100:.1f} cm; "
                  f"within {within * 100:.0f} cm: {sum(e <= within for e in rest)} of {len(flights)}")
        times = [float(r["time_to_land_s"]) for r in landed if isinstance(r.get("time_to_land_s"), float)]
        found = [float(r["target_found_after_in_view_s"]) for r in landed
                 if isinstance(r.get("target_found_after_in_view_s"), float)]  # fmt: skip
        lasts = [float(r["last_target_height_m"]) for r in landed if isinstance(r.get("last_target_height_m"), float)]
        if times:
            print(f"time to land: median {statistics.median(times):.1f} s, worst {max(times):.1f} s")
        if found:
            print(f"pad in view to target found: median {statistics.median(found):.2f} s, worst {max(found):.2f} s")
        if lasts:
            print(f"last target's height: median {statistics.median(lasts):.2f} m, worst {max(lasts):.2f} m")
    loads = [float(r["load_1min"]) for r in flights if isinstance(r.get("load_1min"), float)]
    fps = [float(r["landing_fps"]) for r in landed if isinstance(r.get("landing_fps"), float)]
    if loads:
        print(f"load average (1 min) before each flight: {min(loads):.1f}-{max(loads):.1f}, median "
              f"{statistics.median(loads):.1f}")  # fmt: skip
    if fps:
        print(f"landing frames/s: median {statistics.median(fps):.1f}, lowest {min(fps):.1f}")
    restarts = [why for r in flights for why in (r.get("sitl_restart_reasons") or [])]
    print(f"SITL restarts: {len(restarts)}" + "".join(f"\n  - {w}" for w in restarts))
    gaps = [r for r in landed if r.get("landed_with_target_gap")]
    if gaps:
        print(f"landed with a target gap over 1 s: {len(gaps)} (seeds {', '.join(str(r['seed']) for r in gaps)})")
    breakdown_table([r["touchdown_breakdown"] for r in landed if r.get("touchdown_breakdown")])


# The parts of a PX4 touchdown error (landing_target/sim/sitl_breakdown.py): they add up, as
# vectors, to the error at contact; the slide on the ground takes it to the land detection.
PARTS = (("contact_error", "error at contact"), ("control", "vehicle off its own setpoint (PX4's position loop)"),
         ("setpoint_vs_last_target", "PX4's setpoint off our last target (its trajectory smoothing)"),
         ("last_target", "our last target off the pad, in PX4's frame"),
         ("estimate_drift", "PX4's EKF error moving after our last target"),
         ("slide_after_contact", "slide on the ground, contact to land detection"))  # fmt: skip


def breakdown_table(parts: list[dict[str, Any]]) -> None:
    if not parts:
        return
    print(f"touchdown error, part by part ({len(parts)} landed flights; cm, median / p95 / worst of each part's size):")
    for key, what in PARTS:
        v = [float(p[key]["m"]) for p in parts if isinstance(p.get(key), dict)]
        if v:
            print(f"  {what}: {statistics.median(v) * 100:.1f} / {pct(v, 0.95) * 100:.1f} / {max(v) * 100:.1f}")
    for key, what in (("target_error_median_below_3m_m", "our target's error below 3 m (per flight median), cm"),
                      ("target_error_median_below_1m_m", "... below 1 m, cm")):  # fmt: skip
        v = [float(p[key]) for p in parts if isinstance(p.get(key), float)]
        if v:
            print(f"  {what}: median {statistics.median(v) * 100:.1f}, worst {max(v) * 100:.1f}")
    for key, what in (("sank_below_pad_m", "sank below the pad's plane after contact (SIH's soft ground), m"),
                      ("last_target_before_contact_s", "last target before contact, s"),
                      ("land_detected_after_contact_s", "land detected after contact, s")):  # fmt: skip
        v = [float(p[key]) for p in parts if isinstance(p.get(key), float)]
        if v:
            print(f"  {what}: median {statistics.median(v):.2f}, worst {max(v):.2f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument("--ardupilot-sitl", default=os.environ.get(ENV["ardupilot"]))
    ap.add_argument("--px4-sitl", default=os.environ.get(ENV["px4"]))
    ap.add_argument("--seed0", type=int, default=1)
    ap.add_argument("--sitl-blank-below", type=float, default=0.0)
    ap.add_argument("--sitl-hold", type=float, default=0.0)
    ap.add_argument("--timeout", type=float, default=600.0, help="per flight, seconds")
    ap.add_argument("--json-out", type=Path, help="append each flight's JSON line to this file")
    ap.add_argument("--lock", type=Path, help="hold flock FILE through each flight (e.g. /work/sitl.lock)")
    ap.add_argument("--nice", type=int, default=0, help="run each flight under nice -n N (default: normal priority)")
    ap.add_argument("--sitl-param", action="append", default=[], metavar="NAME=VALUE", help="passed to every flight")
    ap.add_argument("--from-json", type=Path, metavar="FILE", help="print the tables of a --json-out FILE; fly nothing")
    args = ap.parse_args()
    if args.from_json is not None:
        return print_saved(args.from_json)
    if not 1 <= args.flights <= 200:
        ap.error(f"--flights {args.flights}: expected 1 to 200")
    sitls = [(k, b) for k, b in (("ardupilot", args.ardupilot_sitl), ("px4", args.px4_sitl)) if b]
    if not sitls:
        ap.error(f"no SITL: give --ardupilot-sitl / --px4-sitl or set {ENV['ardupilot']} / {ENV['px4']}")
    extra = []
    if args.sitl_blank_below:
        extra += ["--sitl-blank-below", f"{args.sitl_blank_below:g}"]
    if args.sitl_hold:
        extra += ["--sitl-hold", f"{args.sitl_hold:g}"]
    for item in args.sitl_param:
        extra += ["--sitl-param", item]
    if not 0 <= args.nice <= 19:
        ap.error(f"--nice {args.nice}: expected 0 to 19")
    for kind, binary in sitls:
        flights = []
        for i in range(args.flights):
            r = fly(kind, binary, args.seed0 + i, extra, args.timeout, args.nice, args.lock)
            r.setdefault("seed", args.seed0 + i)
            flights.append(r)
            print(f"{kind} seed {r['seed']}: {'landed' if r.get('landed') else 'FAILED'} "
                  f"{cm(r.get('touchdown_error_m'))} cm {r.get('failure') or ''}", flush=True)  # fmt: skip
            if args.json_out is not None:
                with args.json_out.open("a", encoding="utf-8") as f:
                    f.write(json.dumps({"kind": kind, **r}) + "\n")
        table(kind, flights)
    return 0


def print_saved(path: Path) -> int:
    try:
        rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as exc:
        print(f"{path}: not a campaign's JSON lines ({exc})", file=sys.stderr)
        return 2
    for kind in ("ardupilot", "px4"):
        flights = [r for r in rows if r.get("kind") == kind]
        if flights:
            table(kind, flights)
    return 0


if __name__ == "__main__":
    sys.exit(main())
