"""Which autopilot on the link is ours, and staying with it (issue 16, item 1).

A HEARTBEAT is a candidate only if it comes from component 1, its ``autopilot`` is one a dialect
answers to (any but INVALID when ``[mavlink] autopilot`` forces the encoder) and its MAV_TYPE
is a vehicle that can land on a pad; with ``[mavlink] system_id`` set, only that system is. The
only candidate heard is taken at once; with several, each is sent a parameter read and the first
that answers is taken; until then none is (a LANDING_TARGET is not addressed: every vehicle that
hears it uses it). An autopilot that answered our parameter reads is *verified*: from then on
the component is locked to its system id (and, on ``udpin``, to its address). Every heartbeat
not taken is counted by reason and said once per system and reason.

:class:`AutopilotChoice` is mixed into :class:`~.component.MavlinkComponent`: the rules here,
the link, the sending and the connection life cycle there (the names it uses from the component
are declared below, for the type checker).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink import fields as F
from landing_target.mavlink.dialect import dialect_for_heartbeat
from landing_target.mavlink.transport import Link, Source

log = logging.getLogger("landing_target.mavlink.component")  # one logger for the component's lines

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


def type_name(mav_type: int) -> str:
    return MAV_TYPE_NAMES.get(mav_type, f"MAV_TYPE {mav_type}")


def kind_of(autopilot_enum: int) -> str:
    """The name of the dialect that answers to this HEARTBEAT.autopilot, else "other"."""
    dialect = dialect_for_heartbeat(autopilot_enum)
    return dialect.name if dialect is not None else "other"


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
class Candidate:
    """A system whose heartbeats make it a possible autopilot."""

    info: AutopilotInfo
    last_hb_ns: int
    verified: bool = False
    probes: int = 0
    next_probe_ns: int = 0
    custom_mode: int | None = None


class AutopilotChoice:
    """The choice of autopilot, mixed into the component."""

    if TYPE_CHECKING:  # provided by MavlinkComponent
        config: MavlinkConfig
        link: Link
        autopilot: AutopilotInfo | None
        custom_mode: int | None
        heartbeat_timeout_ns: int
        retry_period_ns: int
        _mav: Any
        _source: Source
        _autopilot_source: Source

        def send(self, msg: Any, now_ns: int) -> bool: ...
        def _found(self, info: AutopilotInfo, now: int) -> None: ...
        def _forget(self) -> None: ...

    def _init_choice(self, config: MavlinkConfig) -> None:
        self.choice = ""  # why the autopilot is the one it is (or why there is none)
        self.verified = False  # the chosen autopilot answered our parameter reads
        self._candidates: dict[int, Candidate] = {}
        self._locked_sysid: int | None = config.system_id
        self.undecided = False  # several candidates, none verified: nothing is sent
        self._previous_sysid: int | None = None
        self._said: set[tuple[int, str]] = set()
        self.ignored: Counter[str] = Counter()
        self._verify_source: Source = None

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
            cand = Candidate(info, now, verified)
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

    def _take(self, cand: Candidate, now: int, why: str) -> None:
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
