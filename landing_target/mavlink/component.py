"""Being a MAVLink component: HEARTBEAT, autopilot detection, TIMESYNC, streams, parameters.

:class:`MavlinkComponent` owns the pymavlink codec (MAVLink 2, the ardupilotmega dialect, a
superset of common) and a :class:`~.transport.Link`. It is single-threaded: the owner calls
:meth:`MavlinkComponent.poll` often (>= 10 Hz; the sender does it), and everything - reading,
answering, heartbeats, retries - happens there.

* HEARTBEAT every ``1 / heartbeat_rate_hz`` s as MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID,
  component ``component_id`` (191), system id from the config or else the autopilot's (before
  the autopilot is heard, 1: the MAVLink default vehicle id, so a udpout/tcp peer that waits
  for traffic hears us).
* Which autopilot: :mod:`.autopilot_choice` (candidates, the choice, the lock to a verified one).
* TIMESYNC: requests (tc1 == 0) are answered with tc1 = our clock in ns and ts1 echoed, as PX4's
  Timesync::handle_timesync expects; our own requests (1 Hz) feed the offset estimator.
* The dialect's streams (PX4: LOCAL_POSITION_NED and ATTITUDE_QUATERNION) are requested with
  MAV_CMD_SET_MESSAGE_INTERVAL (repeated until they arrive) and kept in a
  :class:`~.vehicle_state.VehicleStateHistory`; :meth:`MavlinkComponent.state_at_capture` is
  the vehicle at a capture instant, for the dialects that encode with it.
* The dialect's parameters are read by name once per connection; the advice is logged once.
* Reboot: a heartbeat gap > ``heartbeat_timeout_s`` forgets the autopilot: on its next heartbeat
  it is detected again. A jump of its clock (time_boot_ms, TIMESYNC) that ``agree`` samples in a
  row agree on (one bad or forged stamp is dropped and counted, not believed) starts the
  connection over; the streams and parameters are asked for again at most once per
  ``rehandshake_s``. Either way the time sync and vehicle history are reset.
* Vehicle state that jumps beyond what the vehicle can do (:mod:`.vehicle_state`) is dropped,
  counted and said once; text from the autopilot (STATUSTEXT) is escaped before it is logged.
* Signing (``[mavlink] signing_key_file``): every packet we send is signed; what arrives is
  verified before anything else sees it (:mod:`.inbound_signing`).
* What differs per autopilot (encoding, parameters, streams, modes) is the dialect's
  (:mod:`.dialect`); inbound packets are framed once, here, and handed to the handlers, the
  .tlog hook (``rx_hook``) and the flight-mode check (``custom_mode``).
* Garbage and truncated packets are skipped and counted (:mod:`.framing` resynchronises at
  once, where a plain MAVLink parser can lose seconds of a quiet link to one noise byte).
"""

from __future__ import annotations

import logging
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from landing_target.clock import Clock
from landing_target.config.model import MavlinkConfig
from landing_target.mavlink import fields as F
from landing_target.mavlink.autopilot_choice import (
    AutopilotChoice,
    AutopilotInfo,
)
from landing_target.mavlink.dialect import Dialect, dialect_named
from landing_target.mavlink.fields import Skip
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.inbound_signing import InboundSigning
from landing_target.mavlink.params import Expectations, ParamAdvice
from landing_target.mavlink.signing import Verifier, sign_frame, signature_ok
from landing_target.mavlink.timesync import ClockJumpFilter, TimeSyncEstimator
from landing_target.mavlink.transport import Link, Source
from landing_target.mavlink.vehicle_state import VehicleState, VehicleStateHistory

log = logging.getLogger(__name__)

_S = 1_000_000_000

_STATE_MESSAGES = frozenset({"LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "PARAM_VALUE", "STATUSTEXT"})


def printable(text: str, limit: int = 200) -> str:
    """Text from the link made safe for one log line: control characters (newlines, escape
    sequences) and anything not printable shown as escapes, NULs (MAVLink's padding) dropped."""
    text = text.replace("\0", "")[:limit]
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


def load_dialect() -> Any:
    """pymavlink's generated MAVLink 2 dialect module (imported on first use)."""
    from pymavlink.dialects.v20 import ardupilotmega

    return ardupilotmega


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
    ignored_heartbeats: int = 0
    autopilot_verified: bool = False
    choice: str = ""
    rejected_state: int = 0
    clock_outliers: int = 0
    foreign_datagrams: int = 0
    foreign_messages: int = 0
    signing: bool = False  # we sign what we send
    signed_verified: int = 0
    unsigned_ignored: int = 0
    bad_signature_ignored: int = 0
    replayed_ignored: int = 0
    unsigned_accepted: int = 0  # with a key but require_signed_incoming = false


class MavlinkComponent(AutopilotChoice, InboundSigning):
    def __init__(
        self,
        config: MavlinkConfig,
        link: Link,
        clock: Clock,
        expectations: Expectations | None = None,
        heartbeat_timeout_s: float = 3.0,
        timesync_period_s: float = 1.0,
        retry_period_s: float = 1.0,
        rehandshake_s: float = 5.0,
    ) -> None:
        self.config = config
        self.link = link
        self.clock = clock
        self.expectations = expectations or Expectations(max_frame_age_s=config.max_frame_age_ms / 1e3)
        self.heartbeat_timeout_ns = int(heartbeat_timeout_s * _S)
        self.timesync_period_ns = int(timesync_period_s * _S)
        self.retry_period_ns = int(retry_period_s * _S)
        self.rehandshake_ns = int(rehandshake_s * _S)
        dialect = load_dialect()
        self._dialect = dialect
        self._mav = dialect.MAVLink(None, srcSystem=config.system_id or 1, srcComponent=config.component_id)
        self._framers: OrderedDict[Source, Framer] = OrderedDict()
        self._retired_bad = (0, 0)
        self._source: Source = None  # where the message being handled came from
        self._autopilot_source: Source = None
        self.rx_hook: Callable[[bytes], None] | None = None  # every whole packet received
        self.timesync = TimeSyncEstimator()
        self.history = VehicleStateHistory()
        self.autopilot: AutopilotInfo | None = None
        self.custom_mode: int | None = None  # from the chosen autopilot's last HEARTBEAT
        self._init_choice(config)
        self._rejected_said_ns = 0
        self._boot_guard = ClockJumpFilter()
        self._last_reboot_ns: int | None = None
        self._fast_ts: list[int] = []
        self.rejected_state = 0
        self.foreign_messages = 0  # state or text from a system that is not the autopilot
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
        self._init_signing(config)

    # -- identity ----------------------------------------------------------------------------
    @property
    def dialect(self) -> Dialect | None:
        """The dialect we encode for: forced by the config, else the autopilot's; None until known
        (and while several autopilots are undecided)."""
        return None if self.undecided else self._dialect_of(self.autopilot)

    def _dialect_of(self, info: AutopilotInfo | None) -> Dialect | None:
        if self.config.autopilot != "auto":
            return dialect_named(self.config.autopilot)
        return dialect_named(info.kind) if info is not None else None

    @property
    def encoder_kind(self) -> str | None:
        """The dialect's name ("ardupilot", "px4"): forced by the config, else detected; None until known."""
        dialect = self.dialect
        return dialect.name if dialect is not None else None

    def state_at_capture(self, t_capture_ns: int) -> VehicleState | Skip:
        """The vehicle at a capture time on our clock (through the TIMESYNC offset), or why not."""
        t_remote = self.timesync.to_remote_ns(t_capture_ns)
        if t_remote is None:
            return Skip("no_time_sync")
        state = self.history.at(t_remote)
        if state is None:
            return Skip("no_vehicle_state")
        return state

    @property
    def time_offset_ns(self) -> int | None:
        return self.timesync.offset_ns

    # -- sending -----------------------------------------------------------------------------
    def pack(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        if self._signing_key is not None and self.signing_clock is not None:
            buf = sign_frame(self._signing_key, buf, msg.crc_extra, self.config.signing_link_id,
                             self.signing_clock.next())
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
        msgs: list[Any] = []
        for source, data in self.link.poll_sources(now):
            for msg in self._parse(source, data):
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self._note_autopilot_signing(msg)
                if self._verifier is not None and not self._signature_accepts(msg, now):
                    continue
                msgs.append(msg)
                if self.rx_hook is not None:
                    self.rx_hook(bytes(msg.get_msgbuf()))
                self._source = source
                self._handle(msg, now)
        self._periodic(now)
        return msgs

    def _parse(self, source: Source, data: bytes) -> list[Any]:
        """Frame ``data``; each UDP sender has its own framer (a stranger's partial frame must
        not join the autopilot's bytes), at most 8 of them, the least recent dropped."""
        framer = self._framers.get(source)
        if framer is None:
            if len(self._framers) >= 8:
                old = next(k for k in self._framers if k is not None)
                gone = self._framers.pop(old)
                self._retired_bad = (self._retired_bad[0] + gone.bad_frames, self._retired_bad[1] + gone.bad_bytes)
            check = None
            if self._signing_key is not None:
                key = self._signing_key
                check = lambda frame: signature_ok(key, frame)  # noqa: E731
            framer = self._framers[source] = Framer(self._dialect.MAVLink(None), check)
        else:
            self._framers.move_to_end(source)
        out = framer.feed(data)
        for frame in framer.rejected_signatures:  # a bad signature: as if the verifier had said so
            self._rejected_signature(frame)
        self.bad_packets = self._retired_bad[0] + sum(f.bad_frames for f in self._framers.values())
        self.bad_bytes = self._retired_bad[1] + sum(f.bad_bytes for f in self._framers.values())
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
        self._probe(now)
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
            self._candidates.pop(ap.system_id, None)
            if self.link.peer_locked:
                log.warning("MAVLink link %s: unlocked from the silent autopilot's address", self.link.url)
                self.link.unlock_peer()
                self._autopilot_source = None
            self._choose(now)
            return
        if now >= self._next_timesync_ns:
            self._next_timesync_ns = now + self.timesync_period_ns
            self._send_timesync(now)
        if self._stream_requests_left > 0 and now >= self._next_stream_ns:
            if self.state_samples and len(self.history) > 0 and self._stream_requests_left < 5:
                self._stream_requests_left = 0
            else:
                self._request_streams(now)
        if not self._advice_done and now >= self._next_param_ns:
            self._request_params(now)

    def _send_timesync(self, now: int) -> None:
        self._pending_ts[now] = now
        while len(self._pending_ts) > 8:
            self._pending_ts.popitem(last=False)
        self.send(self._mav.timesync_encode(0, now), now)

    # -- connection life cycle -----------------------------------------------------------------
    def _forget(self) -> None:
        self.autopilot = None
        self.custom_mode = None
        self.timesync.reset()
        self.history.clear()
        self._boot_guard.reset()
        self._pending_ts.clear()
        self._stream_requests_left = 0

    def _found(self, info: AutopilotInfo, now: int) -> None:
        self.autopilot = info
        self._previous_sysid = info.system_id
        self.detections += 1
        if self.config.system_id is None:
            self._mav.srcSystem = info.system_id
        log.info("autopilot found: %s: %s", info.describe(), self.choice)
        forced = self.config.autopilot
        if forced != "auto" and forced != info.kind and not self._warned_forced:
            self._warned_forced = True
            log.warning("config forces autopilot = %r but the heartbeat says %s", forced, info.kind)
        self.timesync.reset()
        self.history.clear()
        self._boot_guard.reset()
        self._last_hb_ns = now
        self._next_timesync_ns = now
        # The autopilot being taken: _choose takes it before it clears ``undecided``.
        dialect = self._dialect_of(info)
        self._stream_requests_left = 5 if dialect is not None and dialect.streams else 0
        self._next_stream_ns = now
        self.params.clear()
        self._param_requests = 0
        self._advice_done = dialect is None or not dialect.params
        self._next_param_ns = now

    def _request_streams(self, now: int) -> None:
        self._stream_requests_left -= 1
        self._next_stream_ns = now + 2 * self.retry_period_ns
        sysid, compid = self._target()
        interval_us = 1e6 / self.config.state_rate_hz
        dialect = self._dialect_of(self.autopilot)
        for msg_id in dialect.streams if dialect is not None else ():
            cmd = self._mav.command_long_encode(
                sysid, compid, F.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
            )
            self.send(cmd, now)
        self.stream_requests += 1
        if self._stream_requests_left == 0 and len(self.history) == 0:
            log.warning("the autopilot sends no vehicle state (%s) despite requests", self._stream_names())

    def _stream_names(self) -> str:
        dialect = self.dialect
        names = {F.MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED", F.MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION"}
        return "/".join(names.get(m, f"message {m}") for m in (dialect.streams if dialect is not None else ()))

    def _param_names(self) -> tuple[str, ...]:
        dialect = self.dialect
        return dialect.params if dialect is not None else ()

    def _check_params(self, expect: Expectations) -> list[ParamAdvice]:
        dialect = self.dialect
        return dialect.check_params(self.params, expect) if dialect is not None else []

    def _request_params(self, now: int) -> None:
        missing = [n for n in self._param_names() if n not in self.params]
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
        self.advice = self._check_params(self.expectations)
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
        self.advice = self._check_params(expectations)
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
        if len(self._last_seq) < 256 or key in self._last_seq:  # a bound against forged sources
            self._last_seq[key] = seq
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, sysid, compid, now)
            return
        ap = self.autopilot
        if mtype == "TIMESYNC":
            self._on_timesync(msg, now)
            return
        if mtype == "PARAM_VALUE":
            self._verified_by(sysid, compid, now)
            ap = self.autopilot
        if ap is None or sysid != ap.system_id or compid != ap.component_id:
            if ap is not None and mtype in _STATE_MESSAGES:
                self.foreign_messages += 1
                self._say_once(sysid * 256 + compid, "foreign_state", logging.INFO,
                               "%s from system %d component %d ignored: not the autopilot (%s); counted from now on",
                               mtype, sysid, compid, ap.describe())
            return
        if mtype == "LOCAL_POSITION_NED":
            t = int(msg.time_boot_ms) * 1_000_000
            if not self._boot_clock_ok(t, now):
                return
            p = np.array([msg.x, msg.y, msg.z])
            self._state_added(self.history.add_position(t, p, np.array([msg.vx, msg.vy, msg.vz])), t, now)
        elif mtype == "ATTITUDE_QUATERNION":
            t = int(msg.time_boot_ms) * 1_000_000
            if not self._boot_clock_ok(t, now):
                return
            self._state_added(self.history.add_attitude(t, np.array([msg.q1, msg.q2, msg.q3, msg.q4])), t, now)
        elif mtype == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\0")
            dialect = self.dialect
            if dialect is not None and name in dialect.params:
                self.params[name] = dialect.decode_param_value(float(msg.param_value), int(msg.param_type))
                if all(n in self.params for n in dialect.params) and not self._advice_done:
                    self._finish_params()
        elif mtype == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            text = printable(text)
            self.statustext.append(text)
            del self.statustext[:-50]
            log.info("autopilot says: %s", text)
        elif mtype == "COMMAND_ACK" and msg.command == F.MAV_CMD_SET_MESSAGE_INTERVAL and msg.result != 0:
            log.warning("SET_MESSAGE_INTERVAL refused by the autopilot (result %d)", msg.result)

    def _state_added(self, added: bool, t_ns: int, now: int) -> None:
        """Count what :class:`VehicleStateHistory` made of a sample; say a rejection once a minute."""
        h = self.history
        if added:
            self.state_samples += 1
            self.timesync.add_one_way(t_ns, now)
            if h.last_reset:
                log.warning("vehicle state jumped and the samples after it agree: taken as an estimator reset")
            return
        if h.last_rejection is None:
            return  # not newer than the last sample: a duplicate or reordering, not a fault
        self.rejected_state += 1
        if self.rejected_state == 1 or now - self._rejected_said_ns > 60 * _S:
            self._rejected_said_ns = now
            log.warning(
                "vehicle state sample ignored: %s (%d so far: forged, corrupt or beyond what the vehicle "
                "can do)", h.last_rejection, self.rejected_state,
            )

    def _on_timesync(self, msg: Any, now: int) -> None:
        tc1, ts1 = int(msg.tc1), int(msg.ts1)
        if tc1 == 0:
            if self.send(self._mav.timesync_encode(now, ts1), now):
                self.timesync_answered += 1
            return
        ap = self.autopilot
        if ap is None or msg.get_srcSystem() != ap.system_id:
            return
        sent = self._pending_ts.pop(ts1, None)
        if sent is None:
            return
        outliers = self.timesync.outlier_round_trips
        if self.timesync.add_round_trip(sent, tc1, now):
            self._reboot("its clock jumped (TIMESYNC, confirmed by the next answers)", now)
        elif self.timesync.suspect:
            if outliers == 0:
                log.warning("a TIMESYNC answer disagrees with the autopilot's clock: ignored until the next "
                            "answers confirm it (counted from now on)")
            self._confirm_soon(now)

    def _confirm_soon(self, now: int) -> None:
        """A round trip or stamp disagreed with the clock we know: ask again soon to confirm or
        refute it (at most 5 such extra requests per 5 s, so bad answers cannot make a storm)."""
        self._fast_ts = [t for t in self._fast_ts if now - t < 5 * _S]
        if len(self._fast_ts) < 5:
            self._fast_ts.append(now)
            self._next_timesync_ns = min(self._next_timesync_ns, now + self.timesync_period_ns // 10)

    def _boot_clock_ok(self, t_ns: int, now: int) -> bool:
        """Is this time_boot_ms on the autopilot's clock as we know it? A jump is believed only
        when the next stamps agree on it (a reboot); a lone one is dropped and counted."""
        verdict = self._boot_guard.check(t_ns - now, now)
        if verdict == "ok":
            return True
        if verdict == "jump":
            self._reboot(f"time_boot_ms jumped by {self._boot_guard.last_jump_ns / _S:+.1f} s", now)
            self._boot_guard.check(t_ns - now, now)  # the new clock is the reference after the reset
            return True
        if self._boot_guard.outliers == 1:
            log.warning("a time_boot_ms %.1f s off the autopilot's clock: ignored, counted from now on",
                        (t_ns - now - (self._boot_guard.reference_ns or 0)) / _S)
        self._confirm_soon(now)
        return False

    def _reboot(self, why: str, now: int) -> None:
        """The same autopilot, restarted: start its connection over (no wait for a heartbeat,
        which may be a second away): time sync, history and streams at once; the parameters too,
        unless the last reboot was less than ``rehandshake_s`` ago (then only the log says so)."""
        self.reboots_detected += 1
        info = self.autopilot
        recent = self._last_reboot_ns is not None and now - self._last_reboot_ns < self.rehandshake_ns
        self._last_reboot_ns = now
        if info is None or not recent:
            log.warning("autopilot reboot detected: %s; starting its connection over", why)
            self._forget()
            if info is not None:
                self._found(info, now)
            return
        log.info("autopilot clock jumped again (%s): time sync, state and streams reset", why)
        self.timesync.reset()
        self.history.clear()
        self._boot_guard.reset()
        self._pending_ts.clear()
        dialect = self.dialect
        if dialect is not None and dialect.streams and self._stream_requests_left == 0:
            self._stream_requests_left = 5
            self._next_stream_ns = now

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
            ignored_heartbeats=sum(self.ignored.values()),
            autopilot_verified=self.verified,
            choice=self.choice,
            rejected_state=self.rejected_state,
            clock_outliers=self._boot_guard.outliers + self.timesync.outlier_round_trips,
            foreign_datagrams=self.link.foreign_datagrams,
            foreign_messages=self.foreign_messages,
            signing=self._signing_key is not None,
            signed_verified=self.signed_verified,
            unsigned_ignored=self.signing_rejected[Verifier.UNSIGNED],
            bad_signature_ignored=self.signing_rejected[Verifier.BAD_SIGNATURE],
            replayed_ignored=self.signing_rejected[Verifier.REPLAYED],
            unsigned_accepted=self.unsigned_accepted,
        )

    def close(self) -> None:
        self.link.close()
