"""The simulated autopilot's horizontal position controller (after ArduPilot's AC_PosControl:
a square-root controller on position, PI on velocity, acceleration to lean angles).

Frames: local NED, metres; lean angles are aerospace roll/pitch for the current heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landing_target.sim.vehicle import GRAVITY_MSS, AttitudeCommand, VehicleState
from landing_target.types import FloatArray


@dataclass(frozen=True)
class PosControlParams:
    pos_p: float = 1.0  # PSC_POSXY_P
    vel_p: float = 2.0  # PSC_VELXY_P
    vel_i: float = 1.0  # PSC_VELXY_I
    vel_imax_mss: float = 2.0
    accel_max_mss: float = 2.5  # horizontal acceleration limit (WPNAV_ACCEL / PSC_ACC_XY)
    speed_max_m_s: float = 5.0  # WPNAV_SPEED
    angle_max_rad: float = math.radians(30.0)


def sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot's square-root controller: linear near zero, constant deceleration further out."""
    if accel_max <= 0 or p <= 0:
        return error * p
    linear = accel_max / (p * p)
    if abs(error) <= linear:
        return error * p
    return math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - linear / 2.0)), error)


def sqrt_controller_vec(error: FloatArray, p: float, accel_max: float) -> FloatArray:
    n = float(np.linalg.norm(error))
    if n < 1e-9:
        return np.zeros_like(error)
    return np.asarray(error / n * sqrt_controller(n, p, accel_max), dtype=np.float64)


class PositionController:
    """Holds the velocity integrator (the one piece of state: it learns the wind)."""

    def __init__(self, params: PosControlParams) -> None:
        self.p = params
        self._integ = np.zeros(2)

    def reset(self) -> None:
        self._integ = np.zeros(2)

    def update(
        self,
        state: VehicleState,
        target_ne_m: FloatArray,
        target_vel_ne_m_s: FloatArray,
        climb_rate_m_s: float,
        yaw_rad: float,
        dt_s: float,
        speed_max_m_s: float | None = None,
    ) -> AttitudeCommand:
        p = self.p
        vmax = p.speed_max_m_s if speed_max_m_s is None else speed_max_m_s
        err = np.asarray(target_ne_m, dtype=np.float64) - state.position_ned_m[:2]
        vel_des = sqrt_controller_vec(err, p.pos_p, p.accel_max_mss)
        sp = float(np.linalg.norm(vel_des))
        if sp > vmax:
            vel_des = vel_des * (vmax / sp)
        vel_des = vel_des + np.asarray(target_vel_ne_m_s, dtype=np.float64)
        verr = vel_des - state.velocity_ned_m_s[:2]
        self._integ = np.clip(self._integ + p.vel_i * verr * dt_s, -p.vel_imax_mss, p.vel_imax_mss)
        accel = p.vel_p * verr + self._integ
        amax = min(p.accel_max_mss * 2.0, GRAVITY_MSS * math.tan(p.angle_max_rad))
        an = float(np.linalg.norm(accel))
        if an > amax:
            accel = accel * (amax / an)
        return lean_angles(accel, climb_rate_m_s, yaw_rad)


def lean_angles(accel_ne_mss: FloatArray, climb_rate_m_s: float, yaw_rad: float) -> AttitudeCommand:
    """Lean angles that give this horizontal acceleration at this heading (ArduPilot's
    accel_to_lean_angles)."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = cy * float(accel_ne_mss[0]) + sy * float(accel_ne_mss[1])
    a_right = -sy * float(accel_ne_mss[0]) + cy * float(accel_ne_mss[1])
    pitch = math.atan(-a_fwd / GRAVITY_MSS)
    roll = math.atan(a_right * math.cos(pitch) / GRAVITY_MSS)
    return AttitudeCommand(roll, pitch, yaw_rad, climb_rate_m_s)
