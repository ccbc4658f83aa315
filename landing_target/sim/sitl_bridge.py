"""Bridges that fly the daemon against a real autopilot SITL (ArduCopter or PX4 with SIH).

The SITL binary is the user's (a path given by flag or environment variable; never shipped,
never downloaded, never built here). The bridge:

1. runs in a private network namespace with only loopback (:mod:`.netns`), then starts the SITL
   there, so its every-address ports are reachable from nowhere else;
2. talks to the SITL as a ground station (pymavlink) to read the vehicle's *true* pose
   (ArduPilot: SIMSTATE for attitude and position, GLOBAL_POSITION_INT for height; PX4:
   HIL_STATE_QUATERNION, the SIH ground truth) and to fly: take off to 15 m over a point 4 m
   from the pad, then LAND (ArduPilot) or AUTO precision land (PX4);
3. renders the camera's view of a pad placed 4 m from home from that pose, in real time, and
   gives each frame to the daemon's own Pipeline and TargetSender on their own link (ArduPilot:
   its SERIAL1 TCP port; PX4: the onboard UDP link), whose LANDING_TARGETs go to the SITL;
4. measures the touchdown against the pad from the simulator's own position, notes when the
   pad came into view and when the autopilot found the target (ArduPilot: "PrecLand: Target
   Found"; PX4 says it only on its console, which the bridge reads: "Precland: switching to
   horizontal approach"), and ends the flight with the reason when the SITL disarms or declares
   a failsafe (a SITL that fails before the landing begins is started again, see
   :class:`SitlStartFault`).

Frames: local NED around home (the takeoff point); the pad is at ``pad_ne_m``.

Flown against an ArduCopter SITL built from ArduPilot master (landings 0.6-2.9 cm from the pad)
and a PX4 SITL with SIH (v1.16-era; 2.2-25.4 cm, 12 of 16 within 15 cm, its own hold 7-10 cm:
see the README). Without the binaries the tests only exercise the namespace isolation, the
argument handling and the hold arithmetic.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from landing_target.clock import SystemClock
from landing_target.errors import InputError, LandingTargetError
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim
from landing_target.sim.netns import check_loopback_only
from landing_target.sim.scenario import Scenario
from landing_target.sim.vehicle import VehicleState
from landing_target.types import FloatArray

log = logging.getLogger(__name__)

ENV_ARDUPILOT = "LANDING_TARGET_ARDUPILOT_SITL"
ENV_PX4 = "LANDING_TARGET_PX4_SITL"
EARTH_RADIUS_M = 6378137.0
HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot's CMAC test field, the SITL default
COPTER_MODE_GUIDED = 4
COPTER_MODE_LAND = 9
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_SIMSTATE = 164
MSG_GLOBAL_POSITION_INT = 33
MSG_HIL_STATE_QUATERNION = 115
MSG_EXTENDED_SYS_STATE = 245
MSG_LOCAL_POSITION_NED = 32
MSG_POSITION_TARGET_LOCAL_NED = 85
HOLD_SETTLE_S = 10.0  # of a hold, what is left of the climb is not counted
MAV_LANDED_STATE_ON_GROUND = 1
# The console lines worth keeping: the flight's own (commander, navigator), not start-up noise.
_CONSOLE_KEYS = ("[navigator]", "[commander]", "Failsafe", "failsafe")

ARDUPILOT_PARAMS = """\
# Precision landing over MAVLink for the landing-target SITL bridge (written by the bridge).
PLND_ENABLED 1
PLND_TYPE 1
PLND_EST_TYPE 1
PLND_LAG {lag:.3f}
PLND_ORIENT 25
PLND_YAW_ALIGN 0
PLND_XY_DIST_MAX 2.5
PLND_STRICT 1
LAND_SPEED 50
SERIAL1_PROTOCOL 2
SERIAL1_BAUD 921
SR1_EXTRA1 0
SR1_POSITION 0
"""


# What a fresh ArduCopter SITL ("--model quad", a + frame) needs to arm when the tree's
# copter.parm is not at hand: the frame, and calibrations matching the simulated sensors
# (SIM_MAG*_OFS default to 5, 13, -18 mGauss; the accelerometers only need to look calibrated).
ARDUPILOT_SITL_VEHICLE = "".join(
    ["FRAME_CLASS 1\nFRAME_TYPE 0\n"]
    + [f"COMPASS_OFS{i}_{a} {v}\n" for i in ("", "2", "3") for a, v in zip("XYZ", (5, 13, -18), strict=True)]
    + [f"INS_ACC{i}OFFS_{a} 0.001\nINS_ACC{i}SCAL_{a} 1.001\n" for i in ("", "2") for a in "XYZ"]
)


# What an integrator sets on PX4 for this vehicle, given to the SITL as PX4_PARAM_<name> (its rcS
# "param set"s them at boot, in a work folder that is fresh for every flight).
#
# The EKF's IMU noise to match the airframe's: SIH's armed quadcopter adds white noise of 0.14,
# 0.07, 0.03 rad/s (gyro) and 0.5, 1.7, 1.4 m/s^2 (accel) per 250 Hz sample
# (simulator_sih/sih.cpp), i.e. 10 ms delta angles and velocities as noisy as 0.09 rad/s and
# 1.1 m/s^2 at EKF2's prediction rate, where EKF2 assumes 0.015 and 0.35. With the defaults the
# EKF's roll was 0.6-1.5 degrees off the simulator's for tens of seconds (25-40 cm at 15 m in
# the target it places, and a position loop chasing a tilt it does not know), and the vehicle
# stayed 0.2-0.3 m off the target it saw to 3 cm through the last 3 m of the descent. The
# precland parameters (PLD_*) stay at their defaults: the target is seen down to the ground.
#
# The position loop at the stiff end of PX4's ranges (MPC_XY_P max 2, MPC_XY_VEL_P_ACC max 5):
# what is left after the EKF tuning is the vehicle's own estimate wandering off its own setpoint,
# as the EKF's attitude is 0.6-1 degree off and the thrust goes where it does not know. Measured
# in 70 s loiters at 15 m, no vision involved (what `--sitl-hold` prints; horizontal RMS,
# north/east SD): the defaults (0.95, 1.8, I 0.4, D 0.2) 16.1 and 18.3 cm (8/15 cm); MPC_XY_P
# 1.8, VEL_P 3.6, D 0.4: 10.9 and 10.9 cm; with VEL_I 1.5: 9.5 cm; these values: 8.6 cm (3/8 cm),
# and 7.2-9.7 cm in eight `--sitl-hold 40` landings. East is worse than north: SIH's roll gyro
# noise is twice its pitch noise.
#
# Left at their defaults on purpose, as measured (the README's "PX4 SITL figures"):
# - LTEST_*: our LANDING_TARGET (MAV_FRAME_LOCAL_NED, position_valid) is published by
#   mavlink_receiver straight as landing_target_pose (x_abs/y_abs); the landing_target_estimator
#   is not started on this path, and precland takes each message's x_abs/y_abs as its setpoint.
# - EKF2_GPS_P_NOISE / EKF2_GPS_V_NOISE: EKF2 uses the larger of them and the receiver's own
#   accuracy (SIH reports 0.9 m and 0.4 m/s), so lowering them changes nothing.
PX4_PARAMS: dict[str, float] = {
    "EKF2_GYR_NOISE": 0.08,  # its maximum is 0.1
    "EKF2_ACC_NOISE": 1.0,  # its maximum
    "MPC_XY_P": 2.0,
    "MPC_XY_VEL_P_ACC": 5.0,
    "MPC_XY_VEL_I_ACC": 1.0,
    "MPC_XY_VEL_D_ACC": 0.5,
}


def resolve_binary(flag: Path | None, env_var: str) -> Path:
    path = flag if flag is not None else (Path(os.environ[env_var]) if os.environ.get(env_var) else None)
    if path is None:
        raise InputError(f"no SITL binary: give its path or set {env_var}")
    if not path.is_file() or not os.access(path, os.X_OK):
        raise InputError(f"{path}: not an executable SITL binary")
    return path


@dataclass
class BridgeResult:
    autopilot: str
    landed: bool = False
    touchdown_error_m: float | None = None
    touchdown_estimate_error_m: float | None = None  # from the autopilot's own position estimate
    time_to_land_s: float | None = None
    frames: int = 0
    frames_with_target: int = 0
    messages_sent: int = 0
    # The pad's centre first in the picture while the autopilot looks for a target: ArduPilot's
    # AC_PrecLand runs in every mode once armed ("Target Found" may come during the climb), PX4's
    # precland only once its mode is on (after a --sitl-hold, say).
    pad_in_view_s: float | None = None
    target_found_s: float | None = None
    # Before the landing, with --sitl-hold: how far the autopilot's own position estimate stays
    # from its own setpoint (horizontal RMS), the floor under any precision landing on it.
    hold_rms_m: float | None = None
    hold_axis_sd_m: tuple[float, float] | None = None  # north, east standard deviations
    status: list[tuple[float, str]] = field(default_factory=list)
    sitl_restarts: list[str] = field(default_factory=list)  # why each failed start was abandoned

    def summary(self) -> dict[str, Any]:
        found = (
            self.target_found_s - self.pad_in_view_s
            if self.target_found_s is not None and self.pad_in_view_s is not None
            else None
        )
        return {
            "autopilot": self.autopilot,
            "landed": self.landed,
            "touchdown_error_m": self.touchdown_error_m,
            "touchdown_estimate_error_m": self.touchdown_estimate_error_m,
            "time_to_land_s": self.time_to_land_s,
            "frames": self.frames,
            "frames_with_target": self.frames_with_target,
            "messages_sent": self.messages_sent,
            "target_found_after_in_view_s": found,
            "hold_rms_m": self.hold_rms_m,
            "hold_axis_sd_m": list(self.hold_axis_sd_m) if self.hold_axis_sd_m is not None else None,
            "sitl_restarts": len(self.sitl_restarts),
        }


def ne_from_latlon(lat_deg: float, lon_deg: float, home: tuple[float, float, float]) -> FloatArray:
    """North/east metres of a point from home (equirectangular: exact enough over 100 m)."""
    dn = math.radians(lat_deg - home[0]) * EARTH_RADIUS_M
    de = math.radians(lon_deg - home[1]) * EARTH_RADIUS_M * math.cos(math.radians(home[0]))
    return np.array([dn, de])


def euler_from_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def hold_error(
    estimate: list[tuple[float, float, float]], setpoint: list[tuple[float, float, float]], from_s: float
) -> tuple[float, tuple[float, float]] | None:
    """(horizontal RMS, (north, east) standard deviations) of the estimate (t_s, north_m, east_m)
    minus the setpoint at the same time (the newest setpoint at or before each estimate), over
    the estimates from ``from_s`` on; None without both."""
    sp = sorted(setpoint)
    if not sp:
        return None
    t_sp = np.array([t for t, _, _ in sp])
    xy_sp = np.array([(n, e) for _, n, e in sp])
    rows = [(t, n, e) for t, n, e in estimate if t >= from_s and t >= t_sp[0]]
    if len(rows) < 2:
        return None
    est = np.array(rows)
    idx = np.searchsorted(t_sp, est[:, 0], side="right") - 1
    d = est[:, 1:3] - xy_sp[idx]
    sd = d.std(axis=0)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), (float(sd[0]), float(sd[1]))


class SitlStartFault(LandingTargetError):
    """The SITL failed before the landing began: it never armed, or lost its simulated sensors
    or declared a failsafe while arming or climbing. A lockstep PX4 SITL (SIH) on a loaded
    machine did that in about half the flights: every interval-scheduled module (the simulated
    baro, magnetometer, GPS and battery, the CPU load monitor) stopped publishing at once a few
    seconds after boot ("No valid data from Baro 0", then "Failsafe: blind land"), also with
    the bridge rendering no frames at all. Not the landing under test, so the flight is started
    again (``SitlBridge.attempts``), and the restarts are reported."""


class SitlBridge:
    """One flight against one SITL binary. ``kind`` chooses the start-up and flight sequence."""

    def __init__(
        self,
        kind: Literal["ardupilot", "px4"],
        binary: Path,
        scenario: Scenario,
        pad_ne_m: tuple[float, float] = (4.0, 0.0),
        altitude_m: float = 15.0,
        timeout_s: float = 240.0,
        hold_s: float = 0.0,
    ) -> None:
        self.kind = kind
        self.hold_s = hold_s
        self.binary = binary
        self.sc = scenario
        self.pad_ne = np.array(pad_ne_m)
        self.alt = altitude_m
        self.timeout_s = timeout_s
        self.attempts = 3
        self._reset()

    def _reset(self) -> None:
        """The state of one attempt (a SITL that failed before the landing is started afresh)."""
        self.home = HOME
        self._home_set = False
        self._proc: subprocess.Popen[bytes] | None = None
        self._log_path: Path | None = None
        self._t0 = time.monotonic()
        self.result = BridgeResult(self.kind)
        self._pos_ned = np.zeros(3)
        self._att = np.zeros(3)
        self._est_ne: FloatArray | None = None
        self._pose_t_ns = 0
        self._landed_state = 0
        self._armed = False
        self._console_pos = 0
        self._console_next_s = 0.0
        self._console_tail = ""
        self._failsafe: str | None = None  # the SITL's console line when it declared a failsafe
        self._holding = False
        self._landing = False
        self._hold_est: list[tuple[float, float, float]] = []
        self._hold_sp: list[tuple[float, float, float]] = []

    # -- process --------------------------------------------------------------------------------
    def _start(self, work: Path) -> str:
        """Start the SITL; return the ground-station URL (pymavlink syntax)."""
        self._log_path = work / "sitl.log"
        log_file = self._log_path.open("wb")
        if self.kind == "ardupilot":
            parm = work / "precland.parm"
            lag = self.sc.autopilot.lag_s
            parm.write_text(ARDUPILOT_PARAMS.format(lag=lag), encoding="utf-8")
            home = ",".join(str(v) for v in (*self.home, 0))
            cmd = [str(self.binary), "--model", "quad", "--speedup", "1", "-I0", "--home", home,
                   "--defaults", ",".join(str(p) for p in (*self._sitl_defaults(work), parm))]  # fmt: skip
            gcs = "tcp:127.0.0.1:5760"
            env = dict(os.environ)
        else:
            # As PX4's sitl_run.sh starts it from a build tree: bin/px4 -d <build>/etc, in a work folder.
            etc = self.binary.parent.parent / "etc"
            cmd = [str(self.binary), "-d", str(etc)]
            gcs = "udpin:127.0.0.1:14550"
            env = dict(
                os.environ,
                PX4_SYS_AUTOSTART="10040",
                PX4_SIM_MODEL="sihsim_quadx",
                PX4_HOME_LAT=str(self.home[0]),
                PX4_HOME_LON=str(self.home[1]),
                PX4_HOME_ALT=str(self.home[2]),
                **{f"PX4_PARAM_{name}": f"{value:g}" for name, value in PX4_PARAMS.items()},
            )  # PX4_HOME_* is read by Gazebo classic; SIH has its own origin (see _handle)
        log.info("starting %s in %s", " ".join(cmd), work)
        try:
            self._proc = subprocess.Popen(cmd, cwd=work, stdout=log_file, stderr=subprocess.STDOUT, env=env)
        except OSError as exc:
            raise InputError(f"{self.binary}: cannot start: {exc}") from exc
        return gcs

    def _sitl_defaults(self, work: Path) -> list[Path]:
        """The vehicle defaults ArduPilot's own SITL flights load first (sim_vehicle.py passes
        Tools/autotest/default_params/copter.parm): without them a fresh SITL refuses to arm
        ("Motors: Check frame class and type": FRAME_CLASS is 0; then the uncalibrated
        compass and accelerometers). Found from a binary in its build tree
        (<tree>/build/sitl/bin/arducopter); else the few values arming needs are written."""
        parents = self.binary.resolve().parents
        if len(parents) > 3:
            tree_parm = parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
            if tree_parm.is_file():
                return [tree_parm]
        fallback = work / "sitl_vehicle.parm"
        fallback.write_text(ARDUPILOT_SITL_VEHICLE, encoding="utf-8")
        log.warning("no ArduPilot tree around %s: using the bridge's minimal SITL vehicle defaults", self.binary)
        return [fallback]

    def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def _wait_port(self, port: int, timeout_s: float) -> None:
        """Wait for the SITL to listen on 127.0.0.1:port (it takes a moment after start)."""
        end = time.monotonic() + timeout_s
        while True:
            if self._proc is not None and self._proc.poll() is not None:
                tail = self._log_path.read_text(errors="replace")[-300:].strip() if self._log_path else ""
                raise LandingTargetError(
                    f"{self.binary} exited (code {self._proc.returncode}) before opening port {port}"
                    + (f"; its last output: {tail!r}" if tail else "")
                )
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    return
            except OSError:
                if time.monotonic() > end:
                    raise LandingTargetError(
                        f"the SITL did not open 127.0.0.1:{port} within {timeout_s:.0f} s"
                    ) from None
                time.sleep(0.25)

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    # -- ground station ---------------------------------------------------------------------------
    def _handle(self, m: Any) -> None:
        t = m.get_type()
        if t in ("SIMSTATE", "HIL_STATE_QUATERNION") and not self._home_set:
            # Home is where the simulator first puts the vehicle (PX4's SIH takes its own
            # SIH_LOC_* origin whatever we ask for).
            lon = m.lng if t == "SIMSTATE" else m.lon
            alt = m.alt / 1000.0 if t == "HIL_STATE_QUATERNION" else self.home[2]
            self.home = (m.lat / 1e7, lon / 1e7, alt)
            self._home_set = True
        if t == "SIMSTATE":
            ne = ne_from_latlon(m.lat / 1e7, m.lng / 1e7, self.home)
            self._pos_ned[:2] = ne
            self._att = np.array([m.roll, m.pitch, m.yaw])
            self._pose_t_ns = time.monotonic_ns()
        elif t == "GLOBAL_POSITION_INT":
            self._pos_ned[2] = -m.relative_alt / 1000.0
            if self.kind == "ardupilot":
                self._est_ne = ne_from_latlon(m.lat / 1e7, m.lon / 1e7, self.home)
        elif t == "HIL_STATE_QUATERNION":
            self._pos_ned = np.array([*ne_from_latlon(m.lat / 1e7, m.lon / 1e7, self.home),
                                      -(m.alt / 1000.0 - self.home[2])])  # fmt: skip
            self._att = np.array(euler_from_quaternion(tuple(m.attitude_quaternion)))
            self._pose_t_ns = time.monotonic_ns()
        elif t == "LOCAL_POSITION_NED":
            self._est_ne = np.array([m.x, m.y])
            if self._holding:
                self._hold_est.append((self.now_s(), m.x, m.y))
        elif t == "POSITION_TARGET_LOCAL_NED" and self._holding:
            self._hold_sp.append((self.now_s(), m.x, m.y))
        elif t == "EXTENDED_SYS_STATE":
            self._landed_state = m.landed_state
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self._armed = bool(m.base_mode & 128)
        elif t == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else str(m.text)
            self.result.status.append((self.now_s(), text.rstrip("\0")))
            log.info("SITL: %s", text)

    def _drain(self, gcs: Any) -> None:
        while True:
            m = gcs.recv_match(blocking=False)
            if m is None:
                return
            self._handle(m)

    def _read_console(self) -> None:
        """Note the SITL's own console lines about the flight (PX4 reports its precland states
        only there: "Precland: switching to ...", "Lost landing target ..."), a few times a second."""
        if self._log_path is None or self.now_s() < self._console_next_s:
            return
        self._console_next_s = self.now_s() + 0.25
        try:
            with self._log_path.open("rb") as f:
                f.seek(self._console_pos)
                data = f.read()
        except OSError:
            return
        end = data.rfind(b"\n") + 1  # whole lines only
        self._console_pos += end
        for raw in data[:end].decode(errors="replace").splitlines():
            line = raw.strip()
            if any(k in line for k in _CONSOLE_KEYS):
                if "Failsafe" in line and self._failsafe is None:
                    self._failsafe = line
                self._console_tail = line
                self.result.status.append((self.now_s(), line))
                log.info("SITL console: %s", line)

    def _console_hint(self) -> str:
        return f" (its last flight message: {self._console_tail!r})" if self._console_tail else ""

    def _command(self, gcs: Any, cmd: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        gcs.mav.command_long_send(gcs.target_system, gcs.target_component, cmd, 0, *p)

    def _wait(
        self,
        gcs: Any,
        until: Any,
        timeout_s: float,
        what: str,
        tick: Any = None,
        fail: Any = None,
        error: type[LandingTargetError] = LandingTargetError,
    ) -> None:
        """Loop until ``until()``; ``fail()`` returning a text ends the flight with that reason
        (a SITL that disarmed is not waited out)."""
        end = time.monotonic() + timeout_s
        while not until():
            if self._proc is not None and self._proc.poll() is not None:
                raise error(f"the SITL exited (code {self._proc.returncode}) while {what}")
            if time.monotonic() > end:
                raise error(f"SITL: timed out after {timeout_s:.0f} s {what}{self._console_hint()}")
            self._read_console()
            why = fail() if fail is not None else None
            if why is None and self._failsafe is not None and self._armed:
                # A failsafe (e.g. "Failsafe: blind land" when the SITL lost its simulated baro and
                # compass) ends the flight now, not when a timeout runs out.
                why = "the autopilot declared a failsafe"
            if why:
                raise error(f"SITL: {why} while {what}{self._console_hint()}")
            self._drain(gcs)
            if tick is not None:
                tick()
            time.sleep(0.002)

    # -- the flight ---------------------------------------------------------------------------------
    def fly(self) -> BridgeResult:
        from pymavlink import mavutil  # lazily: only the bridges need it

        from landing_target.mavlink.sender import open_sender

        check_loopback_only()
        restarts: list[str] = []
        while True:
            with tempfile.TemporaryDirectory(prefix=f"lt-{self.kind}-sitl-") as tmp:
                gcs_url = self._start(Path(tmp))
                try:
                    result = self._fly(mavutil, open_sender, gcs_url)
                    result.sitl_restarts = restarts
                    return result
                except SitlStartFault as exc:
                    # Only before the landing began: a landing is never flown twice.
                    if len(restarts) + 1 >= self.attempts:
                        raise
                    log.warning(
                        "%s; starting the SITL afresh (attempt %d of %d)", exc, len(restarts) + 2, self.attempts
                    )
                    restarts.append(str(exc))
                finally:
                    self._stop()
            self._reset()

    def _hold(self, gcs: Any, tick: Any) -> None:
        """Hold at the landing's start height for ``hold_s`` (the camera and the daemon running as
        in flight) and measure the autopilot's own estimate against its own setpoint."""
        for msg_id in (MSG_LOCAL_POSITION_NED, MSG_POSITION_TARGET_LOCAL_NED):
            self._command(gcs, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / 20.0)
        t0 = self.now_s()
        self._holding = True
        try:
            self._wait(gcs, lambda: self.now_s() >= t0 + self.hold_s, self.hold_s + 30.0, "holding", tick,
                       lambda: None if self._armed else "the autopilot disarmed")  # fmt: skip
        finally:
            self._holding = False
        got = hold_error(self._hold_est, self._hold_sp, t0 + min(HOLD_SETTLE_S, self.hold_s / 2))
        if got is None:
            log.warning("the autopilot sent no POSITION_TARGET_LOCAL_NED while holding: hold error not measured")
            return
        self.result.hold_rms_m, self.result.hold_axis_sd_m = got

    def _fly(self, mavutil: Any, open_sender: Any, gcs_url: str) -> BridgeResult:
        if gcs_url.startswith("tcp:"):
            self._wait_port(int(gcs_url.rsplit(":", 1)[1]), 60.0)
        gcs = mavutil.mavlink_connection(gcs_url, source_system=255, source_component=190)
        if gcs.wait_heartbeat(timeout=60) is None:
            raise LandingTargetError("the SITL sent no HEARTBEAT within 60 s")
        truth = MSG_SIMSTATE if self.kind == "ardupilot" else MSG_HIL_STATE_QUATERNION
        for msg_id, hz in ((truth, 50.0), (MSG_GLOBAL_POSITION_INT, 20.0), (MSG_EXTENDED_SYS_STATE, 5.0)):
            self._command(gcs, MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        companion_url = "tcp:127.0.0.1:5762" if self.kind == "ardupilot" else "udpin:127.0.0.1:14540"
        sender = open_sender(
            self.sc.config.mavlink, url=companion_url, autopilot=self.kind, clock=SystemClock(),
            camera_offset_frd_m=self.sc.config.camera.mount.offset_frd_m,
        )  # fmt: skip
        # The pose arrives as it is; a real camera's latency is the daemon's real processing here.
        camera = CameraSim(self.sc.config, replace(self.sc.camera, latency_s=0.0), np.random.default_rng(0))
        pipeline = Pipeline(self.sc.config)
        pad = np.array([self.pad_ne[0], self.pad_ne[1], 0.0])

        def tick() -> None:
            sender.poll()
            now = time.monotonic_ns()
            if self._pose_t_ns == 0 or not camera.due(now):
                return
            state = VehicleState(self._pose_t_ns, self._pos_ned.copy(), np.zeros(3), self._att.copy(),
                                 np.zeros(3), np.zeros(3))  # fmt: skip
            cf = camera.capture(state, pad)
            camera.next_capture_ns = now + round(1e9 / self.sc.camera.fps)
            looking = self._armed if self.kind == "ardupilot" else self._landing
            if cf.pad_in_view and self.result.pad_in_view_s is None and looking:
                self.result.pad_in_view_s = self.now_s()
            result = pipeline.process(cf.frame)
            self.result.frames += 1
            self.result.frames_with_target += result.target is not None
            if sender.submit(result):
                self.result.messages_sent += 1

        try:
            # Arming is refused until the EKF and GPS are ready (15-40 s after boot): ask every 2 s.
            next_try = [0.0]

            def try_arm() -> None:
                tick()
                if self.now_s() >= next_try[0]:
                    next_try[0] = self.now_s() + 2.0
                    if self.kind == "ardupilot":
                        gcs.set_mode(COPTER_MODE_GUIDED)
                    self._command(gcs, MAV_CMD_COMPONENT_ARM_DISARM, 1)

            self._wait(gcs, lambda: self._armed, 120, "arming", try_arm, error=SitlStartFault)
            self._command(gcs, MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                          self.alt if self.kind == "ardupilot" else self.home[2] + self.alt)  # fmt: skip
            self._wait(gcs, lambda: -self._pos_ned[2] > self.alt - 0.5, 60, "climbing", tick,
                       lambda: None if self._armed else "the autopilot disarmed", SitlStartFault)  # fmt: skip
            if self.hold_s > 0:
                self._hold(gcs, tick)
            t_land = self.now_s()
            self._landing = True
            if self.kind == "ardupilot":
                gcs.set_mode(COPTER_MODE_LAND)
            else:
                self._command(gcs, MAV_CMD_DO_SET_MODE, 1, 4, 9)  # AUTO, PRECLAND

            # Disarming on the ground ends a landing; disarming in the air is a failure.
            def down() -> bool:
                on_ground = -self._pos_ned[2] <= 1.0
                return self._landed_state == MAV_LANDED_STATE_ON_GROUND or (not self._armed and on_ground)

            self._wait(
                gcs, down, self.timeout_s, "landing", tick,
                lambda: None if self._armed else f"the autopilot disarmed {-self._pos_ned[2]:.1f} m up",
            )  # fmt: skip
            r = self.result
            r.landed = True
            r.time_to_land_s = self.now_s() - t_land
            r.touchdown_error_m = float(np.linalg.norm(self._pos_ned[:2] - self.pad_ne))
            if self._est_ne is not None:
                r.touchdown_estimate_error_m = float(np.linalg.norm(self._est_ne - self.pad_ne))
            # ArduPilot says "PrecLand: Target Found"; PX4's console "switching to horizontal approach".
            found = next(
                (t for t, s in r.status if "Target Found" in s or "switching to horizontal approach" in s), None
            )
            r.target_found_s = found
        finally:
            sender.close()
            gcs.close()
        return self.result
