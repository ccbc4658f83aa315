"""The simulated autopilot's horizontal position controller, after ArduPilot's AC_PosControl.

Two stages, as ArduCopter runs them every loop:

* a *desired trajectory* (position, velocity, acceleration) shaped toward what the flight mode
  asks for: ``input_pos_vel`` (LAND with a precision-landing target, AUTO, retries) moves it
  toward a position with a velocity feed-forward, ``input_vel`` (LAND without a target) brings
  its velocity to a demand. The shaping is a square-root controller on position (gain
  ``0.5 jerk / accel``, limited to half the acceleration), one on velocity (gain
  ``jerk / accel``) and a jerk limit on the acceleration: a target that jumps or shakes is
  followed along a path the vehicle can fly, not at once (AP_Math control.cpp);
* the *controller* that flies the vehicle along it: square-root P on the position error plus
  the desired velocity, the velocity PID (AC_PID_2D) plus the desired acceleration, limited by
  the lean angle, to lean angles.

Frames: local NED, metres; lean angles are aerospace roll/pitch for the current heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from landing_target.sim.vehicle import GRAVITY_MSS, AttitudeCommand, VehicleState
from landing_target.types import FloatArray

# shape_vel_accel_xy keeps this much of the acceleration limit for turning (a corner flown with
# no overshoot).
_CORNER_ACCEL_RATIO = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class PosControlParams:
    """ArduCopter's horizontal position-controller defaults (AC_PosControl), in SI units.

    The velocity stage is AC_PID_2D: the velocity error is low-passed at ``vel_filt_e_hz``
    (PSC_VELXY_FLTE), its derivative at ``vel_filt_d_hz`` (PSC_VELXY_FLTD); the integrator is
    bounded by ``vel_imax_mss`` (PSC_VELXY_IMAX, 1000 cm/s/s) and does not grow while the
    demanded acceleration is at its limit. ``accel_max_mss`` and ``speed_max_m_s`` are what
    LAND gives the trajectory shaping (WPNAV_ACCEL 250 cm/s/s, WPNAV_SPEED 1000 cm/s), and the
    position P's correction limit; ``jerk_max_msss`` is PSC_JERK_XY.
    """

    pos_p: float = 1.0  # PSC_POSXY_P (1/s)
    vel_p: float = 2.0  # PSC_VELXY_P (1/s)
    vel_i: float = 1.0  # PSC_VELXY_I (1/s^2)
    vel_d_s: float = 0.5  # PSC_VELXY_D (s)
    vel_imax_mss: float = 10.0  # PSC_VELXY_IMAX
    vel_filt_e_hz: float = 5.0  # PSC_VELXY_FLTE
    vel_filt_d_hz: float = 5.0  # PSC_VELXY_FLTD
    accel_max_mss: float = 2.5  # WPNAV_ACCEL
    jerk_max_msss: float = 5.0  # PSC_JERK_XY
    speed_max_m_s: float = 10.0  # WPNAV_SPEED
    angle_max_rad: float = math.radians(30.0)  # ANGLE_MAX: bounds the output acceleration


def sqrt_controller(error: float, p: float, accel_max: float, dt_s: float = 0.0) -> float:
    """ArduPilot's square-root controller: linear near zero, constant deceleration further out;
    with ``dt_s``, never more than closes the error in one step."""
    if accel_max <= 0:
        rate = error * p
    elif p <= 0:
        rate = math.copysign(math.sqrt(2.0 * accel_max * abs(error)), error)
    else:
        linear = accel_max / (p * p)
        if abs(error) <= linear:
            rate = error * p
        else:
            rate = math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - linear / 2.0)), error)
    if dt_s > 0:
        rate = min(max(rate, -abs(error) / dt_s), abs(error) / dt_s)
    return rate


def sqrt_controller_vec(error: FloatArray, p: float, accel_max: float, dt_s: float = 0.0) -> FloatArray:
    n = float(np.linalg.norm(error))
    if n < 1e-12:
        return np.zeros_like(error)
    return np.asarray(error * (sqrt_controller(n, p, accel_max, dt_s) / n), dtype=np.float64)


def _limit_length(v: FloatArray, limit: float) -> FloatArray:
    n = float(np.linalg.norm(v))
    if limit > 0 and n > limit:
        return np.asarray(v * (limit / n), dtype=np.float64)
    return v


def shape_accel_xy(accel_in: FloatArray, accel: FloatArray, jerk_max: float, dt_s: float) -> FloatArray:
    """The acceleration moved toward ``accel_in`` by at most ``jerk_max * dt_s``."""
    return np.asarray(accel + _limit_length(accel_in - accel, jerk_max * dt_s), dtype=np.float64)


def shape_vel_accel_xy(
    vel_in: FloatArray,
    accel_in: FloatArray,
    vel: FloatArray,
    accel: FloatArray,
    accel_max: float,
    jerk_max: float,
    dt_s: float,
    limit_total: bool = False,
) -> FloatArray:
    """The next desired acceleration taking the velocity ``vel`` toward ``vel_in`` (plus the
    feed-forward ``accel_in``) within ``accel_max`` and ``jerk_max``."""
    accel_target = sqrt_controller_vec(vel_in - vel, jerk_max / accel_max, jerk_max, dt_s)
    speed_in = float(np.linalg.norm(vel_in))
    if speed_in < 1e-12:
        accel_target = _limit_length(accel_target, accel_max)
    else:
        # Along the demanded velocity the acceleration may use what turning leaves of the limit.
        unit = vel_in / speed_in
        along = float(unit @ accel_target)
        cross = accel_target - unit * along
        if along * along <= float(cross @ cross):
            accel_target = _limit_length(accel_target, accel_max)
        else:
            cross = _limit_length(cross, _CORNER_ACCEL_RATIO * accel_max)
            along_max = math.sqrt(max(accel_max**2 - float(cross @ cross), 0.0))
            accel_target = cross + unit * min(max(along, -along_max), along_max)
    accel_target = accel_target + accel_in
    if limit_total:
        accel_target = _limit_length(accel_target, accel_max)
    return shape_accel_xy(accel_target, accel, jerk_max, dt_s)


def shape_pos_vel_accel_xy(
    pos_in: FloatArray,
    vel_in: FloatArray,
    accel_in: FloatArray,
    pos: FloatArray,
    vel: FloatArray,
    accel: FloatArray,
    vel_max: float,
    accel_max: float,
    jerk_max: float,
    dt_s: float,
    limit_total: bool = False,
) -> FloatArray:
    """The next desired acceleration taking ``pos`` to ``pos_in`` (moving at ``vel_in``): the
    position error asks for a velocity (within half the acceleration limit, so there is room left
    to follow the target's own motion), the velocity error for an acceleration."""
    vel_target = sqrt_controller_vec(pos_in - pos, 0.5 * jerk_max / accel_max, 0.5 * accel_max, dt_s)
    vel_target = _limit_length(vel_target, vel_max) + vel_in
    if limit_total:
        vel_target = _limit_length(vel_target, vel_max)
    return shape_vel_accel_xy(vel_target, accel_in, vel, accel, accel_max, jerk_max, dt_s, limit_total)


def update_pos_vel_accel_xy(
    pos: FloatArray,
    vel: FloatArray,
    accel: FloatArray,
    dt_s: float,
    limit: FloatArray,
    pos_error: FloatArray,
    vel_error: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Advance a desired position and velocity by one step of ``accel``; while the controller's
    output is saturated along ``limit`` and already behind in that direction, the trajectory
    waits for the vehicle instead of running away from it."""
    dpos = vel * dt_s + accel * (0.5 * dt_s * dt_s)
    dvel = accel * dt_s
    if np.any(limit):
        if float(dpos @ limit) > 0 and float(pos_error @ limit) > 0:
            dpos = np.zeros(2)
        if float(dvel @ limit) > 0 and float(vel_error @ limit) > 0 and float(vel @ limit) >= 0:
            dvel = np.zeros(2)
    return np.asarray(pos + dpos, dtype=np.float64), np.asarray(vel + dvel, dtype=np.float64)


def limit_accel_xy(vel: FloatArray, accel: FloatArray, accel_max: float) -> tuple[FloatArray, bool]:
    """Bound the acceleration, giving up the part along the velocity first (so a turn is still
    flown while braking or speeding up is cut)."""
    if accel_max <= 0 or float(accel @ accel) <= accel_max * accel_max:
        return accel, False
    speed = float(np.linalg.norm(vel))
    if speed < 1e-12:
        return _limit_length(accel, accel_max), True
    unit = vel / speed
    along = float(unit @ accel)
    cross = accel - unit * along
    if float(np.linalg.norm(cross)) > accel_max:
        return _limit_length(cross, accel_max), True
    along_max = math.sqrt(max(accel_max**2 - float(cross @ cross), 0.0))
    return np.asarray(cross + unit * min(max(along, -along_max), along_max), dtype=np.float64), True


def kinematic_limit(direction: FloatArray, max_xy: float, max_up: float, max_down: float) -> float:
    """The fastest speed along a NED direction within the horizontal and vertical limits."""
    n = float(np.linalg.norm(direction))
    if n < 1e-12 or max_xy <= 0 or max_up <= 0 or max_down <= 0:
        return 0.0
    d = direction / n
    xy = math.hypot(float(d[0]), float(d[1]))
    z = float(d[2])
    limits = [max_xy / xy] if xy > 1e-9 else []
    if abs(z) > 1e-9:
        limits.append((max_down if z > 0 else max_up) / abs(z))
    return min(limits)


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """The first-order filter step ArduPilot's AC_PID uses (1 when the filter is off)."""
    if cutoff_hz <= 0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


class PositionController:
    """The desired trajectory and the controller that flies it. Holds the trajectory's state and
    the velocity PID's (the filtered error, its filtered derivative and the integrator, which is
    what learns the wind)."""

    def __init__(self, params: PosControlParams) -> None:
        self.p = params
        self.reset()

    def reset(self) -> None:
        self._integ = np.zeros(2)
        self._err = np.zeros(2)
        self._deriv = np.zeros(2)
        self._fresh = True
        self._limit = np.zeros(2)
        self._pos_err = np.zeros(2)
        self.pos_desired_ne_m: FloatArray | None = None
        self.vel_desired_ne_m_s = np.zeros(2)
        self.accel_desired_ne_mss = np.zeros(2)

    def init(self, state: VehicleState) -> None:
        """Start the trajectory where the vehicle is, at its velocity, with no acceleration, and
        the integrator at the acceleration its lean gives (AC_PosControl::init_NE_controller)."""
        self.reset()
        self.pos_desired_ne_m = state.position_ned_m[:2].copy()
        self.vel_desired_ne_m_s = state.velocity_ned_m_s[:2].copy()
        self._integ = _limit_length(lean_to_accel(state), GRAVITY_MSS * math.tan(self.p.angle_max_rad))

    @property
    def integrator_mss(self) -> FloatArray:
        """The velocity integrator (m/s/s): in steady wind, the acceleration that holds against it."""
        return self._integ.copy()

    def _advance(self, state: VehicleState, dt_s: float) -> FloatArray:
        if self.pos_desired_ne_m is None:
            self.init(state)
        assert self.pos_desired_ne_m is not None
        self.pos_desired_ne_m, self.vel_desired_ne_m_s = update_pos_vel_accel_xy(
            self.pos_desired_ne_m,
            self.vel_desired_ne_m_s,
            self.accel_desired_ne_mss,
            dt_s,
            self._limit,
            self._pos_err,
            self._err,
        )
        return self.pos_desired_ne_m

    def input_pos_vel(
        self,
        state: VehicleState,
        target_ne_m: FloatArray,
        target_vel_ne_m_s: FloatArray,
        dt_s: float,
        speed_max_m_s: float | None = None,
    ) -> None:
        """Shape the trajectory toward a position moving at a velocity (input_pos_vel_accel_NE)."""
        pos = self._advance(state, dt_s)
        p = self.p
        self.accel_desired_ne_mss = shape_pos_vel_accel_xy(
            np.asarray(target_ne_m, dtype=np.float64),
            np.asarray(target_vel_ne_m_s, dtype=np.float64),
            np.zeros(2),
            pos,
            self.vel_desired_ne_m_s,
            self.accel_desired_ne_mss,
            p.speed_max_m_s if speed_max_m_s is None else speed_max_m_s,
            p.accel_max_mss,
            p.jerk_max_msss,
            dt_s,
        )

    def input_vel(self, state: VehicleState, vel_ne_m_s: FloatArray, dt_s: float) -> None:
        """Shape the trajectory's velocity toward a demand (input_vel_accel_NE); with zero, the
        trajectory stops where it can and the vehicle holds there."""
        self._advance(state, dt_s)
        p = self.p
        self.accel_desired_ne_mss = shape_vel_accel_xy(
            np.asarray(vel_ne_m_s, dtype=np.float64),
            np.zeros(2),
            self.vel_desired_ne_m_s,
            self.accel_desired_ne_mss,
            p.accel_max_mss,
            p.jerk_max_msss,
            dt_s,
        )

    def run(self, state: VehicleState, climb_rate_m_s: float, yaw_rad: float, dt_s: float) -> AttitudeCommand:
        """Fly the desired trajectory (update_NE_controller)."""
        p = self.p
        if self.pos_desired_ne_m is None:
            self.init(state)
        assert self.pos_desired_ne_m is not None
        self._pos_err = self.pos_desired_ne_m - state.position_ned_m[:2]
        vel_target = sqrt_controller_vec(self._pos_err, p.pos_p, p.accel_max_mss) + self.vel_desired_ne_m_s
        accel = self._velocity_pid(vel_target - state.velocity_ned_m_s[:2], dt_s) + self.accel_desired_ne_mss
        accel, limited = limit_accel_xy(self.vel_desired_ne_m_s, accel, GRAVITY_MSS * math.tan(p.angle_max_rad))
        # Remembered for the next step's integrator and trajectory (AC_PosControl's limit vector).
        self._limit = accel.copy() if limited else np.zeros(2)
        return lean_angles(accel, climb_rate_m_s, yaw_rad)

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
        """Shape toward a position and fly there, in one step."""
        self.input_pos_vel(state, target_ne_m, target_vel_ne_m_s, dt_s, speed_max_m_s)
        return self.run(state, climb_rate_m_s, yaw_rad, dt_s)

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
        if float(np.dot(delta, self._limit)) <= 0.0:
            self._integ = _limit_length(self._integ + delta, p.vel_imax_mss)
        return np.asarray(p.vel_p * self._err + self._integ + p.vel_d_s * self._deriv, dtype=np.float64)


def lean_to_accel(state: VehicleState) -> FloatArray:
    """The horizontal acceleration (NE) the vehicle's lean gives: lean_angles' inverse."""
    roll, pitch, yaw = (float(a) for a in state.attitude_rad)
    a_fwd = -GRAVITY_MSS * math.tan(pitch)
    a_right = GRAVITY_MSS * math.tan(roll) / max(math.cos(pitch), 1e-6)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([cy * a_fwd - sy * a_right, sy * a_fwd + cy * a_right])


def lean_angles(accel_ne_mss: FloatArray, climb_rate_m_s: float, yaw_rad: float) -> AttitudeCommand:
    """Lean angles that give this horizontal acceleration at this heading (ArduPilot's
    accel_to_lean_angles)."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = cy * float(accel_ne_mss[0]) + sy * float(accel_ne_mss[1])
    a_right = -sy * float(accel_ne_mss[0]) + cy * float(accel_ne_mss[1])
    pitch = math.atan(-a_fwd / GRAVITY_MSS)
    roll = math.atan(a_right * math.cos(pitch) / GRAVITY_MSS)
    return AttitudeCommand(roll, pitch, yaw_rad, climb_rate_m_s)
