"""What a real PX4 SITL does with MAVLink 2 signing (issue 14; docs/mavlink.md "PX4 and signing").

Starts the PX4 SIH SITL (``$LANDING_TARGET_PX4_SITL`` or ``--px4``) inside a private network
namespace (re-executing itself under ``unshare``, as the SITL bridge does), talks to its
companion port 14540, and prints, one line each:

* whether its HEARTBEATs are signed;
* whether PARAM_REQUEST_READ is answered when sent unsigned, signed with a key, and signed with
  a corrupted signature (answered = accepted);
* whether its HEARTBEATs are signed after three SETUP_SIGNING messages, and whether an unsigned
  request is still answered after them.

    python benchmarks/px4_signing_probe.py [--px4 PATH/bin/px4]
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as m2

from landing_target.mavlink.signing import is_signed, sign_frame, timestamp_from_unix_ns
from landing_target.sim.netns import ENV_FLAG, bring_up_loopback, check_loopback_only
from landing_target.sim.sitl_px4 import Px4Sitl

KEY = bytes(range(32))
COMPANION_PORT = 14540


class Probe:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", COMPANION_PORT))
        self.sock.settimeout(0.05)
        self.mav = m2.MAVLink(None, srcSystem=1, srcComponent=191)
        self.parser = m2.MAVLink(None)
        self.peer: tuple[str, int] | None = None
        self.heartbeats: list[bool] = []  # signed?
        self.ts = timestamp_from_unix_ns(time.time_ns())

    def pump(self, seconds: float, param: str | None = None) -> bool:
        """Read for up to ``seconds``; True as soon as PARAM_VALUE ``param`` (or, without one, a
        HEARTBEAT from component 1) arrives."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self.heartbeats.append(is_signed(msg.get_msgbuf()))
                    if param is None:
                        return True
                if param is not None and kind == "PARAM_VALUE" and msg.param_id == param:
                    return True
        return False

    def send(self, msg: Any, how: str = "unsigned") -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if how != "unsigned":
            self.ts += 1
            buf = sign_frame(KEY, buf, msg.crc_extra, 0, self.ts)
            if how == "bad signature":
                buf = buf[:-6] + bytes(b ^ 0xFF for b in buf[-6:])
        assert self.peer is not None
        self.sock.sendto(buf, self.peer)

    def ask(self, name: str, how: str) -> bool:
        for _ in range(3):
            self.send(self.mav.heartbeat_encode(18, 8, 0, 0, 4))
            self.send(self.mav.param_request_read_encode(1, 1, name.encode(), -1), how)
            if self.pump(1.0, name):
                return True
        return False


def run(px4: Path) -> int:
    bring_up_loopback()
    check_loopback_only()
    with tempfile.TemporaryDirectory(prefix="px4-signing-") as tmp:
        work = Path(tmp)
        cmd, env = Px4Sitl().start(px4, work, (0.0, 0.0, 0.0))
        probe = Probe()
        with open(work / "px4.log", "w") as log:
            proc = subprocess.Popen(cmd, env=env, cwd=work, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
            try:
                if not probe.pump(60.0):
                    print("no HEARTBEAT from PX4 within 60 s")
                    return 1
                print(f"PX4 HEARTBEAT signed: {probe.heartbeats[-1]}")
                for name, how in (("PLD_BTOUT", "unsigned"), ("PLD_HACC_RAD", "signed"),
                                  ("PLD_FAPPR_ALT", "bad signature")):
                    print(f"PARAM_REQUEST_READ {how}: {'answered' if probe.ask(name, how) else 'NOT answered'}")
                for _ in range(3):
                    probe.send(probe.mav.setup_signing_encode(1, 1, KEY, probe.ts))
                    probe.pump(0.3)
                n = len(probe.heartbeats)
                probe.pump(3.0, "never")
                after = probe.heartbeats[n:]
                print(f"after SETUP_SIGNING: {sum(after)} of {len(after)} HEARTBEATs signed")
                print(f"unsigned PARAM_REQUEST_READ after SETUP_SIGNING: "
                      f"{'answered' if probe.ask('PLD_MAX_SRCH', 'unsigned') else 'NOT answered'}")
                print(f"all PX4 HEARTBEATs: {sum(probe.heartbeats)} of {len(probe.heartbeats)} signed")
            finally:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px4", type=Path, default=os.environ.get("LANDING_TARGET_PX4_SITL"),
                    help="PX4 SIH binary (build/px4_sitl_sih/bin/px4); default $LANDING_TARGET_PX4_SITL")
    args = ap.parse_args()
    if args.px4 is None or not Path(args.px4).is_file():
        print("give --px4 PATH or set LANDING_TARGET_PX4_SITL to the PX4 SIH binary", file=sys.stderr)
        return 2
    if os.environ.get(ENV_FLAG) != "1":  # PX4 opens UDP ports: keep them in a private namespace
        unshare = shutil.which("unshare")
        if unshare is None:
            print("util-linux 'unshare' is needed to keep the SITL on a private loopback", file=sys.stderr)
            return 2
        cmd = [unshare, "--user", "--map-root-user", "--net", "--pid", "--fork", "--kill-child", "--",
               sys.executable, __file__, "--px4", str(args.px4)]
        return subprocess.call(cmd, env=dict(os.environ, **{ENV_FLAG: "1"}))
    return run(Path(args.px4))


if __name__ == "__main__":
    sys.exit(main())
