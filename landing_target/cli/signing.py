"""``landing-target signing --config FILE [--mavlink URL] [--yes]``: put our MAVLink 2 signing
key on the autopilot with SETUP_SIGNING, then check that the autopilot's HEARTBEAT arrives
signed with it.

The key comes from ``[mavlink] signing_key_file`` (never printed). Until the autopilot has the
key its messages are unsigned, so this command accepts unsigned input whatever
``require_signed_incoming`` says. SETUP_SIGNING carries the key in clear: do this over a wire
(USB, the companion's serial port), never a radio. Exit 0 when a signed HEARTBEAT verified
with our key, 1 when none did (or no autopilot, or the answer was no), 2 for a bad config.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from landing_target.config import load_config
from landing_target.config.signing_key import load_signing_key
from landing_target.errors import ConfigError, LinkError
from landing_target.mavlink.sender import open_sender

_MATCH = "our key matches"


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("signing", help="set up MAVLink 2 signing on the autopilot with our key",
                       description=__doc__)
    p.add_argument("--config", type=Path, required=True, help="config TOML naming [mavlink] signing_key_file")
    p.add_argument("--mavlink", metavar="URL", help="connection string, overrides [mavlink] url")
    p.add_argument("--yes", action="store_true", help="do not ask for confirmation")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the autopilot (default 10)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if config.mavlink.signing_key_file is None:
        raise ConfigError(str(args.config), "[mavlink] signing_key_file", "not set: no key to put on the autopilot")
    key = load_signing_key(config.mavlink.signing_key_file)
    mav_cfg = replace(config.mavlink, require_signed_incoming=False)
    sender = open_sender(mav_cfg, args.mavlink)
    comp = sender.component
    try:
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline and comp.autopilot is None:
            sender.poll()
            time.sleep(0.01)
        ap = comp.autopilot
        if ap is None:
            raise LinkError(f"no autopilot heartbeat on {sender.link.url} within {args.timeout:g} s")
        state = comp.autopilot_signing.get(ap.system_id, "")
        print(f"autopilot: {ap.describe()} on {sender.link.url}; it {state or 'has not said'}")
        if not args.yes:
            answer = input(f"Send SETUP_SIGNING with the {key} to system {ap.system_id}? "
                           "It replaces any key it has. [y/N] ") if sys.stdin.isatty() else ""
            if answer.strip().lower() not in ("y", "yes"):
                print("not sent (give --yes when there is no terminal to ask)")
                return 1
        assert comp.signing_clock is not None
        msg = comp._mav.setup_signing_encode(ap.system_id, ap.component_id, list(key.secret),
                                             comp.signing_clock.next())
        for _ in range(3):  # UDP may lose one; the same key and a later timestamp are harmless
            comp.send(msg, time.monotonic_ns())
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                sender.poll()
                time.sleep(0.01)
        comp.autopilot_signing.pop(ap.system_id, None)
        deadline = time.monotonic() + max(3.0, args.timeout / 2)
        while time.monotonic() < deadline and _MATCH not in comp.autopilot_signing.get(ap.system_id, ""):
            sender.poll()
            time.sleep(0.01)
        state = comp.autopilot_signing.get(ap.system_id, "no HEARTBEAT since")
        print(f"after SETUP_SIGNING the autopilot {state}")
        if _MATCH in state:
            print("OK: the autopilot signs with our key")
            return 0
        print("FAIL: no HEARTBEAT signed with our key came back (ArduPilot takes SETUP_SIGNING only on some "
              "links; PX4 v1.16: see the README)")
        return 1
    finally:
        sender.close()
