"""Bridges that fly the daemon against a real autopilot SITL (ArduCopter or PX4 with SIH).

The SITL binary is the user's (a path given by flag or environment variable; never shipped,
never downloaded, never built here). The bridge:

1. runs in a private network namespace with only loopback (:mod:`.netns`), then starts the SITL
   there with a clean environment (:func:`.sitl_autopilot.clean_env`);
2. talks to the SITL as a ground station (pymavlink): every command it sends is acknowledged and
   its effect confirmed from the autopilot's own messages, retried within a bound, or the
   flight ends naming the command and the answer (:mod:`.sitl_handshake`); every parameter it
   sets is read back;
3. reads the simulator's *true* pose (ArduPilot: SIM_STATE; PX4: HIL_STATE_QUATERNION, the SIH
   ground truth), renders the camera's view of a pad from it in real time, at a bounded cost
   (:mod:`.sitl_camera`), and gives each frame to the daemon's own Pipeline and TargetSender on
   their own link, whose LANDING_TARGETs go to the SITL;
4. takes off to the start height over a point offset from the pad, switches to the landing mode
   (ArduPilot LAND; PX4 AUTO precision land, sent only once the takeoff has ended), and measures
   the touchdown against the pad from the simulator's own position.

Every flight ends in a :class:`~.sitl_result.BridgeResult` (its JSON summary there; the
measurements' geometry in :mod:`.sitl_geometry`), a failed one too (``failure``: one line naming the
phase and the autopilot's last words). A SITL whose simulated sensors fail before the landing
begins is started again (at most ``attempts`` starts, each reason kept); anything else (a
refused command, a failsafe, a timeout) is the flight's failure and is never restarted away.

What differs between the autopilots is in :mod:`.sitl_ardupilot` and :mod:`.sitl_px4`.
Frames: local NED around home (the takeoff point); the pad is at ``pad_ne_m`` on the ground.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import struct
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from landing_target.clock import SystemClock
from landing_target.errors import InputError, LandingTargetError
from landing_target.mavlink.distance_sensor import distance_range_for
from landing_target.mavlink.fields import MAV_FRAME_LOCAL_FRD
from landing_target.mavlink.params import blind_crawl_px4, target_loss_px4
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim
from landing_target.sim.netns import check_loopback_only
from landing_target.sim.scenario import Scenario
from landing_target.sim.scene_pads import scene_board
from landing_target.sim.sitl_autopilot import Kind, SitlAutopilot, autopilot_for, failsafe, sensor_loss
from landing_target.sim.sitl_breakdown import SentTarget, TraceRow, breakdown, contact_row, write_trace
from landing_target.sim.sitl_camera import BoundedRenderer, blank_frame
from landing_target.sim.sitl_geometry import (
    euler_from_quaternion,
    hold_error,
    hold_spread,
    level_target_error_m,
    ne_from_latlon,
    true_range_m,
)
from landing_target.sim.sitl_handshake import CommandChannel, CommandFailed
from landing_target.sim.sitl_result import BridgeResult, gimbal_summary
from landing_target.sim.sitl_truth import DataflashTruth
from landing_target.sim.vehicle import VehicleState
from landing_target.types import FloatArray

log = logging.getLogger(__name__)

ENV_ARDUPILOT = "LANDING_TARGET_ARDUPILOT_SITL"
ENV_PX4 = "LANDING_TARGET_PX4_SITL"
HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot's CMAC test field, the SITL default
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_GLOBAL_POSITION_INT = 33
MSG_RANGEFINDER = 173  # ArduPilot's dialect
MSG_EXTENDED_SYS_STATE = 245
MSG_LOCAL_POSITION_NED = 32
MSG_POSITION_TARGET_LOCAL_NED = 85
MSG_SERVO_OUTPUT_RAW = 36
MSG_DISTANCE_SENSOR = 132
MSG_ALTITUDE = 141
MSG_NAMES = {33: "GLOBAL_POSITION_INT", 245: "EXTENDED_SYS_STATE", 32: "LOCAL_POSITION_NED",
             85: "POSITION_TARGET_LOCAL_NED", 108: "SIM_STATE", 115: "HIL_STATE_QUATERNION",
             36: "SERVO_OUTPUT_RAW"}  # fmt: skip
HOLD_SETTLE_S = 10.0  # of a hold, what is left of the climb is not counted
MAV_LANDED_STATE_ON_GROUND = 1
STALL_S = 30.0  # a landing that has not come 0.2 m lower in this long is stuck
MAX_REENTRIES = 2  # times the landing mode is entered again after the autopilot left it
HEADING_MARKS_M = (14.0, 10.0, 5.0, 2.0, 1.0, 0.5)  # heights the landing's heading is noted at
# The console lines worth keeping: the flight's own (commander, navigator), not start-up noise.
_CONSOLE_KEYS = ("[navigator]", "[commander]", "Failsafe", "failsafe", "No valid data")
_LAST_WORDS = 3


def resolve_binary(flag: Path | None, env_var: str) -> Path:
    path = flag if flag is not None else (Path(os.environ[env_var]) if os.environ.get(env_var) else None)
    if path is None:
        raise InputError(f"no SITL binary: give its path or set {env_var}")
    if not path.is_file() or not os.access(path, os.X_OK):
        raise InputError(f"{path}: not an executable SITL binary")
    return path


def param_value(value: float, param_type: int, bytewise: bool) -> float:
    """A PARAM_VALUE's value: PX4 sends integer parameters bit for bit in the float field."""
    if bytewise and 1 <= param_type <= 6:
        raw = struct.pack("<f", value)
        fmt = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}[param_type]
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])
    return float(value)


# Where the bridge scenarios' camera loses the pad on PX4 (the last target's height, campaign
# worst 0.55 m: the vehicle a few centimetres off the small centre marker at 1280x720).
PX4_PAD_LOST_BELOW_M = 0.6


def _advised(kind: Kind, blank_below_m: float, extra: dict[str, float] | None) -> dict[str, float]:
    """The parameters set on top of the autopilot's own: the caller's, and on PX4 what
    ``check-autopilot --target-lost-below M`` advises, by the same rules
    (:mod:`landing_target.mavlink.params`), for what the caller did not set: the crawl
    (:func:`~landing_target.mavlink.params.blind_crawl_px4`) for the pad lost below
    ``PX4_PAD_LOST_BELOW_M`` (or the blanked height), and PLD_FAPPR_ALT
    (:func:`~landing_target.mavlink.params.target_loss_px4`) with the camera blanked below M. The
    natural loss needs no PLD_FAPPR_ALT: it comes low enough that the descent reaches the ground
    well within PLD_BTOUT (5 s) on the last target."""
    out = dict(extra or {})
    if kind != "px4":
        return out
    advice = blind_crawl_px4({}, max(blank_below_m, PX4_PAD_LOST_BELOW_M))
    if blank_below_m > 0:
        advice += target_loss_px4({}, blank_below_m)
    for a in advice:
        out.setdefault(a.param, a.wanted)
    return out


class SitlStartFault(LandingTargetError):
    """The *simulator* failed before the landing began (its simulated sensors stopped, it exited,
    it never spoke): the SITL is started afresh, the reason kept. Nothing the product or the
    autopilot did is one (a refused command, a failsafe, a timeout)."""


class FlightFailed(LandingTargetError):
    """The flight could not be flown or did not end on the ground; one line naming why."""


class SitlBridge:
    """One flight against one SITL binary. ``kind`` chooses the autopilot (:mod:`.sitl_autopilot`)."""

    def __init__(
        self,
        kind: Kind,
        binary: Path,
        scenario: Scenario,
        pad_ne_m: tuple[float, float] = (4.0, 0.0),
        altitude_m: float = 15.0,
        timeout_s: float = 240.0,
        hold_s: float = 0.0,
        seed: int = 0,
        blank_below_m: float = 0.0,
        extra_params: dict[str, float] | None = None,
        signing_key: Path | None = None,
        sign_targets: bool = True,
        trace_path: Path | None = None,
    ) -> None:
        self.kind = kind
        # [gimbal] sitl_mount: the SITL's own mount commands the gimbal and reports it.
        self.sitl_mount = scenario.gimbal is not None and scenario.gimbal.sitl_mount
        if self.sitl_mount:
            if kind != "ardupilot":
                raise InputError("[gimbal] sitl_mount = true: ArduCopter SITL only (PX4's SIH simulates no mount)")
            from landing_target.sim.sitl_ardupilot import mount_params

            assert scenario.gimbal is not None
            extra_params = {**mount_params(scenario.gimbal.pitch_deg), **(extra_params or {})}
        params = _advised(kind, blank_below_m, extra_params)
        self.ap: SitlAutopilot = autopilot_for(kind, scenario.autopilot.lag_s, params)
        if scenario.start_yaw_rad and self.ap.heading_command(scenario.start_yaw_rad) is None:
            raise InputError(f"[start] yaw_deg: the {kind} SITL bridge has no heading command "
                             "(turn the pad instead: [pad] yaw_deg)")
        self.hold_s = hold_s
        self.binary = binary
        self.sc = scenario
        self.pad_ne = np.array(pad_ne_m)
        self.alt = altitude_m
        self.timeout_s = timeout_s
        self.seed = seed
        self.blank_below_m = blank_below_m
        # MAVLink 2 signing (ArduCopter): the key is put on the SITL with SETUP_SIGNING before
        # arming; the daemon's stream is signed with it unless ``sign_targets`` is False (the check
        # that the SITL then ignores it).
        self.signing_key = signing_key
        self.sign_targets = sign_targets
        self.trace_path = trace_path  # PX4: the landing's truth/estimate/setpoint/target rows, as JSON
        self.attempts = 3
        self._reset()

    def _reset(self) -> None:
        """The state of one attempt (a SITL that failed before the landing is started afresh)."""
        self.home = HOME
        self._home_set = False
        self._proc: subprocess.Popen[bytes] | None = None
        self._log_path: Path | None = None
        self._t0 = time.monotonic()
        self.result = BridgeResult(
            self.kind, camera_fps=self.sc.camera.fps, seed=self.seed,
            pad_ne_m=(float(self.pad_ne[0]), float(self.pad_ne[1])), blank_below_m=self.blank_below_m,
        )  # fmt: skip
        self._pos_ned = np.zeros(3)
        self._att = np.zeros(3)
        self._truth: DataflashTruth | None = None
        self._signed_heartbeat_s = -1.0  # when the autopilot's last HEARTBEAT verified with our key
        self._est_ne: FloatArray | None = None
        self._sp_ne: tuple[float, float] | None = None
        self._trace: list[TraceRow] = []
        self._sent: list[SentTarget] = []
        self._pose_t_ns = 0
        self._landed_state = 0
        self._armed = False
        self._armed_s: float | None = None  # when the autopilot first said it was armed
        self._custom_mode: int | None = None
        self._seen: dict[str, float] = {}
        self._params: dict[str, tuple[float, int]] = {}
        self._console_pos = 0
        self._console_next_s = 0.0
        self._words: list[str] = []  # the autopilot's last STATUSTEXT and console lines
        self._failsafe: str | None = None
        self._sensor_fault: str | None = None
        self._phase = "starting"
        self._holding = False
        self._landing = False
        self._hold_est: list[tuple[float, float, float]] = []
        self._hold_sp: list[tuple[float, float, float]] = []
        self._channel: CommandChannel | None = None
        self._mount_pitch_deg: float | None = None  # what the SITL's mount commands (its SERVO9)
        self._mount_pitches: list[float] = []

    # -- process --------------------------------------------------------------------------------
    def _start(self, work: Path) -> None:
        self._log_path = work / "sitl.log"
        if self.kind == "ardupilot":
            self._truth = DataflashTruth(work / "logs")
        log_file = self._log_path.open("wb")
        cmd, env = self.ap.start(self.binary, work, self.home)
        log.info("starting %s in %s", " ".join(cmd), work)
        try:
            self._proc = subprocess.Popen(cmd, cwd=work, stdout=log_file, stderr=subprocess.STDOUT, env=env)
        except OSError as exc:
            raise InputError(f"{self.binary}: cannot start: {exc}") from exc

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
                raise SitlStartFault(
                    f"{self.binary} exited (code {self._proc.returncode}) before opening port {port}"
                    + (f"; its last output: {tail!r}" if tail else "")
                )
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    return
            except OSError:
                if time.monotonic() > end:
                    raise SitlStartFault(f"the SITL did not open 127.0.0.1:{port} within {timeout_s:.0f} s") from None
                time.sleep(0.25)

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    @property
    def height_m(self) -> float:
        return float(-self._pos_ned[2])

    # -- what the autopilot says ------------------------------------------------------------------
    def _heard(self, text: str, source: str) -> None:
        """One line of the autopilot's (STATUSTEXT or console): kept, and checked for a fault."""
        self.result.status.append((self.now_s(), text))
        self._words = (self._words + [text])[-_LAST_WORDS:]
        if sensor_loss(text) and self._sensor_fault is None:
            self._sensor_fault = text
        elif failsafe(text) and self._failsafe is None and self._armed:
            # Only in the air (a pre-arm "below failsafe" is no failsafe); a clearing is none.
            self._failsafe = text
        log.info("SITL %s: %s", source, text)

    def last_words(self) -> str:
        return " | ".join(repr(w) for w in self._words)

    def _handle(self, m: Any) -> None:
        t = m.get_type()
        self._seen[t] = self.now_s()
        if t in ("SIM_STATE", "HIL_STATE_QUATERNION"):
            if t == "SIM_STATE":
                lat = m.lat_int / 1e7 if m.lat_int else m.lat / 1e7  # ArduPilot fills both in 1e-7 deg
                lon = m.lon_int / 1e7 if m.lon_int else m.lon / 1e7
                alt = float(m.alt)
                att = (m.roll, m.pitch, m.yaw)
            else:
                lat, lon, alt = m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0
                att = euler_from_quaternion(tuple(m.attitude_quaternion))
            if not self._home_set:
                # Home is where the simulator first puts the vehicle, on the ground (PX4's SIH
                # takes its own SIH_LOC_* origin whatever we ask for).
                self.home = (lat, lon, alt)
                self._home_set = True
            stepped = np.array([*ne_from_latlon(lat, lon, self.home), -(alt - self.home[2])])
            corr = self._truth.correction_ne_m if self._truth is not None else None
            if t == "SIM_STATE" and corr is not None:
                # Its position moves in 1 cm steps; the log's SIM2 does not (:mod:`.sitl_truth`).
                stepped[:2] -= np.array(corr)
            self._pos_ned = stepped
            self._att = np.array(att)
            self._pose_t_ns = time.monotonic_ns()
            if self._landing:
                marks = self.result.heading_by_height_deg
                for mark in HEADING_MARKS_M:
                    if self.height_m <= mark and f"{mark:g}" not in marks:
                        marks[f"{mark:g}"] = round(math.degrees(float(att[2])), 2)
            if self._landing and self.kind == "px4":
                est = (float(self._est_ne[0]), float(self._est_ne[1])) if self._est_ne is not None else None
                self._trace.append(TraceRow(self.now_s(), (float(stepped[0]), float(stepped[1])), self.height_m,
                                            est, self._sp_ne))  # fmt: skip
        elif t == "GLOBAL_POSITION_INT" and self.kind == "ardupilot":
            self._est_ne = ne_from_latlon(m.lat / 1e7, m.lon / 1e7, self.home)
            if self._holding:
                self._hold_est.append((self.now_s(), float(self._est_ne[0]), float(self._est_ne[1])))
        elif t == "LOCAL_POSITION_NED" and self.kind == "px4":
            self._est_ne = np.array([m.x, m.y])
            if self._holding:
                self._hold_est.append((self.now_s(), m.x, m.y))
        elif t == "POSITION_TARGET_LOCAL_NED":
            self._sp_ne = (float(m.x), float(m.y))
            if self._holding:
                self._hold_sp.append((self.now_s(), m.x, m.y))
        elif t == "RANGEFINDER" and self._landing and self._pose_t_ns and m.distance > 0:
            truth = true_range_m(self._pos_ned, self._att)
            self.result.autopilot_range_errors_m.append((truth, float(m.distance) - truth))
        elif (
            t == "DISTANCE_SENSOR" and self.kind == "px4" and self._landing and self._pose_t_ns
            and m.get_srcComponent() == 1 and 0 < m.current_distance < 65535
        ):  # fmt: skip
            # PX4's own stream of its distance_sensor topic (the daemon's, SIH's own is off),
            # not the daemon's message forwarded (that comes from the daemon's component).
            truth = true_range_m(self._pos_ned, self._att)
            self.result.autopilot_range_errors_m.append((truth, m.current_distance / 100.0 - truth))
        elif t == "ALTITUDE" and self.kind == "px4" and self._landing and self._pose_t_ns:
            if math.isfinite(m.bottom_clearance):
                truth = self.height_m
                self.result.autopilot_hagl_errors_m.append((truth, float(m.bottom_clearance) - truth))
        elif t == "SERVO_OUTPUT_RAW" and self.sitl_mount:
            from landing_target.sim.sitl_ardupilot import MOUNT_SERVO, mount_pitch_deg_from_pwm

            pwm = int(getattr(m, f"servo{MOUNT_SERVO}_raw", 0) or 0)
            if pwm > 0:
                self._mount_pitch_deg = mount_pitch_deg_from_pwm(pwm)
                if self._landing:
                    self._mount_pitches.append(self._mount_pitch_deg)
        elif t == "EXTENDED_SYS_STATE":
            self._landed_state = m.landed_state
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            self._armed = bool(m.base_mode & 128)
            if self._armed and self._armed_s is None:
                self._armed_s = self.now_s()
            self._custom_mode = int(m.custom_mode)
            if m.get_signed():
                self._signed_heartbeat_s = self.now_s()
        elif t == "COMMAND_ACK" and self._channel is not None:
            self._channel.on_ack(int(m.command), int(m.result))
        elif t == "PARAM_VALUE":
            name = m.param_id.decode(errors="replace") if isinstance(m.param_id, bytes) else str(m.param_id)
            self._params[name.rstrip("\0")] = (float(m.param_value), int(m.param_type))
        elif t == "STATUSTEXT":
            text = m.text.decode(errors="replace") if isinstance(m.text, bytes) else str(m.text)
            self._heard(text.rstrip("\0"), "says")

    def _drain(self, gcs: Any) -> None:
        while True:
            m = gcs.recv_match(blocking=False)
            if m is None:
                return
            self._handle(m)

    def _read_console(self, force: bool = False) -> None:
        """Note the SITL's own console lines about the flight (PX4 reports its precland states
        only there: "Precland: switching to ...", "Lost landing target ..."), and read its
        dataflash truth (ArduCopter), a few times a second."""
        if self._log_path is None or (self.now_s() < self._console_next_s and not force):
            return
        self._console_next_s = self.now_s() + 0.25
        if self._truth is not None and self._home_set:
            self._truth.poll(self.home)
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
                self._heard(line, "console")

    # -- the loop -------------------------------------------------------------------------------
    def _step(self, gcs: Any, tick: Callable[[], None] | None, fail: Callable[[], str | None] | None) -> None:
        """One turn of the bridge's loop: the SITL alive, its words read and judged, its messages
        handled, the camera and the daemon served."""
        what = self._phase
        if self._proc is not None and self._proc.poll() is not None:
            exited = f"the SITL exited (code {self._proc.returncode}) while {what}"
            raise FlightFailed(exited) if self._landing else SitlStartFault(exited)
        self._read_console()
        if self._sensor_fault is not None:
            # When and at what load: SIH's baro losses follow the machine's load (README).
            armed = f", {self.now_s() - self._armed_s:.1f} s after arming" if self._armed_s is not None else ""
            lost = (f"the simulator lost its sensors while {what} ({self._sensor_fault!r}; {self.now_s():.1f} s "
                    f"after its start{armed}, load average {os.getloadavg()[0]:.1f})")  # fmt: skip
            if not self._landing:
                raise SitlStartFault(lost)
            raise FlightFailed(lost)
        why = fail() if fail is not None else None
        if why is None and self._failsafe is not None and self._armed:
            why = f"the autopilot declared a failsafe ({self._failsafe!r})"
        if why:
            raise FlightFailed(f"{why} while {what}; the autopilot's last words: {self.last_words() or '-'}")
        self._drain(gcs)
        if tick is not None:
            tick()
        time.sleep(0.002)

    def _wait(
        self,
        gcs: Any,
        until: Callable[[], bool],
        timeout_s: float,
        what: str,
        tick: Callable[[], None] | None = None,
        fail: Callable[[], str | None] | None = None,
    ) -> None:
        """Loop until ``until()``; ``fail()`` returning a text ends the flight with that reason."""
        self._phase = what
        end = time.monotonic() + timeout_s
        while not until():
            if time.monotonic() > end:
                raise FlightFailed(
                    f"timed out after {timeout_s:.0f} s while {what} (mode {self.ap.mode_name(self._custom_mode)}, "
                    f"{self.height_m:.1f} m up); the autopilot's last words: {self.last_words() or '-'}"
                )
            self._step(gcs, tick, fail)

    # -- the flight ---------------------------------------------------------------------------------
    def fly(self) -> BridgeResult:
        """Fly once; always returns the result (``failure`` says why a flight did not land)."""
        from pymavlink import mavutil  # lazily: only the bridges need it

        from landing_target.mavlink.sender import open_sender

        restarts: list[str] = []
        try:
            check_loopback_only()
        except LandingTargetError as exc:
            self.result.failure = str(exc)
            return self.result
        while True:
            with tempfile.TemporaryDirectory(prefix=f"lt-{self.kind}-sitl-") as tmp:
                try:
                    self._start(Path(tmp))
                    result = self._fly(mavutil, open_sender)
                except SitlStartFault as exc:
                    # Only before the landing began: a landing is never flown twice.
                    if len(restarts) + 1 < self.attempts:
                        restarts.append(str(exc))
                        log.warning("%s; starting the SITL afresh (start %d of %d)", exc, len(restarts) + 1,
                                    self.attempts)  # fmt: skip
                        self._stop()
                        self._reset()
                        continue
                    result = self.result
                    result.failure = f"the SITL failed to start {self.attempts} times; the last: {exc}"
                except LandingTargetError as exc:
                    result = self.result
                    result.failure = str(exc)
                except Exception as exc:  # the JSON line is printed on every outcome
                    log.exception("the SITL bridge failed")
                    result = self.result
                    result.failure = f"the bridge failed while {self._phase}: {type(exc).__name__}: {exc}"
                finally:
                    self._stop()
            if self._channel is not None:
                result.commands = list(self._channel.log)
            result.sitl_restarts = restarts
            return result

    def _turn_to(self, gcs: Any, tick: Callable[[], None], yaw_rad: float) -> None:
        """Turn the hovering vehicle to the scenario's start heading before the landing: the
        command acknowledged, the simulator's own heading within 2 deg of it and the autopilot
        back in its hover mode (the landing-mode command needs it)."""
        assert self._channel is not None
        got = self.ap.heading_command(yaw_rad)
        assert got is not None
        cmd, params = got

        def off() -> float:
            return abs((float(self._att[2]) - yaw_rad + math.pi) % (2 * math.pi) - math.pi)

        self._channel.run(f"turning to heading {math.degrees(yaw_rad):.0f} deg", cmd, params,
                          confirm=lambda: off() < math.radians(2.0), confirm_timeout_s=30.0)  # fmt: skip
        settled = self.now_s() + 3.0
        self._wait(gcs, lambda: self.now_s() > settled, 10.0, "settling on the start heading", tick,
                   lambda: None if self._armed else "the autopilot disarmed")  # fmt: skip

    def _hold(self, gcs: Any, tick: Callable[[], None]) -> None:
        """Hold at the landing's start height for ``hold_s`` (the camera and the daemon running as
        in flight) and measure how far the autopilot's own estimate wanders."""
        assert self._channel is not None
        if self.kind == "px4":
            for msg_id in (MSG_LOCAL_POSITION_NED, MSG_POSITION_TARGET_LOCAL_NED):
                self._request_stream(msg_id, 20.0)
        t0 = self.now_s()
        self._holding = True
        try:
            self._wait(gcs, lambda: self.now_s() >= t0 + self.hold_s, self.hold_s + 30.0, "holding", tick,
                       lambda: None if self._armed else "the autopilot disarmed")  # fmt: skip
        finally:
            self._holding = False
        settle = t0 + min(HOLD_SETTLE_S, self.hold_s / 2)
        got = hold_spread(self._hold_est, settle)
        if got is None:
            log.warning("the autopilot sent no position estimate while holding: hold not measured")
            return
        self.result.hold_rms_m, self.result.hold_axis_sd_m = got
        # ArduCopter reports POSITION_TARGET_LOCAL_NED as (0, 0, 0) through a GUIDED takeoff's
        # hold: only a setpoint that is not all zero is one the autopilot uses.
        if any(n or e for _, n, e in self._hold_sp):
            vs = hold_error(self._hold_est, self._hold_sp, settle)
            self.result.hold_setpoint_rms_m = vs[0] if vs is not None else None

    def _request_stream(self, msg_id: int, hz: float) -> None:
        """SET_MESSAGE_INTERVAL, acknowledged and confirmed by the message arriving after it."""
        assert self._channel is not None
        name = MSG_NAMES.get(msg_id, str(msg_id))
        t_req = self.now_s()
        self._channel.run(
            f"requesting {name} at {hz:g} Hz", MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz),
            confirm=lambda: self._seen.get(name, -1.0) > t_req, confirm_timeout_s=3.0,
        )  # fmt: skip

    def _set_mode(self, custom_mode: int, step: str) -> None:
        assert self._channel is not None
        self._channel.run(
            step, MAV_CMD_DO_SET_MODE, self.ap.mode_params(custom_mode),
            confirm=lambda: self._custom_mode == custom_mode, confirm_timeout_s=3.0,
        )  # fmt: skip

    def _verify_params(self, gcs: Any, tick: Callable[[], None]) -> None:
        """Read back every parameter the bridge set: one the firmware does not know, or one that
        did not take, ends the flight before it begins."""
        self._phase = "reading back the bridge's parameters"
        for name, want in self.ap.parameters().items():
            for _ in range(3):
                self._params.pop(name, None)
                gcs.mav.param_request_read_send(gcs.target_system, gcs.target_component, name.encode(), -1)
                end = self.now_s() + 1.5
                while name not in self._params and self.now_s() < end:
                    self._step(gcs, tick, None)
                if name in self._params:
                    break
            else:
                raise FlightFailed(f"parameter {name}: the autopilot does not know it (no PARAM_VALUE to 3 requests)")
            raw, ptype = self._params[name]
            got = param_value(raw, ptype, bytewise=self.kind == "px4")
            if not math.isclose(got, want, rel_tol=1e-4, abs_tol=1e-6):
                raise FlightFailed(f"parameter {name} is {got:g} on the autopilot; the bridge set {want:g}")

    def _setup_signing(self, gcs: Any, secret: bytes, tick: Callable[[], None]) -> None:
        """SETUP_SIGNING with our key (ArduPilot takes it only disarmed, answers nothing, and
        then signs on every link): confirmed by a HEARTBEAT that verifies with the key, sent at
        most three times, else the flight fails naming it."""
        from landing_target.mavlink.signing import timestamp_from_unix_ns

        self._phase = "setting up MAVLink 2 signing"
        for attempt in range(3):
            t_sent = self.now_s()
            gcs.mav.setup_signing_send(gcs.target_system, gcs.target_component, list(secret),
                                       timestamp_from_unix_ns(time.time_ns()))  # fmt: skip
            while self.now_s() < t_sent + 3.0:
                self._step(gcs, tick, None)
                if self._signed_heartbeat_s > t_sent:
                    self.result.signing = (
                        f"set up on the SITL (SETUP_SIGNING, send {attempt + 1}); the daemon's stream "
                        + ("signed" if self.sign_targets else "NOT signed (the check that the SITL ignores it)")
                    )
                    log.info("the SITL signs with our key: %s", self.result.signing)
                    return
        raise FlightFailed("SETUP_SIGNING sent 3 times: no HEARTBEAT signed with our key came back; "
                           f"the autopilot's last words: {self.last_words() or '-'}")  # fmt: skip

    def _fly(self, mavutil: Any, open_sender: Any) -> BridgeResult:
        ap = self.ap
        if ap.gcs_url.startswith("tcp:"):
            self._wait_port(int(ap.gcs_url.rsplit(":", 1)[1]), 60.0)
        gcs = mavutil.mavlink_connection(ap.gcs_url, source_system=255, source_component=190)
        if gcs.wait_heartbeat(timeout=60) is None:
            raise SitlStartFault("the SITL sent no HEARTBEAT within 60 s")
        mav_cfg = self.sc.config.mavlink
        secret: bytes | None = None
        if self.signing_key is not None:
            from landing_target.config.signing_key import load_signing_key

            secret = load_signing_key(self.signing_key).secret
            # The GCS link verifies what the SITL signs (and accepts it unsigned before that);
            # ArduPilot takes unsigned input on its channel 0 (this link) whatever the key.
            gcs.setup_signing(secret, sign_outgoing=False, allow_unsigned_callback=lambda _mav, _msg_id: True)
            assert self._log_path is not None
            mav_cfg = replace(mav_cfg, signing_key_file=self.signing_key if self.sign_targets else None,
                              signing_state_dir=self._log_path.parent)  # fmt: skip
        landing_cfg = self.sc.config.landing
        sender = open_sender(
            mav_cfg, url=ap.companion_url, autopilot=self.kind, clock=SystemClock(),
            camera_offset_frd_m=self.sc.config.camera.mount.offset_frd_m,
            yaw_align=landing_cfg.align if landing_cfg is not None else None,
            distance_range_m=distance_range_for(self.sc.config),
            gimbal_mount=self.sc.config.camera.mount if self.sc.config.camera.mount.stabilised else None,
        )  # fmt: skip
        # The pose arrives as it is; a real camera's latency is the daemon's real processing here.
        rng = np.random.default_rng(self.seed)
        camera = CameraSim(
            self.sc.config, replace(self.sc.camera, latency_s=0.0), rng,
            scene_board(self.sc.config, self.sc.other_pads_ne_m), pad_yaw_rad=self.sc.pad_yaw_rad,
            gimbal=self.sc.gimbal,
        )
        camera.renderer = BoundedRenderer(camera.renderer, rng)  # type: ignore[assignment]
        pipeline = Pipeline(self.sc.config)
        pad = np.array([self.pad_ne[0], self.pad_ne[1], 0.0])
        stats = self.result.landing
        last_tick = [time.monotonic()]

        def tick() -> None:
            sender.poll()
            now = time.monotonic_ns()
            h = self.height_m
            if self._landing:
                t = time.monotonic()
                stats.add_time(h, t - last_tick[0])
                last_tick[0] = t
            # No frames before they are looked at: a SITL beside a renderer that takes a whole core
            # loses CPU where it can least afford it. ArduCopter's AC_PrecLand looks from arming on;
            # PX4's precland only in its mode, so on PX4 the camera is off through the takeoff and
            # runs for a --sitl-hold (measured as in flight) and the landing. (SIH loses its simulated
            # baro while taking off at a rate that follows the machine's load; with the camera off
            # there it still did, 3 of the first 12 starts at load 13-17: the renderer is not why.)
            looking = (self._armed if self.kind == "ardupilot" else self._holding) or self._landing
            if self._pose_t_ns == 0 or not looking or not camera.due(now):
                return
            state = VehicleState(self._pose_t_ns, self._pos_ned.copy(), np.zeros(3), self._att.copy(),
                                 np.zeros(3), np.zeros(3))  # fmt: skip
            if self._mount_pitch_deg is not None:
                camera.set_gimbal_pitch(math.radians(self._mount_pitch_deg))
            cf = camera.capture(state, pad)
            camera.next_capture_ns = now + round(1e9 / self.sc.camera.fps)
            frame = cf.frame
            if self._landing and h < self.blank_below_m:
                frame = replace(frame, image=blank_frame(frame.image.shape))
            searching = self._armed if self.kind == "ardupilot" else self._landing
            if cf.pad_in_view and self.result.pad_in_view_s is None and searching:
                self.result.pad_in_view_s = self.now_s()
            result = pipeline.process(frame)
            self.result.frames += 1
            self.result.frames_with_target += result.target is not None
            if self._landing:
                stats.add_frame(h)
            n_dist = sender.distance_sent
            if sender.submit(result):
                if sender.distance_sent > n_dist and sender.last_distance is not None:
                    truth = true_range_m(state.position_ned_m, state.attitude_rad)
                    sent_m = sender.last_distance.current_distance_cm / 100.0
                    self.result.distance_errors_m.append((truth, sent_m - truth))
                self.result.messages_sent += 1
                if self._landing:
                    stats.add_sent(self.now_s(), h)
                    f = sender.last_fields
                    if f is not None and f.frame == MAV_FRAME_LOCAL_FRD and h > 0.3:
                        self.result.level_target_errors_m.append((h, level_target_error_m(f, state, pad)))
                    if self.kind == "px4" and f is not None and self._est_ne is not None:
                        self._sent.append(SentTarget(self.now_s(), (f.x_m, f.y_m), (float(state.position_ned_m[0]),
                                          float(state.position_ned_m[1])), (float(self._est_ne[0]),
                                          float(self._est_ne[1])), h))  # fmt: skip

        def send(cmd: int, params: Sequence[float]) -> None:
            p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
            gcs.mav.command_long_send(gcs.target_system, gcs.target_component, cmd, 0, *p)

        self._channel = CommandChannel(send, lambda: self._step(gcs, tick, None), self.now_s, self.last_words)
        ch = self._channel
        try:
            self._phase = "requesting the simulator's truth and the autopilot's state"
            for msg_id, hz in (*ap.truth_messages, (MSG_GLOBAL_POSITION_INT, 20.0), (MSG_EXTENDED_SYS_STATE, 5.0)):
                self._request_stream(msg_id, hz)
            if self.sitl_mount:
                self._request_stream(MSG_SERVO_OUTPUT_RAW, 50.0)
            if self.kind == "px4":
                # Its estimate and setpoint, for the touchdown's breakdown (:mod:`.sitl_breakdown`) only:
                # not a confirmed handshake (without them the breakdown is null, the flight the same).
                for msg_id in (MSG_LOCAL_POSITION_NED, MSG_POSITION_TARGET_LOCAL_NED):
                    send(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / 20.0))
            self._verify_params(gcs, tick)
            if secret is not None:
                self._setup_signing(gcs, secret, tick)
            # Arming is refused until the EKF and GPS are ready (15-40 s after boot): asked again
            # every 2 s for 120 s while the answer is a refusal.
            self._phase = "arming"
            deadline = self.now_s() + 120.0
            while not (self._armed and (ap.guided_mode is None or self._custom_mode == ap.guided_mode)):
                if self.now_s() > deadline:
                    raise FlightFailed(f"not armed in {ap.mode_name(ap.guided_mode)} within 120 s; "
                                       f"the autopilot's last words: {self.last_words() or '-'}")  # fmt: skip
                if ap.guided_mode is not None and self._custom_mode != ap.guided_mode:
                    # ArduPilot SITL's RC mode switch turns the first GUIDED into STABILIZE 2-3 s
                    # after boot; the mode is read back and set again until it stays.
                    self._set_mode(ap.guided_mode, f"setting {ap.mode_name(ap.guided_mode)}")
                if not self._armed:
                    ch.run("arming", MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), confirm=lambda: self._armed,
                           deadline_s=max(1.0, deadline - self.now_s()), retry_results=(1, 2, 4),
                           retry_interval_s=2.0)  # fmt: skip
            h0 = self.height_m
            self._phase = "taking off"
            ch.run("taking off", MAV_CMD_NAV_TAKEOFF, ap.takeoff_params(self.alt, self.home[2]),
                   confirm=lambda: self.height_m > h0 + 0.3, confirm_timeout_s=8.0)  # fmt: skip
            disarmed = lambda: None if self._armed else f"the autopilot disarmed {self.height_m:.1f} m up"  # noqa: E731
            self._wait(gcs, lambda: ap.takeoff_ended(self._custom_mode, self.height_m, self.alt), 90,
                       "climbing", tick, disarmed)  # fmt: skip
            if self.sc.start_yaw_rad:
                self._turn_to(gcs, tick, self.sc.start_yaw_rad)
            if self.hold_s > 0:
                self._hold(gcs, tick)
            t_land = self.now_s()
            self.result.landing_start_yaw_deg = math.degrees(float(self._att[2]))
            if self.sc.config.landing is not None and self.sc.config.landing.distance_sensor:
                # The autopilot's own rangefinder reading, to hold against the truth (not part of
                # the confirmed handshakes: an autopilot without a rangefinder sends none).
                # ArduCopter: RANGEFINDER. PX4: DISTANCE_SENSOR (what it took in) and ALTITUDE
                # (its EKF's height above the ground).
                for msg_id in (MSG_RANGEFINDER,) if self.kind == "ardupilot" else (MSG_DISTANCE_SENSOR, MSG_ALTITUDE):
                    send(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / 10.0))
            self._landing = True
            last_tick[0] = time.monotonic()
            self._set_mode(ap.landing_mode, f"entering {ap.mode_name(ap.landing_mode)}")

            # Disarming on the ground ends a landing; disarming in the air is a failure, and so is
            # leaving the landing mode or hanging above the ground.
            def down() -> bool:
                on_ground = self.height_m <= 1.0
                return self._landed_state == MAV_LANDED_STATE_ON_GROUND or (not self._armed and on_ground)

            lowest = [self.height_m, self.now_s()]
            reentries = [0]

            def landing_fails() -> str | None:
                if not self._armed:
                    return f"the autopilot disarmed {self.height_m:.1f} m up"
                if self._custom_mode != ap.landing_mode:
                    left = f"the autopilot left {ap.mode_name(ap.landing_mode)} for {ap.mode_name(self._custom_mode)}"
                    if reentries[0] >= MAX_REENTRIES:
                        return f"{left} ({MAX_REENTRIES} times)"
                    # Asked again, a bounded number of times (a commander taking the mode back
                    # once is no reason to give up a landing; doing it again and again is).
                    reentries[0] += 1
                    self._set_mode(ap.landing_mode, f"{left} {self.height_m:.1f} m up: entering it again")
                if self.height_m < lowest[0] - 0.2:
                    lowest[:] = [self.height_m, self.now_s()]
                elif self.now_s() - lowest[1] > STALL_S:
                    return f"no descent for {STALL_S:.0f} s at {self.height_m:.2f} m"
                return None

            self._wait(gcs, down, self.timeout_s, "landing", tick, landing_fails)
            r = self.result
            r.landed = True
            r.time_to_land_s = self.now_s() - t_land
            if self._truth is not None:
                self._read_console(force=True)
                r.truth_correction_ne_m = self._truth.correction_ne_m
                r.truth_source = (
                    f"SIM_STATE corrected by the SITL's dataflash SIM2 ({self._truth.pairs} pairs read)"
                    if self._truth.correction_ne_m is not None
                    else "SIM_STATE (1 cm steps: the SITL's dataflash log was not readable)"
                )
                if self._truth.latest_ne_m is not None:
                    # The SITL's own double-precision position, the newest the log holds.
                    self._pos_ned[:2] = np.array(self._truth.latest_ne_m)
            else:
                r.truth_source = "HIL_STATE_QUATERNION (SIH ground truth, 1e-7 degree steps)"
            contact = contact_row(self._trace) if self.kind == "px4" else None
            if contact is not None:
                # SIH's soft ground lets a vehicle sink through the pad's plane while it still moves:
                # the touchdown is where it met that plane (sitl_breakdown); where it rested is kept too.
                r.touchdown_rest_error_m = float(np.linalg.norm(self._pos_ned[:2] - self.pad_ne))
                self._pos_ned[:2] = np.array(contact.truth_ne_m)
            r.touchdown_error_m = float(np.linalg.norm(self._pos_ned[:2] - self.pad_ne))
            r.other_pads_m = {
                name: round(float(np.linalg.norm(self._pos_ned[:2] - self.pad_ne - np.array(ne))), 4)
                for name, ne in self.sc.other_pads_ne_m
            }
            r.other_pad_ids_seen = pipeline.other_pad_ids_seen
            r.touchdown_yaw_deg = math.degrees(float(self._att[2]))
            r.pad_yaw_deg = math.degrees(self.sc.pad_yaw_rad)
            if self._trace:
                pad_ne = (float(self.pad_ne[0]), float(self.pad_ne[1]))
                r.touchdown_breakdown = breakdown(self._trace, self._sent, pad_ne)
                if self.trace_path is not None:
                    write_trace(self.trace_path, self._trace, self._sent, pad_ne)
            if self._est_ne is not None:
                r.touchdown_estimate_error_m = float(np.linalg.norm(self._est_ne - self.pad_ne))
            # ArduPilot says "PrecLand: Target Found"; PX4's console "switching to horizontal approach".
            found = next(
                (t for t, s in r.status if "Target Found" in s or "switching to horizontal approach" in s), None
            )
            r.target_found_s = found
        except CommandFailed as exc:
            raise FlightFailed(str(exc)) from exc
        finally:
            self.result.dropped = dict(sender.stats().dropped)
            if sender.gimbal is not None:
                self.result.gimbal = gimbal_summary(sender.gimbal, self._mount_pitches)
            if sender.yaw is not None:
                al = sender.yaw.aligner
                self.result.yaw_turns = [f"{al.turns_sent} turns, state {al.state} {al.stop_reason}".strip(),
                                         *sender.yaw.acks]  # fmt: skip
            sender.close()
            gcs.close()
        return self.result
