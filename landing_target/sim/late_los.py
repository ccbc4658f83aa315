"""The simulated ArduCopter holding over the pad on a perfect camera whose line of sight arrives
late: PLND_LAG against the real delay without rendering or the daemon (the scenarios have those).

Frames: local NED with the pad at the origin. The line of sight is the true one at capture
(15 Hz, optional noise), reaching the autopilot ``delay_s`` later; LAND holds its height
(``Mission.hover_s``), flying over the target as when descending.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from landing_target.sim.precland import (
    MAV_FRAME_BODY_FRD,
    ArduCopterFlightModel,
    Mission,
    PrecLandParams,
    TargetMessage,
)
from landing_target.sim.runner import SAMPLE_PERIOD_S
from landing_target.sim.vehicle import AirframeParams, WindParams, calm_wind, initial_state, step, wind_step
from landing_target.types import FloatArray
from landing_target.vision.geometry import los_angles

LOOP_RATE_HZ = 200.0
CAMERA_EVERY_STEPS = 13  # 200 Hz / 13: about 15 frames a second


@dataclass(frozen=True)
class HoverTrace:
    """What the vehicle did from ``settle_s`` on: its horizontal distance from the pad at every
    loop step (metres) and its roll and pitch every SAMPLE_PERIOD_S (radians, as the runner
    samples them for :func:`~landing_target.sim.runner.rocking`)."""

    distance_m: FloatArray
    roll_pitch_rad: FloatArray


def hover_on_late_los(
    height_m: float,
    lag_s: float,
    delay_s: float,
    seed: int,
    hover_s: float,
    settle_s: float,
    start_ne_m: tuple[float, float] = (2.4, 3.2),
    gust_sigma_m_s: float = 0.3,
    noise_rad: float = 1e-3,
) -> HoverTrace:
    """Hold ``hover_s`` seconds at ``height_m`` from ``start_ne_m`` off the pad in light air (1 m/s
    mean wind, ``gust_sigma_m_s`` turbulence) with PLND_LAG ``lag_s`` against ``delay_s``."""
    dt = 1.0 / LOOP_RATE_HZ
    rng = np.random.default_rng(seed)
    s = initial_state(np.array([start_ne_m[0], start_ne_m[1], -height_m]))
    ap = ArduCopterFlightModel(PrecLandParams(lag_s=lag_s), LOOP_RATE_HZ, s, Mission(hover_s=hover_s + 1.0))
    wind_p = WindParams(mean_ned_m_s=(1.0, 0.5, 0.0), gust_sigma_m_s=gust_sigma_m_s)
    wind, air = calm_wind(), AirframeParams()
    in_flight: deque[tuple[int, TargetMessage]] = deque()
    sample_every = round(SAMPLE_PERIOD_S * LOOP_RATE_HZ)
    dist: list[float] = []
    tilt: list[FloatArray] = []
    cmd = ap.update(s, dt)
    for i in range(round(hover_s * LOOP_RATE_HZ)):
        wind = wind_step(wind, wind_p, dt, rng)
        s = step(s, cmd, wind.velocity_ned_m_s(wind_p), dt, air)
        if i % CAMERA_EVERY_STEPS == 0:
            los_body = s.r_ned_body().T @ -s.position_ned_m  # the pad is at the origin
            ax, ay = los_angles(los_body)
            if noise_rad:
                ax, ay = ax + rng.normal(0, noise_rad), ay + rng.normal(0, noise_rad)
            msg = TargetMessage(ax, ay, float(np.linalg.norm(los_body)), MAV_FRAME_BODY_FRD)
            in_flight.append((s.t_ns + round(delay_s * 1e9), msg))
        while in_flight and in_flight[0][0] <= s.t_ns:
            ap.handle_landing_target(in_flight.popleft()[1], s.t_ns)
        cmd = ap.update(s, dt)
        if i * dt >= settle_s:
            dist.append(float(np.linalg.norm(s.position_ned_m[:2])))
            if i % sample_every == 0:
                tilt.append(s.attitude_rad[:2].copy())
    return HoverTrace(np.array(dist), np.array(tilt).reshape(-1, 2))
