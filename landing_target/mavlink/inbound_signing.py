"""MAVLink 2 signing on the component's side of the link (issue 14, item 2).

Every packet we send is signed (:meth:`~.component.MavlinkComponent.pack`, timestamps from
:class:`~.signing_clock.SigningClock`, never backwards). Incoming packets are verified before
anything else sees them (the handlers and the .tlog hook): wrongly signed or replayed ones are
always dropped, unsigned ones when ``require_signed_incoming``; each is counted, and a source's
change of state (verified, unsigned, bad signature, old timestamp) is logged once, at most every
5 s per source. Which autopilot signs, and whether our key verifies it, is kept per system for
``check-autopilot`` and ``doctor`` (:meth:`InboundSigning.signing_report`).

:class:`InboundSigning` is mixed into :class:`~.component.MavlinkComponent`.
"""

from __future__ import annotations

import logging
from collections import Counter, OrderedDict
from typing import TYPE_CHECKING, Any

from landing_target.clock import Clock
from landing_target.config.model import MavlinkConfig
from landing_target.config.signing_key import load_signing_key
from landing_target.mavlink.dialect import dialect_for_heartbeat
from landing_target.mavlink.signing import Verifier, is_signed, signature_fields
from landing_target.mavlink.signing_clock import FILE_NAME as _TS_FILE
from landing_target.mavlink.signing_clock import SigningClock

log = logging.getLogger("landing_target.mavlink.component")  # one logger for the component's lines

_S = 1_000_000_000


class InboundSigning:
    """Signing state and the checks on what arrives, mixed into the component."""

    if TYPE_CHECKING:  # provided by MavlinkComponent
        config: MavlinkConfig
        clock: Clock

        def _say_once(self, sysid: int, key: str, level: int, text: str, *args: object) -> None: ...

    def _init_signing(self, config: MavlinkConfig) -> None:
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

    def _rejected_signature(self, frame: bytes) -> None:
        """A frame the framer refused for its signature: counted and said as the verifier would."""
        if frame[6] == 1 and frame[7:10] == b"\0\0\0" and len(self.autopilot_signing) < 64:  # a HEARTBEAT
            self.autopilot_signing[frame[5]] = "signs; our key does NOT match (its signed HEARTBEAT fails our key)"
        self._signing_state(frame[5], frame[6], "bad signature", Verifier.BAD_SIGNATURE, self.clock.monotonic_ns())

    def _note_autopilot_signing(self, msg: Any) -> None:
        if len(self.autopilot_signing) >= 64 and msg.get_srcSystem() not in self.autopilot_signing:
            return  # a bound against forged system ids
        if not is_signed(msg.get_msgbuf()):
            what = "does not sign (its HEARTBEAT is unsigned)"
            dialect = dialect_for_heartbeat(int(msg.autopilot))
            if dialect is not None and not dialect.signs:
                what = (f"does not sign ({dialect.name} has no MAVLink signing: it takes our signed messages "
                        "without checking them)")
                if self.require_signed:
                    self._say_once(msg.get_srcSystem(), "cannot_sign", logging.WARNING,
                                   "system %d is %s, which cannot sign: all its messages are dropped because "
                                   "[mavlink] require_signed_incoming is true; set it false to fly with it",
                                   msg.get_srcSystem(), dialect.name)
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
