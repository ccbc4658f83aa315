"""How far a scenario's wind alone holds the vehicle off the pad: a perfect camera, no rendering.

    nice -n 10 .venv/bin/python benchmarks/bench_wind_floor.py [--seeds 10] [--only gusty nominal]

For each scenario (sitl/scenarios/*.toml, by default nominal and gusty) the simulated ArduCopter's
LAND, descent paused at ``--height`` (default 1.5 m, the last seconds before touchdown), holds
over the pad on the true line of sight (15 Hz, 1 mrad noise) delivered after the scenario's
delay (camera latency + processing + link) with the scenario's PLND_LAG and wind
(landing_target.sim.late_los). So nothing of the camera, the detector, the pose or the link's
jitter is in it: what is left is the wind against ArduPilot's default position-controller gains.
Prints, medians over the seeds, the median and RMS horizontal distance from the pad over the
last 40 s of a 60 s hover (and, over every instant of every seed, the 99th percentile, the
furthest, and the share of the time beyond 10 cm): the distance at an instant drawn at random, which is what the
touchdown error of a landing in that wind is (bench_sim.py's "err med cm" is its median over
the seeds) when the estimate of the pad is perfect.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from landing_target.sim.late_los import hover_on_late_los  # noqa: E402
from landing_target.sim.scenario import load_scenario  # noqa: E402

HOVER_S = 60.0
SETTLE_S = 20.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--height", type=float, default=1.5, help="hover height, m")
    ap.add_argument("--only", nargs="*", default=["nominal", "gusty"])
    args = ap.parse_args()
    print(f"{'scenario':<22}{'delay ms':>9}{'PLND_LAG s':>11}{'median cm':>10}{'RMS cm':>8}{'p95 cm':>8}"
          f"{'p99 cm':>8}{'max cm':>8}{'>10cm %':>8}")
    for name in args.only:
        sc = load_scenario(ROOT / "sitl" / "scenarios" / f"{name}.toml")
        delay_s = sc.camera.latency_s + sc.camera.latency_jitter_s / 2 + sc.processing_s + sc.link_delay_s
        med, rms, p95 = [], [], []
        every: list[np.ndarray] = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            tr = hover_on_late_los(
                args.height, sc.autopilot.lag_s, delay_s, seed, HOVER_S, SETTLE_S,
                start_ne_m=(0.0, 0.0), wind_params=sc.wind,
            )  # fmt: skip
            d = tr.distance_m
            med.append(float(np.median(d)))
            rms.append(float(np.sqrt(np.mean(d * d))))
            p95.append(float(np.percentile(d, 95)))
            every.append(d)
        print(
            f"{name:<22}{delay_s * 1e3:>9.0f}{sc.autopilot.lag_s:>11.2f}{100 * statistics.median(med):>10.1f}"
            f"{100 * statistics.median(rms):>8.1f}{100 * statistics.median(p95):>8.1f}"
            f"{100 * np.percentile(pooled := np.concatenate(every), 99):>8.1f}{100 * pooled.max():>8.1f}"
            f"{100 * np.mean(pooled > 0.10):>8.0f}",
            flush=True,
        )
    print(
        f"(seeds {args.first_seed}..{args.first_seed + args.seeds - 1}; hover at {args.height:g} m on a perfect "
        f"line of sight, last {HOVER_S - SETTLE_S:.0f} s of {HOVER_S:.0f} s; median, RMS, p95: medians over the "
        "seeds; p99, max, >10cm: over every instant of every seed)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
