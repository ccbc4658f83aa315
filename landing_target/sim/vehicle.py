"""A multicopter for the closed loop: point mass with thrust along the body's -z, attitude dynamics
and wind with gusts, integrated at a fixed step.

Frames: the world is local NED (north, east, down, metres), origin at the pad's starting
position on the ground, so altitude is ``-position_ned_m[2]``. Attitude is aerospace Euler
(roll, pitch, yaw; body FRD -> NED as in :func:`landing_target.synth.descent.r_ned_body`).

Everything here is pure: :func:`step` maps (state, command, wind, dt) to the next state and
:func:`wind_step` advances the gust process with a caller-supplied generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from landing_target.synth.descent import r_ned_body
from landing_target.types import FloatArray

GRAVITY_MSS = 9.80665


@dataclass(frozen=True)
class AirframeParams:
    """The airframe's response.

    ``angle_p`` (1/s) and ``rate_tc_s`` shape the attitude loop like ArduPilot's angle P
    (ATC_ANG_RLL_P 4.5) feeding a rate loop with a short time constant; ``rate_max_rad_s``
    bounds the commanded body rate. ``drag_per_s`` is a linear drag of the air-relative velocity
    (a 1.5 kg quad at 5 m/s of wind needs about 7 degrees of tilt against 0.25/s).
    ``climb_p`` and ``accel_z_max_mss`` give the vertical response to a climb-rate demand.
    """

    angle_max_rad: float = math.radians(30.0)
    angle_p: float = 4.5
    rate_tc_s: float = 0.06
    rate_max_rad_s: float = math.radians(120.0)
    yaw_p: float = 2.0
    drag_per_s: float = 0.25
    climb_p: float = 3.0
    accel_z_max_mss: float = 2.5


@dataclass(frozen=True)
class VehicleState:
    """True state. ``rates_rad_s`` are Euler-angle rates (roll, pitch, yaw), close to body rates
    at the small tilts of a landing."""

    t_ns: int
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    attitude_rad: FloatArray  # roll, pitch, yaw
    rates_rad_s: FloatArray
    accel_ned_mss: FloatArray  # kinematic acceleration of the last step
    landed: bool = False

    @property
    def altitude_m(self) -> float:
        return -float(self.position_ned_m[2])

    def r_ned_body(self) -> FloatArray:
        r, p, y = (float(a) for a in self.attitude_rad)
        return r_ned_body(r, p, y)


def initial_state(position_ned_m: FloatArray, yaw_rad: float = 0.0, t_ns: int = 0) -> VehicleState:
    z3 = np.zeros(3)
    return VehicleState(
        t_ns,
        np.asarray(position_ned_m, dtype=np.float64).copy(),
        z3.copy(),
        np.array([0.0, 0.0, yaw_rad]),
        z3.copy(),
        z3.copy(),
    )


@dataclass(frozen=True)
class AttitudeCommand:
    """What the position controller asks for: lean angles, heading and climb rate (NED: positive
    ``climb_rate_m_s`` is up)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    climb_rate_m_s: float


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def step(
    s: VehicleState, cmd: AttitudeCommand, wind_ned_m_s: FloatArray, dt_s: float, p: AirframeParams
) -> VehicleState:
    """Advance the vehicle by ``dt_s`` (semi-implicit Euler: rates, then angles, then velocity,
    then position). On the ground the vehicle stays put: it has landed."""
    if s.landed:
        return replace(s, t_ns=s.t_ns + round(dt_s * 1e9))
    lim = p.angle_max_rad
    want = np.array(
        [min(max(cmd.roll_rad, -lim), lim), min(max(cmd.pitch_rad, -lim), lim), cmd.yaw_rad], dtype=np.float64
    )
    err = want - s.attitude_rad
    err[2] = _wrap_pi(float(err[2]))
    gains = np.array([p.angle_p, p.angle_p, p.yaw_p])
    rate_cmd = np.clip(gains * err, -p.rate_max_rad_s, p.rate_max_rad_s)
    # The rate loop answers with a first-order lag: what makes tilt trail the demand.
    alpha = dt_s / (p.rate_tc_s + dt_s)
    rates = s.rates_rad_s + alpha * (rate_cmd - s.rates_rad_s)
    att = s.attitude_rad + rates * dt_s
    att[2] = _wrap_pi(float(att[2]))
    r_nb = r_ned_body(float(att[0]), float(att[1]), float(att[2]))
    # Thrust sized to follow the climb-rate demand, along -z body.
    vz_err = -cmd.climb_rate_m_s - float(s.velocity_ned_m_s[2])
    az_want = min(max(p.climb_p * vz_err, -p.accel_z_max_mss), p.accel_z_max_mss)
    tilt_cos = max(float(r_nb[2, 2]), 0.5)
    thrust = max((GRAVITY_MSS - az_want) / tilt_cos, 0.0)
    accel = np.array([0.0, 0.0, GRAVITY_MSS]) + r_nb @ np.array([0.0, 0.0, -thrust])
    accel = accel - p.drag_per_s * (s.velocity_ned_m_s - wind_ned_m_s)
    vel = s.velocity_ned_m_s + accel * dt_s
    pos = s.position_ned_m + vel * dt_s
    landed = False
    if pos[2] >= 0.0:
        # Touchdown: the ground stops it (the landing gear's height is folded into the frame).
        pos = pos.copy()
        pos[2] = 0.0
        vel = np.zeros(3)
        landed = True
    return VehicleState(s.t_ns + round(dt_s * 1e9), pos, vel, att, rates, accel, landed)


@dataclass(frozen=True)
class WindParams:
    """Mean wind plus gusts.

    Turbulence is a first-order Gauss-Markov process per horizontal axis (standard deviation
    ``gust_sigma_m_s``, correlation time ``gust_tc_s``), the discrete gusts are 1-cosine
    pulses of up to ``gust_peak_m_s`` lasting ``gust_duration_s``, arriving at ``gusts_per_min``.
    """

    mean_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tc_s: float = 2.0
    gust_peak_m_s: float = 0.0
    gust_duration_s: float = 2.0
    gusts_per_min: float = 0.0


@dataclass(frozen=True)
class WindState:
    turbulence_m_s: FloatArray
    gust_dir: FloatArray  # unit vector of the current discrete gust (NED)
    gust_peak_m_s: float
    gust_age_s: float  # < 0: no gust in progress

    def velocity_ned_m_s(self, p: WindParams) -> FloatArray:
        v = np.asarray(p.mean_ned_m_s, dtype=np.float64) + self.turbulence_m_s
        if 0.0 <= self.gust_age_s < p.gust_duration_s:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * self.gust_age_s / p.gust_duration_s))
            v = v + self.gust_dir * self.gust_peak_m_s * shape
        return np.asarray(v, dtype=np.float64)


def calm_wind() -> WindState:
    return WindState(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, -1.0)


def wind_step(w: WindState, p: WindParams, dt_s: float, rng: np.random.Generator) -> WindState:
    turb = w.turbulence_m_s
    if p.gust_sigma_m_s > 0:
        a = math.exp(-dt_s / p.gust_tc_s)
        noise = rng.normal(0.0, p.gust_sigma_m_s * math.sqrt(1.0 - a * a), 3)
        noise[2] *= 0.3  # vertical turbulence is weaker near the ground
        turb = a * turb + noise
    age, peak, gdir = w.gust_age_s, w.gust_peak_m_s, w.gust_dir
    if age >= 0.0:
        age += dt_s
        if age >= p.gust_duration_s:
            age = -1.0
    elif p.gusts_per_min > 0 and rng.random() < p.gusts_per_min / 60.0 * dt_s:
        heading = rng.uniform(0.0, 2.0 * math.pi)
        mean = np.asarray(p.mean_ned_m_s[:2], dtype=np.float64)
        if np.linalg.norm(mean) > 0.1:
            # Gusts mostly blow the way the wind does.
            heading = math.atan2(mean[1], mean[0]) + rng.normal(0.0, 0.5)
        gdir = np.array([math.cos(heading), math.sin(heading), 0.0])
        peak = p.gust_peak_m_s * rng.uniform(0.5, 1.0)
        age = 0.0
    return WindState(np.asarray(turb, dtype=np.float64), gdir, peak, age)
