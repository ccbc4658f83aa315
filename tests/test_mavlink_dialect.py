"""The dialect interface and its one registry (issue 14 item 1).

Every name ``[mavlink] autopilot`` and ``--autopilot`` accept comes from the registry; each
registered dialect loads and answers to its own HEARTBEAT; and a third dialect planted with one
registry line (tests/dialect_testpilot.py) is taken, asked for its streams and parameters, and
encodes the LANDING_TARGET, over a real UDP socket, with no other code naming it.
"""

from __future__ import annotations

import argparse
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from landing_target.cli import check_autopilot, replay
from landing_target.clock import SystemClock
from landing_target.config import load_config
from landing_target.config.model import MavlinkConfig
from landing_target.errors import ConfigError
from landing_target.mavlink import dialect as D
from landing_target.mavlink.encode_ardupilot import encode_ardupilot
from landing_target.mavlink.encode_px4 import encode_px4
from landing_target.mavlink.fields import Skip
from landing_target.mavlink.sender import TargetSender, open_sender
from landing_target.mavlink.vehicle_state import VehicleState
from landing_target.model import autopilots
from landing_target.service.modes import mode_name
from landing_target.types import FrameResult, TargetObservation

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_the_registry_names_every_choice_and_each_dialect_loads() -> None:
    assert autopilots.AUTOPILOT_CHOICES == ("auto", "ardupilot", "px4")
    dialects = D.all_dialects()
    assert [d.name for d in dialects] == ["ardupilot", "px4"]
    assert len({d.mav_autopilot for d in dialects}) == len(dialects)  # one dialect per HEARTBEAT
    assert D.dialect_for_heartbeat(3) is D.get_dialect("ardupilot")
    assert D.dialect_for_heartbeat(12) is D.get_dialect("px4")
    assert D.dialect_for_heartbeat(0) is None and D.dialect_for_heartbeat(8) is None
    assert D.dialect_named("auto") is None and D.dialect_named("other") is None
    assert D.get_dialect("px4").streams == (32, 31) and D.get_dialect("ardupilot").streams == ()


def test_the_constants_match_pymavlink() -> None:
    assert D.get_dialect("ardupilot").mav_autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert D.get_dialect("px4").mav_autopilot == mavlink2.MAV_AUTOPILOT_PX4
    assert D.get_dialect("px4").streams == (mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)


def test_config_and_cli_choices_come_from_the_registry(tmp_path: Path) -> None:
    base = (CONFIGS / "grid_pad.toml").read_text().replace(
        'calibration = "camera_1280x720.yaml"', f'calibration = "{CONFIGS / "camera_1280x720.yaml"}"'
    )
    cfg = tmp_path / "c.toml"
    cfg.write_text(base + '\n[mavlink]\nautopilot = "inav"\n')
    with pytest.raises(ConfigError) as exc:
        load_config(cfg)
    line = str(exc.value)
    assert "\n" not in line and "autopilot" in line and "inav" in line
    assert "auto, ardupilot, px4" in line
    for name in autopilots.AUTOPILOT_CHOICES:
        cfg.write_text(base + f'\n[mavlink]\nautopilot = "{name}"\n')
        assert load_config(cfg).mavlink.autopilot == name
    for module in (replay, check_autopilot):
        parser = argparse.ArgumentParser()
        module.add_parser(parser.add_subparsers())
        action = next(a for sub in parser._subparsers._group_actions for p in sub.choices.values()  # type: ignore[union-attr]
                      for a in p._actions if a.dest == "autopilot")
        assert tuple(action.choices or ()) == autopilots.AUTOPILOT_CHOICES
    with pytest.raises(ConfigError, match="not one of auto, ardupilot, px4"):
        open_sender(MavlinkConfig(), url="udpout:127.0.0.1:9", autopilot="inav")


def test_a_module_without_its_dialect_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(autopilots.DIALECT_MODULES, "broken", "landing_target.mavlink.fields")
    D.get_dialect.cache_clear()
    try:
        with pytest.raises(TypeError, match="is not the Dialect named 'broken'"):
            D.get_dialect("broken")
    finally:
        D.get_dialect.cache_clear()


def test_param_values_travel_as_each_dialect_encodes_them() -> None:
    ap, px4 = D.get_dialect("ardupilot"), D.get_dialect("px4")
    for value, ptype in ((3, 6), (-2, 2), (25, 2), (0.75, 9), (70000, 5)):
        assert ap.decode_param_value(ap.encode_param_value(value, ptype), ptype) == value
        assert px4.decode_param_value(px4.encode_param_value(value, ptype), ptype) == pytest.approx(value)
    assert ap.encode_param_value(3, 6) == 3.0  # ArduPilot casts
    assert px4.encode_param_value(3, 6) != 3.0  # PX4 copies the bytes: a denormal float


@pytest.fixture
def third_dialect(monkeypatch: pytest.MonkeyPatch) -> Iterator[D.Dialect]:
    monkeypatch.setitem(autopilots.DIALECT_MODULES, "testpilot", "tests.dialect_testpilot")
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1]))
    D.get_dialect.cache_clear()
    try:
        yield D.get_dialect("testpilot")
    finally:
        D.get_dialect.cache_clear()


def _result(t_ns: int, distance_m: float) -> FrameResult:
    v = np.array([0.0, 0.0, distance_m])
    obs = TargetObservation(v, v, v, 0.01, -0.02, distance_m, 0.1, 0.1, np.array([1.0, 0, 0, 0]), 0.2, (0,))
    return FrameResult(0, t_ns, (), (0,), (), None, obs, None)


def test_a_third_dialect_takes_one_module_and_one_registry_line(third_dialect: D.Dialect) -> None:
    assert mode_name(0, 2, 7) == "TP_7"  # the mode check asks the dialect too
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(0.005)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None)
    got: list[object] = []
    clock = SystemClock()
    sender = TargetSender(MavlinkConfig(url=f"udpout:127.0.0.1:{peer.getsockname()[1]}"), clock)
    try:
        address = None
        sent_target = False
        deadline = time.monotonic() + 8.0
        next_hb = 0.0
        while time.monotonic() < deadline:
            sender.poll()
            try:
                data, address = peer.recvfrom(4096)
                got += parser.parse_buffer(data) or []
            except TimeoutError:
                pass
            if address is not None and time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.2
                hb = mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, 0, 0, 7, mavlink2.MAV_STATE_STANDBY)
                peer.sendto(hb.pack(mav), address)
            for m in list(got):
                if m.get_type() == "PARAM_REQUEST_READ" and m.param_id == "TP_GAIN":  # type: ignore[attr-defined]
                    pv = mav.param_value_encode(b"TP_GAIN", third_dialect.encode_param_value(2, 6), 6, 1, 0)
                    peer.sendto(pv.pack(mav), address)
                    got.remove(m)
            if sender.component.params_done and not sent_target:
                now = clock.monotonic_ns()
                assert not sender.submit(_result(now - 2_000_000, 12.0), now)  # the dialect's own Skip
                assert sender.submit(_result(now - 1_000_000, 4.0), now)
                sent_target = True
            if sent_target and any(m.get_type() == "LANDING_TARGET" for m in got):  # type: ignore[attr-defined]
                break
        stats = sender.stats()
        comp = sender.component
        assert stats.encoder == "testpilot" and comp.autopilot is not None and comp.autopilot.kind == "testpilot"
        assert comp.params == {"TP_GAIN": 2.0}  # decoded bytewise, as the dialect says
        assert [a.param for a in comp.advice] == ["TP_GAIN"]
        assert stats.dropped_count("bad_range") == 1
        assert comp.stream_requests >= 1
    finally:
        sender.close()
        peer.close()
    types = [m.get_type() for m in got]  # type: ignore[attr-defined]
    intervals = [m for m in got if m.get_type() == "COMMAND_LONG" and m.command == 511]  # type: ignore[attr-defined]
    assert intervals and {int(m.param1) for m in intervals} == {31}  # type: ignore[attr-defined]
    (lt,) = [m for m in got if m.get_type() == "LANDING_TARGET"]  # type: ignore[attr-defined]
    assert lt.frame == 12 and lt.distance == pytest.approx(4.0) and lt.position_valid == 0  # type: ignore[attr-defined]
    assert "LANDING_TARGET" in types


class _Vehicle:
    """A VehicleView with a fixed answer."""

    def __init__(self, answer: VehicleState | Skip) -> None:
        self.answer = answer
        self.asked: list[int] = []

    def state_at_capture(self, t_capture_ns: int) -> VehicleState | Skip:
        self.asked.append(t_capture_ns)
        return self.answer


def test_the_dialects_send_exactly_what_the_encoders_give() -> None:
    """The sender now asks the dialect: the fields (hence the bytes) are the encoders' own."""
    rng = np.random.default_rng(7)
    ap, px4 = D.get_dialect("ardupilot"), D.get_dialect("px4")
    for i in range(200):
        v = rng.normal(0.0, 2.0, 3) + np.array([0.0, 0.0, 4.0])
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        obs = TargetObservation(v, v, v + 0.1, 0.1, -0.1, float(np.linalg.norm(v)), 0.1, 0.1, q, 0.2, (0,))
        t_us = 1_000_000 + i
        for pv in (False, True):
            got = ap.encode(obs, time_usec=t_us, t_capture_ns=t_us * 1000, vehicle=_Vehicle(Skip("unused")),
                            config=MavlinkConfig(position_valid=pv))
            assert got == encode_ardupilot(obs, t_us, pv)
        state = VehicleState(t_us * 1000, rng.normal(0.0, 5.0, 3), q)
        vehicle = _Vehicle(state)
        assert px4.encode(obs, time_usec=t_us, t_capture_ns=t_us * 1000 + 7, vehicle=vehicle,
                          config=MavlinkConfig()) == encode_px4(obs, state, t_us)
        assert vehicle.asked == [t_us * 1000 + 7]  # the state at the capture instant is asked for
    for why in ("no_time_sync", "no_vehicle_state"):
        assert px4.encode(obs, time_usec=1, t_capture_ns=1, vehicle=_Vehicle(Skip(why)),
                          config=MavlinkConfig()) == Skip(why)
