"""A simulated autopilot for tests, benchmarks and users without a flight controller on the bench.

It speaks MAVLink 2 over a real pseudo-terminal (``os.openpty``; the companion opens the slave
through pyserial, exactly as it would a UART - the path is a symlink that survives the pty being
replaced, like a udev name for a USB autopilot) or over UDP on 127.0.0.1 (it binds a port, as
SITL does, and answers whoever sent last; with ``udp_send_port`` it also sends to that port from
the start, as PX4 SITL does to 14540, for a companion on ``udpin``). It behaves like ArduPilot or
PX4 where the companion can tell:

* HEARTBEAT at 1 Hz from component 1 (MAV_AUTOPILOT_ARDUPILOTMEGA or MAV_AUTOPILOT_PX4, a quadrotor).
* ATTITUDE_QUATERNION and LOCAL_POSITION_NED at the rates asked for with
  MAV_CMD_SET_MESSAGE_INTERVAL (none before; a reboot forgets them), from ``trajectory``.
* TIMESYNC: answers requests with its boot clock in ns; as PX4, also sends requests at 10 Hz and
  keeps PX4's offset estimate from the answers (``px4_offset_ns``, PX4 time - companion time).
* PARAM_VALUE for PARAM_REQUEST_READ / PARAM_REQUEST_LIST; integers encoded as each firmware
  does (ArduPilot casts, PX4 copies the bytes).

It records every message it receives (:attr:`MavlinkSimAutopilot.received`) with the raw bytes, and
injects faults: :meth:`inject_garbage`, :meth:`drop_bytes`, :meth:`go_away` (the port vanishes /
the UDP peer goes silent, then comes back), :meth:`reboot` (silent, then its clock restarts at 0).

Drive it with :meth:`step` from your own loop, or :meth:`start` a background thread. Run
``python -m landing_target.sim.mavlink_autopilot --help`` for a standalone simulator.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import random
import socket
import tempfile
import threading
import time
import tty
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from landing_target.clock import Clock, SystemClock
from landing_target.mavlink import fields as F
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.params import encode_param_value
from landing_target.model.rotation import r_ned_body, rotation_to_quaternion_wxyz
from landing_target.types import FloatArray

log = logging.getLogger(__name__)

_S = 1_000_000_000
SimKind = Literal["ardupilot", "px4"]
Trajectory = Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]

# (name, value, MAV_PARAM_TYPE): INT8 = 2, INT16 = 4, INT32 = 6, REAL32 = 9
ARDUPILOT_DEFAULT_PARAMS: tuple[tuple[str, float, int], ...] = (
    ("PLND_ENABLED", 1, 2),
    ("PLND_TYPE", 1, 2),
    ("PLND_EST_TYPE", 1, 2),
    ("PLND_LAG", 0.02, 9),
    ("PLND_YAW_ALIGN", 0, 4),
    ("PLND_ORIENT", 25, 2),
    ("PLND_CAM_POS_X", 0.0, 9),
    ("PLND_CAM_POS_Y", 0.0, 9),
    ("PLND_CAM_POS_Z", 0.0, 9),
    ("PLND_STRICT", 1, 2),
    ("PLND_ALT_MIN", 0.75, 9),
)
PX4_DEFAULT_PARAMS: tuple[tuple[str, float, int], ...] = (
    ("PLD_BTOUT", 5.0, 9),
    ("PLD_HACC_RAD", 0.2, 9),
    ("PLD_FAPPR_ALT", 0.1, 9),
    ("PLD_SRCH_ALT", 10.0, 9),
    ("PLD_SRCH_TOUT", 10.0, 9),
    ("PLD_MAX_SRCH", 3, 6),
)


def hover_trajectory(t_s: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A vehicle drifting on a 2 m circle at 10 m, yawing slowly and wobbling a few degrees.

    Returns (position NED m, velocity NED m/s, q body->NED wxyz) at ``t_s`` seconds after boot.
    """
    w = 0.3
    p = np.array(
        [5.0 + 2.0 * math.cos(w * t_s), -3.0 + 2.0 * math.sin(w * t_s), -10.0 + 0.5 * math.sin(0.2 * t_s)]
    )
    v = np.array([-2.0 * w * math.sin(w * t_s), 2.0 * w * math.cos(w * t_s), 0.1 * math.cos(0.2 * t_s)])
    roll = math.radians(4.0) * math.sin(1.1 * t_s)
    pitch = math.radians(3.0) * math.sin(0.7 * t_s + 1.0)
    yaw = 0.5 + 0.2 * t_s
    q = rotation_to_quaternion_wxyz(r_ned_body(roll, pitch, yaw))
    return p, v, q


@dataclass(frozen=True)
class Received:
    t_ns: int  # when the simulator parsed it (its clock = the shared monotonic clock)
    msg: Any
    raw: bytes

    @property
    def type(self) -> str:
        t: str = self.msg.get_type()
        return t


@dataclass
class _Faults:
    away_until_ns: int | None = None
    reboot_until_ns: int | None = None
    drop_until_ns: int = 0
    drop_fraction: float = 0.0


@dataclass
class SimStats:
    sent: Counter[str] = field(default_factory=Counter)
    bytes_dropped: int = 0
    writes_lost: int = 0
    bad_packets: int = 0
    boots: int = 1
    comebacks: int = 0


class MavlinkSimAutopilot:
    """An autopilot on the far end of a real MAVLink link (pty or UDP), for the companion's tests
    (the flight itself is :class:`~landing_target.sim.precland.ArduCopterFlightModel`'s)."""

    def __init__(
        self,
        kind: SimKind = "ardupilot",
        transport: Literal["pty", "udp"] = "pty",
        *,
        system_id: int = 1,
        udp_port: int = 0,
        udp_send_port: int | None = None,
        baud: int = 921600,
        clock: Clock | None = None,
        trajectory: Trajectory = hover_trajectory,
        params: tuple[tuple[str, float, int], ...] | None = None,
        timesync_request_hz: float | None = None,
        seed: int = 0,
        device_dir: str | Path | None = None,
    ) -> None:
        from pymavlink.dialects.v20 import ardupilotmega

        self.kind: SimKind = kind
        self.transport = transport
        self.clock: Clock = clock if clock is not None else SystemClock()
        self.trajectory = trajectory
        self.baud = baud
        self._mav = ardupilotmega.MAVLink(None, srcSystem=system_id, srcComponent=F.MAV_COMP_ID_AUTOPILOT1)
        self._mav.robust_parsing = True
        self._framer = Framer(ardupilotmega.MAVLink(None))
        defaults = ARDUPILOT_DEFAULT_PARAMS if kind == "ardupilot" else PX4_DEFAULT_PARAMS
        self.params: dict[str, tuple[float, int]] = {n: (v, t) for n, v, t in (params or defaults)}
        if timesync_request_hz is None:
            timesync_request_hz = 10.0 if kind == "px4" else 0.0  # PX4 asks at 10 Hz on an onboard link
        self.timesync_request_hz = timesync_request_hz
        self._rng = random.Random(seed)
        self._own_dir = device_dir is None
        self._dir = Path(tempfile.mkdtemp(prefix="simap-")) if device_dir is None else Path(device_dir)
        self.device_path = self._dir / "ttyAutopilot"
        self._udp_port = udp_port
        self._udp_send_port = udp_send_port
        self._master: int | None = None
        self._slave: int | None = None
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None
        self.received: list[Received] = []
        self.stats = SimStats()
        self._faults = _Faults()
        self._boot_ns = self.clock.monotonic_ns()
        self.boot_history_ns: list[int] = [self._boot_ns]
        self._intervals_ns: dict[int, int] = {}
        self._next_due: dict[str, int] = {}
        self._pending_ts: dict[int, int] = {}
        self.px4_offset_ns: int | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._open()

    # -- where to connect ------------------------------------------------------------------------
    @property
    def url(self) -> str:
        if self.transport == "pty":
            return f"serial:{self.device_path}:{self.baud}"
        if self._udp_send_port is not None:
            return f"udpin:127.0.0.1:{self._udp_send_port}"
        return f"udpout:127.0.0.1:{self._udp_port}"

    @property
    def is_present(self) -> bool:
        return self._faults.away_until_ns is None

    def boot_time_ns(self, t_ns: int | None = None) -> int:
        """The autopilot's boot clock at monotonic time ``t_ns`` (now by default)."""
        return (self.clock.monotonic_ns() if t_ns is None else t_ns) - self._boot_ns

    @property
    def boot_ns(self) -> int:
        """The monotonic instant the simulated autopilot last booted."""
        return self._boot_ns

    # -- opening and closing the port ------------------------------------------------------------
    def _open(self) -> None:
        if self.transport == "pty":
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo or line editing before pyserial configures its side
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            tmp = self.device_path.with_suffix(".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(os.ttyname(slave))
            tmp.replace(self.device_path)
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(("127.0.0.1", self._udp_port))
            sock.setblocking(False)
            self._udp_port = sock.getsockname()[1]
            self._sock = sock
            if self._udp_send_port is not None:  # like SITL: it sends to a fixed port from the start
                self._peer = ("127.0.0.1", self._udp_send_port)

    def _close_port(self) -> None:
        if self._master is not None:
            self.device_path.unlink(missing_ok=True)
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            self._peer = None if self._udp_send_port is None else ("127.0.0.1", self._udp_send_port)

    def close(self) -> None:
        self.stop()
        self._close_port()
        if self._own_dir:
            self.device_path.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                self._dir.rmdir()

    def __enter__(self) -> MavlinkSimAutopilot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- faults ---------------------------------------------------------------------------------
    def inject_garbage(self, n_bytes: int = 256) -> None:
        """Write random bytes, with MAVLink start markers among them to provoke false starts."""
        junk = bytearray(self._rng.getrandbits(8) for _ in range(n_bytes))
        for i in range(0, n_bytes, 17):
            junk[i] = 0xFD if i % 2 else 0xFE
        with self._lock:
            self._write(bytes(junk), raw=True)

    def drop_bytes(self, duration_s: float, fraction: float = 0.05) -> None:
        """For ``duration_s``, lose each outgoing byte with probability ``fraction`` (truncated packets)."""
        self._faults.drop_until_ns = self.clock.monotonic_ns() + int(duration_s * _S)
        self._faults.drop_fraction = fraction

    def go_away(self, duration_s: float) -> None:
        """The port vanishes (USB unplugged / UDP peer silent) for ``duration_s``, then returns."""
        # Under the lock: the stepping thread must never see a half-closed port.
        with self._lock:
            self._close_port()
            self._faults.away_until_ns = self.clock.monotonic_ns() + int(duration_s * _S)

    def reboot(self, duration_s: float = 1.0) -> None:
        """Silent for ``duration_s``, then the boot clock restarts at 0 and stream rates are forgotten."""
        with self._lock:
            self._faults.reboot_until_ns = self.clock.monotonic_ns() + int(duration_s * _S)

    # -- the loop -------------------------------------------------------------------------------
    def start(self, period_s: float = 0.002) -> None:
        """Run :meth:`step` in a background thread until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop.clear()

        def loop() -> None:
            while not self._stop.is_set():
                self.step()
                time.sleep(period_s)

        self._thread = threading.Thread(target=loop, name="sim-autopilot", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=2.0)
            self._thread = None

    def step(self, now_ns: int | None = None) -> None:
        with self._lock:
            self._step(self.clock.monotonic_ns() if now_ns is None else now_ns)

    def _step(self, now: int) -> None:
        f = self._faults
        if f.away_until_ns is not None:
            if now < f.away_until_ns:
                return
            f.away_until_ns = None
            self._open()
            self.stats.comebacks += 1
        if f.reboot_until_ns is not None:
            self._read(now)  # what arrives while rebooting is lost, as on a real one
            if now < f.reboot_until_ns:
                return
            f.reboot_until_ns = None
            self._boot_ns = now
            self.boot_history_ns.append(now)
            self._intervals_ns.clear()
            self._next_due.clear()
            self._pending_ts.clear()
            self.px4_offset_ns = None
            self.stats.boots += 1
        for msg, raw in self._read(now):
            with_raw = Received(now, msg, raw)
            self.received.append(with_raw)
            self._handle(msg, now)
        self._periodic(now)

    def _due(self, key: str, period_ns: int, now: int) -> bool:
        due = self._next_due.get(key)
        if due is None or now >= due:
            on_phase = due is not None and now - due < period_ns
            self._next_due[key] = due + period_ns if on_phase and due is not None else now + period_ns
            return True
        return False

    def _periodic(self, now: int) -> None:
        boot = now - self._boot_ns
        if self._due("hb", _S, now):
            autopilot = F.MAV_AUTOPILOT_ARDUPILOTMEGA if self.kind == "ardupilot" else F.MAV_AUTOPILOT_PX4
            self._send(self._mav.heartbeat_encode(2, autopilot, 0, 0, F.MAV_STATE_ACTIVE))
        p, v, q = self.trajectory(boot / _S)
        ms = boot // 1_000_000
        for msg_id, period in list(self._intervals_ns.items()):
            if not self._due(f"msg{msg_id}", period, now):
                continue
            if msg_id == F.MSG_ID_LOCAL_POSITION_NED:
                pv = [float(c) for c in (*p, *v)]
                self._send(self._mav.local_position_ned_encode(ms, *pv))
            elif msg_id == F.MSG_ID_ATTITUDE_QUATERNION:
                self._send(self._mav.attitude_quaternion_encode(ms, *(float(c) for c in q), 0.0, 0.0, 0.0))
        if self.timesync_request_hz > 0 and self._due("ts", int(_S / self.timesync_request_hz), now):
            self._pending_ts[boot] = boot
            if len(self._pending_ts) > 32:
                self._pending_ts.pop(next(iter(self._pending_ts)))
            self._send(self._mav.timesync_encode(0, boot))

    def _handle(self, msg: Any, now: int) -> None:
        mtype = msg.get_type()
        boot = now - self._boot_ns
        if mtype == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(self._mav.timesync_encode(boot, msg.ts1))
            elif msg.ts1 in self._pending_ts:
                self._pending_ts.pop(msg.ts1)
                # PX4's formula (Timesync::handle_timesync): offset = (ts1 + now) / 2 - tc1.
                self.px4_offset_ns = (int(msg.ts1) + boot) // 2 - int(msg.tc1)
        elif mtype == "COMMAND_LONG" and msg.command == F.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), float(msg.param2)
            ok = msg_id in (F.MSG_ID_LOCAL_POSITION_NED, F.MSG_ID_ATTITUDE_QUATERNION)
            if ok:
                if interval_us < 0:
                    self._intervals_ns.pop(msg_id, None)
                else:
                    self._intervals_ns[msg_id] = int((interval_us or 20000.0) * 1000)
            self._send(self._mav.command_ack_encode(F.MAV_CMD_SET_MESSAGE_INTERVAL, 0 if ok else 3))
        elif mtype == "PARAM_REQUEST_READ":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
            names = list(self.params)
            if msg.param_index >= 0 and msg.param_index < len(names):
                name = names[msg.param_index]
            if name in self.params:
                self._send_param(name)
        elif mtype == "PARAM_REQUEST_LIST":
            for name in self.params:
                self._send_param(name)

    def _send_param(self, name: str) -> None:
        names = list(self.params)
        value, ptype = self.params[name]
        wire = encode_param_value(self.kind, value, ptype)
        self._send(self._mav.param_value_encode(name.encode(), wire, ptype, len(names), names.index(name)))

    # -- bytes ----------------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self.stats.sent[msg.get_type()] += 1
        self._write(buf)

    def _write(self, data: bytes, raw: bool = False) -> None:
        f = self._faults
        if f.away_until_ns is not None or f.reboot_until_ns is not None:
            return
        if not raw and f.drop_fraction > 0 and self.clock.monotonic_ns() < f.drop_until_ns:
            kept = bytes(b for b in data if self._rng.random() >= f.drop_fraction)
            self.stats.bytes_dropped += len(data) - len(kept)
            data = kept
        try:
            if self._master is not None:
                os.write(self._master, data)
            elif self._sock is not None and self._peer is not None:
                self._sock.sendto(data, self._peer)
        except (BlockingIOError, ConnectionRefusedError):
            self.stats.writes_lost += 1  # nobody reading (pty buffer full / peer gone): lost

    def _read(self, now: int) -> list[tuple[Any, bytes]]:
        data = b""
        try:
            if self._master is not None:
                chunks = []
                while True:
                    try:
                        chunk = os.read(self._master, 65536)
                    except BlockingIOError:
                        break
                    if not chunk:
                        break
                    chunks.append(chunk)
                data = b"".join(chunks)
            elif self._sock is not None:
                chunks = []
                while True:
                    try:
                        chunk, addr = self._sock.recvfrom(65535)
                    except BlockingIOError:
                        break
                    self._peer = (addr[0], addr[1])
                    chunks.append(chunk)
                data = b"".join(chunks)
        except OSError:
            # EIO on the pty master: the companion has no fd on the slave right now.
            return []
        if not data:
            return []
        out = [(msg, bytes(msg.get_msgbuf())) for msg in self._framer.feed(data)]
        self.stats.bad_packets = self._framer.bad_frames
        return out

    # -- queries for tests ----------------------------------------------------------------------
    def messages(self, mtype: str) -> list[Received]:
        with self._lock:
            return [r for r in self.received if r.type == mtype]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="A simulated ArduPilot/PX4: MAVLink 2 on a pty or UDP")
    parser.add_argument("--kind", choices=("ardupilot", "px4"), default="ardupilot")
    parser.add_argument("--transport", choices=("pty", "udp"), default="pty")
    parser.add_argument("--udp-port", type=int, default=14550)
    parser.add_argument("--seconds", type=float, default=0.0, help="run this long (0: until Ctrl-C)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    with MavlinkSimAutopilot(args.kind, args.transport, udp_port=args.udp_port) as sim:
        log.info("simulated %s: connect with --mavlink %s", args.kind, sim.url)
        sim.start()
        t_end = time.monotonic() + args.seconds if args.seconds > 0 else math.inf
        try:
            while time.monotonic() < t_end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        lt = len(sim.messages("LANDING_TARGET"))
        log.info("received %d LANDING_TARGET, %d messages in all", lt, len(sim.received))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
