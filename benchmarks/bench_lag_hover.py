"""PLND_LAG against the real delay, hovering over the pad: the simulated ArduCopter's LAND with
its descent paused, fed a perfect camera's line of sight late, at several heights.

    .venv/bin/python benchmarks/bench_lag_hover.py [--seeds 5] [--heights 10 20 30 45 60] [--delay-ms 137]

No rendering and no daemon here (bench_sim.py has those): the line of sight is the true one at
capture (15 Hz, 1 mrad noise), reaching the autopilot 137 ms later as in the latency scenarios
(or ``--delay-ms``); light air as in them. PLND_LAG matched to the delay (within its 0.25 s
range) against the default 0.02 s. Prints the horizontal RMS and the furthest distance from the
pad over the last 25 s of a 40 s hover (after the move over it), medians over the seeds, and the
RMS over the last 40 s of a 120 s calm hover (no turbulence, no noise): zero when the swing the
approach started dies out, the swing itself when the loop keeps one going or lets it grow. A
mismatched PLND_LAG turns each attitude change into an apparent target move of height x angle,
so its effect grows with height.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections import deque
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from landing_target.sim.precland import Mission, PrecLandParams, SimAutopilot, TargetMessage  # noqa: E402
from landing_target.sim.vehicle import AirframeParams, WindParams, calm_wind, initial_state, step, wind_step  # noqa: E402
from landing_target.vision.geometry import los_angles  # noqa: E402

LOOP_RATE_HZ = 200.0
CAMERA_EVERY_STEPS = 13  # 200 Hz / 13: about 15 frames a second
DELAY_S = 0.137  # default: 120 ms camera + 15 ms processing + 2 ms link, as latency_*.toml
HOVER_S = 40.0
SETTLE_S = 15.0  # the move over the pad (4 m) is over by then
CALM_HOVER_S = 120.0
CALM_SETTLE_S = 80.0  # a lightly damped swing (about 5 s, decaying over ~30 s) is gone by then


def hover(
    height_m: float, lag_s: float, seed: int, delay_s: float = DELAY_S, calm: bool = False
) -> tuple[float, float]:
    """(RMS, furthest) horizontal distance from the pad, metres, once settled over it. ``calm``:
    no turbulence and no measurement noise, so what is left is motion the loop keeps up itself."""
    dt = 1.0 / LOOP_RATE_HZ
    rng = np.random.default_rng(seed)
    s = initial_state(np.array([2.4, 3.2, -height_m]))
    hover_s, settle_s = (CALM_HOVER_S, CALM_SETTLE_S) if calm else (HOVER_S, SETTLE_S)
    ap = SimAutopilot(PrecLandParams(lag_s=lag_s), LOOP_RATE_HZ, s, Mission(hover_s=hover_s + 1.0))
    wind_p = WindParams(mean_ned_m_s=(1.0, 0.5, 0.0), gust_sigma_m_s=0.0 if calm else 0.3)
    noise_rad = 0.0 if calm else 1e-3
    wind, air = calm_wind(), AirframeParams()
    in_flight: deque[tuple[int, TargetMessage]] = deque()
    d = []
    cmd = ap.update(s, dt)
    for i in range(round(hover_s * LOOP_RATE_HZ)):
        wind = wind_step(wind, wind_p, dt, rng)
        s = step(s, cmd, wind.velocity_ned_m_s(wind_p), dt, air)
        if i % CAMERA_EVERY_STEPS == 0:
            los_body = s.r_ned_body().T @ -s.position_ned_m  # the pad is at the origin
            ax, ay = los_angles(los_body)
            msg = TargetMessage(
                ax + rng.normal(0, noise_rad), ay + rng.normal(0, noise_rad), float(np.linalg.norm(los_body)), 12
            )
            in_flight.append((s.t_ns + round(delay_s * 1e9), msg))
        while in_flight and in_flight[0][0] <= s.t_ns:
            ap.handle_landing_target(in_flight.popleft()[1], s.t_ns)
        cmd = ap.update(s, dt)
        if i * dt >= settle_s:
            d.append(float(np.linalg.norm(s.position_ned_m[:2])))
    a = np.array(d)
    return float(np.sqrt(np.mean(a * a))), float(a.max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--heights", type=float, nargs="*", default=[10.0, 20.0, 30.0, 45.0, 60.0])
    ap.add_argument("--delay-ms", type=float, default=DELAY_S * 1000.0, help="capture to autopilot")
    args = ap.parse_args()
    delay_s = args.delay_ms / 1000.0
    matched = round(min(max(delay_s, 0.02), 0.25), 2)
    print(f"{'height m':>9}{'PLND_LAG s':>11}{'RMS cm':>8}{'furthest cm':>12}{'calm late RMS cm':>17}")
    for h in args.heights:
        for lag in (matched, 0.02):
            runs = [hover(h, lag, seed, delay_s) for seed in range(args.seeds)]
            rms = 100 * statistics.median(r for r, _ in runs)
            far = 100 * statistics.median(f for _, f in runs)
            calm = 100 * hover(h, lag, 0, delay_s, calm=True)[0]
            print(f"{h:>9.0f}{lag:>11.2f}{rms:>8.1f}{far:>12.1f}{calm:>17.1f}", flush=True)
    print(
        f"({args.seeds} seeds each; true delay {delay_s * 1000:.0f} ms; last {HOVER_S - SETTLE_S:.0f} s of the hover)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
