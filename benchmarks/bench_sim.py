"""Closed-loop landings: every scenario in sitl/scenarios over several seeds, one table.

    .venv/bin/python benchmarks/bench_sim.py [--seeds 5] [--only NAME ...] [--json FILE]
    .venv/bin/python benchmarks/bench_sim.py --table-from FILE ...   (the table from saved runs)

Per scenario: touchdown error median and worst over the seeds, how many landed, time to land,
frames with a target, message rate, capture-to-autopilot latency, and the oscillation over the
pad (horizontal RMS about the pad, the same above 5 m where a mismatched PLND_LAG acts, the
furthest swing from the pad, RMS error of the autopilot's target estimate and tilt RMS, from 3 s
after the vehicle is first within 0.5 m of it), and whether the vehicle rocks: how far its tilt
swings back each half period (the autocorrelation's dip) and the period of that swing.
Targets (issue 5): nominal median <= 5 cm, every scenario median <= 10 cm; the mismatched-lag
scenario oscillates (rocking >= ROCKING_ALARM), the matched one does not.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from landing_target.sim.runner import ROCKING_ALARM, run_scenario  # noqa: E402
from landing_target.sim.scenario import STANDARD_SCENARIOS, load_scenario  # noqa: E402

ORDER = list(STANDARD_SCENARIOS)


def row(name: str, res: list[dict[str, Any]]) -> tuple[Any, ...]:
    """One table row from the runs' summaries (SimResult.summary()) of one scenario."""

    def med(key: str, scale: float = 1.0) -> float:
        v = [r[key] for r in res if r[key] is not None]
        return scale * statistics.median(v) if v else float("nan")

    errs = [r["touchdown_error_m"] for r in res if r["touchdown_error_m"] is not None]
    tgt = [r["frames_with_target"] / max(r["frames"], 1) for r in res]
    return (
        name,
        sum(bool(r["landed"]) for r in res),
        len(res),
        100 * statistics.median(errs) if errs else float("nan"),
        100 * max(errs) if errs else float("nan"),
        med("time_to_land_s"),
        100 * statistics.median(tgt),
        med("message_rate_hz"),
        med("latency_ms"),
        med("settled_rms_m", 100),
        med("settled_high_rms_m", 100),
        med("swing_max_m", 100),
        med("estimate_rms_m", 100),
        med("tilt_rms_deg"),
        med("rocking"),
        med("rocking_period_s"),
        sum(r["retries"] for r in res),
    )


def print_table(rows: list[tuple[Any, ...]]) -> None:
    head = (
        f"{'scenario':<23}{'landed':>7}{'err med cm':>11}{'worst cm':>9}{'land s':>8}{'tgt %':>7}"
        f"{'msg Hz':>7}{'lat ms':>7}{'wobble cm':>10}{'>5m cm':>7}{'swing cm':>9}{'est cm':>7}{'tilt deg':>9}"
        f"{'rocking':>8}{'period s':>9}{'retries':>8}"
    )
    print(head)
    print("-" * len(head))
    for name, landed, n, emed, ewst, tland, tgt, hz, lat, wob, high, swing, est, tilt, rock, period, retries in rows:
        print(
            f"{name:<23}{f'{landed}/{n}':>7}{emed:>11.1f}{ewst:>9.1f}{tland:>8.1f}{tgt:>7.0f}"
            f"{hz:>7.1f}{lat:>7.0f}{wob:>10.1f}{high:>7.1f}{swing:>9.1f}{est:>7.1f}{tilt:>9.2f}"
            f"{rock:>8.2f}{period:>9.1f}{retries:>8}"
        )


LEGEND = (
    "wobble = horizontal RMS about the pad from 3 s after first arrival within 0.5 m to touchdown; >5m = the "
    "same while above 5 m; swing = furthest from the pad over that span; est = RMS error of the autopilot's "
    "target estimate over it; rocking = how far the tilt swings back each half period over it (0..1; "
    f"{ROCKING_ALARM} or more: the control loop oscillates), period = its period; medians over the seeds"
)


def table_from(files: list[Path]) -> int:
    """The table from saved runs (this script's --json, bench_compensation.py's --json: its
    compensation-off runs are the shipped setting), one row per scenario in the usual order."""
    by_name: dict[str, list[dict[str, Any]]] = {}
    for f in files:
        for r in json.loads(f.read_text(encoding="utf-8")):
            if not r.get("compensation", False):
                by_name.setdefault(r["scenario"], []).append(r)
    names = sorted(by_name, key=lambda n: ORDER.index(n) if n in ORDER else len(ORDER))
    print_table([row(n, by_name[n]) for n in names])
    seeds = sorted({len(v) for v in by_name.values()})
    print(f"({'/'.join(map(str, seeds))} seeds per scenario, from {', '.join(f.name for f in files)}; {LEGEND})")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first..first+N-1 (100+: not the tables')")
    ap.add_argument("--json", type=Path, default=None, help="also write every run's summary here")
    ap.add_argument("--table-from", type=Path, nargs="*", default=None,
                    help="fly nothing: print the table from these saved runs (--json files)")
    args = ap.parse_args()
    if args.table_from:
        return table_from(args.table_from)
    logging.basicConfig(level=logging.ERROR)
    files = sorted(
        (ROOT / "sitl" / "scenarios").glob("*.toml"),
        key=lambda p: ORDER.index(p.stem) if p.stem in ORDER else len(ORDER),
    )
    if args.only:
        files = [f for f in files if f.stem in args.only]
    rows, runs = [], []
    t0 = time.perf_counter()
    for f in files:
        sc = load_scenario(f)
        res = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            r = run_scenario(sc, seed=seed)
            runs.append(r.summary())
            res.append(r.summary())
            print(f"  {sc.name} seed {seed}: {json.dumps(r.summary())}", file=sys.stderr, flush=True)
        rows.append(row(sc.name, res))
    print_table(rows)
    print(f"({args.seeds} seeds per scenario; {time.perf_counter() - t0:.0f} s wall; {LEGEND})")
    if args.json is not None:
        args.json.write_text(json.dumps(runs, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
