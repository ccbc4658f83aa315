"""What latency jitter costs the simulated ArduCopter, and what a compensation could take back
(issue 13, item 4: why latency_jitter costs nothing over nominal in the scenario table).

    nice -n 10 .venv/bin/python benchmarks/bench_jitter_hover.py [--seeds 5] [--heights 2 5 10 20]
        [--base-ms 77] [--jitter-ms 100] [--gust 0.3]

No rendering and no daemon (the loop is landing_target.sim.late_los): LAND with its descent
paused over the pad, a perfect camera's line of sight (15 Hz, 1 mrad noise) reaching the
autopilot late. Three ways, same seeds (same wind, same noise):

* steady: every frame ``base + jitter / 2`` late (the mean), PLND_LAG at that;
* jitter: each frame ``base + uniform(0, jitter)`` late, delivered in order (the runner's rule),
  PLND_LAG at the mean of the delays as delivered;
* jitter, compensated: as jitter, the line of sight turned to the attitude ArduPilot pairs it
  with (PLND_LAG before arrival), as ``[mavlink] attitude_compensation`` does with a perfect
  attitude stream: the most any compensation can take back.

Defaults are latency_jitter.toml's (60-160 ms camera + 15 ms processing + 2 ms link, light air).
Per way: the horizontal RMS distance from the pad over the last 25 s of a 40 s hover (median
over seeds), and, measured on the messages, the pairing error: the angle between the line of
sight sent and the one at the attitude ArduPilot pairs it with (RMS, mrad), and that times the
height (cm): the apparent target motion the jitter puts into ArduPilot's estimate (against the
camera's own 1 mrad of noise).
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

HOVER_S = 40.0
SETTLE_S = 15.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--heights", type=float, nargs="*", default=[2.0, 5.0, 10.0, 20.0])
    ap.add_argument("--base-ms", type=float, default=77.0, help="the shortest delay, capture to autopilot")
    ap.add_argument("--jitter-ms", type=float, default=100.0, help="uniform spread on top of it")
    ap.add_argument("--gust", type=float, default=0.3, help="turbulence sigma, m/s (1 m/s mean wind)")
    args = ap.parse_args()
    base, jit = args.base_ms / 1e3, args.jitter_ms / 1e3
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    # The delays as delivered (in order) have a longer mean than base + jitter / 2: a frame
    # behind a slow one waits for it. PLND_LAG is set to that mean, as a user who measured it would.
    probe = hover_on_late_los(5.0, 0.127, base, 0, HOVER_S, SETTLE_S, delay_jitter_s=jit)
    mean_delay = float(np.mean(probe.delay_s))
    lag = round(min(max(mean_delay, 0.02), 0.25), 3)
    print(f"delays {args.base_ms:g}-{args.base_ms + args.jitter_ms:g} ms drawn; as delivered in order: mean "
          f"{1e3 * mean_delay:.0f} ms, sd {1e3 * float(np.std(probe.delay_s)):.0f} ms, "
          f"{1e3 * float(np.min(probe.delay_s)):.0f}-{1e3 * float(np.max(probe.delay_s)):.0f} ms; PLND_LAG {lag:g} s")
    print(f"{'height m':>9} {'way':<22}{'RMS cm':>8}{'pairing mrad':>13}{'x height cm':>12}")
    for h in args.heights:
        ways = [("steady", dict(delay_jitter_s=0.0), lag), ("jitter", dict(delay_jitter_s=jit), base),
                ("jitter, compensated", dict(delay_jitter_s=jit, compensate=True), base)]
        for name, kw, delay in ways:
            d = lag if name == "steady" else delay
            traces = [hover_on_late_los(h, lag, d, seed, HOVER_S, SETTLE_S, gust_sigma_m_s=args.gust, **kw)  # type: ignore[arg-type]
                      for seed in seeds]
            rms = 100 * statistics.median(float(np.sqrt(np.mean(t.distance_m**2))) for t in traces)
            pe = np.concatenate([t.pairing_error_rad for t in traces])
            pe_rms = float(np.sqrt(np.mean(pe * pe))) if len(pe) else float("nan")
            print(f"{h:>9.0f} {name:<22}{rms:>8.1f}{1e3 * pe_rms:>13.2f}{100 * pe_rms * h:>12.2f}", flush=True)
    print(f"({args.seeds} seeds each, {args.first_seed}..; last {HOVER_S - SETTLE_S:.0f} s of a {HOVER_S:.0f} s hover; "
          f"gust sigma {args.gust:g} m/s; pairing: line of sight sent vs at the attitude it is paired with)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
