"""Hostile MAVLink links (issue 16), each played against the daemon's own sink (MavlinkSink) and
the simulated autopilot over a real pseudo-terminal or real UDP sockets, in real time.

Shared by ``tests/test_mavlink_hostile.py`` (short runs, asserted) and
``benchmarks/hostile_mavlink.py`` (longer runs, printed, also against an older checkout: so this
file uses only what the sink, the sender and the simulator offered before the fixes).

Each ``case_*`` function returns a dict of figures.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import random
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from landing_target.clock import SystemClock
from landing_target.config import load_config
from landing_target.model.rotation import quaternion_to_rotation
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot, hover_trajectory
from landing_target.types import FrameResult, TargetObservation

S = 1_000_000_000
ROOT = Path(__file__).resolve().parents[1]
TARGET_NED = np.array([4.0, -2.0, 0.0])
AGE_NS = 15_000_000
FPS = 15.0


def sink_for(url: str, **service: Any) -> Any:
    from landing_target.service.link import MavlinkSink

    config = load_config(ROOT / "configs" / "nested_pad.toml")
    config = replace(config, mavlink=replace(config.mavlink, url=url))
    if service:
        config = replace(config, service=replace(config.service, **service))
    return MavlinkSink(config, SystemClock())


def result(seq: int, t_capture_ns: int, body_frd: np.ndarray) -> FrameResult:
    v = np.asarray(body_frd, dtype=np.float64)
    obs = TargetObservation(
        camera_xyz_m=v,
        camera_los_frd_m=v,
        body_frd_m=v,
        angle_x_rad=float(np.arctan2(v[1], v[2])),
        angle_y_rad=float(-np.arctan2(v[0], v[2])),
        distance_m=float(np.linalg.norm(v)),
        size_x_rad=0.1,
        size_y_rad=0.1,
        q_body_board_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        reproj_rms_px=0.3,
        marker_ids=(0,),
    )
    return FrameResult(seq, t_capture_ns, (), (0,), (), None, obs, None)


def truth_body(sim: MavlinkSimAutopilot, t_ns: int) -> np.ndarray:
    """The pad in body axes at ``t_ns`` (monotonic), from the simulator's own trajectory. A
    reboot restarts the trajectory: the boot that was current at ``t_ns`` counts."""
    boot = max(b for b in sim.boot_history_ns if b <= t_ns) if sim.boot_history_ns[0] <= t_ns else sim.boot_ns
    p, _, q = hover_trajectory((t_ns - boot) / S)
    return np.asarray(quaternion_to_rotation(q).T @ (TARGET_NED - p))


def inject(sim: MavlinkSimAutopilot, data: bytes) -> None:
    """Bytes on the autopilot's side of the link, as another system or a noise source would put
    them there (a router forwarding, a radio, a fuzzer)."""
    with sim._lock:  # the simulator's own write path, raw (no fault dropping)
        sim._write(data, raw=True)


class Encoder:
    """Packs messages as system ``sysid``, component ``compid``."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        from pymavlink.dialects.v20 import ardupilotmega

        self.mav = ardupilotmega.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def pack(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def __getattr__(self, name: str) -> Callable[..., bytes]:
        encode = getattr(self.mav, name + "_encode")
        return lambda *args: self.pack(encode(*args))


@dataclass
class Flight:
    sim: MavlinkSimAutopilot
    sink: Any
    t0_ns: int
    submitted: int = 0
    states: list[Any] = field(default_factory=list)
    cpu_s: float = 0.0
    wall_s: float = 0.0
    log: list[logging.LogRecord] = field(default_factory=list)

    def targets(self, after_s: float = 0.0) -> list[Any]:
        return [m for m in self.sim.messages("LANDING_TARGET") if m.t_ns >= self.t0_ns + after_s * S]

    def errors_m(self, after_s: float = 0.0) -> list[float]:
        """PX4 form: each target's local-NED position against the pad's true place."""
        return [
            float(np.linalg.norm(np.array([m.msg.x, m.msg.y, m.msg.z]) - TARGET_NED)) for m in self.targets(after_s)
        ]

    def stat(self, name: str, default: Any = None) -> Any:
        return getattr(self.sink.sender.stats().component, name, default)


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def fly(
    sim: MavlinkSimAutopilot,
    sink: Any,
    seconds: float,
    hostile: Callable[[int, float], None] | None = None,
    before_start: Callable[[], None] | None = None,
) -> Flight:
    """Real-time loop: step the simulator, poll the sink, submit a fresh target at 15 Hz, and
    let ``hostile(now_ns, elapsed_s)`` do its worst each turn. The sink is closed at the end."""
    handler = _Records()
    logger = logging.getLogger("landing_target")
    logger.addHandler(handler)
    old_level = logger.level
    logger.setLevel(logging.INFO)
    try:
        if before_start is not None:
            before_start()
        t0 = time.monotonic_ns()
        flight = Flight(sim, sink, t0)
        cpu0 = time.process_time()
        n = 0
        while True:
            now = time.monotonic_ns()
            el = (now - t0) / S
            if el >= seconds:
                break
            if hostile is not None:
                hostile(now, el)
            sim.step(now)
            flight.states.append((now, sink.poll(now)))
            if now >= t0 + int(n * S / FPS):
                t_cap = now - AGE_NS
                sink.submit(result(n, t_cap, truth_body(sim, t_cap)), time.monotonic_ns())
                flight.submitted += 1
                n += 1
            time.sleep(0.004)
        sim.step()
        flight.cpu_s = time.process_time() - cpu0
        flight.wall_s = (time.monotonic_ns() - t0) / S
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)
    flight.log = handler.records
    sink.close()
    return flight


def every(period_s: float, action: Callable[[int, float], None], phase_s: float = 0.0) -> Callable[[int, float], None]:
    """``action`` once per ``period_s`` of elapsed time, starting at ``phase_s``."""
    state = {"next": phase_s}

    def go(now: int, el: float) -> None:
        if el >= state["next"]:
            state["next"] += period_s
            action(now, el)

    return go


def both(*actions: Callable[[int, float], None]) -> Callable[[int, float], None]:
    def go(now: int, el: float) -> None:
        for a in actions:
            a(now, el)

    return go


# -- 1. which autopilot ------------------------------------------------------------------------
def case_other_px4_first(seconds: float = 6.0) -> dict[str, Any]:
    """Another PX4 (system 2, 30 m away in its own frame, streaming its state at 50 Hz, deaf to
    us) heartbeats first on the same serial link (forwarded)."""
    other = Encoder(2)
    boot = time.monotonic_ns()

    def other_state(now: int, el: float) -> None:
        p, v, q = hover_trajectory((now - boot) / S)
        ms = (now - boot) // 1_000_000 + 500_000
        inject(sim, other.local_position_ned(ms, *(float(c) for c in (*(p + [30.0, 0.0, 0.0]), *v))))
        inject(sim, other.attitude_quaternion(ms, *(float(c) for c in q), 0.0, 0.0, 0.0))

    with MavlinkSimAutopilot("px4", "pty") as sim:
        sink = sink_for(sim.url)
        hb = every(1.0, lambda now, el: inject(sim, other.heartbeat(2, 12, 0, 0, 4)))
        first = {"done": False}

        def hostile(now: int, el: float) -> None:
            hb(now, el)
            other_state(now, el)

        def start() -> None:
            inject(sim, other.heartbeat(2, 12, 0, 0, 4))
            sink.poll(time.monotonic_ns())  # it is heard before the real autopilot's first heartbeat
            first["done"] = True

        f = fly(sim, sink, seconds, every(0.02, hostile), before_start=start)
    errs = f.errors_m()
    ap = f.sink.sender.component.autopilot
    return {
        "targets": len(errs),
        "off_by_more_than_1m": sum(e > 1.0 for e in errs),
        "autopilot_system": None if ap is None else ap.system_id,
        "other_systems_state_ignored": f.stat("foreign_messages", "n/a"),
    }


def _first_heartbeat_case(autopilot: int, mav_type: int, seconds: float) -> Flight:
    other = Encoder(2)
    with MavlinkSimAutopilot("px4", "pty") as sim:
        sink = sink_for(sim.url)

        def start() -> None:
            inject(sim, other.heartbeat(mav_type, autopilot, 0, 0, 4))
            sink.poll(time.monotonic_ns())

        return fly(
            sim,
            sink,
            seconds,
            every(1.0, lambda now, el: inject(sim, other.heartbeat(mav_type, autopilot, 0, 0, 4))),
            before_start=start,
        )


def case_tracker_first(seconds: float = 5.0) -> dict[str, Any]:
    """An ArduPilot antenna tracker (MAV_TYPE 5) heartbeats first; the vehicle is a PX4."""
    f = _first_heartbeat_case(3, 5, seconds)
    got = f.targets()
    return {
        "targets": len(got),
        "ardupilot_form": sum(m.msg.frame == 12 for m in got),
        "px4_form": sum(m.msg.frame == 1 and m.msg.position_valid == 1 for m in got),
    }


def case_generic_first(seconds: float = 5.0) -> dict[str, Any]:
    """A GENERIC-autopilot (MAV_AUTOPILOT 0) quadrotor heartbeats first; the vehicle is a PX4."""
    f = _first_heartbeat_case(0, 2, seconds)
    return {"submitted": f.submitted, "targets": len(f.targets())}


def case_modes_second_system(seconds: float = 6.0) -> dict[str, Any]:
    """``activation = "modes"``: a second system heartbeats half a second out of phase with the
    autopilot (which is in LAND), from 1.5 s on (after the autopilot's heartbeat at 1 s: its
    first, at 0 s, is written before our port is open). The flight mode the daemon activates on
    must not flip."""
    other = Encoder(2)
    land = 9  # ArduCopter LAND

    class LandingSim(MavlinkSimAutopilot):
        def _send(self, msg: Any) -> None:
            if msg.get_type() == "HEARTBEAT":
                msg.custom_mode = land
            super()._send(msg)

    with LandingSim("ardupilot", "pty") as sim:
        sink = sink_for(sim.url, activation="modes", active_modes=("LAND",))
        f = fly(sim, sink, seconds, every(1.0, lambda now, el: inject(sim, other.heartbeat(2, 3, 0, 5, 4)), 1.5))
    from landing_target.service.modes import is_active_mode, mode_name

    active = []
    for _, st in f.states:
        if st.autopilot_seen:
            name = mode_name(st.autopilot, st.mav_type or 0, st.custom_mode) if st.custom_mode is not None else None
            active.append(is_active_mode(name, ("LAND",)))
    flips = sum(a != b for a, b in itertools.pairwise(active))
    return {"polls_with_autopilot": len(active), "inactive_polls": active.count(False), "active_idle_flips": flips}


# -- 6. the link -------------------------------------------------------------------------------
def case_timesync_all_bad(seconds: float = 5.0) -> dict[str, Any]:
    """Every TIMESYNC answer from the autopilot is garbage (a random tc1)."""
    rng = random.Random(3)

    class BadClockSim(MavlinkSimAutopilot):
        def _handle(self, msg: Any, now: int) -> None:
            if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                self._send(self._mav.timesync_encode(rng.getrandbits(62), msg.ts1))
                return
            super()._handle(msg, now)

    with BadClockSim("px4", "pty") as sim:
        f = fly(sim, sink_for(sim.url), seconds)
    requests = [m for m in sim.messages("TIMESYNC") if m.msg.tc1 == 0]
    warnings = [r for r in f.log if r.levelno >= logging.WARNING and r.name.startswith("landing_target.mavlink")]
    return {
        "timesync_requests_per_s": round(len(requests) / f.wall_s, 1),
        "warnings_per_s": round(len(warnings) / f.wall_s, 1),
        "reboots_detected": f.stat("reboots_detected"),
        "targets_per_s": round(len(f.targets(2.0)) / (f.wall_s - 2.0), 1),
    }


def case_boot_clock_fuzz(seconds: float = 6.0, rate_hz: float = 20.0) -> dict[str, Any]:
    """LOCAL_POSITION_NED from the autopilot's own id with random time_boot_ms at ``rate_hz``."""
    rng = random.Random(5)
    forger = Encoder(1)

    def forge(now: int, el: float) -> None:
        inject(sim, forger.local_position_ned(rng.getrandbits(32), 0.0, 0.0, -5.0, 0.0, 0.0, 0.0))

    with MavlinkSimAutopilot("px4", "pty") as sim:
        f = fly(sim, sink_for(sim.url), seconds, every(1.0 / rate_hz, forge, 2.0))
    return {
        "reboots_detected": f.stat("reboots_detected"),
        "targets_per_s_after_2s": round(len(f.targets(2.0)) / (f.wall_s - 2.0), 1),
        "submitted_per_s": round(f.submitted / f.wall_s, 1),
    }


def case_spoofed_position(seconds: float = 6.0) -> dict[str, Any]:
    """LOCAL_POSITION_NED from the autopilot's own id, on its clock, 30 m off, at 50 Hz."""
    forger = Encoder(1)

    def forge(now: int, el: float) -> None:
        t = sim.boot_time_ns(now)
        p, v, _ = hover_trajectory(t / S)
        inject(sim, forger.local_position_ned(t // 1_000_000 + 1, *(float(c) for c in (*(p + [30.0, 0, 0]), *v))))

    with MavlinkSimAutopilot("px4", "pty") as sim:
        f = fly(sim, sink_for(sim.url), seconds, every(0.02, forge, 1.5))
    errs = f.errors_m(2.0)
    return {
        "targets": len(errs),
        "moved_more_than_1m": sum(e > 1.0 for e in errs),
        "state_rejected": f.stat("rejected_state", "n/a"),
    }


def case_crafted_noise(seconds: float = 5.0, rate_bps: int = 90_000) -> dict[str, Any]:
    """0xFD/0xFE start markers at ``rate_bps`` on the serial link, beside the autopilot's traffic."""
    rng = random.Random(9)
    state = {"sent": 0}

    def noise(now: int, el: float) -> None:
        due = int(el * rate_bps) - state["sent"]
        if due > 0:
            inject(sim, bytes(rng.choice((0xFD, 0xFE)) for _ in range(due)))
            state["sent"] += due

    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        f = fly(sim, sink_for(sim.url), seconds, noise)
    return {
        "noise_bytes_per_s": round(state["sent"] / f.wall_s),
        "targets_per_s": round(len(f.targets(1.5)) / (f.wall_s - 1.5), 1),
        "submitted_per_s": round(f.submitted / f.wall_s, 1),
        "cpu_share_of_this_process": round(f.cpu_s / f.wall_s, 2),
    }


def case_statustext_newline(seconds: float = 3.0) -> dict[str, Any]:
    """A STATUSTEXT from the autopilot with a newline and an escape sequence in it."""
    forger = Encoder(1)
    text = b"PreArm: ok\nERROR landing_target forged line\x1b[2J"

    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        say = every(1.0, lambda now, el: inject(sim, forger.statustext(4, text)), 1.5)
        f = fly(sim, sink_for(sim.url), seconds, say)
    said = [r.getMessage() for r in f.log if "autopilot says" in r.getMessage()]
    return {
        "statustext_lines": len(said),
        "with_newline_or_escape": sum(("\n" in m or "\x1b" in m) for m in said),
        "example": said[0] if said else None,
    }


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def case_udpin_any_sender(seconds: float = 6.0) -> dict[str, Any]:
    """``udpin:0.0.0.0:PORT`` with the autopilot (SITL-style, sending to that port) and a
    stranger on another socket sending heartbeats and junk datagrams at 20 Hz."""
    port = _free_udp_port()
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.bind(("127.0.0.1", 0))
    junk.setblocking(False)
    stranger = Encoder(42, 1)
    rng = random.Random(11)
    from pymavlink.dialects.v20 import ardupilotmega

    parser = ardupilotmega.MAVLink(None)
    parser.robust_parsing = True
    to_junk: list[str] = []

    def hostile(now: int, el: float) -> None:
        with contextlib.suppress(OSError):
            junk.sendto(stranger.heartbeat(6, 8, 0, 0, 4) + rng.randbytes(40), ("127.0.0.1", port))
        while True:
            try:
                data, _ = junk.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                break
            for m in parser.parse_buffer(data) or []:
                to_junk.append(m.get_type())

    try:
        with MavlinkSimAutopilot("ardupilot", "udp", udp_send_port=port) as sim:
            sink = sink_for(f"udpin:0.0.0.0:{port}")
            f = fly(sim, sink, seconds, every(0.05, hostile))
    finally:
        junk.close()
    warned = any("any host" in r.getMessage() for r in f.log)
    return {
        "warned_at_open": warned,
        "targets_to_autopilot": len(f.targets()),
        "targets_to_stranger": to_junk.count("LANDING_TARGET"),
        "foreign_datagrams_dropped": f.stat("foreign_datagrams", "n/a"),
    }


# -- the fuzz campaign -------------------------------------------------------------------------
FAMILIES = ("random", "truncated", "bit_flipped", "crafted", "markers")
_FLOATS = (0.0, -0.0, 1.0, -1.0, 1e-30, 1e30, 3.4e38, float("nan"), float("inf"), float("-inf"))


def _rand_float(rng: random.Random) -> float:
    return rng.choice(_FLOATS) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3)


def crafted_frame(rng: random.Random, encoders: dict[int, Encoder]) -> bytes:
    """A frame with a valid CRC and hostile contents: random ids, types, clocks, states, text."""
    sysid = rng.choice((1, 1, 1, 2, 3, 255, 0))
    compid = rng.choice((1, 1, 0, 191, 100))
    enc = encoders.setdefault(sysid * 256 + compid, Encoder(sysid, compid))
    kind = rng.randrange(8)
    f = lambda: _rand_float(rng)  # noqa: E731
    u32 = lambda: rng.getrandbits(32)  # noqa: E731
    if kind == 0:
        return enc.heartbeat(rng.randrange(45), rng.randrange(20), rng.getrandbits(8), u32(), rng.randrange(9))
    if kind == 1:
        return enc.local_position_ned(u32(), f(), f(), f(), f(), f(), f())
    if kind == 2:
        return enc.attitude_quaternion(u32(), f(), f(), f(), f(), f(), f(), f())
    if kind == 3:
        return enc.timesync(rng.getrandbits(63) - rng.getrandbits(62), rng.getrandbits(63) - rng.getrandbits(62))
    if kind == 4:
        name = bytes(rng.getrandbits(8) for _ in range(16))
        return enc.param_value(name, f(), rng.randrange(12), rng.randrange(65535), rng.randrange(65535))
    if kind == 5:
        return enc.statustext(rng.randrange(256), bytes(rng.getrandbits(8) for _ in range(50)))
    if kind == 6:
        return enc.command_ack(rng.choice((511, rng.randrange(65535))), rng.randrange(256))
    return enc.landing_target(u32(), 0, 12, f(), f(), f(), f(), f(), f(), f(), f(), [f()] * 4, 2, 1)


def fuzz_frame(family: str, rng: random.Random, real: list[bytes], encoders: dict[int, Encoder]) -> bytes:
    if family == "random":
        return rng.randbytes(rng.randrange(1, 300))
    if family == "truncated":
        frame = rng.choice(real)
        return frame[: rng.randrange(1, len(frame))]
    if family == "bit_flipped":
        frame = bytearray(rng.choice(real))
        for _ in range(rng.randrange(1, 4)):
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
        return bytes(frame)
    if family == "crafted":
        return crafted_frame(rng, encoders)
    return bytes(rng.choice((0xFD, 0xFE)) for _ in range(rng.randrange(1, 600)))


def case_fuzz(seconds: float = 8.0, per_s: float = 250.0, seed: int = 0, transport: str = "udp") -> dict[str, Any]:
    """Random, truncated, bit-flipped, crafted and start-marker frames from the autopilot's side
    (``per_s`` a second, each family in turn) while a PX4 lands on our targets. Figures: cases per
    family and every broken promise found (``findings``)."""
    rng = random.Random(seed)
    encoders: dict[int, Encoder] = {}
    cases = dict.fromkeys(FAMILIES, 0)
    real_src = Encoder(1)
    real = [
        real_src.heartbeat(2, 12, 0, 0, 4),
        real_src.local_position_ned(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
        real_src.attitude_quaternion(1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        real_src.timesync(0, 123456789),
        real_src.param_value(b"PLD_BTOUT", 5.0, 9, 20, 0),
        real_src.statustext(6, b"hello"),
    ]
    state = {"done": 0, "k": 0}

    def hostile(now: int, el: float) -> None:
        if el < 1.0:
            return
        due = int((el - 1.0) * per_s) - state["done"]
        for _ in range(max(0, min(due, 50))):
            family = FAMILIES[state["k"] % len(FAMILIES)]
            state["k"] += 1
            inject(sim, fuzz_frame(family, rng, real, encoders))
            cases[family] += 1
        state["done"] += max(0, due)

    with MavlinkSimAutopilot("px4", transport, seed=seed) as sim:  # type: ignore[arg-type]
        f = fly(sim, sink_for(sim.url), seconds, hostile)
    findings: list[str] = []
    crashes = [r for r in f.log if r.exc_info]
    if crashes:
        findings.append(f"{len(crashes)} exceptions logged, first: {crashes[0].getMessage()}")
    got = f.targets()
    stamps = [int(m.msg.time_usec) for m in got]
    if any(b <= a for a, b in itertools.pairwise(stamps)):
        findings.append("LANDING_TARGET time_usec not increasing")
    values = [[m.msg.x, m.msg.y, m.msg.z, m.msg.angle_x, m.msg.angle_y, m.msg.distance, *m.msg.q] for m in got]
    if values and not np.isfinite(np.array(values, dtype=np.float64)).all():
        findings.append("non-finite LANDING_TARGET")
    if any(m.msg.frame != 1 or m.msg.position_valid != 1 for m in got):
        findings.append(f"{sum(m.msg.frame != 1 for m in got)} LANDING_TARGET not in PX4's form")
    errs = f.errors_m()
    off = sum(e > 1.0 for e in errs)
    if off:
        findings.append(f"{off} of {len(errs)} targets more than 1 m off")
    stale = sum(1 for m in got if m.t_ns - m.msg.time_usec * 1000 > 250_000_000)
    if stale:
        findings.append(f"{stale} stale LANDING_TARGET (> 250 ms after capture)")
    ap = f.sink.sender.component.autopilot
    if ap is None or ap.system_id != 1:
        findings.append(f"autopilot at the end: {ap}")
    reboots = f.stat("reboots_detected")
    if reboots:
        findings.append(f"{reboots} reboots detected (the autopilot never rebooted)")
    window = f.wall_s - 2.0
    rate = len(f.targets(2.0)) / window
    submitted = f.submitted / f.wall_s
    if rate < 0.8 * submitted:
        findings.append(f"rate fell to {rate:.1f}/s of {submitted:.1f}/s submitted")
    return {
        "cases": cases,
        "total_cases": sum(cases.values()),
        "targets_per_s_after_2s": round(rate, 1),
        "submitted_per_s": round(submitted, 1),
        "reboots_detected": f.stat("reboots_detected"),
        "bad_packets": f.stat("bad_packets"),
        "state_rejected": f.stat("rejected_state", "n/a"),
        "clock_outliers": f.stat("clock_outliers", "n/a"),
        "findings": findings,
    }


CASES: dict[str, Callable[..., dict[str, Any]]] = {
    "other_px4_first": case_other_px4_first,
    "tracker_first": case_tracker_first,
    "generic_first": case_generic_first,
    "modes_second_system": case_modes_second_system,
    "timesync_all_bad": case_timesync_all_bad,
    "boot_clock_fuzz": case_boot_clock_fuzz,
    "spoofed_position": case_spoofed_position,
    "crafted_noise": case_crafted_noise,
    "statustext_newline": case_statustext_newline,
    "udpin_any_sender": case_udpin_any_sender,
    "fuzz": case_fuzz,
}
