"""The simulated autopilot's horizontal position controller (after ArduPilot's AC_PosControl:
a square-root controller on position, PID on velocity, acceleration to lean angles).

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
    """ArduCopter's horizontal position-controller defaults (AC_PosControl), in SI units.

    The velocity stage is AC_PID_2D: the velocity error is low-passed at ``vel_filt_e_hz``
    (PSC_VELXY_FLTE), its derivative at ``vel_filt_d_hz`` (PSC_VELXY_FLTD); the integrator is
    bounded by ``vel_imax_mss`` (PSC_VELXY_IMAX, 1000 cm/s/s) and does not grow while the
    demanded acceleration is at its limit.
    """

    pos_p: float = 1.0  # PSC_POSXY_P (1/s)
    vel_p: float = 2.0  # PSC_VELXY_P (1/s)
    vel_i: float = 1.0  # PSC_VELXY_I (1/s^2)
    vel_d_s: float = 0.5  # PSC_VELXY_D (s)
    vel_imax_mss: float = 10.0  # PSC_VELXY_IMAX
    vel_filt_e_hz: float = 5.0  # PSC_VELXY_FLTE
    vel_filt_d_hz: float = 5.0  # PSC_VELXY_FLTD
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


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """The first-order filter step ArduPilot's AC_PID uses (1 when the filter is off)."""
    if cutoff_hz <= 0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


class PositionController:
    """Position to lean angles. Holds the velocity PID's state: the filtered error, its
    filtered derivative and the integrator (what learns the wind)."""

    def __init__(self, params: PosControlParams) -> None:
        self.p = params
        self.reset()

    def reset(self) -> None:
        self._integ = np.zeros(2)
        self._err = np.zeros(2)
        self._deriv = np.zeros(2)
        self._fresh = True
        self._limit_dir = np.zeros(2)

    @property
    def integrator_mss(self) -> FloatArray:
        """The velocity integrator (m/s/s): in steady wind, the acceleration that holds against it."""
        return self._integ.copy()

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
        accel = self._velocity_pid(vel_des - state.velocity_ned_m_s[:2], dt_s)
        amax = min(p.accel_max_mss * 2.0, GRAVITY_MSS * math.tan(p.angle_max_rad))
        an = float(np.linalg.norm(accel))
        self._limit_dir = np.zeros(2)
        if an > amax:
            accel = accel * (amax / an)
            # Remembered for the next step's integrator (AC_PosControl's limit vector).
            self._limit_dir = accel / amax
        return lean_angles(accel, climb_rate_m_s, yaw_rad)

    def _velocity_pid(self, verr: FloatArray, dt_s: float) -> FloatArray:
        """AC_PID_2D.update_all: P and D on the filtered error, integrator of the filtered
        error that may only shrink in the direction the acceleration is saturated."""
        p = self.p
        if self._fresh:
            # Engaging: no derivative kick from the jump to the first error.
            self._err = verr.copy()
            self._deriv = np.zeros(2)
            self._fresh = False
        else:
            last = self._err
            self._err = last + (verr - last) * _lowpass_alpha(p.vel_filt_e_hz, dt_s)
            d = (self._err - last) / dt_s
            self._deriv = self._deriv + (d - self._deriv) * _lowpass_alpha(p.vel_filt_d_hz, dt_s)
        delta = self._err * p.vel_i * dt_s
        if float(np.dot(delta, self._limit_dir)) <= 0.0:
            integ = self._integ + delta
            n = float(np.linalg.norm(integ))
            if n > p.vel_imax_mss:
                integ = integ * (p.vel_imax_mss / n)
            self._integ = integ
        return np.asarray(p.vel_p * self._err + self._integ + p.vel_d_s * self._deriv, dtype=np.float64)


def lean_angles(accel_ne_mss: FloatArray, climb_rate_m_s: float, yaw_rad: float) -> AttitudeCommand:
    """Lean angles that give this horizontal acceleration at this heading (ArduPilot's
    accel_to_lean_angles)."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = cy * float(accel_ne_mss[0]) + sy * float(accel_ne_mss[1])
    a_right = -sy * float(accel_ne_mss[0]) + cy * float(accel_ne_mss[1])
    pitch = math.atan(-a_fwd / GRAVITY_MSS)
    roll = math.atan(a_right * math.cos(pitch) / GRAVITY_MSS)
    return AttitudeCommand(roll, pitch, yaw_rad, climb_rate_m_s)
