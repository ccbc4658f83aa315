"""Pure parts of the MAVLink package: URLs, vehicle-state history, time sync, parameter advice, config."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.mavlink.params import (
    Expectations,
    check_ardupilot,
    check_px4,
    decode_param_value,
    encode_param_value,
)
from landing_target.mavlink.timesync import TimeSyncEstimator
from landing_target.mavlink.vehicle_state import VehicleStateHistory, slerp
from landing_target.model.link_url import LinkUrl, UrlError, parse_url
from landing_target.model.rotation import quaternion_to_rotation
from landing_target.sim.mavlink_autopilot import ARDUPILOT_DEFAULT_PARAMS, hover_trajectory

MS = 1_000_000
S = 1_000 * MS


def test_parse_url() -> None:
    assert parse_url("serial:/dev/ttyAMA0:921600") == LinkUrl("serial", "/dev/ttyAMA0", 921600, False)
    assert parse_url("serial:/dev/ttyAMA0:921600:rtscts").rtscts
    assert parse_url("udpout:127.0.0.1:14550") == LinkUrl("udpout", "127.0.0.1", 14550)
    assert parse_url("udpin:127.0.0.1:14540").kind == "udpin"
    assert parse_url("tcp:127.0.0.1:5760").number == 5760
    for bad in ("serial:/dev/ttyS0", "serial:/dev/ttyS0:12345", "udp:1.2.3.4:5", "tcp:host:99999", "tcp::5"):
        with pytest.raises(UrlError):
            parse_url(bad)


def test_history_interpolates_position_and_attitude() -> None:
    h = VehicleStateHistory()
    for i in range(0, 101):
        t_s = i * 0.02
        p, v, q = hover_trajectory(t_s)
        h.add_position(i * 20 * MS, p, v)
        h.add_attitude(i * 20 * MS, q)
    for t_s in (0.013, 0.5071, 1.2345, 1.999):
        s = h.at(int(t_s * 1e9))
        assert s is not None
        p, _, q = hover_trajectory(t_s)
        assert np.linalg.norm(s.position_ned_m - p) < 2e-4
        r_err = quaternion_to_rotation(s.q_ned_body_wxyz).T @ quaternion_to_rotation(q)
        assert math.acos(min(1.0, (np.trace(r_err) - 1) / 2)) < 1e-4
    assert h.at(-1) is None  # before the history
    assert h.at(2_000 * MS + 51 * MS) is None  # too far past the newest sample
    p_last, v_last, _ = hover_trajectory(2.0)
    s = h.at(2_000 * MS + 30 * MS)  # a short extrapolation by the velocity
    assert s is not None and np.allclose(s.position_ned_m, p_last + 0.03 * v_last)


def test_history_refuses_gaps_and_stale_samples() -> None:
    h = VehicleStateHistory(max_gap_ns=200 * MS)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    z = np.zeros(3)
    assert h.add_position(0, z, z) and h.add_attitude(0, q)
    assert h.add_position(500 * MS, np.ones(3), z) and h.add_attitude(500 * MS, q)
    assert h.at(250 * MS) is None  # a 500 ms hole is not interpolated across
    assert not h.add_position(400 * MS, z, z)  # older than the newest: ignored
    assert not h.add_attitude(600 * MS, np.array([2.0, 0.0, 0.0, 0.0]))  # not a unit quaternion
    assert h.at(500 * MS) is not None


def test_slerp_shortest_path() -> None:
    a = np.array([1.0, 0.0, 0.0, 0.0])
    b = -np.array([math.cos(0.5), 0.0, 0.0, math.sin(0.5)])  # same rotation as +q, other sign
    mid = slerp(a, b, 0.5)
    assert abs(abs(mid[0]) - math.cos(0.25)) < 1e-9


def test_timesync_round_trips_prefer_the_shortest() -> None:
    ts = TimeSyncEstimator()
    true_offset = 7_000_000_000
    assert ts.offset_ns is None
    ts.add_one_way(1_000 * MS + true_offset - 3 * MS, 1_000 * MS)  # arrived 3 ms after stamping
    assert ts.offset_ns == true_offset - 3 * MS
    # Asymmetric delays: a long round trip biases the midpoint; the short one wins.
    ts.add_round_trip(2_000 * MS, 2_001 * MS + true_offset, 2_020 * MS)  # out 1 ms, back 19 ms
    ts.add_round_trip(3_000 * MS, 3_001 * MS + true_offset, 3_002 * MS)  # 1 ms each way
    assert ts.offset_ns == true_offset
    assert ts.uncertainty_ns == 1 * MS
    assert ts.to_remote_ns(10) == 10 + true_offset
    # An answer that took too long is ignored.
    assert not ts.add_round_trip(4_000 * MS, 0, 4_500 * MS)
    assert ts.rejected_round_trips == 1
    # One answer far off is a suspect, not a reboot: ignored, counted, the estimate kept.
    assert not ts.add_round_trip(5_000 * MS, 5 * MS, 5_002 * MS)
    assert ts.suspect and ts.outlier_round_trips == 1 and ts.offset_ns == true_offset
    # A clock that restarted (reboot): the next answers agree with it, so it is a jump,
    # reported on the third, and the estimate starts over from them.
    assert not ts.add_round_trip(5_100 * MS, 105 * MS, 5_102 * MS)
    assert ts.add_round_trip(5_200 * MS, 205 * MS, 5_202 * MS)
    assert not ts.suspect
    assert ts.offset_ns is not None and abs(ts.offset_ns - (5 * MS - 5_001 * MS)) <= MS


def test_timesync_bad_answers_that_disagree_are_never_a_reboot() -> None:
    # Every answer garbage (issue 16: each one was taken as a reboot, 450 requests a second).
    rng = np.random.default_rng(4)
    ts = TimeSyncEstimator()
    for k in range(3):
        ts.add_round_trip(k * 1_000 * MS, k * 1_000 * MS + MS + 7 * S, k * 1_000 * MS + 2 * MS)
    for k in range(3, 300):
        t = k * 1_000 * MS
        assert not ts.add_round_trip(t, int(rng.integers(0, 2**62)), t + 2 * MS)
    assert ts.outlier_round_trips == 297
    assert ts.offset_ns is not None and abs(ts.offset_ns - 7 * S) <= MS


def test_clock_jump_filter_believes_only_agreeing_stamps() -> None:
    from landing_target.mavlink.timesync import ClockJumpFilter

    f = ClockJumpFilter()
    assert [f.check(5 * S + k * MS, k * 20 * MS) for k in range(5)] == ["ok"] * 5
    # A forged stamp 30 s off, then good ones: dropped, the reference unchanged.
    assert f.check(35 * S, 100 * MS) == "outlier"
    assert f.check(5 * S, 120 * MS) == "ok"
    # Alternating forged and good stamps never make a jump.
    assert {f.check(-3 * S if k % 2 else 5 * S, (140 + 20 * k) * MS) for k in range(50)} == {"ok", "outlier"}
    # A reboot: the stamps that follow agree, the third is the jump.
    t = 2_000 * MS
    assert [f.check(-2 * S, t + k * 20 * MS) for k in range(4)] == ["outlier", "outlier", "jump", "ok"]
    assert f.last_jump_ns == -7 * S


def test_param_values_bytewise_for_px4() -> None:
    for kind in ("ardupilot", "px4"):
        for value, ptype in ((3, 6), (-2, 6), (25, 2), (0.02, 9)):
            wire = encode_param_value(kind, value, ptype)
            assert decode_param_value(kind, wire, ptype) == pytest.approx(value, rel=1e-6)
    assert encode_param_value("px4", 3, 6) != 3.0  # PX4 copies the int's bytes into the float
    assert encode_param_value("ardupilot", 3, 6) == 3.0


def test_ardupilot_advice_names_param_and_value() -> None:
    good = {n: float(v) for n, v, _ in ARDUPILOT_DEFAULT_PARAMS}
    assert check_ardupilot(good, Expectations()) == []
    bad = dict(good, PLND_TYPE=2.0, PLND_YAW_ALIGN=9000.0, PLND_CAM_POS_X=0.0)
    advice = check_ardupilot(bad, Expectations(camera_offset_frd_m=(0.12, 0.0, 0.0)))
    lines = [a.line() for a in advice]
    assert any(line.startswith("set PLND_TYPE = 1 (now 2)") for line in lines)
    assert any(line.startswith("set PLND_YAW_ALIGN = 0 (now 9000)") for line in lines)
    assert any(line.startswith("set PLND_CAM_POS_X = 0.12 (now 0)") for line in lines)
    # PLND_LAG against the measured latency (clamped to ArduPilot's 0.02..0.25 s range).
    lag = check_ardupilot(good, Expectations(latency_s=0.09))
    assert [a.param for a in lag] == ["PLND_LAG"] and lag[0].wanted == pytest.approx(0.09)
    assert check_ardupilot(dict(good, PLND_LAG=0.08), Expectations(latency_s=0.09)) == []
    missing = check_ardupilot({}, Expectations())
    assert "missing" in missing[0].line()


def test_px4_advice() -> None:
    assert check_px4({"PLD_BTOUT": 5.0}, Expectations()) == []
    advice = check_px4({"PLD_BTOUT": 0.3}, Expectations())
    assert advice and advice[0].line().startswith("set PLD_BTOUT = 1 (now 0.3)")


def _write_config(tmp_path: Path, configs: Path, mavlink: str) -> Path:
    text = (configs / "nested_pad.toml").read_text()
    text = text.replace(
        'calibration = "camera_1280x720.yaml"', f'calibration = "{configs / "camera_1280x720.yaml"}"'
    )
    path = tmp_path / "c.toml"
    path.write_text(text + "\n[mavlink]\n" + mavlink)
    return path


def test_config_section(tmp_path: Path, configs: Path) -> None:
    cfg = load_config(_write_config(tmp_path, configs, 'url = "udpout:127.0.0.1:14550"\nautopilot = "px4"\n'))
    m = cfg.mavlink
    assert (m.url, m.autopilot, m.component_id, m.max_frame_age_ms, m.position_valid) == (
        "udpout:127.0.0.1:14550",
        "px4",
        191,
        250.0,
        False,
    )
    assert load_config(configs / "nested_pad.toml").mavlink.url is None  # old configs still load
    with pytest.raises(ConfigError, match=r"mavlink.url: 'serial:/dev/x'"):
        load_config(_write_config(tmp_path, configs, 'url = "serial:/dev/x"\n'))
    with pytest.raises(ConfigError, match=r"mavlink.autopilot"):
        load_config(_write_config(tmp_path, configs, 'autopilot = "inav"\n'))
    with pytest.raises(ConfigError, match=r"mavlink.max_frame_age"):
        load_config(_write_config(tmp_path, configs, "max_frame_age_ms = 0\n"))
    with pytest.raises(ConfigError, match=r"mavlink.rate_hz: unknown key"):
        load_config(_write_config(tmp_path, configs, "rate_hz = 3\n"))


def _cli(argv: list[str]) -> int:
    import argparse

    from landing_target.cli import check_autopilot

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    check_autopilot.add_parser(sub)
    args = parser.parse_args(["check-autopilot", *argv])
    code: int = args.run(args)
    return code


def test_check_autopilot_cli(tmp_path: Path, configs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot

    cfg = _write_config(tmp_path, configs, "")
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sim.start()
        ok = ["--config", str(cfg), "--mavlink", sim.url, "--timeout", "5", "--latency-ms", "25"]
        assert _cli([*ok, "--target-lost-below", "0"]) == 0
        out = capsys.readouterr().out
        assert "autopilot: ardupilot (system 1, component 1)" in out and "PLND_ORIENT = 25" in out
        # By default a target lost below 1 m must still end in a landing: ArduCopter's default
        # PLND_ALT_MIN (0.75 m) would have it climb back to retry from 1 m.
        assert _cli(ok) == 1
        assert "WARNING: set PLND_ALT_MIN = 1.3 (now 0.75)" in capsys.readouterr().out
        sim.params["PLND_ALT_MIN"] = (1.5, 9)
        sim.params["PLND_STRICT"] = (2, 2)
        assert _cli([*ok, "--target-lost-below", "1.2"]) == 1
        out = capsys.readouterr().out
        assert "WARNING: set PLND_STRICT = 1 (now 2): 2 hovers" in out and "set PLND_ALT_MIN" not in out
        sim.params["PLND_STRICT"] = (1, 2)
        sim.params["PLND_CAM_POS_Y"] = (0.07, 9)
        sim.params["PLND_TYPE"] = (0, 2)
        assert _cli(["--config", str(cfg), "--mavlink", sim.url, "--timeout", "5"]) == 1
        out = capsys.readouterr().out
        assert "WARNING: set PLND_TYPE = 1 (now 0)" in out
        assert "WARNING: set PLND_CAM_POS_Y = 0 (now 0.07)" in out
    with pytest.raises(ConfigError):
        _cli(["--config", str(tmp_path / "absent.toml")])
    from landing_target.cli.main import main

    # Through the real entry point: one line and exit 2 for a bad URL, 1 when nobody answers.
    assert main(["check-autopilot", "--config", str(cfg), "--mavlink", "udp:x:1"]) == 2
    assert main(["check-autopilot", "--config", str(cfg), "--mavlink", "udpout:127.0.0.1:9", "--timeout", "0.3"]) == 1
    err = capsys.readouterr().err
    assert "config error" in err and "no autopilot heartbeat" in err and "Traceback" not in err


def test_timesync_follows_a_clock_running_slow() -> None:
    # A PX4 SITL in lockstep keeps simulation time, measured at 0.944x the wall clock on a busy
    # machine: a constant offset from a 16 s old round trip was 0.7 s off; the fitted rate is not.
    ts = TimeSyncEstimator()
    off0 = -7_824_000 * MS

    def remote(t_ns: int) -> int:
        return int(0.944 * t_ns) + off0

    for k in range(20):
        t = (5 + k) * 1_000 * MS
        assert not ts.add_round_trip(t, remote(t + MS // 2), t + MS)  # drift is not a reboot
    est = ts.to_remote_ns(25_000 * MS)
    assert est is not None and abs(est - remote(25_000 * MS)) < MS
    # Newer one-way stamps than the round trips bound the offset from below.
    ts.add_one_way(remote(26_000 * MS) + 50 * MS, 26_000 * MS)
    est = ts.to_remote_ns(26_000 * MS)
    assert est is not None and est >= remote(26_000 * MS) + 50 * MS


def test_timesync_follows_a_clock_whose_rate_changes() -> None:
    # A lockstep SITL on a loaded machine: 0.9x the wall clock, then 0.55x from t = 20 s (both
    # measured within one flight). Round trips once a second cannot follow the change quickly;
    # the one-way stamps (100 a second, each 0-20 ms late) can, and hold the estimate.
    rng = np.random.default_rng(1)
    ts = TimeSyncEstimator()

    def remote(t_ns: int) -> int:
        t_s = t_ns / 1e9
        return round(1e9 * (0.9 * min(t_s, 20.0) + 0.55 * max(t_s - 20.0, 0.0))) + 3_000 * MS

    errors = []
    for k in range(3_000):  # 10 ms steps over 30 s
        t = 10 * MS * k
        stamp = remote(t)
        ts.add_one_way(stamp - stamp % MS, t + int(rng.uniform(0, 20) * MS))  # time_boot_ms, late
        if k % 100 == 50:
            assert not ts.add_round_trip(t, remote(t + 2 * MS), t + 4 * MS)
        if k > 300 and k % 7 == 0:
            est = ts.to_remote_ns(t)
            assert est is not None
            errors.append(abs(est - remote(t)))
    # Within the history's 50 ms extrapolation even right after the step; a few ms otherwise.
    assert max(errors) < 40 * MS, max(errors) / MS
    assert float(np.median(errors)) < 5 * MS


def test_target_loss_advice_px4_final_approach_reaches_above_the_blind_height() -> None:
    from landing_target.mavlink.params import Expectations, check_px4

    defaults = {"PLD_BTOUT": 5.0, "PLD_FAPPR_ALT": 0.1}
    assert check_px4(defaults, Expectations()) == []  # the daemon's own check: unchanged
    advice = check_px4(defaults, Expectations(target_lost_below_m=3.0))
    got = [(a.param, a.current, a.wanted) for a in advice]
    assert got == [("PLD_FAPPR_ALT", 0.1, 3.3), ("MPC_LAND_CRWL", None, 0.7)]
    assert "Lost landing target while landing" in advice[0].reason
    fine = {"PLD_BTOUT": 5.0, "PLD_FAPPR_ALT": 3.5, "MPC_LAND_SPEED": 0.7, "MPC_LAND_CRWL": 0.7}
    assert check_px4(fine, Expectations(target_lost_below_m=3.0)) == []


def test_target_loss_advice_px4_final_approach_not_far_above_where_targets_still_come() -> None:
    from landing_target.mavlink.params import Expectations, check_px4

    # From PLD_FAPPR_ALT down precland keeps the target it took there: 3 m above a loss at 1 m
    # throws away the targets of the last 2 m.
    crawl = {"MPC_LAND_SPEED": 0.7, "MPC_LAND_CRWL": 0.7}
    advice = check_px4({"PLD_BTOUT": 5.0, "PLD_FAPPR_ALT": 3.0, **crawl}, Expectations(target_lost_below_m=1.0))
    assert [(a.param, a.current, a.wanted) for a in advice] == [("PLD_FAPPR_ALT", 3.0, 1.3)]
    assert "ignores the ones still coming" in advice[0].reason
    assert check_px4({"PLD_BTOUT": 5.0, "PLD_FAPPR_ALT": 1.8, **crawl}, Expectations(target_lost_below_m=1.0)) == []


def test_px4_crawl_advice_the_last_metre_no_slower_than_the_landing_speed() -> None:
    from landing_target.mavlink.params import Expectations, check_px4

    base = {"PLD_BTOUT": 5.0, "PLD_FAPPR_ALT": 1.3, "MPC_LAND_SPEED": 0.8}
    advice = check_px4({**base, "MPC_LAND_CRWL": 0.3}, Expectations(target_lost_below_m=1.0))
    assert [(a.param, a.current, a.wanted) for a in advice] == [("MPC_LAND_CRWL", 0.3, 0.8)]
    assert "blind" in advice[0].reason
    assert check_px4({**base, "MPC_LAND_CRWL": 0.8}, Expectations(target_lost_below_m=1.0)) == []
    assert check_px4({**base, "MPC_LAND_CRWL": 0.3}, Expectations()) == []  # no loss expected: no advice
