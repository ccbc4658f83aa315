"""PLND_LAG against the real delay, hovering over the pad: the simulated ArduCopter's LAND with
its descent paused, fed a perfect camera's line of sight late, at several heights.

    .venv/bin/python benchmarks/bench_lag_hover.py [--seeds 5] [--heights 10 20 30 45 60] [--delay-ms 137]

No rendering and no daemon here (bench_sim.py has those; the loop is
landing_target.sim.late_los): the line of sight is the true one at
capture (15 Hz, 1 mrad noise), reaching the autopilot 137 ms later as in the latency scenarios
(or ``--delay-ms``); light air as in them. PLND_LAG matched to the delay (within its 0.25 s
range) against the default 0.02 s and the maximum 0.25 s. Prints the horizontal RMS and the
furthest distance from the pad over the last 25 s of a 40 s hover (after the move over it) and
how much the tilt rocks (runner.rocking), medians over the seeds, and the RMS over the last
40 s of a 120 s calm hover (no turbulence, no noise): zero when the swing the approach started
dies out, the swing itself when the loop keeps one going or lets it grow. A
mismatched PLND_LAG turns each attitude change into an apparent target move of height x angle,
so its effect grows with height.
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
from landing_target.sim.runner import SAMPLE_PERIOD_S, rocking  # noqa: E402

DELAY_S = 0.137  # default: 120 ms camera + 15 ms processing + 2 ms link, as latency_*.toml
HOVER_S = 40.0
SETTLE_S = 15.0  # the move over the pad (4 m) is over by then
CALM_HOVER_S = 120.0
CALM_SETTLE_S = 80.0  # a lightly damped swing (about 5 s, decaying over ~30 s) is gone by then


def hover(
    height_m: float, lag_s: float, seed: int, delay_s: float = DELAY_S, calm: bool = False
) -> tuple[float, float, float]:
    """(RMS, furthest) horizontal distance from the pad, metres, once settled over it, and the
    rocking of its tilt. ``calm``: no turbulence and no measurement noise, so what is left is
    motion the loop keeps up itself."""
    hover_s, settle_s = (CALM_HOVER_S, CALM_SETTLE_S) if calm else (HOVER_S, SETTLE_S)
    tr = hover_on_late_los(
        height_m, lag_s, delay_s, seed, hover_s, settle_s,
        gust_sigma_m_s=0.0 if calm else 0.3, noise_rad=0.0 if calm else 1e-3,
    )  # fmt: skip
    a = tr.distance_m
    rock = rocking(tr.roll_pitch_rad, SAMPLE_PERIOD_S)
    return float(np.sqrt(np.mean(a * a))), float(a.max()), rock[0] if rock else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--heights", type=float, nargs="*", default=[10.0, 20.0, 30.0, 45.0, 60.0])
    ap.add_argument("--delay-ms", type=float, default=DELAY_S * 1000.0, help="capture to autopilot")
    args = ap.parse_args()
    delay_s = args.delay_ms / 1000.0
    matched = round(min(max(delay_s, 0.02), 0.25), 2)
    lags = list(dict.fromkeys((matched, 0.02, 0.25)))  # matched, the default, the maximum
    print(f"{'height m':>9}{'PLND_LAG s':>11}{'RMS cm':>8}{'furthest cm':>12}{'rocking':>8}{'calm late RMS cm':>17}")
    for h in args.heights:
        for lag in lags:
            runs = [hover(h, lag, seed, delay_s) for seed in range(args.seeds)]
            rms = 100 * statistics.median(r for r, _, _ in runs)
            far = 100 * statistics.median(f for _, f, _ in runs)
            rock = statistics.median(k for _, _, k in runs)
            calm = 100 * hover(h, lag, 0, delay_s, calm=True)[0]
            print(f"{h:>9.0f}{lag:>11.2f}{rms:>8.1f}{far:>12.1f}{rock:>8.2f}{calm:>17.1f}", flush=True)
    print(
        f"({args.seeds} seeds each; true delay {delay_s * 1000:.0f} ms; last {HOVER_S - SETTLE_S:.0f} s of the hover; "
        "rocking: how far the tilt swings back each half period, 0.6 or more is the loop oscillating)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
