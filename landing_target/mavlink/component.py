"""Being a MAVLink component: HEARTBEAT, autopilot detection, TIMESYNC, streams, parameters.

:class:`MavlinkComponent` owns the pymavlink codec (MAVLink 2, the ardupilotmega dialect, a
superset of common) and a :class:`~.transport.Link`. It is single-threaded: the owner calls
:meth:`MavlinkComponent.poll` often (>= 10 Hz; the sender does it), and everything - reading,
answering, heartbeats, retries - happens there.

* HEARTBEAT every ``1 / heartbeat_rate_hz`` s as MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID,
  component ``component_id`` (191), system id from the config or else the autopilot's (before
  the autopilot is heard, 1: the MAVLink default vehicle id, so a udpout/tcp peer that waits
  for traffic hears us).
* The autopilot is the sender of a HEARTBEAT from component 1 whose type is neither GCS nor
  onboard controller; ``autopilot`` 3 is ArduPilot, 12 is PX4.
* TIMESYNC: requests (tc1 == 0) are answered with tc1 = our clock in ns and ts1 echoed, as PX4's
  Timesync::handle_timesync expects; our own requests (1 Hz) feed the offset estimator.
* PX4: LOCAL_POSITION_NED and ATTITUDE_QUATERNION are requested with MAV_CMD_SET_MESSAGE_INTERVAL
  (repeated until they arrive) and kept in a :class:`~.vehicle_state.VehicleStateHistory`.
* Parameters in :mod:`.params` are read by name once per connection; the advice is logged once.
* Reboot: a heartbeat gap > ``heartbeat_timeout_s`` forgets the autopilot: on its next heartbeat
  it is detected again. A jump back of its clock (time_boot_ms, TIMESYNC) starts the connection
  over at once. Either way the time sync and vehicle history are reset, the streams requested
  again and the parameters read again.
* Garbage and truncated packets are skipped and counted (:mod:`.framing` resynchronises at
  once, where a plain MAVLink parser can lose seconds of a quiet link to one noise byte).
"""

from __future__ import annotations

import logging
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from landing_target.clock import Clock
from landing_target.config.model import MavlinkConfig
from landing_target.mavlink import fields as F
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.params import (
    Expectations,
    ParamAdvice,
    check_params,
    decode_param_value,
    param_names,
)
from landing_target.mavlink.timesync import TimeSyncEstimator
from landing_target.mavlink.transport import Link
from landing_target.mavlink.vehicle_state import VehicleStateHistory

log = logging.getLogger(__name__)

_S = 1_000_000_000


def load_dialect() -> Any:
    """pymavlink's generated MAVLink 2 dialect module (imported on first use)."""
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


@dataclass(frozen=True)
class AutopilotInfo:
    system_id: int
    component_id: int
    kind: str  # "ardupilot", "px4" or "other"
    autopilot_enum: int
    mav_type: int


@dataclass(frozen=True)
class ComponentStats:
    link_up: bool
    link_ups: int
    link_failures: int
    autopilot: str | None
    heartbeats_sent: int
    heartbeats_received: int
    messages_received: int
    bad_packets: int
    bad_bytes: int
    lost_packets: int
    timesync_answered: int
    timesync_round_trips: int
    time_offset_ns: int | None
    reboots_detected: int
    detections: int
    stream_requests: int
    state_samples: int
    params: tuple[tuple[str, float], ...]


def kind_of(autopilot_enum: int) -> str:
    if autopilot_enum == F.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot_enum == F.MAV_AUTOPILOT_PX4:
        return "px4"
    return "other"


class MavlinkComponent:
    def __init__(
        self,
        config: MavlinkConfig,
        link: Link,
        clock: Clock,
        expectations: Expectations | None = None,
        heartbeat_timeout_s: float = 3.0,
        timesync_period_s: float = 1.0,
        retry_period_s: float = 1.0,
    ) -> None:
        self.config = config
        self.link = link
        self.clock = clock
        self.expectations = expectations or Expectations(max_frame_age_s=config.max_frame_age_ms / 1e3)
        self.heartbeat_timeout_ns = int(heartbeat_timeout_s * _S)
        self.timesync_period_ns = int(timesync_period_s * _S)
        self.retry_period_ns = int(retry_period_s * _S)
        dialect = load_dialect()
        self._dialect = dialect
        self._mav = dialect.MAVLink(None, srcSystem=config.system_id or 1, srcComponent=config.component_id)
        self._framer = Framer(dialect.MAVLink(None))
        self.timesync = TimeSyncEstimator()
        self.history = VehicleStateHistory()
        self.autopilot: AutopilotInfo | None = None
        self.params: dict[str, float] = {}
        self.advice: list[ParamAdvice] = []
        self._advice_done = False
        self._logged_advice: set[str] = set()
        self._param_requests = 0
        self._next_param_ns = 0
        self._next_heartbeat_ns = 0
        self._next_timesync_ns = 0
        self._next_stream_ns = 0
        self._stream_requests_left = 0
        self._last_hb_ns = 0
        self._last_boot_ns: int | None = None
        self._pending_ts: OrderedDict[int, int] = OrderedDict()
        self._last_seq: dict[tuple[int, int], int] = {}
        self._warned_forced = False
        self.received: Counter[str] = Counter()
        self.heartbeats_sent = 0
        self.bad_packets = 0
        self.bad_bytes = 0
        self.lost_packets = 0
        self.timesync_answered = 0
        self.reboots_detected = 0
        self.detections = 0
        self.stream_requests = 0
        self.state_samples = 0
        self.statustext: list[str] = []

    # -- identity ----------------------------------------------------------------------------
    @property
    def encoder_kind(self) -> str | None:
        """ "ardupilot" or "px4": forced by the config, else detected; None until known."""
        if self.config.autopilot != "auto":
            return self.config.autopilot
        if self.autopilot is not None and self.autopilot.kind in ("ardupilot", "px4"):
            return self.autopilot.kind
        return None

    @property
    def time_offset_ns(self) -> int | None:
        return self.timesync.offset_ns

    # -- sending -----------------------------------------------------------------------------
    def pack(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return buf

    def send(self, msg: Any, now_ns: int) -> bool:
        return self.link.write(self.pack(msg), now_ns)

    def landing_target_message(self, f: F.LandingTargetFields) -> Any:
        return self._mav.landing_target_encode(
            f.time_usec,
            f.target_num,
            f.frame,
            f.angle_x_rad,
            f.angle_y_rad,
            f.distance_m,
            f.size_x_rad,
            f.size_y_rad,
            f.x_m,
            f.y_m,
            f.z_m,
            list(f.q_wxyz),
            f.type,
            1 if f.position_valid else 0,
        )

    def _target(self) -> tuple[int, int]:
        ap = self.autopilot
        return (ap.system_id, ap.component_id) if ap is not None else (0, 0)

    # -- the loop ----------------------------------------------------------------------------
    def poll(self, now_ns: int | None = None) -> list[Any]:
        """Read and handle everything that arrived, send what is due. Never raises LinkError."""
        now = self.clock.monotonic_ns() if now_ns is None else now_ns
        data = self.link.poll(now)
        msgs: list[Any] = []
        if data:
            msgs = self._parse(data)
            for msg in msgs:
                self._handle(msg, now)
        self._periodic(now)
        return msgs

    def _parse(self, data: bytes) -> list[Any]:
        out = self._framer.feed(data)
        self.bad_packets = self._framer.bad_frames
        self.bad_bytes = self._framer.bad_bytes
        return out

    def _periodic(self, now: int) -> None:
        if now >= self._next_heartbeat_ns:
            period = int(_S / self.config.heartbeat_rate_hz)
            # Keep the 1 Hz phase (no drift from late polls) but never burst after a stall.
            self._next_heartbeat_ns = max(self._next_heartbeat_ns + period, now + period // 2)
            hb = self._mav.heartbeat_encode(
                F.MAV_TYPE_ONBOARD_CONTROLLER, F.MAV_AUTOPILOT_INVALID, 0, 0, F.MAV_STATE_ACTIVE
            )
            if self.send(hb, now):
                self.heartbeats_sent += 1
        ap = self.autopilot
        if ap is None:
            return
        if now - self._last_hb_ns > self.heartbeat_timeout_ns:
            log.warning(
                "autopilot (system %d) silent for %.1f s: forgetting it until its next heartbeat",
                ap.system_id,
                (now - self._last_hb_ns) / _S,
            )
            self._forget()
            return
        if now >= self._next_timesync_ns:
            self._next_timesync_ns = now + self.timesync_period_ns
            self._pending_ts[now] = now
            while len(self._pending_ts) > 8:
                self._pending_ts.popitem(last=False)
            self.send(self._mav.timesync_encode(0, now), now)
        if self._stream_requests_left > 0 and now >= self._next_stream_ns:
            if self.state_samples and len(self.history) > 0 and self._stream_requests_left < 5:
                self._stream_requests_left = 0
            else:
                self._request_streams(now)
        if not self._advice_done and now >= self._next_param_ns:
            self._request_params(now)

    # -- connection life cycle -----------------------------------------------------------------
    def _forget(self) -> None:
        self.autopilot = None
        self.timesync.reset()
        self.history.clear()
        self._last_boot_ns = None
        self._pending_ts.clear()
        self._stream_requests_left = 0

    def _found(self, info: AutopilotInfo, now: int) -> None:
        self.autopilot = info
        self.detections += 1
        if self.config.system_id is None:
            self._mav.srcSystem = info.system_id
        log.info(
            "autopilot found: %s (system %d, component %d)", info.kind, info.system_id, info.component_id
        )
        forced = self.config.autopilot
        if forced == "auto" and info.kind == "other":
            log.warning(
                "the autopilot (MAV_AUTOPILOT %d) is neither ArduPilot nor PX4: nothing will be sent "
                "until [mavlink] autopilot names the encoder to use",
                info.autopilot_enum,
            )
        if forced != "auto" and forced != info.kind and not self._warned_forced:
            self._warned_forced = True
            log.warning("config forces autopilot = %r but the heartbeat says %s", forced, info.kind)
        self.timesync.reset()
        self.history.clear()
        self._last_boot_ns = None
        self._last_hb_ns = now
        self._next_timesync_ns = now
        kind = self.encoder_kind
        self._stream_requests_left = 5 if kind == "px4" else 0
        self._next_stream_ns = now
        self.params.clear()
        self._param_requests = 0
        self._advice_done = not param_names(kind or "")
        self._next_param_ns = now

    def _request_streams(self, now: int) -> None:
        self._stream_requests_left -= 1
        self._next_stream_ns = now + 2 * self.retry_period_ns
        sysid, compid = self._target()
        interval_us = 1e6 / self.config.state_rate_hz
        for msg_id in (F.MSG_ID_LOCAL_POSITION_NED, F.MSG_ID_ATTITUDE_QUATERNION):
            cmd = self._mav.command_long_encode(
                sysid, compid, F.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
            )
            self.send(cmd, now)
        self.stream_requests += 1
        if self._stream_requests_left == 0 and len(self.history) == 0:
            log.warning("the autopilot sends no LOCAL_POSITION_NED/ATTITUDE_QUATERNION despite requests")

    def _request_params(self, now: int) -> None:
        kind = self.encoder_kind or ""
        missing = [n for n in param_names(kind) if n not in self.params]
        if not missing or self._param_requests >= 3:
            self._finish_params()
            return
        self._param_requests += 1
        self._next_param_ns = now + self.retry_period_ns
        sysid, compid = self._target()
        for name in missing:
            self.send(self._mav.param_request_read_encode(sysid, compid, name.encode(), -1), now)

    def _finish_params(self) -> None:
        self._advice_done = True
        kind = self.encoder_kind or ""
        self.advice = check_params(kind, self.params, self.expectations)
        self._log_advice()

    def _log_advice(self) -> None:
        # Once per advice for the component's life: a reconnect or reboot reads the parameters
        # again but repeats only what changed.
        for a in self.advice:
            if a.line() not in self._logged_advice:
                self._logged_advice.add(a.line())
                log.warning("autopilot parameter: %s", a.line())

    def recheck_params(self, expectations: Expectations) -> list[ParamAdvice]:
        """Check again with new expectations (e.g. a measured latency); log only new advice."""
        self.expectations = expectations
        if not self._advice_done:
            return []
        self.advice = check_params(self.encoder_kind or "", self.params, expectations)
        self._log_advice()
        return self.advice

    @property
    def params_done(self) -> bool:
        return self._advice_done and self.autopilot is not None

    # -- receiving -----------------------------------------------------------------------------
    def _handle(self, msg: Any, now: int) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if compid == self.config.component_id and sysid == self._mav.srcSystem:
            return  # our own packet echoed back (a loop in a router)
        mtype = msg.get_type()
        self.received[mtype] += 1
        key = (sysid, compid)
        seq = msg.get_seq()
        last = self._last_seq.get(key)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # larger "gaps" are reordering or a restart, not loss
                self.lost_packets += gap
        self._last_seq[key] = seq
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, sysid, compid, now)
            return
        ap = self.autopilot
        if mtype == "TIMESYNC":
            self._on_timesync(msg, now)
            return
        if ap is None or sysid != ap.system_id:
            return
        if mtype == "LOCAL_POSITION_NED":
            t = int(msg.time_boot_ms) * 1_000_000
            if self._boot_clock_jumped(t, now):
                return
            self.timesync.add_one_way(t, now)
            p = np.array([msg.x, msg.y, msg.z])
            if self.history.add_position(t, p, np.array([msg.vx, msg.vy, msg.vz])):
                self.state_samples += 1
        elif mtype == "ATTITUDE_QUATERNION":
            t = int(msg.time_boot_ms) * 1_000_000
            if self._boot_clock_jumped(t, now):
                return
            self.timesync.add_one_way(t, now)
            if self.history.add_attitude(t, np.array([msg.q1, msg.q2, msg.q3, msg.q4])):
                self.state_samples += 1
        elif mtype == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\0")
            kind = self.encoder_kind or ""
            if name in param_names(kind):
                self.params[name] = decode_param_value(kind, float(msg.param_value), int(msg.param_type))
                if all(n in self.params for n in param_names(kind)) and not self._advice_done:
                    self._finish_params()
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.statustext.append(text)
            del self.statustext[:-50]
            log.info("autopilot says: %s", text)
        elif mtype == "COMMAND_ACK" and msg.command == F.MAV_CMD_SET_MESSAGE_INTERVAL and msg.result != 0:
            log.warning("SET_MESSAGE_INTERVAL refused by the autopilot (result %d)", msg.result)

    def _on_heartbeat(self, msg: Any, sysid: int, compid: int, now: int) -> None:
        if compid != F.MAV_COMP_ID_AUTOPILOT1 or msg.type in (F.MAV_TYPE_GCS, F.MAV_TYPE_ONBOARD_CONTROLLER):
            return
        if msg.autopilot == F.MAV_AUTOPILOT_INVALID:
            return
        if self.config.system_id is not None and sysid != self.config.system_id:
            return
        ap = self.autopilot
        if ap is not None and ap.system_id != sysid:
            return  # another vehicle on the same link: stay with the first
        if ap is None:
            enum = int(msg.autopilot)
            self._found(AutopilotInfo(sysid, compid, kind_of(enum), enum, int(msg.type)), now)
        self._last_hb_ns = now

    def _on_timesync(self, msg: Any, now: int) -> None:
        tc1, ts1 = int(msg.tc1), int(msg.ts1)
        if tc1 == 0:
            if self.send(self._mav.timesync_encode(now, ts1), now):
                self.timesync_answered += 1
            return
        sent = self._pending_ts.pop(ts1, None)
        if sent is None or self.autopilot is None or msg.get_srcSystem() != self.autopilot.system_id:
            return
        if self.timesync.add_round_trip(sent, tc1, now):
            self._reboot("its clock jumped (TIMESYNC)", now)

    def _boot_clock_jumped(self, t_ns: int, now: int) -> bool:
        last = self._last_boot_ns
        if last is not None and t_ns < last - _S:
            self._reboot(f"time_boot_ms went back {(last - t_ns) / _S:.1f} s", now)
            return True
        self._last_boot_ns = t_ns if last is None else max(last, t_ns)
        return False

    def _reboot(self, why: str, now: int) -> None:
        """The same autopilot, restarted: start its connection over at once (no wait for a
        heartbeat, which may be a second away): time sync, history, streams, parameters."""
        self.reboots_detected += 1
        info = self.autopilot
        log.warning("autopilot reboot detected: %s; starting its connection over", why)
        self._forget()
        if info is not None:
            self._found(info, now)

    # -- reporting -----------------------------------------------------------------------------
    def stats(self) -> ComponentStats:
        return ComponentStats(
            link_up=self.link.is_up,
            link_ups=self.link.ups,
            link_failures=self.link.failures,
            autopilot=self.encoder_kind,
            heartbeats_sent=self.heartbeats_sent,
            heartbeats_received=self.received["HEARTBEAT"],
            messages_received=sum(self.received.values()),
            bad_packets=self.bad_packets,
            bad_bytes=self.bad_bytes,
            lost_packets=self.lost_packets,
            timesync_answered=self.timesync_answered,
            timesync_round_trips=self.timesync.round_trips,
            time_offset_ns=self.timesync.offset_ns,
            reboots_detected=self.reboots_detected,
            detections=self.detections,
            stream_requests=self.stream_requests,
            state_samples=self.state_samples,
            params=tuple(sorted(self.params.items())),
        )

    def close(self) -> None:
        self.link.close()
