"""The sender's timing rules, deterministic: a manual clock shared with the simulated autopilot
over a real UDP socket on 127.0.0.1."""

from __future__ import annotations

import numpy as np
import pytest

from landing_target.clock import ManualClock
from landing_target.config.model import MavlinkConfig
from landing_target.errors import ConfigError
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.sender import TargetSender, open_sender, restamped
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from landing_target.types import FrameResult, TargetObservation

MS = 1_000_000


def _result(t_ns: int, los: tuple[float, float, float] | None = (0.2, 0.1, 5.0), seq: int = 0) -> FrameResult:
    if los is None:
        return FrameResult(seq, t_ns, (), (0,), (), None, None, "ambiguous pose")
    v = np.array(los)
    obs = TargetObservation(
        v,
        v,
        v,
        float(np.arctan2(v[1], v[2])),
        float(-np.arctan2(v[0], v[2])),
        float(np.linalg.norm(v)),
        0.1,
        0.1,
        np.array([1.0, 0.0, 0.0, 0.0]),
        0.2,
        (0,),
    )
    return FrameResult(seq, t_ns, (), (0,), (), None, obs, None)


def _spin(clock: ManualClock, sim: MavlinkSimAutopilot, sender: TargetSender, ms: int) -> None:
    for _ in range(ms // 5):
        clock.advance(5 * MS)
        sim.step()
        sender.poll()


def test_timing_rules_drop_and_count() -> None:
    clock = ManualClock(10_000 * MS)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock)
        t = clock.monotonic_ns()
        assert not sender.submit(_result(t - 10 * MS))  # nobody heard yet
        assert sender.stats().dropped_count("no_autopilot") == 1
        _spin(clock, sim, sender, 1500)  # the 1 Hz heartbeat arrives; ArduPilot detected
        assert sender.stats().encoder == "ardupilot"
        now = clock.monotonic_ns()
        assert sender.submit(_result(now - 249 * MS))  # just fresh enough
        assert not sender.submit(_result(now - 251 * MS))  # stale (and older, but stale wins)
        assert sender.submit(_result(now - 10 * MS))
        assert not sender.submit(_result(now - 10 * MS))  # repeated timestamp
        assert not sender.submit(_result(now - 20 * MS))  # going back
        assert not sender.submit(_result(now - 5 * MS, None))  # rejected pose
        assert not sender.submit(_result(now - 4 * MS, (1.0, 0.0, -2.0)))  # above the vehicle
        assert sender.submit(_result(now - 3 * MS))
        _spin(clock, sim, sender, 50)
        s = sender.stats()
        sender.close()
    assert s.sent == 3
    assert dict(s.dropped) == {
        "no_autopilot": 1,
        "stale": 1,
        "non_increasing_time": 2,
        "rejected": 1,
        "target_not_below": 1,
    }
    got = sim.messages("LANDING_TARGET")
    assert [m.msg.time_usec for m in got] == [
        (now - 249 * MS) // 1000,
        (now - 10 * MS) // 1000,
        (now - 3 * MS) // 1000,
    ]


def test_px4_needs_vehicle_state_at_capture_time() -> None:
    clock = ManualClock(50_000 * MS)
    with MavlinkSimAutopilot("px4", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock)
        _spin(clock, sim, sender, 1100)  # heartbeat -> detection -> stream requests
        now = clock.monotonic_ns()
        # The streams started only now: a frame from before them has no vehicle state.
        first_state = sender.component.history.newest_ns
        assert first_state is not None
        assert not sender.submit(_result(now - 200 * MS))
        _spin(clock, sim, sender, 300)
        now = clock.monotonic_ns()
        assert sender.submit(_result(now - 30 * MS))
        s = sender.stats()
        sender.close()
    assert s.dropped_count("no_vehicle_state") == 1
    assert s.encoder == "px4" and s.sent == 1
    assert s.component.stream_requests >= 1


def test_forced_autopilot_and_bad_arguments() -> None:
    clock = ManualClock(0)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, autopilot="ardupilot", clock=clock)
        assert sender.submit(_result(clock.monotonic_ns()))  # no heartbeat needed when forced
        sender.close()
    with pytest.raises(ConfigError, match="--autopilot"):
        open_sender(MavlinkConfig(), url="udpout:127.0.0.1:9", autopilot="inav")
    with pytest.raises(ConfigError, match="--mavlink"):
        open_sender(MavlinkConfig(), url="serial:/dev/ttyS0")
    with pytest.raises(ConfigError, match="--mavlink"):
        open_sender(MavlinkConfig())


def test_framer_resyncs_after_noise_and_truncation() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m

    tx = m.MAVLink(None, srcSystem=1, srcComponent=1)

    def hb() -> bytes:
        b: bytes = tx.heartbeat_encode(2, 3, 0, 0, 4).pack(tx)
        tx.seq = (tx.seq + 1) % 256
        return b

    fr = Framer(m.MAVLink(None))
    noise = bytes([0xFD, 0xF0, 0x00, 0x00, 0x01]) + bytes(range(40))  # a marker claiming 240 bytes
    truncated = hb()[:-4]
    stream = hb() + noise + hb() + truncated + hb() + hb()
    got = []
    for i in range(0, len(stream), 7):  # in pieces, as a UART delivers it
        got += fr.feed(stream[i : i + 7])
    assert [g.get_type() for g in got] == ["HEARTBEAT"] * 4
    assert fr.bad_bytes >= len(noise) + len(truncated)


def test_restamped_for_replay() -> None:
    r = restamped(_result(5, seq=3), 123_456_789)
    assert r.t_capture_ns == 123_456_789 and r.target is not None
    assert r.frame_seq == 3


def test_tcp_link_reconnects() -> None:
    import socket
    import time

    from landing_target.mavlink.transport import Link

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    link = Link(f"tcp:127.0.0.1:{port}", min_backoff_s=0.05, max_backoff_s=0.2)

    def until(cond: object, seconds: float = 2.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not cond():  # type: ignore[operator]
            time.sleep(0.01)

    got = bytearray()
    link.poll(time.monotonic_ns())
    conn, _ = server.accept()
    conn.sendall(b"\xfd hello")
    until(lambda: got.extend(link.poll(time.monotonic_ns())) or bytes(got) == b"\xfd hello")
    assert bytes(got) == b"\xfd hello"
    assert link.write(b"abc", time.monotonic_ns()) and conn.recv(16) == b"abc"
    conn.close()  # the peer goes away
    until(lambda: link.poll(time.monotonic_ns()) == b"" and not link.is_up)
    assert not link.is_up and link.failures >= 1
    server.settimeout(2.0)
    until(lambda: link.poll(time.monotonic_ns()) is not None and link.is_up)
    conn2, _ = server.accept()  # reconnected by the back-off loop
    conn2.sendall(b"again")
    got.clear()
    until(lambda: got.extend(link.poll(time.monotonic_ns())) or bytes(got) == b"again")
    assert bytes(got) == b"again" and link.ups == 2
    conn2.close()
    link.close()
    server.close()


def test_udpin_like_px4_sitl() -> None:
    """PX4 SITL sends to a fixed port; the companion listens there (udpin) and answers the sender."""
    import socket

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    clock = ManualClock(1_000 * MS)
    with MavlinkSimAutopilot("px4", "udp", clock=clock, udp_send_port=port) as sim:
        assert sim.url == f"udpin:127.0.0.1:{port}"
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock)
        _spin(clock, sim, sender, 1500)
        now = clock.monotonic_ns()
        assert sender.submit(_result(now - 20 * MS))
        _spin(clock, sim, sender, 20)
        sender.close()
    assert len(sim.messages("LANDING_TARGET")) == 1
    assert sim.messages("HEARTBEAT")  # our heartbeats reached it through the learnt peer address


def test_drops_logged_once_then_summarised(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    clock = ManualClock(100_000 * MS)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, autopilot="ardupilot", clock=clock)
        with caplog.at_level(logging.INFO, logger="landing_target.mavlink.sender"):
            sender.poll()
            for _ in range(5):
                clock.advance(100 * MS)
                sender.submit(_result(clock.monotonic_ns() - 400 * MS))  # stale every time
            _spin(clock, sim, sender, 10_100)
        sender.close()
    lines = [r.getMessage() for r in caplog.records]
    assert sum("not sent (stale)" in m for m in lines) == 1  # the first, then counted
    assert any("dropped stale=5" in m for m in lines)  # the periodic summary


def test_param_advice_once_and_plnd_lag_from_measured_latency(caplog: pytest.LogCaptureFixture) -> None:
    import logging

    clock = ManualClock(200_000 * MS)
    with MavlinkSimAutopilot("ardupilot", "udp", clock=clock) as sim:
        sim.params["PLND_YAW_ALIGN"] = (9000, 4)
        sender = open_sender(MavlinkConfig(), url=sim.url, clock=clock)
        with caplog.at_level(logging.WARNING, logger="landing_target.mavlink.component"):
            _spin(clock, sim, sender, 1500)
            assert sender.component.params_done
            sim.reboot(0.5)  # the parameters are read again after it
            _spin(clock, sim, sender, 2500)
            assert sender.component.reboots_detected == 1 and sender.component.params_done
            for _ in range(61):  # frames reaching the sender 90 ms after capture
                clock.advance(33 * MS)
                sim.step()
                sender.poll()
                sender.submit(_result(clock.monotonic_ns() - 90 * MS))
            _spin(clock, sim, sender, 20)
        sender.close()
    lines = [r.getMessage() for r in caplog.records if "autopilot parameter" in r.getMessage()]
    assert sum("PLND_YAW_ALIGN = 0 (now 9000)" in m for m in lines) == 1  # not repeated after the reboot
    assert any("set PLND_LAG = 0.09 (now 0.02)" in m and "90 ms" in m for m in lines)
