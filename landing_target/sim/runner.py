"""The closed loop on simulated time: vehicle -> camera -> the daemon's pipeline and MAVLink
sender -> a real link -> the simulated autopilot -> the vehicle.

Time is the simulation's own (nanoseconds from 0) and runs as fast as the machine allows. One
fixed step (``loop_rate_hz``) advances wind, vehicle and autopilot; the camera captures when a
period has passed; a frame reaches the daemon ``latency`` after its mid-exposure instant and its
message leaves ``processing`` later (modelled times, so a run is reproducible; the pipeline's
real wall time is measured and reported beside them). Bytes really cross a UDP socket on
127.0.0.1 or a pseudo-terminal; the loop waits for each message to arrive before going on, and
the autopilot acts on it ``link delay`` later.

Frames: local NED around the pad's starting point on the ground (see :mod:`.vehicle`).
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from landing_target.camera.calibration import calibration_to_dict
from landing_target.camera.recording import RecordingWriter
from landing_target.clock import ManualClock
from landing_target.pipeline import Pipeline
from landing_target.sim.camera_sim import CameraSim, CapturedFrame
from landing_target.sim.link import AutopilotEnd
from landing_target.sim.precland import ArduCopterFlightModel, TargetMessage
from landing_target.sim.scenario import Scenario
from landing_target.sim.scene_pads import scene_board
from landing_target.sim.vehicle import AirframeParams, calm_wind, initial_state, step, wind_step
from landing_target.types import FloatArray, FrameResult
from landing_target.vision.geometry import r_ned_body, rotation_to_quaternion_wxyz

log = logging.getLogger(__name__)

SAMPLE_PERIOD_S = 0.05
STATE_PERIOD_NS = 20_000_000  # LOCAL_POSITION_NED / ATTITUDE_QUATERNION at 50 Hz, as asked
OSCILLATION_SETTLE_S = 3.0
# The wobble is also reported above this height on its own: a PLND_LAG that does not match the
# delay turns an attitude change into an apparent target move of height x angle, so that is
# where it shows, while the last metres of a landing are quiet either way.
OSCILLATION_HIGH_ALT_M = 5.0
# Rocking is looked for at periods up to twice this (a copter's position loop swings in 4-10 s).
ROCKING_MAX_LAG_S = 5.0
# From here the tilt comes back most of the way it leaned, period after period: the control loop
# itself oscillates (0.8-0.9 with PLND_LAG 0.11 s longer than the delay; 0-0.4 when matched).
ROCKING_ALARM = 0.6


class Companion(Protocol):
    """The daemon's side of the link as the loop drives it (its TargetSender)."""

    def submit(self, result: FrameResult, now_ns: int) -> None: ...
    def poll(self, now_ns: int) -> None: ...
    def close(self) -> None: ...
    @property
    def messages_sent(self) -> int: ...


CompanionFactory = Callable[[Scenario, str], Companion]


@dataclass(frozen=True)
class Sample:
    """One trajectory point (every 50 ms of simulated time)."""

    t_s: float
    position_ned_m: FloatArray
    attitude_rad: FloatArray
    pad_ned_m: FloatArray
    estimate_ne_m: FloatArray | None  # the autopilot's target estimate, when acquired
    mode: str


@dataclass
class SimResult:
    scenario: str
    seed: int
    landed: bool
    touchdown_ne_m: FloatArray | None
    pad_ne_m: FloatArray
    touchdown_error_m: float | None
    time_to_land_s: float | None
    frames: int
    frames_with_target: int
    messages_sent: int
    messages_received: int
    message_rate_hz: float
    latency_ms: float | None  # capture -> the autopilot acting on it, simulated time
    pipeline_ms: float | None  # the pipeline's real wall time per frame
    pad_in_view_s: float | None
    target_found_s: float | None
    settled_rms_m: float | None  # horizontal RMS about the pad once over it (oscillation)
    settled_high_rms_m: float | None  # the same, only while above OSCILLATION_HIGH_ALT_M
    swing_max_m: float | None  # the furthest from the pad over the same span
    estimate_rms_m: float | None  # RMS error of the autopilot's target estimate, same span
    tilt_rms_deg: float | None
    rocking: float | None  # how far the tilt swings back each half period, 0..1 (see rocking())
    rocking_period_s: float | None
    retries: int
    wall_s: float
    sim_s: float
    status: list[tuple[float, str]] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)  # the daemon's parameter advice
    trajectory: list[Sample] = field(default_factory=list)
    pad: str = ""  # the pad landed on ([landing] pad), at pad_ne_m
    other_pads_m: dict[str, float] = field(default_factory=dict)  # touchdown to each other pad placed
    other_pad_ids_seen: int = 0  # markers of the other pads the pipeline saw (and ignored)
    # A stabilised camera: targets turned through the gimbal's report / left at nadir (None: no gimbal)
    gimbal_corrected: int | None = None
    gimbal_nominal: int | None = None

    def summary(self) -> dict[str, Any]:
        def r(v: float | None, nd: int = 4) -> float | None:
            return None if v is None else round(float(v), nd)

        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "landed": self.landed,
            "touchdown_error_m": r(self.touchdown_error_m),
            "time_to_land_s": r(self.time_to_land_s, 2),
            "frames": self.frames,
            "frames_with_target": self.frames_with_target,
            "messages_sent": self.messages_sent,
            "messages_received": self.messages_received,
            "message_rate_hz": r(self.message_rate_hz, 2),
            "latency_ms": r(self.latency_ms, 1),
            "pipeline_ms": r(self.pipeline_ms, 2),
            "pad_in_view_s": r(self.pad_in_view_s, 3),
            "target_found_s": r(self.target_found_s, 3),
            "settled_rms_m": r(self.settled_rms_m),
            "settled_high_rms_m": r(self.settled_high_rms_m),
            "swing_max_m": r(self.swing_max_m),
            "estimate_rms_m": r(self.estimate_rms_m),
            "tilt_rms_deg": r(self.tilt_rms_deg, 2),
            "rocking": r(self.rocking, 2),
            "rocking_period_s": r(self.rocking_period_s, 2),
            "retries": self.retries,
            "sim_s": r(self.sim_s, 2),
            "wall_s": r(self.wall_s, 2),
            "pad": self.pad,
            "other_pads_m": self.other_pads_m,
            "other_pad_ids_seen": self.other_pad_ids_seen,
            "gimbal_corrected": self.gimbal_corrected,
            "gimbal_nominal": self.gimbal_nominal,
        }


class SenderCompanion:
    """The daemon's own :class:`~landing_target.mavlink.sender.TargetSender`, on the loop's clock,
    connected to the simulated autopilot by its own URL parser and transport."""

    def __init__(self, scenario: Scenario, url: str) -> None:
        from landing_target.mavlink.sender import open_sender

        self.clock = ManualClock()
        self.sender = open_sender(
            scenario.config.mavlink,
            url=url,
            autopilot="auto",
            clock=self.clock,
            camera_offset_frd_m=scenario.config.camera.mount.offset_frd_m,
            gimbal_mount=scenario.config.camera.mount if scenario.config.camera.mount.stabilised else None,
        )

    @property
    def messages_sent(self) -> int:
        return self.sender.sent

    def submit(self, result: FrameResult, now_ns: int) -> None:
        self.clock.set(max(now_ns, self.clock.monotonic_ns()))
        self.sender.submit(result, now_ns)

    def poll(self, now_ns: int) -> None:
        self.clock.set(max(now_ns, self.clock.monotonic_ns()))
        self.sender.poll(now_ns)

    def advice(self) -> list[str]:
        return [a.line() for a in self.sender.component.advice]

    def gimbal_counts(self) -> tuple[int, int] | None:
        """(turned through the gimbal's report, left at nadir), or None without a gimbal."""
        g = self.sender.gimbal
        return None if g is None else (g.corrected, g.nominal)

    def close(self) -> None:
        self.sender.close()


def ardupilot_params(scenario: Scenario) -> dict[str, float]:
    """What the simulated ArduCopter answers PARAM_REQUEST_READ with."""
    ap = scenario.autopilot
    cam = ap.cam_pos_frd_m
    return {
        "PLND_ENABLED": 1.0,
        "PLND_TYPE": 1.0,
        "PLND_EST_TYPE": 1.0,
        "PLND_LAG": ap.lag_s,
        "PLND_YAW_ALIGN": math.degrees(ap.yaw_align_rad) * 100.0,
        "PLND_ORIENT": 25.0,
        "PLND_CAM_POS_X": cam[0],
        "PLND_CAM_POS_Y": cam[1],
        "PLND_CAM_POS_Z": cam[2],
        "PLND_STRICT": float(ap.strict),
        "PLND_RET_MAX": float(ap.retry_max),
        "PLND_TIMEOUT": ap.retry_timeout_s,
        "PLND_XY_DIST_MAX": ap.xy_dist_max_m,
        "PLND_OPTIONS": float(ap.options),
        # A gimbal that reports: a self-stabilising one (BrushlessPWM), whose reports the daemon
        # uses (mavlink/gimbal.py asks for it).
        **({"MNT1_TYPE": 7.0} if scenario.gimbal is not None and scenario.gimbal.report else {}),
    }


def _recording_meta(scenario: Scenario, seed: int) -> dict[str, Any]:
    cfg = scenario.config
    cam = cfg.camera.model
    return {
        "source": "sim",
        "fps": scenario.camera.fps,
        "width_px": cam.width_px,
        "height_px": cam.height_px,
        "config_toml": cfg.file.read_text(encoding="utf-8") if cfg.file.exists() else "",
        "config_file": cfg.file.name,
        "calibration": calibration_to_dict(cam),
        "sim": {
            "scenario": scenario.name,
            "scenario_file": str(scenario.file),
            "seed": seed,
            # The scenario may turn the mount; config_toml is the file as written.
            "mount_yaw_deg": cfg.camera.mount.yaw_deg,
        },
    }


def run_scenario(
    scenario: Scenario,
    companion_factory: CompanionFactory = SenderCompanion,
    seed: int = 0,
    record_dir: Path | None = None,
    airframe: AirframeParams | None = None,
    wait_timeout_s: float = 2.0,
) -> SimResult:
    """Fly one scenario to touchdown (or ``duration_max_s``)."""
    wall0 = time.perf_counter()
    sc = scenario
    air = airframe or AirframeParams()
    rng = np.random.default_rng(seed)
    wind_rng, cam_rng, ahrs_rng = (np.random.default_rng(s) for s in rng.integers(0, 2**63, 3))
    tilt_e = ahrs_rng.normal(0.0, sc.ahrs_tilt_sigma_rad, 2)
    ahrs_error = (float(tilt_e[0]), float(tilt_e[1]), float(ahrs_rng.normal(0.0, sc.ahrs_yaw_sigma_rad)))
    dt_s = 1.0 / sc.loop_rate_hz
    dt_ns = round(dt_s * 1e9)
    pad0 = np.zeros(3)
    pad_vel = np.array([*sc.pad_velocity_ne_m_s, 0.0])
    state = initial_state(np.array([sc.start_ne_m[0], sc.start_ne_m[1], -sc.start_altitude_m]), sc.start_yaw_rad)
    wind = calm_wind()
    scene = scene_board(sc.config, sc.other_pads_ne_m)
    camera = CameraSim(sc.config, sc.camera, cam_rng, scene, sc.pad_yaw_rad, sc.gimbal)
    pipeline = Pipeline(sc.config)
    autopilot = ArduCopterFlightModel(
        sc.autopilot,
        sc.loop_rate_hz,
        state,
        sc.mission,
        rangefinder=sc.rangefinder,
        ahrs_error_rad=ahrs_error,
    )
    writer = RecordingWriter(record_dir, _recording_meta(sc, seed), with_truth=True) if record_dir else None
    end = AutopilotEnd(
        sc.transport, tlog=record_dir / "mavlink.tlog" if record_dir else None, params=ardupilot_params(sc)
    )
    companion = companion_factory(sc, end.url)
    processing_ns = round(sc.processing_s * 1e9)
    link_ns = round(sc.link_delay_s * 1e9)
    pending: deque[CapturedFrame] = deque()
    in_flight: deque[tuple[int, int, TargetMessage]] = deque()  # (arrive_ns, capture_ns, message)
    frames = with_target = received = 0
    latencies: list[float] = []
    wall_pipeline: list[float] = []
    first_msg_ns: int | None = None
    last_msg_ns = 0
    pad_in_view_ns: int | None = None
    samples: list[Sample] = []
    next_sample_ns = 0
    next_heartbeat_ns = 0
    next_state_ns = 0
    t_ns = 0
    max_ns = round(sc.duration_max_s * 1e9)
    cmd = autopilot.update(state, dt_s)
    try:
        while t_ns < max_ns and not state.landed:
            t_ns += dt_ns
            pad = pad0 + pad_vel * (t_ns / 1e9)
            wind = wind_step(wind, sc.wind, dt_s, wind_rng)
            state = step(state, cmd, wind.velocity_ned_m_s(sc.wind), dt_s, air)
            if t_ns >= next_heartbeat_ns:
                end.send_heartbeat()
                next_heartbeat_ns += 1_000_000_000
            if t_ns >= next_state_ns:
                # The autopilot's state streams (sent once asked for): its own attitude estimate.
                next_state_ns += STATE_PERIOD_NS
                r_est = r_ned_body(*(float(a) + e for a, e in zip(state.attitude_rad, ahrs_error, strict=True)))
                end.send_state(t_ns, state.position_ned_m, state.velocity_ned_m_s, rotation_to_quaternion_wxyz(r_est))
            if camera.due(t_ns):
                cf = camera.capture(state, pad)
                pending.append(cf)
                if sc.gimbal is not None and sc.gimbal.report and camera.gimbal_report_q_wxyz is not None:
                    end.send_gimbal_status(camera.gimbal_report_q_wxyz, t_ns // 1_000_000)
                if cf.pad_in_view and pad_in_view_ns is None:
                    pad_in_view_ns = t_ns
                if writer is not None:
                    writer.write_frame(cf.frame, (cf.rvec, cf.tvec_m))
            while pending and pending[0].ready_ns + processing_ns <= t_ns:
                cf = pending.popleft()
                w0 = time.perf_counter()
                result = pipeline.process(cf.frame)
                wall_pipeline.append(time.perf_counter() - w0)
                frames += 1
                with_target += result.target is not None
                sent_before = companion.messages_sent
                companion.submit(result, t_ns)
                if companion.messages_sent > sent_before:
                    # Wait (wall time) for the bytes, so a run does not depend on scheduling.
                    got = _collect(end, t_ns, link_ns, cf.frame.t_capture_ns, in_flight, wait_timeout_s)
                    if not got:
                        log.warning("t=%.2f s: a sent LANDING_TARGET did not arrive", t_ns / 1e9)
            companion.poll(t_ns)
            _collect(end, t_ns, link_ns, None, in_flight, 0.0)
            while in_flight and in_flight[0][0] <= t_ns:
                arrive_ns, capture_ns, msg = in_flight.popleft()
                autopilot.handle_landing_target(msg, arrive_ns)
                received += 1
                latencies.append((arrive_ns - capture_ns) / 1e6)
                first_msg_ns = arrive_ns if first_msg_ns is None else first_msg_ns
                last_msg_ns = arrive_ns
            cmd = autopilot.update(state, dt_s)
            if t_ns >= next_sample_ns or state.landed:
                next_sample_ns += round(SAMPLE_PERIOD_S * 1e9)
                est = autopilot.precland.target_position_ne_m()
                samples.append(
                    Sample(
                        t_ns / 1e9,
                        state.position_ned_m.copy(),
                        state.attitude_rad.copy(),
                        pad.copy(),
                        est,
                        autopilot.mode,
                    )
                )
        advice = list(getattr(companion, "advice", list)())
        gimbal_counts = getattr(companion, "gimbal_counts", lambda: None)()
    finally:
        companion.close()
        end.close()
        if writer is not None:
            writer.close()
    pad_final = pad0 + pad_vel * (t_ns / 1e9)
    touchdown = state.position_ned_m[:2].copy() if state.landed else None
    err = float(np.linalg.norm(touchdown - pad_final[:2])) if touchdown is not None else None
    span_s = (last_msg_ns - first_msg_ns) / 1e9 if first_msg_ns is not None else 0.0
    osc = _oscillation(samples)
    found = autopilot.status.first("PrecLand: Target Found")
    return SimResult(
        scenario=sc.name,
        seed=seed,
        landed=state.landed,
        touchdown_ne_m=touchdown,
        pad_ne_m=pad_final[:2],
        touchdown_error_m=err,
        time_to_land_s=t_ns / 1e9 if state.landed else None,
        frames=frames,
        frames_with_target=with_target,
        messages_sent=companion.messages_sent,
        messages_received=received,
        message_rate_hz=(received - 1) / span_s if span_s > 0 else 0.0,
        latency_ms=float(np.mean(latencies)) if latencies else None,
        pipeline_ms=1e3 * float(np.mean(wall_pipeline)) if wall_pipeline else None,
        pad_in_view_s=pad_in_view_ns / 1e9 if pad_in_view_ns is not None else None,
        target_found_s=found,
        settled_rms_m=osc.rms_m if osc else None,
        settled_high_rms_m=osc.high_rms_m if osc else None,
        swing_max_m=osc.swing_max_m if osc else None,
        estimate_rms_m=osc.estimate_rms_m if osc else None,
        tilt_rms_deg=osc.tilt_rms_deg if osc else None,
        rocking=osc.rocking if osc else None,
        rocking_period_s=osc.rocking_period_s if osc else None,
        retries=autopilot.sm.retry_count,
        wall_s=time.perf_counter() - wall0,
        sim_s=t_ns / 1e9,
        status=list(autopilot.status.entries),
        advice=advice,
        trajectory=samples,
        pad=pipeline.pads.current.name,
        other_pads_m={
            name: round(float(np.linalg.norm(touchdown - pad_final[:2] - np.array(ne))), 4)
            for name, ne in sc.other_pads_ne_m
        } if touchdown is not None else {},
        other_pad_ids_seen=pipeline.other_pad_ids_seen,
        gimbal_corrected=gimbal_counts[0] if gimbal_counts else None,
        gimbal_nominal=gimbal_counts[1] if gimbal_counts else None,
    )


def _collect(
    end: AutopilotEnd,
    t_ns: int,
    link_ns: int,
    capture_ns: int | None,
    in_flight: deque[tuple[int, int, TargetMessage]],
    wait_s: float,
) -> bool:
    """Read what has arrived; with ``wait_s``, wait for at least one LANDING_TARGET."""
    deadline = time.monotonic() + wait_s
    while True:
        got = False
        for m in end.read(t_ns):
            if m.get_type() == "LANDING_TARGET":
                in_flight.append(
                    (
                        t_ns + link_ns,
                        capture_ns if capture_ns is not None else t_ns,
                        TargetMessage.from_message(m),
                    )
                )
                got = True
        left = deadline - time.monotonic()
        if got or left <= 0 or not end.wait_readable(left):
            return got


@dataclass(frozen=True)
class Oscillation:
    """How the vehicle moved about the pad once over it (see :func:`_oscillation`)."""

    rms_m: float  # horizontal RMS distance to the pad
    high_rms_m: float | None  # the same over the samples above OSCILLATION_HIGH_ALT_M
    swing_max_m: float  # the largest horizontal distance to the pad
    tilt_rms_deg: float
    estimate_rms_m: float | None  # RMS error of the autopilot's target estimate
    rocking: float | None  # see rocking()
    rocking_period_s: float | None


def _oscillation(samples: list[Sample]) -> Oscillation | None:
    """The motion about the pad from 3 s after the vehicle first comes within 0.5 m of it in LAND
    (past the overshoot of the move over it) until touchdown: small for a clean landing, large
    when the vehicle keeps swinging about the pad (a PLND_LAG that does not match the delay,
    strong wind). The estimate error over the same span is what drives the swinging, as opposed
    to wind; the rocking tells a loop that oscillates from one that follows gusts."""
    start = None
    for i, s in enumerate(samples):
        if s.mode == "LAND" and np.linalg.norm(s.position_ned_m[:2] - s.pad_ned_m[:2]) < 0.5:
            start = i + round(OSCILLATION_SETTLE_S / SAMPLE_PERIOD_S)
            break
    if start is None or len(samples) - start < 3:
        return None
    span = samples[start:]
    d = np.array([np.linalg.norm(s.position_ned_m[:2] - s.pad_ned_m[:2]) for s in span])
    high = np.array([-float(s.position_ned_m[2]) >= OSCILLATION_HIGH_ALT_M for s in span])
    tilt = np.array([math.degrees(math.hypot(s.attitude_rad[0], s.attitude_rad[1])) for s in span])
    e = np.array([np.linalg.norm(s.estimate_ne_m - s.pad_ned_m[:2]) for s in span if s.estimate_ne_m is not None])
    rock = rocking(np.array([s.attitude_rad[:2] for s in span]), SAMPLE_PERIOD_S)
    return Oscillation(
        rms_m=float(np.sqrt(np.mean(d * d))),
        high_rms_m=float(np.sqrt(np.mean(d[high] ** 2))) if high.any() else None,
        swing_max_m=float(d.max()),
        tilt_rms_deg=float(np.sqrt(np.mean(tilt * tilt))),
        estimate_rms_m=float(np.sqrt(np.mean(e * e))) if len(e) else None,
        rocking=rock[0] if rock else None,
        rocking_period_s=rock[1] if rock else None,
    )


def rocking(roll_pitch_rad: FloatArray, sample_period_s: float) -> tuple[float, float] | None:
    """Whether the vehicle rocks: the deepest dip of the autocorrelation of its roll and pitch
    (each about its own mean, summed) within ROCKING_MAX_LAG_S, negated, and twice the lag of
    that dip (the period). A vehicle that rocks back and forth swings back nearly as far as it
    leaned every half period (near 1: an undamped oscillation); tilting to follow gusts and a
    target estimate's noise comes back far less (0 to 0.4 in the matched-lag scenarios). None
    when the span is shorter than two ROCKING_MAX_LAG_S."""
    n = len(roll_pitch_rad)
    lags = round(ROCKING_MAX_LAG_S / sample_period_s)
    if n < 2 * lags:
        return None
    x = roll_pitch_rad - roll_pitch_rad.mean(axis=0)
    ac = np.array([float(np.sum(x[: n - k] * x[k:])) for k in range(lags + 1)])
    if ac[0] <= 0.0:
        return None
    ac /= ac[0]
    i = int(np.argmin(ac))
    return max(0.0, -float(ac[i])), 2.0 * i * sample_period_s
