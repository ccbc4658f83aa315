"""The real-SITL bridges: loopback isolation (real namespaces), and flights that run only when
a SITL binary is given (LANDING_TARGET_ARDUPILOT_SITL / LANDING_TARGET_PX4_SITL)."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from landing_target.errors import InputError
from landing_target.sim.sitl_bridge import ENV_ARDUPILOT, ENV_PX4, resolve_binary
from landing_target.sim.sitl_geometry import hold_error, ne_from_latlon

ROOT = Path(__file__).resolve().parent.parent

_CHILD = """
import socket, sys
from landing_target.sim.netns import bring_up_loopback, check_loopback_only, interfaces
bring_up_loopback()
check_loopback_only()
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("0.0.0.0", int(sys.argv[1])))   # "every address", as a SITL binds
s.settimeout(1.5)
try:
    s.recvfrom(100)
    print("reached")
except TimeoutError:
    print("isolated", ",".join(interfaces()))
"""


def _netns_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "--user", "--map-root-user", "--net", "true"], capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _netns_works(), reason="unprivileged network namespaces are not available here")
def test_a_port_bound_to_every_address_in_the_namespace_is_unreachable_from_outside() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    child = subprocess.Popen(
        ["unshare", "--user", "--map-root-user", "--net", "--", sys.executable, "-c", _CHILD, str(port)],
        stdout=subprocess.PIPE, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )  # fmt: skip
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            s.sendto(b"x", ("127.0.0.1", port))
            time.sleep(0.05)
    out, _ = child.communicate(timeout=10)
    assert out.strip() == "isolated lo"


def test_missing_binary_is_one_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_ARDUPILOT, raising=False)
    with pytest.raises(InputError, match=ENV_ARDUPILOT):
        resolve_binary(None, ENV_ARDUPILOT)
    with pytest.raises(InputError, match="not an executable"):
        resolve_binary(tmp_path / "arducopter", ENV_ARDUPILOT)


def test_px4_flights_get_the_crawl_and_blanked_ones_the_final_approach_check_autopilot_advises() -> None:
    from landing_target.sim.sitl_bridge import _advised

    assert _advised("px4", 3.0, None) == {"PLD_FAPPR_ALT": 3.3, "MPC_LAND_CRWL": 0.7}
    assert _advised("px4", 3.0, {"PLD_FAPPR_ALT": 0.1})["PLD_FAPPR_ALT"] == 0.1  # the caller's wins
    assert _advised("px4", 0.0, {"MPC_XY_P": 1.0}) == {"MPC_XY_P": 1.0, "MPC_LAND_CRWL": 0.7}
    assert _advised("px4", 0.0, {"MPC_LAND_CRWL": 0.3}) == {"MPC_LAND_CRWL": 0.3}
    assert _advised("ardupilot", 3.0, None) == {}


def test_ne_from_latlon_is_metres() -> None:
    home = (-35.363261, 149.165230, 584.0)
    ne = ne_from_latlon(home[0] + 1e-5, home[1] + 1e-5, home)
    assert ne[0] == pytest.approx(1.113, abs=0.002)
    assert ne[1] == pytest.approx(0.908, abs=0.002)


def test_hold_error_compares_each_estimate_with_the_setpoint_then_in_force() -> None:
    """The setpoint steps 1 m north at t = 5 s; the estimate follows with a 3 cm east offset and
    a 4 cm north swing. Estimates before ``from_s`` or before the first setpoint do not count."""
    import math

    sp = [(0.0, 0.0, 0.0), (5.0, 1.0, 0.0)]
    est = [(-1.0, 9.0, 9.0)]  # before any setpoint arrived
    for i in range(200):
        t = i * 0.05
        north = (1.0 if t >= 5.0 else 0.0) + 0.04 * math.sin(2 * math.pi * t / 2.0)
        est.append((t, north, 0.03))
    got = hold_error(est, sp, from_s=0.0)
    assert got is not None
    rms, (sd_n, sd_e) = got
    assert rms == pytest.approx(math.hypot(0.04 / math.sqrt(2), 0.03), rel=0.02)
    assert sd_n == pytest.approx(0.04 / math.sqrt(2), rel=0.02) and sd_e == pytest.approx(0.0, abs=1e-9)
    late = hold_error(est + [(20.0, 5.0, 5.0)], sp, from_s=19.0)  # one estimate is not a hold
    assert late is None
    assert hold_error(est, [], from_s=0.0) is None


def test_sitl_hold_without_a_sitl_or_out_of_range_is_one_line() -> None:
    scenario = str(ROOT / "sitl/scenarios/nominal.toml")
    cases = (
        (["--sitl-hold", "5"], "only with --ardupilot-sitl"),
        (["--sitl-hold", "-1", "--px4-sitl", sys.executable], "expected 0 to 600"),
        (["--sitl-param", "PLD_FAPPR_ALT", "--px4-sitl", sys.executable], "expected NAME=VALUE"),
        (["--sitl-blank-below", "30", "--px4-sitl", sys.executable], "expected 0 to 20 metres"),
        (["--sitl-signing-key", "k", "--px4-sitl", sys.executable], "ArduCopter SITL only"),
        (["--sitl-signing-key", "/nonexistent/key", "--ardupilot-sitl", sys.executable], "signing key file not found"),
        (["--sitl-unsigned-targets", "--ardupilot-sitl", sys.executable], "only with --sitl-signing-key"),
    )
    for extra, want in cases:
        out = subprocess.run(
            [sys.executable, "-m", "landing_target", "sim", "--scenario", scenario, *extra],
            capture_output=True, text=True, timeout=60, cwd=ROOT,
        )  # fmt: skip
        assert out.returncode != 0
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and want in lines[0] and "Traceback" not in out.stderr


def _fly(flag: str, binary: str, *extra: str) -> dict[str, object]:
    scenario = str(ROOT / "sitl/bridge_nominal.toml")
    out = subprocess.run(
        [sys.executable, "-m", "landing_target", "sim", "--scenario", scenario, flag, binary, "--json", *extra],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.skipif(not os.environ.get(ENV_ARDUPILOT), reason=f"set {ENV_ARDUPILOT} to an ArduCopter SITL binary")
def test_ardupilot_sitl_lands_on_the_pad() -> None:
    r = _fly("--ardupilot-sitl", os.environ[ENV_ARDUPILOT])
    assert r["landed"] is True
    # Measured from the SITL's own double-precision position (its dataflash log), not the
    # 1 cm steps of SIM_STATE; the bound for every ArduCopter landing is 3 cm.
    assert "dataflash" in str(r["truth_source"])
    assert isinstance(r["touchdown_error_m"], float) and r["touchdown_error_m"] < 0.03
    last = r["last_target_height_m"]
    assert isinstance(last, float) and last <= 1.0
    found = r["target_found_after_in_view_s"]
    assert isinstance(found, float) and found < 1.0


@pytest.mark.skipif(not os.environ.get(ENV_PX4), reason=f"set {ENV_PX4} to a PX4 SITL (SIH) px4 binary")
def test_px4_sitl_lands_on_the_pad() -> None:
    """One flight with a hold first. SIH's own hold is 7-10 cm RMS (its IMU noise), so a single
    landing is held to 35 cm, still far inside what a landing without the target does (metres
    off; 16 flights: 2.2-25.4 cm, median 11.1); the README's 15 cm figure is met by the median
    over many flights, not by each."""
    r = _fly("--px4-sitl", os.environ[ENV_PX4], "--sitl-hold", "30")
    assert r["landed"] is True
    assert isinstance(r["touchdown_error_m"], float) and r["touchdown_error_m"] < 0.35
    assert isinstance(r["hold_rms_m"], float) and r["hold_rms_m"] < 0.15
    found = r["target_found_after_in_view_s"]
    assert isinstance(found, float) and found < 1.0


class _QuietLink:
    def recv_match(self, blocking: bool = False) -> None:
        return None


def test_a_sitl_failsafe_in_its_console_ends_the_flight_at_once(tmp_path: Path) -> None:
    # PX4 reports precland states and failsafes only on its console (the SITL's stdout, which
    # the bridge keeps in its work folder); a failsafe while climbing must not be waited out, and
    # it is the flight's failure (never a restart), named with the autopilot's last words.
    from landing_target.sim.scenario import load_scenario
    from landing_target.sim.sitl_bridge import FlightFailed, SitlBridge, SitlStartFault

    bridge = SitlBridge("px4", Path(sys.executable), load_scenario(ROOT / "sitl/bridge_nominal.toml"))
    bridge._log_path = tmp_path / "sitl.log"
    bridge._log_path.write_text(
        "INFO  [px4] Startup script returned successfully\n"
        "INFO  [navigator] Precland: switching to horizontal approach\n"
        "WARN  [mc_pos_control] Failsafe: blind land\n"
        "WARN  [failsafe] Failsa"  # a line still being written is not read yet
    )
    bridge._armed = True
    t0 = time.monotonic()
    with pytest.raises(FlightFailed, match=r"declared a failsafe.*Failsafe: blind land.*while climbing"):
        bridge._wait(_QuietLink(), lambda: False, 60, "climbing")
    assert time.monotonic() - t0 < 5
    texts = [s for _, s in bridge.result.status]
    assert texts == [
        "INFO  [navigator] Precland: switching to horizontal approach",
        "WARN  [mc_pos_control] Failsafe: blind land",
    ]
    # The simulator's sensors stopping before the landing is a start fault (the SITL is restarted).
    bridge._reset()
    bridge._log_path = tmp_path / "sitl2.log"
    bridge._log_path.write_text("WARN  [health_and_arming_checks] Preflight Fail: No valid data from Baro 0\n")
    with pytest.raises(SitlStartFault, match="lost its sensors while arming"):
        bridge._wait(_QuietLink(), lambda: False, 60, "arming")


# -- the bridge's handshakes and JSON against a scripted autopilot (tests/sitl_peer.py) ----------
# The "SITL binary" is a real process speaking MAVLink over real UDP in the bridge's own network
# namespace: what is tested is the bridge's logic (commands acknowledged and confirmed, retried,
# refused; parameters read back; restarts; the JSON line), not a flight.


def _peer_binary(tmp_path: Path, script: dict[str, object]) -> Path:
    bin_dir = tmp_path / "build" / "bin"
    bin_dir.mkdir(parents=True)
    (tmp_path / "build" / "etc").mkdir()
    px4 = bin_dir / "px4"
    px4.write_text(f"#!{sys.executable}\n" + (ROOT / "tests" / "sitl_peer.py").read_text())
    px4.chmod(0o755)
    (bin_dir / "peer.json").write_text(json.dumps(script))
    return px4


def _fly_peer(tmp_path: Path, script: dict[str, object], *extra: str) -> tuple[int, dict[str, object], str]:
    binary = _peer_binary(tmp_path, script)
    scenario = str(ROOT / "sitl/bridge_nominal.toml")
    env = dict(os.environ, PX4_PARAM_MPC_XY_P="0.1", PX4_SIM_MODEL="stray")  # must not reach the SITL
    out = subprocess.run(
        [sys.executable, "-m", "landing_target", "sim", "--scenario", scenario, "--px4-sitl", str(binary),
         "--json", *extra],
        capture_output=True, text=True, timeout=120, cwd=ROOT, env=env,
    )  # fmt: skip
    last = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else "{}"
    return out.returncode, json.loads(last), out.stdout + out.stderr


_needs_netns = pytest.mark.skipif(not _netns_works(), reason="unprivileged network namespaces are not available here")


@_needs_netns
def test_a_landing_against_the_scripted_peer_prints_the_contract_and_a_clean_environment(tmp_path: Path) -> None:
    code, r, text = _fly_peer(tmp_path, {"arm_rejections": 1}, "--seed", "7")
    assert code == 0, text[-3000:]
    assert r["landed"] is True and r["failure"] is None
    assert r["sitl_restarts"] == 0 and r["sitl_restart_reasons"] == []
    assert isinstance(r["touchdown_error_m"], float)
    assert "last_target_height_m" in r and isinstance(r["landing_fps_by_height_m"], dict)
    # --seed moves the pad (the start offset) on the SITL path: seed 0 is the scenario as written.
    pad = r["pad_ne_m"]
    assert isinstance(pad, list) and pad != [-2.4, -3.2] and abs(pad[0] + 2.4) <= 0.5
    env = json.loads((tmp_path / "build" / "bin" / "env.json").read_text())
    assert env["PX4_PARAM_MPC_XY_P"] == "2" and env["PX4_SIM_MODEL"] == "sihsim_quadx"
    assert set(env) <= {"PATH", "HOME", "LANG", "LC_ALL", "PX4_SYS_AUTOSTART", "PX4_SIM_MODEL"} | {
        k for k in env if k.startswith("PX4_PARAM_")
    }
    assert "LANDING_TARGET_PRIVATE_NETNS" not in env
    # Arming was refused twice (TEMPORARILY_REJECTED) and asked again, then confirmed.
    assert "arming: MAV_CMD_COMPONENT_ARM_DISARM TEMPORARILY_REJECTED (try 1)" in text


@_needs_netns
def test_a_landing_mode_the_autopilot_refuses_fails_in_seconds_naming_command_and_answer(tmp_path: Path) -> None:
    t0 = time.monotonic()
    code, r, text = _fly_peer(tmp_path, {"set_mode": "deny"})
    assert code == 1 and r["landed"] is False, text[-3000:]
    failure = r["failure"]
    assert isinstance(failure, str)
    assert "entering AUTO_PRECLAND: MAV_CMD_DO_SET_MODE answered DENIED" in failure
    assert r["touchdown_error_m"] is None and r["sitl_restarts"] == 0
    assert time.monotonic() - t0 < 60


@_needs_netns
def test_an_accepted_landing_mode_undone_by_the_autopilot_ends_the_flight_naming_the_mode(tmp_path: Path) -> None:
    code, r, text = _fly_peer(tmp_path, {"set_mode": "undo", "statustext_at_land": "Landing on the pad"})
    assert code == 1, text[-3000:]
    failure = r["failure"]
    assert isinstance(failure, str)
    assert "left AUTO_PRECLAND for AUTO_LOITER (2 times) while landing" in failure
    assert "Landing on the pad" in failure
    assert text.count("m up: entering it again: MAV_CMD_DO_SET_MODE ACCEPTED") == 2


@_needs_netns
def test_a_parameter_the_firmware_does_not_know_is_an_error(tmp_path: Path) -> None:
    code, r, _ = _fly_peer(tmp_path, {"unknown_params": ["PLD_FAPPR_ALTX"]}, "--sitl-param", "PLD_FAPPR_ALTX=1.3")
    assert code == 1
    assert r["failure"] == "parameter PLD_FAPPR_ALTX: the autopilot does not know it (no PARAM_VALUE to 3 requests)"
    env = json.loads((tmp_path / "build" / "bin" / "env.json").read_text())
    assert env["PX4_PARAM_PLD_FAPPR_ALTX"] == "1.3"


@_needs_netns
def test_a_start_that_loses_its_sensors_is_restarted_with_its_reason(tmp_path: Path) -> None:
    code, r, text = _fly_peer(tmp_path, {"sensor_loss_starts": 1})
    assert code == 0, text[-3000:]
    assert r["landed"] is True and r["sitl_restarts"] == 1
    reasons = r["sitl_restart_reasons"]
    assert isinstance(reasons, list) and "No valid data from Baro 0" in reasons[0]
    assert re.search(r"s after its start.*load average \d", reasons[0]), reasons[0]


def test_an_ardupilot_failsafe_in_a_statustext_ends_the_flight_and_a_prearm_one_does_not() -> None:
    from pymavlink.dialects.v20 import common as mav

    from landing_target.sim.scenario import load_scenario
    from landing_target.sim.sitl_bridge import FlightFailed, SitlBridge

    bridge = SitlBridge("ardupilot", Path(sys.executable), load_scenario(ROOT / "sitl/bridge_nominal.toml"))
    link = mav.MAVLink(None, srcSystem=1, srcComponent=1)

    def say(text: str) -> None:
        m = link.statustext_encode(4, text.encode())
        m.pack(link)
        bridge._handle(m)

    say("PreArm: Throttle below failsafe")
    bridge._armed = True
    bridge._wait(_QuietLink(), lambda: True, 1, "arming")  # nothing to fail on: it is done
    say("EKF Failsafe Cleared")
    with pytest.raises(FlightFailed, match=r"declared a failsafe \('Radio Failsafe'\) while landing"):
        say("Radio Failsafe")
        bridge._wait(_QuietLink(), lambda: False, 5, "landing")


@_needs_netns
def test_the_ardupilot_path_sets_guided_again_after_the_rc_switch_and_reads_back_mav2_params(tmp_path: Path) -> None:
    binary = _peer_binary(tmp_path, {"rc_flip_s": 0.5, "arm_rejections": 1})
    copter = binary.parent / "arducopter"
    binary.rename(copter)
    scenario = str(ROOT / "sitl/bridge_nominal.toml")
    out = subprocess.run(
        [sys.executable, "-m", "landing_target", "sim", "--scenario", scenario, "--ardupilot-sitl", str(copter),
         "--json"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["landed"] is True and r["autopilot"] == "ardupilot"
    # The defaults file the bridge wrote names MAV2_* streams (SR1_* are no ArduPilot parameters),
    # and GUIDED was set again after the simulated RC switch took it away.
    assert out.stdout.count("setting GUIDED: MAV_CMD_DO_SET_MODE ACCEPTED") >= 2
    assert "entering LAND: MAV_CMD_DO_SET_MODE ACCEPTED" in out.stdout


@_needs_netns
def test_signing_is_set_up_before_arming_and_a_sitl_that_does_not_sign_fails_naming_it(tmp_path: Path) -> None:
    key = tmp_path / "signing.key"
    key.write_text("correct horse battery staple\n")
    key.chmod(0o600)
    for case, script in (("takes", {}), ("ignores", {"signing": "ignore"})):
        binary = _peer_binary(tmp_path / case, script)
        copter = binary.parent / "arducopter"
        binary.rename(copter)
        out = subprocess.run(
            [sys.executable, "-m", "landing_target", "sim", "--scenario", str(ROOT / "sitl/bridge_nominal.toml"),
             "--ardupilot-sitl", str(copter), "--json", "--sitl-signing-key", str(key)],
            capture_output=True, text=True, timeout=120, cwd=ROOT,
        )  # fmt: skip
        r = json.loads(out.stdout.strip().splitlines()[-1])
        if case == "takes":
            assert out.returncode == 0 and r["landed"] is True, (out.stdout + out.stderr)[-3000:]
            assert r["signing"] == "set up on the SITL (SETUP_SIGNING, send 1); the daemon's stream signed"
        else:
            assert out.returncode == 1 and r["landed"] is False
            assert r["failure"].startswith("SETUP_SIGNING sent 3 times: no HEARTBEAT signed with our key came back")
            assert r["signing"] is None
        assert "correct horse" not in out.stdout + out.stderr


@pytest.mark.skipif(not os.environ.get(ENV_ARDUPILOT), reason=f"set {ENV_ARDUPILOT} to an ArduCopter SITL binary")
def test_ardupilot_sitl_with_signing_takes_the_signed_stream_and_ignores_the_unsigned_one(tmp_path: Path) -> None:
    """Issue 14 on the real SITL: with our key put on it by SETUP_SIGNING, the signed stream finds
    the target and lands on the pad; the same stream unsigned is dropped (ArduPilot accepts
    unsigned input only on its channel 0), so no target is ever found and LAND comes down where
    it started, metres from the pad."""
    key = tmp_path / "signing.key"
    key.write_text("9f" * 32 + "\n")
    key.chmod(0o600)
    signed = _fly("--ardupilot-sitl", os.environ[ENV_ARDUPILOT], "--sitl-signing-key", str(key))
    assert signed["landed"] is True and signed["target_found"] is True
    assert "daemon's stream signed" in str(signed["signing"])
    assert isinstance(signed["touchdown_error_m"], float) and signed["touchdown_error_m"] < 0.03
    unsigned = _fly("--ardupilot-sitl", os.environ[ENV_ARDUPILOT], "--sitl-signing-key", str(key),
                    "--sitl-unsigned-targets")  # fmt: skip
    assert "NOT signed" in str(unsigned["signing"])
    assert unsigned["target_found"] is False
    assert unsigned["landed"] is True  # a plain LAND where it was: the bridge reports it as it is
    assert isinstance(unsigned["touchdown_error_m"], float) and unsigned["touchdown_error_m"] > 1.0


def _from(src_component: int, encode: str, *fields: object) -> object:
    """A message as the bridge gets it from pymavlink: encoded by a MAVLink 2 peer, parsed back."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    peer = mav.MAVLink(None, srcSystem=1, srcComponent=src_component)
    peer.robust_parsing = True
    buf = getattr(peer, encode)(*fields).pack(peer)
    reader = mav.MAVLink(None)
    msgs = reader.parse_buffer(buf)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def test_px4_distance_readbacks_and_the_landing_heading_are_taken_from_the_right_messages() -> None:
    """PX4's own DISTANCE_SENSOR stream (component 1) and its EKF's bottom clearance (ALTITUDE)
    are held against the truth during the landing; the daemon's own message forwarded by PX4
    (another component) and a NaN clearance (dist_bottom not valid) are not; the heading is
    noted as the landing comes down through each mark."""
    import math

    from landing_target.sim.scenario import load_scenario
    from landing_target.sim.sitl_bridge import SitlBridge

    bridge = SitlBridge("px4", Path(sys.executable), load_scenario(ROOT / "sitl/bridge_distance.toml"))
    q_yaw30 = [math.cos(math.radians(15)), 0.0, 0.0, math.sin(math.radians(15))]
    truth = _from(1, "hil_state_quaternion_encode", 0, q_yaw30, 0, 0, 0, 473977040, 85455440, 488000 + 9500,
                  0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
    bridge._handle(truth)  # home: where the truth first puts the vehicle
    bridge._landing = True
    bridge._handle(_from(1, "hil_state_quaternion_encode", 0, q_yaw30, 0, 0, 0, 473977040, 85455440,
                         488000 + 9500 + 4000, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    assert abs(bridge.height_m - 4.0) < 1e-9
    assert bridge.result.heading_by_height_deg == {"5": 30.0, "10": 30.0, "14": 30.0}
    bridge._handle(_from(1, "distance_sensor_encode", 0, 20, 4000, 412, 0, 0, 25, 0))
    bridge._handle(_from(197, "distance_sensor_encode", 0, 20, 4000, 999, 0, 0, 25, 0))  # the daemon's, forwarded
    bridge._handle(_from(1, "altitude_encode", 0, 0, 0, 0, 0, 0, math.nan))
    bridge._handle(_from(1, "altitude_encode", 0, 0, 0, 0, 0, 0, 4.25))
    assert [round(e, 6) for _, e in bridge.result.autopilot_range_errors_m] == [0.12]
    assert [round(e, 6) for _, e in bridge.result.autopilot_hagl_errors_m] == [0.25]
    s = bridge.result.summary()
    assert s["autopilot_hagl"]["n"] == 1 and s["autopilot_rangefinder"]["n"] == 1


def test_the_sitl_mount_is_read_from_servo9_and_refused_on_px4() -> None:
    from landing_target.sim.scenario import load_scenario
    from landing_target.sim.sitl_bridge import SitlBridge

    sc = load_scenario(ROOT / "sitl/bridge_stabilised_mount.toml")
    bridge = SitlBridge("ardupilot", Path(sys.executable), sc)
    params = bridge.ap.parameters()
    assert (params["MNT1_TYPE"], params["MNT1_NEUTRAL_Y"], params["SERVO9_FUNCTION"], params["MAV2_EXTRA3"]) == (
        7, -84.0, 7, 20
    )
    # 1066 us: what move_servo makes of -84 deg over -90..0 onto 1000..2000 us.
    bridge._handle(_from(1, "servo_output_raw_encode", 0, 0, *([1500] * 8), *([1066] + [0] * 7)))
    assert bridge._mount_pitch_deg is not None and abs(bridge._mount_pitch_deg + 84.06) < 1e-9
    with pytest.raises(InputError, match="ArduCopter SITL only"):
        SitlBridge("px4", Path(sys.executable), sc)


def test_a_local_frd_target_is_placed_on_the_ground_from_the_true_pose() -> None:
    """Heading east 10 m up, the pad 2 m east and 1 m south: 2 m ahead, 1 m to the right."""
    import math
    from types import SimpleNamespace

    import numpy as np

    from landing_target.sim.sitl_geometry import level_target_error_m
    from landing_target.sim.vehicle import initial_state

    state = initial_state(np.array([0.0, 0.0, -10.0]), math.radians(90.0))
    f = SimpleNamespace(angle_x_rad=math.atan2(1.0, 10.0), angle_y_rad=-math.atan2(2.0, 10.0))
    assert level_target_error_m(f, state, np.array([-1.0, 2.0, 0.0])) < 1e-9
    assert abs(level_target_error_m(f, state, np.array([1.0, 2.0, 0.0])) - 2.0) < 1e-9
