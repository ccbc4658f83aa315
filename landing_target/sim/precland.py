"""A simulated autopilot that lands on LANDING_TARGET the way ArduCopter does.

Modelled on ArduPilot's libraries/AC_PrecLand (AC_PrecLand.cpp, AC_PrecLand_MAVLink.cpp,
PosVelEKF.cpp, AC_PrecLand_StateMachine.cpp) and ArduCopter's land logic (mode.cpp:
land_run_vertical_control, land_run_horizontal_control, precland_run), re-written here from
reading them:

* the MAVLink backend turns each message into a unit line of sight in body FRD (angle form:
  ``(-tan(angle_y), tan(angle_x), 1)``; position form: ``(x, y, z) / distance``), valid for 1 s;
* every loop the vehicle's delta velocity and attitude go into a ring buffer of
  ``round(PLND_LAG * loop rate)`` entries; a measurement is rotated into NED with the attitude
  of the buffer's oldest entry and fused (two 1-D position/velocity Kalman filters, driven by
  the vehicle's delta velocity, with the NIS outlier test) on that delayed horizon, then
  predicted forward through the buffer. This is the only lag compensation: a PLND_LAG shorter
  than the real delay rotates the measurement by the wrong attitude;
* the target is "acquired" 2 s after it is first seen ("PrecLand: Target Found", then
  "PrecLand: Init Complete") and "lost" 2 s after the last fused measurement;
* LAND: hold over the target while more than PLND_XY_DIST_MAX away, else descend
  (WPNAV_SPEED_DN above LAND_ALT_LOW, LAND_SPEED below, slower over the last 2 m when off the
  target); when the target is lost: keep descending PLND_TIMEOUT s, then retry (PLND_STRICT,
  PLND_RET_MAX, PLND_RET_BEHAVE), climbing 1.5 m above where it was last seen;
* the target position (and a moving target's velocity) goes to the position controller as
  land_run_horizontal_control gives it: into the jerk-limited trajectory of
  :class:`~landing_target.sim.control.PositionController`, not as the controller's setpoint.

Frames: local NED (metres), origin at the pad's starting point on the ground. Times are the
simulation's monotonic nanoseconds; ArduPilot's millisecond arithmetic is kept where it matters.
What is left out: the EKF's position and velocity errors (known exactly here; the attitude
estimate carries a fixed per-flight error, ``ahrs_error_rad``),
IMU offsets, PLND_LAND_OFS_*, pilot repositioning and yaw alignment to the target.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from landing_target.sim.control import PosControlParams, PositionController, kinematic_limit, sqrt_controller
from landing_target.sim.vehicle import AttitudeCommand, VehicleState
from landing_target.synth.descent import r_ned_body
from landing_target.types import FloatArray

MAV_FRAME_LOCAL_FRD = 20
MAV_FRAME_BODY_FRD = 12

EKF_INIT_TIME_MS = 2000
EKF_INIT_SENSOR_MIN_UPDATE_MS = 500
LANDING_TARGET_TIMEOUT_MS = 2000
LANDING_TARGET_LOST_TIMEOUT_MS = 180000
LANDING_TARGET_LOST_DIST_THRESH_M = 30.0
LOS_MEAS_MAX_AGE_MS = 1000
RETRY_MAX_POS_ERROR_M = 0.75
RETRY_OFFSET_ALT_M = 1.5
FAILSAFE_INIT_TIMEOUT_MS = 7000
PLND_OPTION_MOVING_TARGET = 1


@dataclass(frozen=True)
class PrecLandParams:
    """The PLND_* parameters (SI units) and the copter LAND parameters they work with."""

    lag_s: float = 0.02  # PLND_LAG, constrained to [0.02, 0.25] as ArduPilot does
    accel_noise: float = 2.5  # PLND_ACC_P_NSE
    xy_dist_max_m: float = 2.5  # PLND_XY_DIST_MAX
    strict: int = 1  # PLND_STRICT: 0 land vertically, 1 retry, 2 hover
    retry_max: int = 4  # PLND_RET_MAX
    retry_timeout_s: float = 4.0  # PLND_TIMEOUT
    retry_behave: int = 0  # PLND_RET_BEHAVE: 0 last vehicle position, 1 last target position
    alt_min_m: float = 0.75  # PLND_ALT_MIN
    alt_max_m: float = 8.0  # PLND_ALT_MAX
    options: int = 0  # PLND_OPTIONS (bit 0: moving target)
    yaw_align_rad: float = 0.0  # PLND_YAW_ALIGN
    cam_pos_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # PLND_CAM_POS_*
    land_speed_m_s: float = 0.5  # LAND_SPEED
    land_speed_high_m_s: float = 1.5  # LAND_SPEED_HIGH (0 in ArduPilot means WPNAV_SPEED_DN: 1.5)
    land_alt_low_m: float = 10.0  # LAND_ALT_LOW
    pos_z_p: float = 1.0  # PSC_POSZ_P
    accel_z_mss: float = 2.5  # PSC_ACCZ max


@dataclass(frozen=True)
class TargetMessage:
    """The LANDING_TARGET fields the MAVLink backend reads (from a decoded message)."""

    angle_x_rad: float
    angle_y_rad: float
    distance_m: float
    frame: int
    position_valid: int = 0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0

    @staticmethod
    def from_message(msg: object) -> TargetMessage:
        """From a pymavlink LANDING_TARGET (MAVLink 1 messages lack the extension fields)."""
        return TargetMessage(
            float(getattr(msg, "angle_x")),  # noqa: B009 - pymavlink messages are untyped
            float(getattr(msg, "angle_y")),  # noqa: B009
            float(getattr(msg, "distance")),  # noqa: B009
            int(getattr(msg, "frame")),  # noqa: B009
            int(getattr(msg, "position_valid", 0) or 0),
            float(getattr(msg, "x", 0.0) or 0.0),
            float(getattr(msg, "y", 0.0) or 0.0),
            float(getattr(msg, "z", 0.0) or 0.0),
        )


class PosVelEKF:
    """One axis of the target filter: state (position, velocity), covariance (P00, P01, P11)."""

    def __init__(self) -> None:
        self.x = np.zeros(2)
        self.p = np.zeros(3)

    def init(self, pos: float, pos_var: float, vel: float, vel_var: float) -> None:
        self.x = np.array([pos, vel])
        self.p = np.array([pos_var, 0.0, vel_var])

    def predict(self, dt: float, dvel: float, dvel_noise: float) -> None:
        p0, p1, p2 = self.p
        self.x = np.array([self.x[0] + dt * self.x[1], self.x[1] + dvel])
        self.p = np.array([p0 + 2.0 * dt * p1 + dt * dt * p2, p1 + dt * p2, p2 + dvel_noise * dvel_noise])

    def pos_nis(self, pos: float, pos_var: float) -> float:
        return float((pos - self.x[0]) ** 2 / (self.p[0] + pos_var))

    def fuse_pos(self, pos: float, pos_var: float) -> None:
        p0, p1, p2 = self.p
        s = p0 + pos_var
        k0, k1 = p0 / s, p1 / s
        innov = pos - self.x[0]
        self.x = np.array([self.x[0] + k0 * innov, self.x[1] + k1 * innov])
        self.p = np.array([(1 - k0) * p0, (1 - k0) * p1, p2 - k1 * p1])


@dataclass(frozen=True)
class InertialFrame:
    """One loop's entry in the lag buffer."""

    t_ms: int
    dt_s: float
    delta_vel_ned_m_s: FloatArray
    r_ned_body: FloatArray
    vel_ned_m_s: FloatArray


class TargetState(Enum):
    NEVER_SEEN = "never seen"
    OUT_OF_RANGE = "out of range"
    RECENTLY_LOST = "recently lost"
    FOUND = "found"


@dataclass
class StatusLog:
    """STATUSTEXTs the real autopilot would send, with the simulated time they were sent."""

    entries: list[tuple[float, str]] = field(default_factory=list)

    def send(self, t_ms: int, text: str) -> None:
        self.entries.append((t_ms / 1000.0, text))

    def first(self, text: str) -> float | None:
        return next((t for t, s in self.entries if s == text), None)


class PrecLand:
    """AC_PrecLand with the MAVLink backend and the Kalman-filter estimator."""

    def __init__(self, params: PrecLandParams, loop_rate_hz: float, status: StatusLog) -> None:
        self.p = params
        self.status = status
        lag = min(max(params.lag_s, 0.02), 0.25)
        self._history: deque[InertialFrame] = deque(maxlen=max(round(lag * loop_rate_hz), 1))
        self._ekf = (PosVelEKF(), PosVelEKF())
        self._cam = np.asarray(params.cam_pos_frd_m, dtype=np.float64)
        # backend
        self._los_body = np.zeros(3)
        self._los_frame = MAV_FRAME_BODY_FRD
        self._distance_m = 0.0
        self._los_time_ms = 0
        self._have_los = False
        self._wrong_frame_sent = False
        # estimator
        self._last_used_los_ms = -1
        self._estimator_initialized = False
        self._acquired = False
        self._last_update_ms = -(10**9)
        self._estimator_init_ms = 0
        self._outliers = 0
        self.meas_rel_ned_m = np.zeros(3)
        self.rel_ne_m = np.zeros(2)  # target relative to the vehicle, now (output)
        self.rel_vel_ne_m_s = np.zeros(2)
        self.last_target_ned_m = np.zeros(3)  # x, y: target; z: vehicle down when last seen
        self.last_vehicle_ned_m = np.zeros(3)
        self.last_valid_target_ms = -(10**9)
        self.state = TargetState.NEVER_SEEN
        self.now_ms = 0
        self._pos_ned = np.zeros(3)
        self._vel_ned = np.zeros(3)
        self.measurements_fused = 0

    # --- MAVLink backend -------------------------------------------------------------------
    def handle_msg(self, m: TargetMessage, t_ms: int) -> None:
        if m.frame not in (MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_FRD):
            if not self._wrong_frame_sent:
                self._wrong_frame_sent = True
                self.status.send(t_ms, "Plnd: Frame not supported ")
            return
        self._distance_m = m.distance_m
        if m.position_valid == 1:
            if m.distance_m <= 0:
                return
            los = np.array([m.x_m, m.y_m, m.z_m]) / m.distance_m
        else:
            los = np.array([-math.tan(m.angle_y_rad), math.tan(m.angle_x_rad), 1.0])
            los /= np.linalg.norm(los)
        self._los_body, self._los_frame = los, m.frame
        self._los_time_ms = t_ms
        self._have_los = True

    # --- AC_PrecLand -----------------------------------------------------------------------
    def target_acquired(self) -> bool:
        if self.now_ms - self._last_update_ms > LANDING_TARGET_TIMEOUT_MS:
            if self._acquired:
                self.status.send(self.now_ms, "PrecLand: Target Lost")
            self._estimator_initialized = False
            self._acquired = False
        return self._acquired

    def target_position_ne_m(self) -> FloatArray | None:
        if not self.target_acquired():
            return None
        return np.asarray(self._pos_ned[:2] + self.rel_ne_m, dtype=np.float64)

    def target_velocity_ne_m_s(self) -> FloatArray:
        if not (self.p.options & PLND_OPTION_MOVING_TARGET) or not self.target_acquired():
            return np.zeros(2)
        return np.asarray(self.rel_vel_ne_m_s + self._vel_ned[:2], dtype=np.float64)

    def update(
        self,
        now_ms: int,
        frame: InertialFrame,
        pos_ned_m: FloatArray,
        gyro_rad_s: float,
        rangefinder_m: float | None,
    ) -> None:
        self.now_ms = now_ms
        self._pos_ned, self._vel_ned = pos_ned_m, frame.vel_ned_m_s
        self._history.append(frame)
        self._have_los = self._have_los and now_ms - self._los_time_ms <= LOS_MEAS_MAX_AGE_MS
        self._run_estimator(gyro_rad_s, rangefinder_m)
        self._check_target_status(rangefinder_m)

    def _run_estimator(self, gyro_rad_s: float, rangefinder_m: float | None) -> None:
        delayed = self._history[0]
        ex, ey = self._ekf
        if self.target_acquired() or self._estimator_initialized:
            dv = delayed.delta_vel_ned_m_s
            ex.predict(delayed.dt_s, -float(dv[0]), self.p.accel_noise * delayed.dt_s)
            ey.predict(delayed.dt_s, -float(dv[1]), self.p.accel_noise * delayed.dt_s)
        if self._construct_measurement(delayed, rangefinder_m):
            m = self.meas_rel_ned_m
            var = (float(m[2]) * (0.01 + 0.01 * gyro_rad_s) + 0.02) ** 2
            if not self._estimator_initialized:
                self.status.send(self.now_ms, "PrecLand: Target Found")
                v = delayed.vel_ned_m_s
                ex.init(float(m[0]), var, -float(v[0]), 4.0)
                ey.init(float(m[1]), var, -float(v[1]), 4.0)
                self._last_update_ms = self.now_ms
                self._estimator_init_ms = self.now_ms
                self._estimator_initialized = True
                self.measurements_fused += 1
            else:
                nis = max(ex.pos_nis(float(m[0]), var), ey.pos_nis(float(m[1]), var))
                if nis < 3.0 or self._outliers >= 3:
                    self._outliers = 0
                    ex.fuse_pos(float(m[0]), var)
                    ey.fuse_pos(float(m[1]), var)
                    self._last_update_ms = self.now_ms
                    self.measurements_fused += 1
                else:
                    self._outliers += 1
        # check_ekf_init_timeout
        if not self.target_acquired() and self._estimator_initialized:
            if self.now_ms - self._last_update_ms > EKF_INIT_SENSOR_MIN_UPDATE_MS:
                self._estimator_initialized = False
                self.status.send(self.now_ms, "PrecLand: Init Failed")
            elif self.now_ms - self._estimator_init_ms > EKF_INIT_TIME_MS:
                self._acquired = True
                self.status.send(self.now_ms, "PrecLand: Init Complete")
        if self.target_acquired():
            self._output_prediction(np.array([ex.x[0], ey.x[0]]), np.array([ex.x[1], ey.x[1]]))

    def _construct_measurement(self, delayed: InertialFrame, rangefinder_m: float | None) -> bool:
        if not self._have_los or self._los_time_ms == self._last_used_los_ms:
            return False
        self._last_used_los_ms = self._los_time_ms
        los = self._los_body.copy()
        if self.p.yaw_align_rad:
            c, s = math.cos(self.p.yaw_align_rad), math.sin(self.p.yaw_align_rad)
            los = np.array([c * los[0] - s * los[1], s * los[0] + c * los[1], los[2]])
        if los[2] <= 0.0:  # not toward the approach vector (down)
            return False
        r = delayed.r_ned_body
        if self._los_frame == MAV_FRAME_BODY_FRD:
            los_ned = r @ los
        else:
            yaw = math.atan2(r[1, 0], r[0, 0])
            c, s = math.cos(yaw), math.sin(yaw)
            los_ned = np.array([c * los[0] - s * los[1], s * los[0] + c * los[1], los[2]])
        cam_ned = r @ self._cam
        if self._distance_m > 0:
            dist = self._distance_m
        elif rangefinder_m is not None and rangefinder_m > 0:
            # Only the direction is known: scale it to the rangefinder's height.
            dist = max(rangefinder_m - float(cam_ned[2]), 0.0) / max(float(los_ned[2]), 1e-3)
        else:
            return False
        self.meas_rel_ned_m = los_ned * dist + cam_ned
        self.last_target_ned_m[2] = self._pos_ned[2]
        self.last_vehicle_ned_m = self._pos_ned.copy()
        return True

    def _output_prediction(self, pos: FloatArray, vel: FloatArray) -> None:
        hist = self._history
        for i in range(1, len(hist)):
            f = hist[i]
            vel = vel - f.delta_vel_ned_m_s[:2]
            pos = pos + vel * f.dt_s
        r_now = hist[-1].r_ned_body
        cam_h = r_now @ np.array([self._cam[0], self._cam[1], 0.0])
        self.rel_ne_m = pos - cam_h[:2]
        self.rel_vel_ne_m_s = vel
        self.last_target_ned_m[:2] = self._pos_ned[:2] + self.rel_ne_m
        self.last_valid_target_ms = self.now_ms

    def _sensor_in_range(self, rangefinder_m: float | None) -> bool:
        if self.p.alt_max_m == 0 and self.p.alt_min_m == 0:
            return True
        if rangefinder_m is None:
            return False
        if self.p.alt_max_m and rangefinder_m > self.p.alt_max_m:
            return False
        return not (self.p.alt_min_m and rangefinder_m < self.p.alt_min_m)

    def _check_target_status(self, rangefinder_m: float | None) -> None:
        if self.target_acquired():
            self.state = TargetState.FOUND
            return
        if self.state in (TargetState.FOUND, TargetState.RECENTLY_LOST):
            self.state = TargetState.RECENTLY_LOST
        else:
            self.state = TargetState.NEVER_SEEN
        if not self._sensor_in_range(rangefinder_m):
            self.state = TargetState.OUT_OF_RANGE
            return
        if self.state is TargetState.RECENTLY_LOST:
            d_target = float(np.linalg.norm(self._pos_ned[:2] - self.last_target_ned_m[:2]))
            d_vehicle = float(np.linalg.norm(self._pos_ned[:2] - self.last_vehicle_ned_m[:2]))
            if (
                self.now_ms - self.last_valid_target_ms > LANDING_TARGET_LOST_TIMEOUT_MS
                or max(d_target, d_vehicle) > LANDING_TARGET_LOST_DIST_THRESH_M
            ):
                self.state = TargetState.NEVER_SEEN


class Status(Enum):
    DESCEND = "descend"
    RETRYING = "retrying"
    FAILSAFE = "failsafe"


class PrecLandStateMachine:
    """AC_PrecLand_StateMachine: what LAND does when the target is not in sight."""

    def __init__(self, precland: PrecLand) -> None:
        self.pl = precland
        self.retry_count = 0
        self._lost_action = "init"
        self._retry_state = "init"
        self._failsafe_start_ms: int | None = None

    def reset(self) -> None:
        self._lost_action = "init"
        self._retry_state = "init"
        self._failsafe_start_ms = None

    def update(self, pos_ned_m: FloatArray) -> tuple[Status, FloatArray | None]:
        st = self.pl.state
        if st is TargetState.RECENTLY_LOST:
            return self._lost_actions(pos_ned_m)
        if st is TargetState.NEVER_SEEN:
            return Status.FAILSAFE, None
        self.reset()
        return Status.DESCEND, None

    def _lost_actions(self, pos_ned_m: FloatArray) -> tuple[Status, FloatArray | None]:
        pl = self.pl
        if self._lost_action == "init":
            self._lost_action = "descend" if pl.p.strict in (1, 2) else "land_vertically"
            return Status.DESCEND, None
        if self._lost_action == "descend":
            if pl.now_ms - pl.last_valid_target_ms >= pl.p.retry_timeout_s * 1000:
                self._lost_action = "retry"
                self._retry_state = "init"
            return Status.DESCEND, None
        if self._lost_action == "retry":
            return self._retry(pos_ned_m)
        return Status.DESCEND, None

    def _retry(self, pos_ned_m: FloatArray) -> tuple[Status, FloatArray | None]:
        pl = self.pl
        if pl.p.retry_max == 0 or self.retry_count > pl.p.retry_max:
            return Status.FAILSAFE, None
        go = (pl.last_target_ned_m if pl.p.retry_behave == 1 else pl.last_vehicle_ned_m).copy()
        go[2] -= RETRY_OFFSET_ALT_M
        if self._retry_state == "init":
            self.retry_count += 1
            self._retry_state = "in_progress"
            if self.retry_count <= pl.p.retry_max:
                pl.status.send(pl.now_ms, "PrecLand: Retrying")
            return Status.RETRYING, go
        if self._retry_state == "in_progress":
            if float(np.linalg.norm(go - pos_ned_m)) < RETRY_MAX_POS_ERROR_M:
                self._retry_state = "descend"
            return Status.RETRYING, go
        if self._retry_state == "descend":
            target = np.array([pos_ned_m[0], pos_ned_m[1], go[2] + RETRY_OFFSET_ALT_M])
            if abs(float(pos_ned_m[2]) - float(target[2])) < RETRY_MAX_POS_ERROR_M:
                self._retry_state = "complete"
                pl.status.send(pl.now_ms, "PrecLand: Retry Completed")
            return Status.RETRYING, target
        return Status.FAILSAFE, None

    def failsafe_hold(self) -> bool:
        """True: hold position (do not descend)."""
        pl = self.pl
        if self._failsafe_start_ms is None:
            self._failsafe_start_ms = pl.now_ms
            pl.status.send(pl.now_ms, "PrecLand: Failsafe Measures")
        if pl.p.strict == 2:
            return True
        if pl.p.strict == 1:
            return pl.now_ms - self._failsafe_start_ms < FAILSAFE_INIT_TIMEOUT_MS
        return False


@dataclass(frozen=True)
class Mission:
    """Where the flight goes before it lands: to ``land_at_ne_m`` (a GPS landing point, NED),
    at its starting altitude, then LAND there. None: LAND where it starts. ``hover_s``: LAND
    first holds its height that long (ArduCopter's land pause), flying over the target as it
    would while descending, which shows how the target estimate's errors move a hovering vehicle."""

    land_at_ne_m: tuple[float, float] | None = None
    speed_m_s: float = 5.0
    hover_s: float = 0.0


class ArduCopterFlightModel:
    """Precision landing as ArduCopter flies it: AUTO to the landing point, then LAND (the
    closed-loop simulator's autopilot; it takes decoded LANDING_TARGETs, no MAVLink link: that
    is :class:`~landing_target.sim.mavlink_autopilot.MavlinkSimAutopilot`)."""

    def __init__(
        self,
        params: PrecLandParams,
        loop_rate_hz: float,
        start: VehicleState,
        mission: Mission,
        pos_params: PosControlParams | None = None,
        rangefinder: bool = True,
        ahrs_error_rad: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.p = params
        # The AHRS's attitude error (roll, pitch, yaw): PrecLand rotates each line of sight with
        # the *estimated* attitude, so a real autopilot's fraction of a degree shows at touchdown.
        self.ahrs_error_rad = ahrs_error_rad
        self.status = StatusLog()
        self.precland = PrecLand(params, loop_rate_hz, self.status)
        self.sm = PrecLandStateMachine(self.precland)
        self.pos = PositionController(pos_params or PosControlParams())
        self.pos.init(start)
        self.mission = mission
        self.rangefinder = rangefinder
        self.yaw_rad = float(start.attitude_rad[2])
        self.mode = "AUTO" if mission.land_at_ne_m is not None else "LAND"
        self._prev_vel = start.velocity_ned_m_s.copy()
        self.prec_land_active = False
        if self.mode == "LAND":
            self.status.send(start.t_ns // 1_000_000, "Mode LAND")
        self._land_start_ms = start.t_ns // 1_000_000

    def handle_landing_target(self, m: TargetMessage, t_ns: int) -> None:
        self.precland.handle_msg(m, t_ns // 1_000_000)

    def update(self, s: VehicleState, dt_s: float) -> AttitudeCommand:
        now_ms = s.t_ns // 1_000_000
        alt = s.altitude_m
        rf = alt if self.rangefinder else None
        er, ep, ey = self.ahrs_error_rad
        roll, pitch, yaw = (float(a) for a in s.attitude_rad)
        r_est = r_ned_body(roll + er, pitch + ep, yaw + ey)
        frame = InertialFrame(now_ms, dt_s, s.velocity_ned_m_s - self._prev_vel, r_est, s.velocity_ned_m_s)
        self._prev_vel = s.velocity_ned_m_s.copy()
        self.precland.update(now_ms, frame, s.position_ned_m, float(np.linalg.norm(s.rates_rad_s)), rf)
        if self.mode == "AUTO":
            return self._auto(s, dt_s, now_ms)
        if now_ms - self._land_start_ms < self.mission.hover_s * 1000.0:
            # land_run_normal_or_precland with the descent paused: no state machine, the
            # horizontal control (over the target when acquired) as when descending.
            return self._land(s, dt_s, True)
        status, retry = self.sm.update(s.position_ned_m)
        if status is Status.RETRYING and retry is not None:
            return self._goto(s, retry, dt_s)
        pause = status is Status.FAILSAFE and self.sm.failsafe_hold()
        return self._land(s, dt_s, pause)

    def _auto(self, s: VehicleState, dt_s: float, now_ms: int) -> AttitudeCommand:
        assert self.mission.land_at_ne_m is not None
        wp = np.asarray(self.mission.land_at_ne_m, dtype=np.float64)
        cmd = self.pos.update(s, wp, np.zeros(2), 0.0, self.yaw_rad, dt_s, self.mission.speed_m_s)
        if np.linalg.norm(wp - s.position_ned_m[:2]) < 0.5 and np.linalg.norm(s.velocity_ned_m_s[:2]) < 0.5:
            self.mode = "LAND"
            self.sm = PrecLandStateMachine(self.precland)
            self.status.send(now_ms, "Mode LAND")
            self._land_start_ms = now_ms
        return cmd

    def _goto(self, s: VehicleState, target_ned: FloatArray, dt_s: float) -> AttitudeCommand:
        climb = sqrt_controller(float(s.position_ned_m[2] - target_ned[2]), self.p.pos_z_p, self.p.accel_z_mss)
        climb = min(max(climb, -self.p.land_speed_high_m_s), 2.5)
        # input_pos_NEU: the straight line there, as fast as the horizontal (WPNAV_SPEED) and
        # vertical (up 2.5, down 1.5 m/s) limits allow together.
        d = np.asarray(target_ned - s.position_ned_m, dtype=np.float64)
        speed = kinematic_limit(d, self.pos.p.speed_max_m_s, 2.5, self.p.land_speed_high_m_s)
        vmax = speed * math.hypot(float(d[0]), float(d[1])) / max(float(np.linalg.norm(d)), 1e-9)
        return self.pos.update(s, target_ned[:2], np.zeros(2), climb, self.yaw_rad, dt_s, vmax)

    def _land(self, s: VehicleState, dt_s: float, pause: bool) -> AttitudeCommand:
        pl = self.precland
        target = pl.target_position_ne_m()
        self.prec_land_active = target is not None
        if target is not None:
            # land_run_horizontal_control: the target (and, for a moving one, its velocity) is
            # not flown to directly but shaped into a jerk-limited trajectory the controller follows.
            self.pos.input_pos_vel(s, target, pl.target_velocity_ne_m_s(), dt_s)
        else:
            # No target: the trajectory's velocity is brought to zero and the vehicle holds
            # where that leaves it.
            self.pos.input_vel(s, np.zeros(2), dt_s)
        climb = 0.0 if pause else self._land_climb_rate(s, target)
        return self.pos.run(s, climb, self.yaw_rad, dt_s)

    def _land_climb_rate(self, s: VehicleState, target: FloatArray | None) -> float:
        p = self.p
        alt = s.altitude_m
        low = max(p.land_alt_low_m, 1.0)
        rate = sqrt_controller(low - alt, p.pos_z_p, p.accel_z_mss)
        rate = min(max(rate, -p.land_speed_high_m_s), -abs(p.land_speed_m_s))
        if target is not None:
            err = float(np.linalg.norm(target - s.position_ned_m[:2]))
            if p.xy_dist_max_m and err > p.xy_dist_max_m:
                return 0.0
            if self.rangefinder and 0.35 < alt < 2.0:
                # Close to the ground: slow down the further off the target (mode.cpp).
                vmax = abs(p.land_speed_m_s) * 0.5
                slowdown = max(0.0, err * (vmax / 0.15))
                rate = min(-0.10, -vmax + slowdown)
        return rate
