"""Switching the landing pad over MAVLink (``[landing]`` with several pads).

A ground station or a mission script sends COMMAND_LONG MAV_CMD_USER_1 (31010) to our
component (the config's ``[mavlink] component_id``, 191 by default; target_system ours or 0)
with ``param1`` = the pad's number: 1 for the ``[board]`` pad, 2, 3, ... for the
``[[landing.pads]]`` entries in the order the config lists them. The answer is COMMAND_ACK:
ACCEPTED when that pad is now the one landed on, DENIED for a number that names no pad. The
other params are ignored. MAVLink has no standard command for this; a user command is the one
the protocol leaves for such things. With ``[mavlink] signing_key_file`` set, only signed
commands reach here (the component drops the rest).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from landing_target.vision.pads import PadSelector

log = logging.getLogger(__name__)

MAV_CMD_USER_1 = 31010
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_DENIED = 2


class PadCommand:
    """Handles the pad command among the messages the component read (``on_messages``)."""

    def __init__(self, component: Any, selector: PadSelector) -> None:
        self._component = component
        self.selector = selector
        self.accepted = 0
        self.denied = 0

    def on_messages(self, msgs: list[Any], now_ns: int) -> None:
        mav = self._component._mav  # our own system and component ids live in the encoder
        for m in msgs:
            if m.get_type() != "COMMAND_LONG" or int(m.command) != MAV_CMD_USER_1:
                continue
            if int(m.target_component) != int(mav.srcComponent) or int(m.target_system) not in (0, int(mav.srcSystem)):
                continue
            names = self.selector.pads.names
            p1 = float(m.param1)
            number = int(p1) if math.isfinite(p1) and p1 == int(p1) else 0
            source = f"MAV_CMD_USER_1 from system {m.get_srcSystem()} component {m.get_srcComponent()}"
            ok = 1 <= number <= len(names) and self.selector.select(names[number - 1], source=source)
            if ok:
                self.accepted += 1
            else:
                self.denied += 1
                log.warning("%s: pad number %s is not one of 1..%d (%s): denied", source, p1, len(names),
                            ", ".join(names))  # fmt: skip
            ack = mav.command_ack_encode(
                MAV_CMD_USER_1, MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED, 0, 0,
                m.get_srcSystem(), m.get_srcComponent(),
            )  # fmt: skip
            self._component.send(ack, now_ns)
