"""Being a MAVLink component: HEARTBEAT, autopilot detection, TIMESYNC, streams, parameters.

:class:`MavlinkComponent` owns the pymavlink codec (MAVLink 2, the ardupilotmega dialect, a
superset of common) and a :class:`~.transport.Link`. It is single-threaded: the owner calls
:meth:`MavlinkComponent.poll` often (>= 10 Hz; the sender does it), and everything - reading,
answering, heartbeats, retries - happens there.

* HEARTBEAT every ``1 / heartbeat_rate_hz`` s as MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID,
  component ``component_id`` (191), system id from the config or else the autopilot's (before
  the autopilot is heard, 1: the MAVLink default vehicle id, so a udpout/tcp peer that waits
  for traffic hears us).
* Which autopilot (:meth:`MavlinkComponent._choose`): a HEARTBEAT is a candidate when it comes
  from component 1, its ``autopilot`` is ArduPilot (3) or PX4 (12) (any but INVALID when the
  config forces the encoder) and its MAV_TYPE is a vehicle that can land on a pad (multirotors,
  helicopters, VTOLs, QuadPlanes); with ``[mavlink] system_id`` set, only that system is. The
  only candidate heard is taken at once; with several, each is sent a parameter read and the
  one that answers is taken; if none or more than one answer, none is (nothing is sent: a
  LANDING_TARGET is not addressed, so every vehicle that hears it would use it) and that is
  said once. An autopilot that answered our parameter reads is *verified*: from then on the
  component is locked to its system id (and, on ``udpin``, to its address), and another
  system is never taken silently. Every heartbeat not taken is counted by reason and logged
  once per system and reason.
* TIMESYNC: requests (tc1 == 0) are answered with tc1 = our clock in ns and ts1 echoed, as PX4's
  Timesync::handle_timesync expects; our own requests (1 Hz) feed the offset estimator.
* PX4: LOCAL_POSITION_NED and ATTITUDE_QUATERNION are requested with MAV_CMD_SET_MESSAGE_INTERVAL
  (repeated until they arrive) and kept in a :class:`~.vehicle_state.VehicleStateHistory`.
* Parameters in :mod:`.params` are read by name once per connection; the advice is logged once.
* Reboot: a heartbeat gap > ``heartbeat_timeout_s`` forgets the autopilot: on its next heartbeat
  it is detected again. A jump of its clock (time_boot_ms, TIMESYNC) that ``agree`` samples in a
  row agree on (one bad or forged stamp is dropped and counted, not believed) starts the
  connection over; the streams and parameters are asked for again at most once per
  ``rehandshake_s``. Either way the time sync and vehicle history are reset.
* Vehicle state that jumps beyond what the vehicle can do (:mod:`.vehicle_state`) is dropped,
  counted and said once; text from the autopilot (STATUSTEXT) is escaped before it is logged.
* Signing (``[mavlink] signing_key_file``, :mod:`.signing`): every packet we send is signed
  (timestamps from :class:`~.signing_clock.SigningClock`, never backwards). Incoming packets
  are verified before anything else sees them (the handlers and the .tlog hook): wrongly
  signed or replayed ones are always dropped, unsigned ones when ``require_signed_incoming``;
  each is counted, and a source's change of state (verified, unsigned, bad signature, old
  timestamp) is logged once, at most every 5 s per source.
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
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.params import (
    Expectations,
    ParamAdvice,
    check_params,
    decode_param_value,
    param_names,
)
from landing_target.mavlink.signing import Verifier, is_signed, sign_frame, signature_fields, signature_ok
from landing_target.mavlink.signing_clock import FILE_NAME as _TS_FILE
from landing_target.mavlink.signing_clock import SigningClock
from landing_target.mavlink.signing_key import load_signing_key
from landing_target.mavlink.timesync import ClockJumpFilter, TimeSyncEstimator
from landing_target.mavlink.transport import Link, Source
from landing_target.mavlink.vehicle_state import VehicleStateHistory

log = logging.getLogger(__name__)

_S = 1_000_000_000

# MAV_TYPE values of vehicles that can land on a pad: multirotors, helicopters, VTOLs, and fixed
# wing (older ArduPlane QuadPlanes heartbeat as FIXED_WING). Not: trackers, rovers, boats, subs,
# gimbals, cameras, ADS-B receivers, ...
LANDING_TYPES = frozenset({1, 2, 3, 4, 13, 14, 15, 19, 20, 21, 22, 23, 24, 25, 29, 35, 43})
MAV_TYPE_NAMES = {
    0: "generic", 1: "fixed wing", 2: "quadrotor", 3: "coaxial", 4: "helicopter",
    5: "antenna tracker", 6: "GCS", 7: "airship", 10: "ground rover", 11: "surface boat",
    12: "submarine", 13: "hexarotor", 14: "octorotor", 15: "tricopter", 18: "onboard controller",
    19: "VTOL duo tailsitter", 20: "VTOL quad tailsitter", 21: "VTOL tiltrotor", 22: "VTOL",
    23: "VTOL tailsitter", 24: "VTOL tiltwing", 26: "gimbal", 27: "ADS-B", 29: "dodecarotor",
    30: "camera", 35: "decarotor", 43: "multirotor",
}  # fmt: skip


_STATE_MESSAGES = frozenset({"LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "PARAM_VALUE", "STATUSTEXT"})


def type_name(mav_type: int) -> str:
    return MAV_TYPE_NAMES.get(mav_type, f"MAV_TYPE {mav_type}")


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
class AutopilotInfo:
    system_id: int
    component_id: int
    kind: str  # "ardupilot", "px4" or "other"
    autopilot_enum: int
    mav_type: int

    def describe(self) -> str:
        return f"{self.kind} {type_name(self.mav_type)} (system {self.system_id}, component {self.component_id})"


@dataclass
class _Candidate:
    """A system whose heartbeats make it a possible autopilot."""

    info: AutopilotInfo
    last_hb_ns: int
    verified: bool = False
    probes: int = 0
    next_probe_ns: int = 0
    custom_mode: int | None = None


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
        self._verify_source: Source = None
        self.rx_hook: Callable[[bytes], None] | None = None  # every whole packet received
        self.timesync = TimeSyncEstimator()
        self.history = VehicleStateHistory()
        self.autopilot: AutopilotInfo | None = None
        self.custom_mode: int | None = None  # from the chosen autopilot's last HEARTBEAT
        self.choice = ""  # why the autopilot is the one it is (or why there is none)
        self.verified = False  # the chosen autopilot answered our parameter reads
        self._candidates: dict[int, _Candidate] = {}
        self._locked_sysid: int | None = config.system_id
        self.undecided = False  # several candidates, none verified: nothing is sent
        self._previous_sysid: int | None = None
        self._rejected_said_ns = 0
        self._said: set[tuple[int, str]] = set()
        self.ignored: Counter[str] = Counter()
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
        self._signing_key: bytes | None = None
        self._verifier: Verifier | None = None
        self.signing_clock: SigningClock | None = None
        if config.signing_key_file is not None:
            key = load_signing_key(config.signing_key_file)  # ConfigError: one line, exit 2
            self._signing_key = key.secret
            self._verifier = Verifier(key.secret)
            state = config.signing_state_dir
            self.signing_clock = SigningClock(state / _TS_FILE if state is not None else None)
            log.info("MAVLink 2 signing on: %s, link id %d, unsigned incoming %s", key,
                     config.signing_link_id, "dropped" if config.signed_incoming_required else "accepted")
        self.require_signed = config.signed_incoming_required and self._verifier is not None
        self.signing_rejected: Counter[str] = Counter()
        self.signed_verified = 0
        self.unsigned_accepted = 0
        self._sig_state: OrderedDict[tuple[int, int], tuple[str, int]] = OrderedDict()
        self.autopilot_signing: dict[int, str] = {}  # per system: how its component-1 HEARTBEAT came

    # -- identity ----------------------------------------------------------------------------
    @property
    def encoder_kind(self) -> str | None:
        """ "ardupilot" or "px4": forced by the config, else detected; None until known."""
        if self.undecided:
            return None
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
            if frame[6] == 1 and frame[7:10] == b"\0\0\0" and len(self.autopilot_signing) < 64:  # a HEARTBEAT
                self.autopilot_signing[frame[5]] = "signs; our key does NOT match (its signed HEARTBEAT fails our key)"
            self._signing_state(frame[5], frame[6], "bad signature", Verifier.BAD_SIGNATURE, self.clock.monotonic_ns())
        self.bad_packets = self._retired_bad[0] + sum(f.bad_frames for f in self._framers.values())
        self.bad_bytes = self._retired_bad[1] + sum(f.bad_bytes for f in self._framers.values())
        return out

    def _note_autopilot_signing(self, msg: Any) -> None:
        if len(self.autopilot_signing) >= 64 and msg.get_srcSystem() not in self.autopilot_signing:
            return  # a bound against forged system ids
        if not is_signed(msg.get_msgbuf()):
            what = "does not sign (its HEARTBEAT is unsigned)"
        elif self._signing_key is None:
            what = "signs (its HEARTBEAT is signed); we hold no key to check it"
        else:  # the framer has already checked the signature against our key
            what = "signs; our key matches (a signed HEARTBEAT verified)"
        self.autopilot_signing[msg.get_srcSystem()] = what

    def signing_report(self) -> list[str]:
        """One line per system heard: does its autopilot sign, does our key match; and what we do."""
        ours = (f"we sign with link id {self.config.signing_link_id}; unsigned input "
                f"{'dropped' if self.require_signed else 'accepted'}" if self._signing_key is not None
                else "we do not sign (no [mavlink] signing_key_file)")
        lines = [f"system {sysid}: {what}" for sysid, what in sorted(self.autopilot_signing.items())]
        return [*(lines or ["no autopilot HEARTBEAT heard"]), ours]

    def _signature_accepts(self, msg: Any, now: int) -> bool:
        """Whether a received packet passes signing; counts and says (once per change) why not."""
        assert self._verifier is not None and self.signing_clock is not None
        raw = msg.get_msgbuf()
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        reason = self._verifier.check(raw, sysid, compid, self.signing_clock.peek())
        if reason is None:
            self.signed_verified += 1
            self.signing_clock.observe(signature_fields(raw)[1])
            state = "verified"
        elif reason == Verifier.UNSIGNED and not self.require_signed:
            self.unsigned_accepted += 1
            state = "unsigned, accepted"
        else:
            self.signing_rejected[reason] += 1
            state = reason
        self._signing_state(sysid, compid, msg.get_type(), state, now)
        return reason is None or state == "unsigned, accepted"

    def _signing_state(self, sysid: int, compid: int, what: str, state: str, now: int) -> None:
        if state == Verifier.BAD_SIGNATURE and what == "bad signature":
            self.signing_rejected[state] += 1
        key = (sysid, compid)
        said = self._sig_state.get(key)
        if said is None or (said[0] != state and now - said[1] >= 5 * _S):
            if state != "verified" or said is not None:
                ok = state in ("verified", "unsigned, accepted")
                log.log(logging.INFO if ok else logging.WARNING,
                        "MAVLink signing: %s from system %d component %d (%s)%s", state, sysid, compid,
                        what, "" if ok else "; dropped and counted")
            self._sig_state[key] = (state, now)
            self._sig_state.move_to_end(key)
            if len(self._sig_state) > 256:
                self._sig_state.popitem(last=False)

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

    # -- which autopilot -----------------------------------------------------------------------
    def _say_once(self, sysid: int, key: str, level: int, text: str, *args: object) -> None:
        if (sysid, key) not in self._said:
            self._said.add((sysid, key))
            log.log(level, text, *args)

    def _ignore(self, sysid: int, reason: str, text: str, *args: object) -> None:
        """A heartbeat not taken as the autopilot's: counted by reason, said once per system."""
        self.ignored[reason] += 1
        self._say_once(sysid, reason, logging.INFO, text + " (counted from now on)", *args)

    def _eligible(self, msg: Any, sysid: int, compid: int) -> AutopilotInfo | None:
        """The heartbeat's sender as a candidate autopilot, or None (counted, said once)."""
        mav_type, enum = int(msg.type), int(msg.autopilot)
        if mav_type in (F.MAV_TYPE_GCS, F.MAV_TYPE_ONBOARD_CONTROLLER) or enum == F.MAV_AUTOPILOT_INVALID:
            return None  # ground stations and companions like us: not worth a line
        info = AutopilotInfo(sysid, compid, kind_of(enum), enum, mav_type)
        if compid != F.MAV_COMP_ID_AUTOPILOT1:
            self._ignore(sysid, "not_component_1", "heartbeat from %s: not component 1, not an autopilot",
                         info.describe())
            return None
        if self._locked_sysid is not None and sysid != self._locked_sysid:
            why = "[mavlink] system_id" if self.config.system_id is not None else "the verified autopilot"
            self._ignore(sysid, "other_system", "heartbeat from %s ignored: %s is system %d",
                         info.describe(), why, self._locked_sysid)
            return None
        if self.config.autopilot == "auto" and info.kind == "other":
            self._ignore(sysid, "not_ardupilot_or_px4",
                         "heartbeat from %s ignored: MAV_AUTOPILOT %d is neither ArduPilot nor PX4 "
                         "(set [mavlink] autopilot to send it that encoder's form)", info.describe(), enum)
            return None
        if mav_type not in LANDING_TYPES and self.config.system_id is None:
            self._ignore(sysid, "cannot_land", "heartbeat from %s ignored: a %s does not land on a pad "
                         "(set [mavlink] system_id to take it all the same)", info.describe(), type_name(mav_type))
            return None
        return info

    def _choose(self, now: int) -> None:
        """Decide which candidate is the autopilot (see the module docstring)."""
        live = {s: c for s, c in self._candidates.items() if now - c.last_hb_ns <= self.heartbeat_timeout_ns}
        self._candidates = live
        ap = self.autopilot
        verified = [c for c in live.values() if c.verified]
        if verified and not (self.verified and ap is not None):
            first = verified[0]
            if ap is not None and ap.system_id != first.info.system_id:
                log.warning(
                    "autopilot switched from %s to %s: it answers our parameter reads and the first did not",
                    ap.describe(), first.info.describe(),
                )
                self._forget()
            if self.autopilot is None:
                self._take(first, now, "it answers our parameter reads (the first that did)")
            self._lock(now)
            return
        undecided = len(live) >= 2 and not self.verified
        if undecided != self.undecided:
            self.undecided = undecided
            if undecided:
                names = ", ".join(c.info.describe() for c in live.values())
                self.choice = f"undecided: {len(live)} autopilots heartbeat and none has answered yet"
                log.warning(
                    "%d autopilots heartbeat (%s): sending nothing until one answers our parameter reads "
                    "(every vehicle that hears a LANDING_TARGET uses it); set [mavlink] system_id to choose",
                    len(live), names,
                )
            else:
                log.info("only one autopilot heartbeats now")
        if ap is not None or len(live) != 1:
            return
        (cand,) = live.values()
        if self.config.system_id is not None:
            why = f"[mavlink] system_id = {self.config.system_id}"
        elif self._locked_sysid is not None:
            why = "the autopilot verified before (it answered our parameter reads)"
        else:
            point = "a point-to-point serial port" if self.link.url.kind == "serial" else str(self.link.url)
            why = f"the only autopilot heartbeat on {point}"
        self._take(cand, now, why)

    def _take(self, cand: _Candidate, now: int, why: str) -> None:
        previous = self._previous_sysid
        if previous is not None and previous != cand.info.system_id:
            log.warning("the autopilot is now %s (it was system %d)", cand.info.describe(), previous)
        self.choice = why
        self.verified = cand.verified
        self._found(cand.info, now)
        self.custom_mode = cand.custom_mode

    def _lock(self, now: int) -> None:
        """The chosen autopilot answered us: lock to its system (and, on udpin, its address)."""
        ap = self.autopilot
        if ap is None or (self.verified and self._locked_sysid == ap.system_id):
            return
        self.verified = True
        self.undecided = False
        if self._locked_sysid is None:
            self._locked_sysid = ap.system_id
            log.info("autopilot %s answers our parameter reads: locked to it (%s)", ap.describe(), self.choice)
        self._candidates = {s: c for s, c in self._candidates.items() if s == ap.system_id}
        self.link.lock_peer(self._verify_source or self._autopilot_source)

    def _probe(self, now: int) -> None:
        """While several candidates are undecided, ask each one that has not answered for a
        parameter (index 0: any autopilot has one); three tries a second apart."""
        if self.verified or len(self._candidates) < 2:
            return
        for cand in self._candidates.values():
            if cand.verified or cand.probes >= 3 or now < cand.next_probe_ns:
                continue
            cand.probes += 1
            cand.next_probe_ns = now + self.retry_period_ns
            info = cand.info
            self.send(self._mav.param_request_read_encode(info.system_id, info.component_id, b"", 0), now)

    def _verified_by(self, sysid: int, compid: int, now: int) -> None:
        """A PARAM_VALUE from a candidate: it hears us and answers, as the autopilot does."""
        cand = self._candidates.get(sysid)
        if cand is None or cand.info.component_id != compid or cand.verified:
            return
        cand.verified = True
        self._verify_source = self._source
        self._choose(now)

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
        kind = self.encoder_kind
        wants_state = kind == "px4" or self.config.attitude_compensation  # (ArduPilot: for attitude_comp)
        self._stream_requests_left = 5 if wants_state else 0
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
            kind = self.encoder_kind or ""
            if name in param_names(kind):
                self.params[name] = decode_param_value(kind, float(msg.param_value), int(msg.param_type))
                if all(n in self.params for n in param_names(kind)) and not self._advice_done:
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

    def _on_heartbeat(self, msg: Any, sysid: int, compid: int, now: int) -> None:
        ap = self.autopilot
        if ap is not None and (sysid, compid) == (ap.system_id, ap.component_id):
            self._autopilot_seen_at(self._source)
            self._last_hb_ns = now
            self.custom_mode = int(msg.custom_mode)
            cand = self._candidates.get(sysid)
            if cand is not None:
                cand.last_hb_ns = now
            return
        info = self._eligible(msg, sysid, compid)
        if info is None:
            return
        cand = self._candidates.get(sysid)
        if cand is None or cand.info != info:
            if len(self._candidates) >= 16 and cand is None:
                self._ignore(sysid, "too_many_systems", "heartbeat from %s ignored: 16 candidates already",
                             info.describe())
                return
            verified = cand.verified if cand is not None else False
            cand = _Candidate(info, now, verified)
            self._candidates[sysid] = cand
        cand.last_hb_ns = now
        cand.custom_mode = int(msg.custom_mode)
        if ap is not None and ap.system_id != sysid:
            self.ignored["second_autopilot"] += 1
            self._say_once(
                sysid, "second", logging.WARNING,
                "%s also heartbeats as an autopilot; staying with %s (%s); set [mavlink] system_id to choose",
                info.describe(), ap.describe(), self.choice,
            )
        self._choose(now)
        if self.autopilot is not None and self.autopilot.system_id == sysid:
            self._autopilot_seen_at(self._source)
            self.custom_mode = int(msg.custom_mode)

    def _autopilot_seen_at(self, source: Source) -> None:
        if source is not None and source != self._autopilot_source:
            self._autopilot_source = source
            self.link.prefer_peer(source)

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
        if self.encoder_kind == "px4" and self._stream_requests_left == 0:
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
