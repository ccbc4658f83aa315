"""Attitude compensation on and off, per scenario (issue 13, item 4).

    nice -n 10 .venv/bin/python benchmarks/bench_compensation.py [--seeds 2] [--only NAME ...]

Each scenario (sitl/scenarios/*.toml; by default the ones where the delay from exposure to
ArduPilot's use differs from PLND_LAG frame to frame or on average: latency_jitter, nominal,
gusty, latency_mismatched, latency_default_lag) is flown with ``[mavlink] attitude_compensation``
off and on, same seeds (so the same wind and camera noise). Per scenario and setting, medians over
the seeds of: the RMS error of the autopilot's target estimate (est), the horizontal RMS about
the pad (wobble) and the furthest swing from it, from 3 s after the vehicle is first within
0.5 m of the pad to touchdown (as benchmarks/bench_sim.py), and the touchdown error. Then the
change with compensation on. Target: est and wobble >= 30 % lower, touchdown no worse.
``--only`` also takes a path (``sitl/studies/gusty_jitter.toml``: gusty's wind with the jittering camera).
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from landing_target.sim.runner import SimResult, run_scenario  # noqa: E402
from landing_target.sim.scenario import Scenario, load_scenario  # noqa: E402

DEFAULT = ["latency_jitter", "nominal", "gusty", "latency_mismatched", "latency_default_lag"]


def with_compensation(sc: Scenario, on: bool) -> Scenario:
    cfg = sc.config
    return replace(sc, config=replace(cfg, mavlink=replace(cfg.mavlink, attitude_compensation=on)))


def med(vals: list[float | None]) -> float:
    v = [x for x in vals if x is not None]
    return statistics.median(v) if v else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first..first+N-1 (100+: not the tables')")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    names = args.only or DEFAULT
    rows = []
    runs = []
    for name in names:
        # A name is a shipped scenario; a path (sitl/studies/*.toml) a study.
        sc = load_scenario(ROOT / name if name.endswith(".toml") else ROOT / "sitl" / "scenarios" / f"{name}.toml")
        cells = {}
        for on in (False, True):
            res: list[SimResult] = []
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                r = run_scenario(with_compensation(sc, on), seed=seed)
                res.append(r)
                s = r.summary() | {"compensation": on}
                runs.append(s)
                tag = f"{name} comp={'on' if on else 'off'} seed {seed}"
                print(f"  {tag}: {json.dumps(s)}", file=sys.stderr, flush=True)
            cells[on] = (
                100 * med([r.estimate_rms_m for r in res]),
                100 * med([r.settled_rms_m for r in res]),
                100 * med([r.swing_max_m for r in res]),
                100 * med([r.touchdown_error_m for r in res]),
                sum(r.landed for r in res),
            )
        rows.append((sc.name, cells))
    print(f"{'scenario':<22}{'comp':>5}{'landed':>7}{'est cm':>8}{'wobble cm':>10}{'swing cm':>9}{'touch cm':>9}")
    for name, cells in rows:
        for on in (False, True):
            est, wob, swing, td, landed = cells[on]
            print(f"{name:<22}{'on' if on else 'off':>5}{f'{landed}/{args.seeds}':>7}{est:>8.1f}{wob:>10.1f}"
                  f"{swing:>9.1f}{td:>9.1f}")
        off, on_ = cells[False], cells[True]
        ch = [100.0 * (b - a) / a if a else float("nan") for a, b in zip(off[:4], on_[:4], strict=True)]
        print(f"{'':<22}{'change':>12}{ch[0]:>7.0f}%{ch[1]:>9.0f}%{ch[2]:>8.0f}%{ch[3]:>8.0f}%")
    print(f"({args.seeds} seeds per setting; medians over the seeds; est = RMS error of the autopilot's target "
          "estimate, wobble = horizontal RMS about the pad, swing = furthest from it, from 3 s after first within "
          "0.5 m to touchdown; touch = touchdown error)")
    if args.json is not None:
        args.json.write_text(json.dumps(runs, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
