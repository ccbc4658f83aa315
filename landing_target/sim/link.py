"""The simulated autopilot's end of the MAVLink link: a real UDP socket on 127.0.0.1 or the
master side of a real pseudo-terminal, speaking MAVLink 2 through pymavlink.

The daemon's end (its own sender and transport) connects to :attr:`AutopilotEnd.url`. This end
sends the autopilot's HEARTBEAT (so the daemon picks its ArduPilot encoder) and decodes every
message the daemon sends; LANDING_TARGET goes to the simulated precision landing.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import socket
import struct
import time
import tty
from pathlib import Path
from typing import Any, Literal

from landing_target.errors import LinkError

log = logging.getLogger(__name__)

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
COPTER_MODE_LAND = 9
MAV_PARAM_TYPE_REAL32 = 9
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MSG_ID_LOCAL_POSITION_NED = 32
MSG_ID_ATTITUDE_QUATERNION = 31


class AutopilotEnd:
    """One link end. ``system_id`` 1, component 1, like an ArduCopter."""

    def __init__(
        self,
        transport: Literal["udp", "pty"],
        tlog: Path | None = None,
        params: dict[str, float] | None = None,
    ) -> None:
        from pymavlink.dialects.v20 import common as mavlink2  # lazily: only the simulator needs it

        self.transport = transport
        self._sock: socket.socket | None = None
        self._master_fd: int | None = None
        self._slave_fd: int | None = None
        self._peer: tuple[str, int] | None = None
        try:
            if transport == "udp":
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.1", 0))  # loopback only, a free port
                sock.setblocking(False)
                self._sock = sock
                self.url = f"udpout:127.0.0.1:{sock.getsockname()[1]}"
            else:
                master, slave = os.openpty()
                tty.setraw(slave)
                os.set_blocking(master, False)
                self._master_fd, self._slave_fd = master, slave
                self.url = f"serial:{os.ttyname(slave)}:921600"
        except OSError as exc:
            raise LinkError(f"cannot open the simulated autopilot's {transport} end: {exc}") from exc
        self._mav: Any = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self._mav.robust_parsing = True
        self._tlog = tlog.open("wb") if tlog is not None else None
        self.params = dict(params or {})
        self.received: dict[str, int] = {}
        self.bytes_received = 0
        self.streams_requested: set[int] = set()

    def _write(self, data: bytes) -> None:
        if self._sock is not None:
            if self._peer is not None:
                try:
                    self._sock.sendto(data, self._peer)
                except OSError as exc:
                    log.debug("autopilot end: send failed: %s", exc)
        elif self._master_fd is not None:
            try:
                os.write(self._master_fd, data)
            except BlockingIOError:
                log.debug("autopilot end: pty full, HEARTBEAT dropped")

    def send_heartbeat(self) -> None:
        msg = self._mav.heartbeat_encode(
            MAV_TYPE_QUADROTOR,
            MAV_AUTOPILOT_ARDUPILOTMEGA,
            MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            COPTER_MODE_LAND,
            MAV_STATE_ACTIVE,
        )
        self._write(msg.pack(self._mav))

    def send_gimbal_status(self, q_wxyz: Any, time_boot_ms: int, flags: int = 4 | 8 | 32) -> None:
        """GIMBAL_DEVICE_ATTITUDE_STATUS as ArduPilot sends it for its mount: yaw in the vehicle's
        frame (flags ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME, and NEUTRAL (2) in the
        mount's neutral mode), delta_yaw unknown."""
        msg = self._mav.gimbal_device_attitude_status_encode(
            0, 0, time_boot_ms % 2**32, flags, [float(v) for v in q_wxyz], float("nan"), float("nan"),
            float("nan"), 0, float("nan"), float("nan"), 1,
        )  # fmt: skip
        self._write(msg.pack(self._mav))

    def _read_raw(self) -> bytes:
        chunks = []
        if self._sock is not None:
            while True:
                try:
                    data, addr = self._sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                first = self._peer is None
                self._peer = addr  # answer whoever talks to us (the daemon's udpout socket)
                if first:
                    self.send_heartbeat()  # as a GCS-facing port would: let it know who we are at once
                chunks.append(data)
        elif self._master_fd is not None:
            while True:
                try:
                    data = os.read(self._master_fd, 65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break  # the daemon closed its end
                if not data:
                    break
                chunks.append(data)
        return b"".join(chunks)

    def read(self, t_ns: int) -> list[Any]:
        """Every complete message that has arrived, decoded (bad bytes are skipped)."""
        raw = self._read_raw()
        if not raw:
            return []
        self.bytes_received += len(raw)
        msgs = self._mav.parse_buffer(raw) or []
        for m in msgs:
            name = m.get_type()
            self.received[name] = self.received.get(name, 0) + 1
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", t_ns // 1000) + bytes(m.get_msgbuf()))
            if name == "PARAM_REQUEST_READ":
                self._answer_param(m)
            elif name == "TIMESYNC" and m.tc1 == 0:
                # As ArduPilot's GCS_MAVLINK::handle_timesync: tc1 = our clock (ns), ts1 echoed.
                self._write(self._mav.timesync_encode(t_ns, m.ts1).pack(self._mav))
            elif name == "COMMAND_LONG" and m.command == MAV_CMD_SET_MESSAGE_INTERVAL:
                self.streams_requested.add(int(m.param1))
                self._write(self._mav.command_ack_encode(m.command, 0).pack(self._mav))
        return list(msgs)

    def send_state(self, t_ns: int, position_ned_m: Any, velocity_ned_m_s: Any, q_ned_body_wxyz: Any) -> None:
        """LOCAL_POSITION_NED and ATTITUDE_QUATERNION stamped ``t_ns`` (the autopilot's boot
        clock), each only once the daemon has asked for it (SET_MESSAGE_INTERVAL)."""
        ms = t_ns // 1_000_000
        if MSG_ID_LOCAL_POSITION_NED in self.streams_requested:
            p, v = position_ned_m, velocity_ned_m_s
            msg = self._mav.local_position_ned_encode(ms, *(float(x) for x in p), *(float(x) for x in v))
            self._write(msg.pack(self._mav))
        if MSG_ID_ATTITUDE_QUATERNION in self.streams_requested:
            q = [float(x) for x in q_ned_body_wxyz]
            msg = self._mav.attitude_quaternion_encode(ms, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0)
            self._write(msg.pack(self._mav))

    def _answer_param(self, req: Any) -> None:
        pid = req.param_id
        name = pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)
        name = name.rstrip("\0")
        if name not in self.params:
            return  # ArduPilot stays silent about a parameter it does not have
        names = sorted(self.params)
        msg = self._mav.param_value_encode(
            name.encode(), float(self.params[name]), MAV_PARAM_TYPE_REAL32, len(names), names.index(name)
        )
        self._write(msg.pack(self._mav))

    def wait_readable(self, timeout_s: float) -> bool:
        fd = self._sock.fileno() if self._sock is not None else self._master_fd
        if fd is None:
            return False
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return False
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                return True

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        for fd in (self._master_fd, self._slave_fd):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master_fd = self._slave_fd = None
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
