"""The sender against the simulated autopilot over a real pseudo-terminal (pyserial) and UDP.

Real time, one thread: each loop turn steps the simulator, polls the sender and submits a frame
every 1/30 s. Frames are stamped on the monotonic clock both sides share, so the simulator's
receive times tell how old each message's frame was.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable

import numpy as np
import pytest

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.sender import TargetSender, open_sender
from landing_target.model.rotation import quaternion_to_rotation
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot, hover_trajectory
from landing_target.types import FrameResult
from tests import mavlink_hostile as H

S = 1_000_000_000
FPS = 30.0
TARGET_NED = np.array([4.0, -2.0, 0.0])


def _result(seq: int, t_capture_ns: int, body_frd: np.ndarray | None) -> FrameResult:
    if body_frd is None:
        return FrameResult(seq, t_capture_ns, (), (), (), None, None, "reprojection error 3.1 px > 2")
    return H.result(seq, t_capture_ns, body_frd)


def _truth_body(sim: MavlinkSimAutopilot, t_capture_ns: int) -> np.ndarray:
    """The pad as the vehicle saw it at that instant (from the simulator's own trajectory)."""
    p, _, q = hover_trajectory(sim.boot_time_ns(t_capture_ns) / S)
    return np.asarray(quaternion_to_rotation(q).T @ (TARGET_NED - p))


def run(
    sim: MavlinkSimAutopilot,
    sender: TargetSender,
    seconds: float,
    frame: Callable[[int, int], FrameResult],
    events: dict[float, Callable[[], None]] | None = None,
) -> tuple[int, list[tuple[int, FrameResult]]]:
    """Run the loop for ``seconds``; returns (start ns, [(submit time, result)])."""
    events = dict(events or {})
    t0 = time.monotonic_ns()
    submitted: list[tuple[int, FrameResult]] = []
    n = 0
    while True:
        now = time.monotonic_ns()
        el = (now - t0) / S
        if el >= seconds:
            break
        for at in sorted(k for k in events if k <= el):
            events.pop(at)()
        sim.step(now)
        sender.poll(now)
        if now >= t0 + int(n * S / FPS):
            r = frame(n, now)
            sender.submit(r, time.monotonic_ns())
            submitted.append((now, r))
            n += 1
        time.sleep(0.004)
    sim.step()
    return t0, submitted


def test_pty_30hz_in_30hz_out_heartbeat_and_no_stale_frames() -> None:
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url)
        stale_every = 10

        def frame(n: int, now: int) -> FrameResult:
            if n % stale_every == 5:  # a frame that reached us 300 ms late
                return _result(n, now - 300_000_000, np.array([0.3, 0.2, 6.0]))
            if n % stale_every == 7:
                return _result(n, now - 15_000_000, None)  # a rejected pose
            return _result(n, now - 15_000_000, np.array([0.3, 0.2, 6.0]))

        t0, submitted = run(sim, sender, 5.0, frame)
        stats = sender.stats()
        sender.close()

    got = sim.messages("LANDING_TARGET")
    hbs = [r for r in sim.messages("HEARTBEAT")]
    assert stats.encoder == "ardupilot"
    # Every message came from a fresh frame, and went out within 250 ms of capture.
    fresh = {r.t_capture_ns // 1000 for _, r in submitted if r.target is not None and r.frame_seq % 10 != 5}
    assert got and all(m.msg.time_usec in fresh for m in got)
    assert all(m.t_ns - m.msg.time_usec * 1000 < 250_000_000 for m in got)
    assert stats.dropped_count("stale") == sum(1 for _, r in submitted if r.frame_seq % 10 == 5)
    assert stats.dropped_count("rejected") == sum(1 for _, r in submitted if r.frame_seq % 10 == 7)
    # Rates once the autopilot is known (detection waits for its 1 Hz heartbeat): 30 Hz of frames
    # in, 24 Hz of them fresh and with a pose -> 24 Hz out; time_usec strictly increasing.
    window = [m for m in got if t0 + 2 * S <= m.t_ns < t0 + 5 * S]
    assert len(window) / 3.0 == pytest.approx(FPS * 0.8, rel=0.07)
    stamps = [m.msg.time_usec for m in got]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert len(hbs) == pytest.approx(5, abs=1)
    hb = hbs[-1].msg
    assert (hb.type, hb.autopilot, hb.get_srcComponent(), hb.get_srcSystem()) == (18, 8, 191, 1)
    assert stats.added_latency_median_ns is not None and stats.added_latency_median_ns < 1_000_000


def test_pty_all_fresh_frames_out_at_30hz() -> None:
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url, autopilot="ardupilot")  # forced: no wait
        _t0, submitted = run(
            sim, sender, 3.0, lambda n, now: _result(n, now - 10_000_000, np.array([0.1, 0.0, 3.0]))
        )
        stats = sender.stats()
        sender.close()
    got = sim.messages("LANDING_TARGET")
    assert stats.sent == len(submitted) == len(got)
    span_s = (got[-1].t_ns - got[0].t_ns) / S
    assert (len(got) - 1) / span_s == pytest.approx(FPS, rel=0.05)


def _truth_then(sim: MavlinkSimAutopilot, t_capture_ns: int) -> np.ndarray:
    """As :func:`_truth_body`, with the boot the simulator was in at that instant."""
    boot = max(b for b in sim.boot_history_ns if b <= t_capture_ns)
    p, _, q = hover_trajectory((t_capture_ns - boot) / S)
    return np.asarray(quaternion_to_rotation(q).T @ (TARGET_NED - p))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_pty_faults_resume_within_2s(kind: str) -> None:
    with MavlinkSimAutopilot(kind, "pty", seed=7) as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url)
        fired: dict[str, int] = {}

        def at_once(name: str, action: Callable[[], None]) -> Callable[[], None]:
            def go() -> None:
                fired[name] = time.monotonic_ns()
                action()

            return go

        # (when, name, fault, seconds until the link is back)
        schedule = [
            (2.5, "garbage", lambda: sim.inject_garbage(600), 0.0),
            (3.5, "dropped bytes", lambda: sim.drop_bytes(1.0, 0.05), 1.0),
            (5.0, "unplugged", lambda: sim.go_away(1.5), 1.5),
            (8.0, "reboot", lambda: sim.reboot(1.0), 1.0),
        ]
        events = {at: at_once(name, action) for at, name, action, _ in schedule}
        run(
            sim,
            sender,
            11.0,
            lambda n, now: _result(n, now - 15_000_000, _truth_body(sim, now - 15_000_000)),
            events,
        )
        stats = sender.stats()
        sender.close()

    got = sim.messages("LANDING_TARGET")
    c = stats.component
    assert c.bad_packets > 0, "garbage and truncated packets were seen and counted"
    assert c.link_failures >= 1 and c.link_ups >= 2, "the unplugged port was noticed and reopened"
    assert c.reboots_detected >= 1 and c.detections >= 2, "the reboot restarted the connection"
    assert sim.stats.boots == 2 and sim.stats.comebacks == 1
    for _, name, _, down_s in schedule:
        t_back = fired[name] + int(down_s * S)
        after = [m.t_ns for m in got if m.t_ns >= t_back]
        assert after, f"nothing sent after {name}"
        assert (after[0] - t_back) / S < 2.0, f"{name}: resumed after {(after[0] - t_back) / S:.2f} s"
    assert all(m.t_ns - m.msg.time_usec * 1000 < 250_000_000 for m in got)
    # No message while the port was gone (there was nowhere to write it).
    gone = fired["unplugged"]
    assert not [m for m in got if gone + 10_000_000 <= m.t_ns < gone + int(1.5 * S)]
    if kind == "px4":
        assert c.stream_requests >= 2  # asked again after the reboot
        # Every message, also around the reboot, used the state of its own capture instant.
        for m in got:
            t_capture = m.msg.time_usec * 1000
            rng = float(np.linalg.norm(_truth_then(sim, t_capture)))
            err = float(np.linalg.norm(np.array([m.msg.x, m.msg.y, m.msg.z]) - TARGET_NED))
            assert err <= 0.01 * rng, (t_capture, err)


def test_udp_px4_target_in_local_ned_at_capture_time() -> None:
    with MavlinkSimAutopilot("px4", "udp") as sim:
        sender = open_sender(MavlinkConfig(), url=sim.url)
        # Frames 40 ms old: the state must be interpolated at the capture instant, not "now".
        _t0, _ = run(
            sim, sender, 4.0, lambda n, now: _result(n, now - 40_000_000, _truth_body(sim, now - 40_000_000))
        )
        stats = sender.stats()
        sender.close()
    got = sim.messages("LANDING_TARGET")
    assert stats.encoder == "px4" and len(got) > 60
    assert sim.px4_offset_ns is not None
    for m in got:
        msg = m.msg
        assert (msg.frame, msg.position_valid) == (1, 1)
        t_capture_ns = msg.time_usec * 1000
        rng = float(np.linalg.norm(_truth_body(sim, t_capture_ns)))
        assert np.linalg.norm(np.array([msg.x, msg.y, msg.z]) - TARGET_NED) <= 0.01 * rng
        # time_usec is on our clock; PX4's TIMESYNC offset maps it onto the capture instant. The
        # frames are 40 ms old, so a stamp of "now" would be 40 ms off; 25 ms leaves room for the
        # round trips of a loaded 2-core machine (5 ms and 15 ms flaked there) and still tells them apart.
        px4_stamp = t_capture_ns + sim.px4_offset_ns
        assert abs(px4_stamp - sim.boot_time_ns(t_capture_ns)) < 25_000_000
    assert dict(stats.component.params)["PLD_MAX_SRCH"] == 3.0  # PX4's bytewise int decoded
    assert stats.component.timesync_answered > 20  # PX4 asks at 10 Hz
