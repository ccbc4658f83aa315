"""Landing aligned with the pad (``[landing] align_yaw``): when to ask the autopilot to turn.

The pad's yaw is in every observation (``q_body_board_wxyz``). How each autopilot is turned
during a precision landing, if at all, is its dialect's (:meth:`~.dialect.Dialect.heading_turn`:
ArduCopter's MAV_CMD_CONDITION_YAW, relative form; PX4 offers no way and gets nothing; read in
their sources, proved on their SITLs, see docs/landing.md).

:class:`YawAligner` is pure (no I/O, times given): fed each frame's target and the flight mode,
it says when to send which turn. Rules: only in one of ``modes`` and only once the pad has been
seen in ``min_track_frames`` frames in a row; one turn at a time, the next only after the last
should have ended (its angle at ``rate_deg_s`` plus ``settle_s``) and only when the pad is more
than ``tolerance_deg`` off; it stops for the rest of the landing on target loss (no pose for
``lost_s``), on a mode change, and on pilot input (after a turn has ended the pad is found more
than ``override_deg`` off again: someone else turned the vehicle), and on a refusal by the
autopilot. A stop while a turn may still be under way sends a turn of 0 degrees (on ArduCopter
this ends the slew where it is).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from landing_target.config.model import YawAlignConfig
from landing_target.types import FloatArray

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class YawTurn:
    """A turn to ask for: ``relative_deg`` clockwise seen from above (negative: anticlockwise)."""

    relative_deg: float
    rate_deg_s: float


def rotation_from_quaternion(q_wxyz: FloatArray) -> FloatArray:
    w, x, y, z = (float(v) for v in np.asarray(q_wxyz, dtype=np.float64) / np.linalg.norm(q_wxyz))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pad_yaw_error_deg(q_body_board_wxyz: FloatArray, heading_deg: float) -> float:
    """How far the vehicle must turn (degrees, clockwise seen from above positive, in (-180, 180])
    so that its nose points along the pad direction ``heading_deg`` (clockwise from board +y).

    The direction is taken into body axes (``q_body_board_wxyz``: board -> body FRD) and its
    angle from the nose in the body's x-y plane is the turn."""
    h = math.radians(heading_deg)
    if not np.all(np.isfinite(q_body_board_wxyz)) or float(np.linalg.norm(q_body_board_wxyz)) < 1e-9:
        return math.nan
    d_body = rotation_from_quaternion(q_body_board_wxyz) @ np.array([math.sin(h), math.cos(h), 0.0])
    err = math.degrees(math.atan2(float(d_body[1]), float(d_body[0])))
    return 180.0 if err <= -180.0 else err


class YawAligner:
    """The alignment's state for one link; see the module docstring for the rules.

    ``state``: "waiting" (not in a landing mode, or the pad not tracked yet), "turning",
    "aligned", or "stopped" (``stop_reason`` says why; cleared when the landing mode is left)."""

    def __init__(self, config: YawAlignConfig) -> None:
        self.cfg = config
        self.state = "waiting"
        self.stop_reason = ""
        self.turns_sent = 0
        self.last_error_deg: float | None = None
        self._mode: str | None = None
        self._streak = 0
        self._last_seen_ns: int | None = None
        self._turn_ends_ns: int | None = None
        self._turned = False  # a turn was asked for in this landing

    def _stop(self, why: str, now_ns: int) -> YawTurn | None:
        busy = self._turn_ends_ns is not None and now_ns < self._turn_ends_ns
        self.state, self.stop_reason = "stopped", why
        self._turn_ends_ns = None
        log.info("yaw alignment stopped: %s", why)
        return YawTurn(0.0, self.cfg.rate_deg_s) if busy else None

    def _restart(self) -> None:
        self.state, self.stop_reason = "waiting", ""
        self._streak = 0
        self._turn_ends_ns = None
        self._turned = False

    def refused(self, answer: str) -> None:
        """The autopilot refused the command (COMMAND_ACK not ACCEPTED): stop for this landing."""
        if self.state != "stopped":
            self.state, self.stop_reason = "stopped", f"the autopilot answered {answer}"
            self._turn_ends_ns = None
            log.warning("yaw alignment stopped: the autopilot answered the heading command with %s", answer)

    def update(self, now_ns: int, q_body_board_wxyz: FloatArray | None, mode: str | None) -> YawTurn | None:
        """One frame: its pad attitude (None: no pose this frame) and the flight mode now.
        Returns the turn to send now, if any."""
        cfg = self.cfg
        in_mode = mode is not None and mode.upper() in cfg.modes
        if mode != self._mode:
            was, self._mode = self._mode, mode
            if in_mode:
                self._restart()  # a landing begins (or goes on in another landing mode)
            elif self.state in ("turning", "aligned"):
                self._stop(f"mode changed from {was} to {mode}", now_ns)  # the new mode sets its heading
        if not in_mode:
            if self.state != "stopped":
                self.state = "waiting"
            return None
        if self.state == "stopped":
            return None
        if q_body_board_wxyz is None:
            self._streak = 0
            if self._turned and self._last_seen_ns is not None and now_ns - self._last_seen_ns > cfg.lost_s * 1e9:
                return self._stop(f"target lost for more than {cfg.lost_s:g} s", now_ns)
            return None
        err = pad_yaw_error_deg(q_body_board_wxyz, cfg.heading_deg)
        if not math.isfinite(err):
            return None  # no attitude in it: as good as no pose (and never a command)
        self._streak += 1
        self._last_seen_ns = now_ns
        self.last_error_deg = err
        if self._streak < cfg.min_track_frames:
            return None
        if self._turn_ends_ns is not None:
            if now_ns < self._turn_ends_ns:
                return None
            self._turn_ends_ns = None
        if self._turned and abs(err) > cfg.override_deg:
            # Our turns have ended and the pad is far off again: someone else turned the vehicle.
            return self._stop(f"pad {err:+.1f} deg off after our turn ended: pilot (or other) yaw input", now_ns)
        if abs(err) <= cfg.tolerance_deg:
            self.state = "aligned"
            return None
        self.state = "turning"
        self._turned = True
        self.turns_sent += 1
        self._turn_ends_ns = now_ns + round((abs(err) / cfg.rate_deg_s + cfg.settle_s) * 1e9)
        return YawTurn(err, cfg.rate_deg_s)


_ACK_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
              5: "IN_PROGRESS", 6: "CANCELLED"}  # fmt: skip


class YawAlignLink:
    """The aligner on a MAVLink component: the flight mode from the autopilot's HEARTBEAT (named
    by its dialect), each turn sent as the dialect's command (COMMAND_LONG), its COMMAND_ACK read
    back. Where the dialect has no heading command, it says once why and sends nothing."""

    def __init__(self, config: YawAlignConfig, component: Any) -> None:
        self.aligner = YawAligner(config)
        self._component = component
        self._said_none: set[str] = set()
        self._commands: set[int] = set()  # the MAV_CMDs sent, whose COMMAND_ACKs are ours to read
        self.acks: list[str] = []

    def mode(self) -> str | None:
        ap = self._component.autopilot
        custom = self._component.custom_mode
        dialect = self._component.dialect
        if ap is None or custom is None or dialect is None:
            return None
        return str(dialect.mode_name(ap.mav_type, custom))

    def on_frame(self, t_capture_ns: int, q_body_board_wxyz: FloatArray | None, now_ns: int) -> YawTurn | None:
        dialect = self._component.dialect
        if dialect is None:
            return None
        if dialect.heading_turn(0.0, self.aligner.cfg.rate_deg_s) is None:
            if dialect.name not in self._said_none:
                self._said_none.add(dialect.name)
                log.warning("[landing] align_yaw: %s; nothing will be sent", dialect.no_heading_command)
            return None
        turn = self.aligner.update(t_capture_ns, q_body_board_wxyz, self.mode())
        if turn is None:
            return None
        cmd = dialect.heading_turn(turn.relative_deg, turn.rate_deg_s)
        ap = self._component.autopilot
        from pymavlink.dialects.v20 import common as mavlink2

        msg = mavlink2.MAVLink_command_long_message(ap.system_id, ap.component_id, cmd.command, 0, *cmd.params)
        self._commands.add(cmd.command)
        if self._component.send(msg, now_ns):
            log.info("yaw alignment: turning %+.1f deg at %g deg/s", turn.relative_deg, turn.rate_deg_s)
        return turn

    def on_messages(self, msgs: list[Any]) -> None:
        ap = self._component.autopilot
        for m in msgs:
            if m.get_type() != "COMMAND_ACK" or int(m.command) not in self._commands:
                continue
            if ap is None or m.get_srcSystem() != ap.system_id:
                continue
            answer = _ACK_NAMES.get(int(m.result), f"result {int(m.result)}")
            self.acks.append(answer)
            if int(m.result) not in (0, 5):
                self.aligner.refused(answer)
