"""The closed-loop simulator: the pure models, the scenario files, and short real landings with
the daemon's pipeline and MAVLink sender in the loop over UDP and a pseudo-terminal."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from landing_target.camera.recording import read_frame_entries, read_metadata, read_truth
from landing_target.errors import ConfigError
from landing_target.sim.camera_sim import CameraSim, CameraSimParams
from landing_target.sim.control import PosControlParams, PositionController
from landing_target.sim.late_los import hover_on_late_los
from landing_target.sim.precland import (
    ArduCopterFlightModel,
    InertialFrame,
    Mission,
    PosVelEKF,
    PrecLand,
    PrecLandParams,
    PrecLandStateMachine,
    Status,
    StatusLog,
    TargetMessage,
    TargetState,
)
from landing_target.sim.runner import ROCKING_ALARM, SAMPLE_PERIOD_S, Sample, _oscillation, rocking, run_scenario
from landing_target.sim.scenario import STANDARD_SCENARIOS, load_scenario
from landing_target.sim.vehicle import (
    AirframeParams,
    AttitudeCommand,
    WindParams,
    calm_wind,
    initial_state,
    step,
    wind_step,
)
from landing_target.synth.descent import r_ned_body
from landing_target.vision.geometry import los_angles

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "sitl" / "scenarios"


def _short(tmp_path: Path, name: str = "short", transport: str = "udp", alt: float = 6.0, extra: str = "") -> Path:
    """A short nominal landing: 6 m up, the pad 1.5 m away, everything else nominal."""
    f = tmp_path / f"{name}.toml"
    f.write_text(
        f'name = "{name}"\nconfig = "{(ROOT / "sitl" / "pad_640x360.toml").as_posix()}"\n'
        "duration_max_s = 40.0\n"
        f"[start]\noffset_ne_m = [0.9, 1.2]\naltitude_m = {alt}\n"
        "[camera]\nlatency_ms = 40.0\nprocessing_ms = 15.0\n"
        f'[autopilot]\nplnd_lag_s = 0.06\nland_alt_low_m = 3.0\n[link]\ntransport = "{transport}"\n{extra}',
        encoding="utf-8",
    )
    return f


# --- the vehicle -------------------------------------------------------------------------------


def test_vehicle_tilts_to_accelerate_and_hovers_level() -> None:
    p = AirframeParams()
    s = initial_state(np.array([0.0, 0.0, -10.0]))
    forward = AttitudeCommand(0.0, math.radians(-10.0), 0.0, 0.0)  # nose down: accelerate north
    for _ in range(200):
        s = step(s, forward, np.zeros(3), 0.005, p)
    assert s.attitude_rad[1] == pytest.approx(math.radians(-10.0), abs=math.radians(0.5))
    assert s.velocity_ned_m_s[0] > 1.0  # ~g tan(10 deg) = 1.7 m/s^2 minus drag, for 1 s
    assert abs(s.position_ned_m[2] + 10.0) < 0.05  # thrust was raised to hold the height
    level = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
    for _ in range(4000):
        s = step(s, level, np.zeros(3), 0.005, p)
    assert abs(s.velocity_ned_m_s[0]) < 0.05  # drag bleeds off the speed


def test_wind_pushes_downwind_and_gusts_vary() -> None:
    p = AirframeParams()
    wp = WindParams(mean_ned_m_s=(0.0, 4.0, 0.0), gust_sigma_m_s=1.0, gust_peak_m_s=3.0, gusts_per_min=30.0)
    rng = np.random.default_rng(1)
    s, w = initial_state(np.array([0.0, 0.0, -10.0])), calm_wind()
    level = AttitudeCommand(0.0, 0.0, 0.0, 0.0)
    speeds = []
    for _ in range(4000):
        w = wind_step(w, wp, 0.005, rng)
        speeds.append(float(np.linalg.norm(w.velocity_ned_m_s(wp))))
        s = step(s, level, w.velocity_ned_m_s(wp), 0.005, p)
    assert s.velocity_ned_m_s[1] > 2.0  # drifting east with the wind
    assert np.std(speeds) > 0.3


def test_touchdown_stops_the_vehicle() -> None:
    s = initial_state(np.array([0.0, 0.0, -0.3]))
    down = AttitudeCommand(0.0, 0.0, 0.0, -1.0)
    for _ in range(400):
        s = step(s, down, np.zeros(3), 0.005, AirframeParams())
    assert s.landed and s.altitude_m == 0.0 and not np.any(s.velocity_ned_m_s)


def test_position_controller_integrator_holds_against_steady_wind() -> None:
    """PSC_VELXY_I learns the wind: in 5 m/s of steady wind the vehicle settles on its target,
    and the integrator holds the drag the wind exerts (0.25/s * 5 m/s, upwind)."""
    air = AirframeParams()
    pc = PositionController(PosControlParams())
    s = initial_state(np.array([0.0, 0.0, -5.0]))
    wind = np.array([0.0, 5.0, 0.0])
    for _ in range(int(40 / 0.005)):
        cmd = pc.update(s, np.zeros(2), np.zeros(2), 0.0, 0.0, 0.005)
        s = step(s, cmd, wind, 0.005, air)
    assert np.linalg.norm(s.position_ned_m[:2]) < 0.01
    assert pc.integrator_mss[1] == pytest.approx(-air.drag_per_s * 5.0, rel=0.05)
    assert math.degrees(s.attitude_rad[0]) == pytest.approx(-7.3, abs=0.5)  # leaning into it (west)


def test_trajectory_shaping_keeps_the_acceleration_and_jerk_limits() -> None:
    """A target 4 m off is reached along a path within WPNAV_ACCEL (2.5 m/s/s) and PSC_JERK_XY
    (5 m/s/s/s), overshooting a little, and a target shaking 20 cm at 2 Hz (what a lag-mismatched
    estimate does) moves the desired position by a few centimetres only."""
    p = PosControlParams()
    dt = 0.005
    pc = PositionController(p)
    s = initial_state(np.array([0.0, 0.0, -10.0]))
    pc.init(s)
    target = np.array([2.4, 3.2])
    last = np.zeros(2)
    furthest = 0.0
    for _ in range(int(12 / dt)):
        pc.input_pos_vel(s, target, np.zeros(2), dt)
        a = pc.accel_desired_ne_mss
        assert np.linalg.norm(a) <= p.accel_max_mss + 1e-9
        assert np.linalg.norm(a - last) <= p.jerk_max_msss * dt + 1e-9
        last = a.copy()
        assert pc.pos_desired_ne_m is not None
        furthest = max(furthest, float(pc.pos_desired_ne_m @ target) / float(np.linalg.norm(target)))
    assert pc.pos_desired_ne_m is not None
    assert np.linalg.norm(pc.pos_desired_ne_m - target) < 0.01
    # The shaping's two square-root stages (gains 1 and 2 /s) are a 0.7-damped pair near the end:
    # a few per cent overshoot of the linear span (13.5 cm measured), not a swing.
    assert furthest < float(np.linalg.norm(target)) + 0.2
    pc.init(s)
    swing = []
    for i in range(int(10 / dt)):
        shake = 0.2 * math.copysign(1.0, math.sin(2 * math.pi * 2.0 * i * dt))
        pc.input_pos_vel(s, np.array([shake, 0.0]), np.zeros(2), dt)
        assert pc.pos_desired_ne_m is not None
        if i * dt > 5.0:
            swing.append(float(pc.pos_desired_ne_m[0]))
    assert max(swing) - min(swing) < 0.05


# --- the autopilot's estimator ------------------------------------------------------------------


def test_posvel_ekf_converges_and_rejects_an_outlier_by_nis() -> None:
    f = PosVelEKF()
    f.init(0.0, 1.0, 0.0, 4.0)
    for _ in range(50):
        f.predict(0.1, 0.0, 0.25)
        f.fuse_pos(2.0, 0.01)
    assert f.x[0] == pytest.approx(2.0, abs=0.01)
    assert f.pos_nis(2.0, 0.01) < 1.0 < f.pos_nis(5.0, 0.01)


def _fly_wobble(lag_param_s: float, true_delay_s: float) -> float:
    """Roll a vehicle hovering at 10 m over a target at the origin back and forth (3 deg, 1 Hz)
    and feed PrecLand the true line of sight ``true_delay_s`` late; return the RMS error of its
    target estimate."""
    rate = 400.0
    dt = 1 / rate
    status = StatusLog()
    pl = PrecLand(PrecLandParams(lag_s=lag_param_s), rate, status)
    pos = np.array([0.0, 0.0, -10.0])
    delay_steps = round(true_delay_s * rate)
    history: list[np.ndarray] = []
    errs = []
    for i in range(int(12 * rate)):
        t_ms = int(i * dt * 1000)
        roll = math.radians(3.0) * math.sin(2 * math.pi * 1.0 * i * dt)
        r = r_ned_body(roll, 0.0, 0.0)
        history.append(r)
        if i % 27 == 0 and i >= delay_steps:  # ~15 Hz camera
            r_then = history[i - delay_steps]
            los_body = r_then.T @ (np.zeros(3) - pos)
            ax, ay = los_angles(los_body)
            pl.handle_msg(TargetMessage(ax, ay, float(np.linalg.norm(los_body)), 12), t_ms)
        pl.update(t_ms, InertialFrame(t_ms, dt, np.zeros(3), r, np.zeros(3)), pos, 0.0, 10.0)
        est = pl.target_position_ne_m()
        if est is not None and i > 6 * rate:
            errs.append(float(np.linalg.norm(est)))
    assert status.first("PrecLand: Target Found") is not None
    assert status.first("PrecLand: Init Complete") is not None
    return float(np.sqrt(np.mean(np.square(errs))))


def test_plnd_lag_compensates_only_when_it_matches_the_delay() -> None:
    matched = _fly_wobble(0.135, 0.135)
    mismatched = _fly_wobble(0.02, 0.135)
    # 3 deg of roll swinging at 1 Hz changes by up to 2.5 deg in 115 ms: up to 0.4 m at 10 m
    # before the filter smooths it (about 9 cm RMS after it).
    assert matched < 0.01
    assert mismatched > 10 * matched and mismatched > 0.05


def _hover_rocking(lag_param_s: float, delay_s: float = 0.137, height_m: float = 20.0) -> tuple[float, float]:
    """Closed loop, no rendering: the simulated ArduCopter holds over the pad at ``height_m``
    on a perfect camera's line of sight arriving ``delay_s`` late, in light turbulence;
    (rocking, horizontal RMS m) over the last 15 s of 25."""
    tr = hover_on_late_los(height_m, lag_param_s, delay_s, 1, 25.0, 10.0, start_ne_m=(0.3, -0.2), noise_rad=0.0)
    r = rocking(tr.roll_pitch_rad, SAMPLE_PERIOD_S)
    assert r is not None
    return r[0], float(np.sqrt(np.mean(np.square(tr.distance_m))))


def test_plnd_lag_too_long_makes_the_vehicle_rock_and_matched_does_not() -> None:
    """The latency scenarios' 137 ms delay at 20 m: PLND_LAG 0.25 s rotates each line of sight
    with an attitude from before the picture, and the loop rocks (tilt coming back most of the
    way every ~2.5 s, the vehicle tens of centimetres off); matched, it holds within a few cm."""
    matched_rock, matched_rms = _hover_rocking(0.14)
    long_rock, long_rms = _hover_rocking(0.25)
    assert matched_rock < 0.4 < ROCKING_ALARM < long_rock
    assert matched_rms < 0.06 and long_rms > 3 * matched_rms


def test_latency_scenarios_rock_only_when_plnd_lag_is_too_long() -> None:
    """The scenario files themselves, rendered, through the daemon's pipeline and sender: the
    mismatched one (PLND_LAG 0.25 s against 137 ms) rocks, the matched one does not, and both
    still land close (the swing shrinks with height)."""
    mism = run_scenario(load_scenario(SCENARIOS / "latency_mismatched.toml"), seed=0)
    match = run_scenario(load_scenario(SCENARIOS / "latency_matched.toml"), seed=0)
    assert mism.rocking is not None and match.rocking is not None and mism.rocking_period_s is not None
    assert mism.rocking > ROCKING_ALARM > 0.4 > match.rocking
    assert 1.5 < mism.rocking_period_s < 3.0
    assert mism.tilt_rms_deg is not None and match.tilt_rms_deg is not None
    assert mism.tilt_rms_deg > 1.5 * match.tilt_rms_deg
    assert mism.landed and match.landed
    assert mism.touchdown_error_m is not None and mism.touchdown_error_m < 0.10


def test_target_lost_after_two_seconds_without_messages() -> None:
    status = StatusLog()
    pl = PrecLand(PrecLandParams(), 100.0, status)
    pos = np.array([0.0, 0.0, -5.0])
    eye = np.eye(3)
    for i in range(600):
        t_ms = i * 10
        if i < 300 and i % 7 == 0:
            pl.handle_msg(TargetMessage(0.0, 0.0, 5.0, 12), t_ms)
        pl.update(t_ms, InertialFrame(t_ms, 0.01, np.zeros(3), eye, np.zeros(3)), pos, 0.0, 5.0)
    texts = [s for _, s in status.entries]
    assert texts == ["PrecLand: Target Found", "PrecLand: Init Complete", "PrecLand: Target Lost"]
    lost_t = status.first("PrecLand: Target Lost")
    assert lost_t is not None and 4.9 < lost_t < 5.1  # last message at ~2.94 s, + 2 s
    assert pl.state is TargetState.RECENTLY_LOST


def test_lost_target_descends_then_retries_from_higher_up() -> None:
    """PLND_STRICT = 1: keep descending PLND_TIMEOUT s after the target was last used, then
    climb back 1.5 m above where it was last seen (PLND_RET_BEHAVE = 0)."""
    status = StatusLog()
    pl = PrecLand(PrecLandParams(strict=1, retry_timeout_s=1.0), 100.0, status)
    sm = PrecLandStateMachine(pl)
    pos = np.array([1.0, 2.0, -5.0])
    eye = np.eye(3)
    seen = []
    for i in range(800):
        t_ms = i * 10
        if i < 300 and i % 7 == 0:
            pl.handle_msg(TargetMessage(0.0, 0.0, 5.0, 12), t_ms)
        pl.update(t_ms, InertialFrame(t_ms, 0.01, np.zeros(3), eye, np.zeros(3)), pos, 0.0, 5.0)
        st, goto = sm.update(pos)
        seen.append((t_ms, st, goto))
    lost_ms = 1000 * (status.first("PrecLand: Target Lost") or 0.0)
    retry_ms = 1000 * (status.first("PrecLand: Retrying") or 0.0)
    init_ms = 1000 * (status.first("PrecLand: Init Complete") or 0.0)
    assert lost_ms > 4900
    # Seen but not yet initialised: "never seen", the failsafe (hold, then land).
    assert all(st is Status.FAILSAFE for t, st, _ in seen if t < init_ms - 10)
    # Then descending, through the loss, until PLND_TIMEOUT has passed since the last output.
    assert all(st is Status.DESCEND for t, st, _ in seen if init_ms + 10 < t < retry_ms)
    retrying = [g for t, st, g in seen if st is Status.RETRYING]
    assert retrying and retrying[0] is not None
    assert np.allclose(retrying[0], [1.0, 2.0, -6.5])
    assert sm.retry_count == 1


def test_land_holds_its_height_for_hover_s_then_descends() -> None:
    s = initial_state(np.array([0.0, 0.0, -10.0]))
    ap = ArduCopterFlightModel(PrecLandParams(), 200.0, s, Mission(hover_s=2.0))
    early = ap.update(replace(s, t_ns=1_900_000_000), 0.005)
    late = ap.update(replace(s, t_ns=2_100_000_000), 0.005)
    assert early.climb_rate_m_s == 0.0
    assert late.climb_rate_m_s < 0.0


def test_unsupported_frame_is_dropped_with_one_statustext() -> None:
    status = StatusLog()
    pl = PrecLand(PrecLandParams(), 100.0, status)
    pl.handle_msg(TargetMessage(0.1, 0.1, 5.0, 0), 0)
    pl.handle_msg(TargetMessage(0.1, 0.1, 5.0, 0), 10)
    assert [s for _, s in status.entries] == ["Plnd: Frame not supported "]


def test_oscillation_measures_the_swing_high_up_apart_from_the_quiet_end() -> None:
    """From 3 s after arrival: a 0.3 m swing while above 5 m, 2 cm of wander below it."""
    samples = []
    for i in range(int(40 / SAMPLE_PERIOD_S)):
        t = i * SAMPLE_PERIOD_S
        alt = 15.0 - 0.5 * t
        amp = 0.3 if alt >= 5.0 else 0.02
        n = amp * math.cos(2 * math.pi * t / 4.5)
        pos = np.array([n, 0.0, -alt])
        samples.append(Sample(t, pos, np.zeros(3), np.zeros(3), np.array([n, 0.0]), "LAND"))
    osc = _oscillation(samples)
    assert osc is not None and osc.high_rms_m is not None and osc.estimate_rms_m is not None
    assert osc.high_rms_m == pytest.approx(0.3 / math.sqrt(2), rel=0.1)
    assert osc.swing_max_m == pytest.approx(0.3, abs=0.01)
    assert osc.rms_m < osc.high_rms_m  # the quiet last metres dilute the whole-span figure
    assert osc.estimate_rms_m == pytest.approx(osc.rms_m)


def test_rocking_tells_an_oscillating_tilt_from_tilting_after_noise() -> None:
    """A tilt swinging at 2.1 s under noise rocks (near 1, its period found); the same noise
    through a first-order lag (tilting after gusts) does not; too short a span says nothing."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 30.0, SAMPLE_PERIOD_S)
    swing = np.column_stack([0.05 * np.sin(2 * math.pi * t / 2.1), 0.03 * np.cos(2 * math.pi * t / 2.1 + 0.4)])
    noisy_swing = swing + rng.normal(0.0, 0.01, swing.shape)
    back, period = rocking(noisy_swing, SAMPLE_PERIOD_S) or (0.0, 0.0)
    assert back > 0.8 and back > ROCKING_ALARM
    assert period == pytest.approx(2.1, abs=0.15)
    lagged = np.zeros_like(swing)
    white = rng.normal(0.0, 0.02, swing.shape)
    for i in range(1, len(t)):  # 1 s time constant
        lagged[i] = lagged[i - 1] + (white[i] - lagged[i - 1]) * SAMPLE_PERIOD_S / 1.0
    back_lagged, _ = rocking(lagged, SAMPLE_PERIOD_S) or (1.0, 0.0)
    assert back_lagged < 0.4
    assert rocking(swing[:100], SAMPLE_PERIOD_S) is None  # 5 s: shorter than two 5 s lags
    assert rocking(np.zeros((400, 2)), SAMPLE_PERIOD_S) is None  # never tilted


def test_camera_at_the_pad_level_sees_no_pad_and_does_not_fail() -> None:
    """A vehicle sitting on the ground with its camera exactly at the pad's level (as a real
    SITL's vehicle is on its takeoff point: a PX4 bridge flight failed there): the pad plane is
    seen edge-on, as nothing, where the plane-to-image map is singular."""
    sc = load_scenario(SCENARIOS / "nominal.toml")
    cam = CameraSim(sc.config, CameraSimParams(), np.random.default_rng(0))
    down_m = float(sc.config.camera.mount.offset_frd_m[2])
    s = initial_state(np.array([0.0, 0.0, -down_m]))  # the lens on the pad's centre
    cf = cam.capture(s, np.zeros(3))
    model = cam.renderer.camera
    assert cf.frame.image.shape[:2] == (model.height_px, model.width_px)
    assert not cf.pad_in_view
    assert int(cf.frame.image.max()) - int(cf.frame.image.min()) < 60  # plain ground and noise


# --- scenarios ----------------------------------------------------------------------------------


def test_every_scenario_file_loads() -> None:
    names = {load_scenario(f).name for f in SCENARIOS.glob("*.toml")}
    assert set(STANDARD_SCENARIOS) <= names


def test_scenario_errors_name_the_key(tmp_path: Path) -> None:
    f = _short(tmp_path, extra="[wind]\nmean_ne_m_s = [1.0]\n")
    with pytest.raises(ConfigError, match=r"wind\.mean_ne_m_s: expected a list of 2"):
        load_scenario(f)
    g = _short(tmp_path, name="typo", extra="[camera2]\nfps = 3\n")
    with pytest.raises(ConfigError, match="camera2: unknown key"):
        load_scenario(g)


# --- closed loop --------------------------------------------------------------------------------


def test_short_nominal_landing_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The CI landing: the daemon's pipeline and sender over UDP 127.0.0.1, simulated time."""
    from landing_target.cli.main import main

    rec, png = tmp_path / "rec", tmp_path / "t.png"
    code = main(["sim", "--scenario", str(_short(tmp_path)), "--json", "--plot", str(png), "--record", str(rec)])
    assert code == 0
    out = capsys.readouterr().out.strip().splitlines()
    res = json.loads(out[-1])
    assert res["landed"] is True
    assert res["touchdown_error_m"] < 0.05
    assert res["frames_with_target"] > 0.6 * res["frames"]
    assert res["messages_sent"] == res["frames_with_target"] == res["messages_received"]
    assert 10.0 < res["message_rate_hz"] < 16.0
    assert res["latency_ms"] == pytest.approx(57.0, abs=1.0)  # 40 camera + 15 processing + 2 link
    assert any("PrecLand: Init Complete" in line for line in out)
    assert png.read_bytes()[:4] == b"\x89PNG"
    # The recording is one replay reads: frames, truth and the MAVLink the autopilot received.
    assert read_metadata(rec)["source"] == "sim"
    entries = read_frame_entries(rec)
    assert len(entries) >= res["frames"]  # frames still in the camera pipe at touchdown too
    assert len(read_truth(rec)) == len(entries)
    assert (rec / "mavlink.tlog").stat().st_size > 0
    replayed = tmp_path / "replay.jsonl"
    cfg = str(ROOT / "sitl" / "pad_640x360.toml")
    assert main(["replay", str(rec), "--config", cfg, "--json-out", str(replayed)]) == 0
    lines = replayed.read_text(encoding="utf-8").splitlines()
    assert len(lines) == len(entries)


def test_landing_over_a_pseudo_terminal(tmp_path: Path) -> None:
    r = run_scenario(load_scenario(_short(tmp_path, "pty", transport="pty", alt=3.0)), seed=3)
    assert r.landed and r.touchdown_error_m is not None and r.touchdown_error_m < 0.05
    assert r.messages_received == r.messages_sent > 20


def test_gustys_wind_alone_holds_a_perfect_camera_several_cm_off_the_pad() -> None:
    """bench_wind_floor's premise: on the true line of sight with a matched PLND_LAG, gusty's wind
    keeps the vehicle far further off the pad than nominal's light air (so gusty's touchdown
    error is the wind's, README)."""
    rms = {}
    for name in ("nominal", "gusty"):
        sc = load_scenario(ROOT / "sitl" / "scenarios" / f"{name}.toml")
        tr = hover_on_late_los(1.5, sc.autopilot.lag_s, 0.057, 3, 30.0, 10.0, start_ne_m=(0.0, 0.0),
                               wind_params=sc.wind)
        rms[name] = float(np.sqrt(np.mean(tr.distance_m**2)))
    assert rms["nominal"] < 0.06
    assert rms["gusty"] > 0.06 and rms["gusty"] > 2.5 * rms["nominal"], rms


def test_latency_jitter_reaches_the_pairing_and_a_perfect_compensation_takes_it_out() -> None:
    # latency_jitter.toml's delays (77-177 ms, PLND_LAG at their mean) over the simulated ArduCopter.
    run = partial(hover_on_late_los, 5.0, 0.127, 0.077, 2, 12.0, 4.0)
    jittered = run(delay_jitter_s=0.1)
    compensated = run(delay_jitter_s=0.1, compensate=True)
    steady = hover_on_late_los(5.0, 0.127, 0.127, 2, 12.0, 4.0)
    assert 0.115 < float(np.mean(jittered.delay_s)) < 0.14 and float(np.std(jittered.delay_s)) > 0.02
    # ArduPilot pairs each message with its attitude PLND_LAG before arrival: with the delay off it,
    # the line of sight sent is turned by the attitude change in between ...
    assert float(np.sqrt(np.mean(jittered.pairing_error_rad**2))) > 1e-4
    # ... and not when the delay is PLND_LAG, or when the line of sight is turned to that attitude.
    assert float(np.max(steady.pairing_error_rad)) < 1e-6  # acos of a rounded 1
    assert float(np.max(compensated.pairing_error_rad)) < 1e-6  # acos of a rounded 1
    assert len(jittered.pairing_error_rad) == len(compensated.pairing_error_rad) > 100
