"""The simulated ArduCopter holding over the pad on a perfect camera whose line of sight arrives
late: PLND_LAG against the real delay without rendering or the daemon (the scenarios have those).

Frames: local NED with the pad at the origin. The line of sight is the true one at capture
(15 Hz, optional noise), reaching the autopilot ``delay_s`` later; LAND holds its height
(``Mission.hover_s``), flying over the target as when descending.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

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
    # Per message from ``settle_s`` on: capture to arrival (s), and the angle (rad) between the
    # line of sight sent and the one at the attitude ArduPilot pairs it with (what ArduPilot
    # takes for target motion; zero when the delay equals PLND_LAG or with ``compensate``).
    delay_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    pairing_error_rad: FloatArray = field(default_factory=lambda: np.zeros(0))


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
    wind_params: WindParams | None = None,
    delay_jitter_s: float = 0.0,
    compensate: bool = False,
) -> HoverTrace:
    """Hold ``hover_s`` seconds at ``height_m`` from ``start_ne_m`` off the pad in light air (1 m/s
    mean wind, ``gust_sigma_m_s`` turbulence), or in ``wind_params`` (a scenario's wind), with
    PLND_LAG ``lag_s`` against ``delay_s``.

    ``delay_jitter_s``: each frame's delay is ``delay_s + uniform(0, this)`` (drawn from its own
    generator, so the wind and the noise stay the seed's), delivered in order as the simulator's
    runner does (a frame never overtakes the one before). ``compensate``: the line of sight is
    turned to the attitude ArduPilot pairs it with (PLND_LAG before its arrival), the position
    kept at capture, which is what ``[mavlink] attitude_compensation`` does with a perfect
    attitude stream: the best any compensation can do."""
    dt = 1.0 / LOOP_RATE_HZ
    rng = np.random.default_rng(seed)
    s = initial_state(np.array([start_ne_m[0], start_ne_m[1], -height_m]))
    ap = ArduCopterFlightModel(PrecLandParams(lag_s=lag_s), LOOP_RATE_HZ, s, Mission(hover_s=hover_s + 1.0))
    wind_p = wind_params or WindParams(mean_ned_m_s=(1.0, 0.5, 0.0), gust_sigma_m_s=gust_sigma_m_s)
    wind, air = calm_wind(), AirframeParams()
    in_flight: deque[tuple[int, int, FloatArray, float, float]] = deque()  # arrive, capture, pos, noise
    jitter_rng = np.random.default_rng(seed + 1_000_003)
    last_arrive_ns = 0
    # Body-to-NED rotations of the last second, for the attitude at a past instant.
    history: deque[tuple[int, FloatArray]] = deque(maxlen=round(LOOP_RATE_HZ))
    lag_ns = round(min(max(lag_s, 0.02), 0.25) * 1e9)
    sample_every = round(SAMPLE_PERIOD_S * LOOP_RATE_HZ)
    dist: list[float] = []
    delays: list[float] = []
    pairing: list[float] = []
    tilt: list[FloatArray] = []
    cmd = ap.update(s, dt)
    for i in range(round(hover_s * LOOP_RATE_HZ)):
        wind = wind_step(wind, wind_p, dt, rng)
        s = step(s, cmd, wind.velocity_ned_m_s(wind_p), dt, air)
        history.append((s.t_ns, s.r_ned_body()))
        if i % CAMERA_EVERY_STEPS == 0:
            nx, ny = (rng.normal(0, noise_rad), rng.normal(0, noise_rad)) if noise_rad else (0.0, 0.0)
            delay = delay_s + (float(jitter_rng.uniform(0.0, delay_jitter_s)) if delay_jitter_s > 0 else 0.0)
            last_arrive_ns = max(s.t_ns + round(delay * 1e9), last_arrive_ns)
            in_flight.append((last_arrive_ns, s.t_ns, s.position_ned_m.copy(), nx, ny))
        while in_flight and in_flight[0][0] <= s.t_ns:
            arrive_ns, capture_ns, pos, nx, ny = in_flight.popleft()
            at = arrive_ns - lag_ns if compensate else capture_ns
            r_ned_body = min(history, key=lambda h: abs(h[0] - at))[1]
            los_body = r_ned_body.T @ -pos  # the pad is at the origin
            if i * dt >= settle_s:
                r_pair = min(history, key=lambda h: abs(h[0] - (arrive_ns - lag_ns)))[1]
                u, w = los_body, r_pair.T @ -pos
                cosang = float(u @ w) / float(np.linalg.norm(u) * np.linalg.norm(w))
                delays.append((arrive_ns - capture_ns) / 1e9)
                pairing.append(math.acos(min(1.0, max(-1.0, cosang))))
            ax, ay = los_angles(los_body)
            msg = TargetMessage(ax + nx, ay + ny, float(np.linalg.norm(los_body)), MAV_FRAME_BODY_FRD)
            ap.handle_landing_target(msg, s.t_ns)
        cmd = ap.update(s, dt)
        if i * dt >= settle_s:
            dist.append(float(np.linalg.norm(s.position_ned_m[:2])))
            if i % sample_every == 0:
                tilt.append(s.attitude_rad[:2].copy())
    return HoverTrace(np.array(dist), np.array(tilt).reshape(-1, 2), np.array(delays), np.array(pairing))
