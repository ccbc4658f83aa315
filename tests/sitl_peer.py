"""A scripted PX4-like autopilot for the SITL bridge's tests: a real process the bridge starts as
its "SITL binary", speaking MAVLink (pymavlink's own encoder) over real UDP inside the bridge's
network namespace. It flies nothing: it answers the bridge's commands as its script says
(``peer.json`` beside it), moves its reported truth up and down at a set speed, and writes the
environment it was started with to ``env.json`` (the bridge must give it a clean one).

Started with ArduPilot's command line (``--model quad ... --defaults A,B``) it plays ArduCopter
instead: TCP 5760 for the ground station and 5762 for the companion, its parameters read from
the defaults files, SIM_STATE as the truth, GUIDED / LAND modes, and ``rc_flip_s`` (the SITL's
RC mode switch turning the first GUIDED into STABILIZE that long after it was set).

Script keys: ``set_mode`` ("accept", "deny", "ignore", "accept_no_effect", "undo": accepted, then
the mode falls back to loiter), ``arm_rejections`` (TEMPORARILY_REJECTED answers before
accepting), ``unknown_params`` (names it does not answer), ``statustext_at_land`` (a text sent
as the landing starts), ``sensor_loss_starts`` (the first N starts print "No valid data from
Baro 0" and stop sending truth), ``signing`` ("take": SETUP_SIGNING makes it sign all it sends;
"ignore").
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

HERE = Path(__file__).resolve().parent
AUTO, TAKEOFF, LOITER, PRECLAND = 4, 2, 3, 9
STABILIZE, GUIDED, LAND = 0, 4, 9
HOME = (47.397742, 8.545594, 488.0)


def mode(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


def main() -> int:
    script = json.loads((HERE / "peer.json").read_text())
    (HERE / "env.json").write_text(json.dumps(dict(os.environ)))
    starts_file = HERE / "starts"
    starts = int(starts_file.read_text()) + 1 if starts_file.exists() else 1
    starts_file.write_text(str(starts))
    lose_sensors = starts <= int(script.get("sensor_loss_starts", 0))
    ardupilot = "--model" in sys.argv
    if ardupilot:
        params = {}
        for f in sys.argv[sys.argv.index("--defaults") + 1].split(","):
            for line in Path(f).read_text().splitlines():
                if line.strip() and not line.startswith("#"):
                    name, value = line.split()[:2]
                    params[name] = float(value)
    else:
        params = {k[len("PX4_PARAM_") :]: float(v) for k, v in os.environ.items() if k.startswith("PX4_PARAM_")}
    unknown = set(script.get("unknown_params", []))
    conn: list[socket.socket] = []
    companions: list[socket.socket] = []
    if ardupilot:
        servers = []
        for port in (5760, 5762):
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            srv.bind(("127.0.0.1", port))
            srv.listen(1)
            servers.append(srv)
        print("INFO scripted ArduCopter up", flush=True)
        c, _ = servers[0].accept()
        c.setblocking(False)
        conn.append(c)
        servers[1].setblocking(False)

        class Out:
            def write(self, b: bytes) -> None:
                with contextlib.suppress(OSError):
                    conn[0].sendall(b)

        def recv() -> bytes:
            try:
                data = conn[0].recv(2048)
            except BlockingIOError:
                return b""
            except ConnectionError:
                data = b""
            if not data:  # the ground station went (the bridge's port probe): wait for the next
                c, _ = servers[0].accept()
                c.setblocking(False)
                conn[0] = c
            return data

    else:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        gcs = ("127.0.0.1", 14550)

        class Out:  # type: ignore[no-redef]
            def write(self, b: bytes) -> None:
                sock.sendto(b, gcs)

        def recv() -> bytes:
            try:
                return sock.recvfrom(2048)[0]
            except BlockingIOError:
                return b""

    link = mav.MAVLink(Out(), srcSystem=1, srcComponent=1)
    armed = False
    custom = STABILIZE if ardupilot else mode(AUTO, LOITER)
    flip_at: float | None = None
    flipped = False
    height = 0.0
    climb_to = 0.0
    speed = float(script.get("speed_m_s", 10.0))
    landing = False
    rejections = int(script.get("arm_rejections", 0))
    undo_at: float | None = None
    climbing = False
    t0 = time.monotonic()
    next_hb = 0.0
    if not ardupilot:
        print("INFO  [px4] scripted peer up", flush=True)
    if lose_sensors:
        print("WARN  [health_and_arming_checks] Preflight Fail: No valid data from Baro 0", flush=True)
    last = time.monotonic()
    while time.monotonic() - t0 < 120:
        now = time.monotonic()
        dt, last = now - last, now
        while data := recv():
            for m in link.parse_buffer(data) or []:
                t = m.get_type()
                if t == "COMMAND_LONG":
                    result = 0
                    if m.command == 400:
                        if rejections > 0:
                            rejections -= 1
                            result = 1
                        else:
                            armed = True
                    elif m.command == 22:
                        if ardupilot and (custom != GUIDED or not armed):
                            result = 4  # ArduCopter takes off only armed in GUIDED
                        else:
                            climb_to = m.param7 if ardupilot else m.param7 - HOME[2]
                            custom = custom if ardupilot else mode(AUTO, TAKEOFF)
                            climbing = True
                    elif m.command == 176:
                        how = script.get("set_mode", "accept")
                        wanted = int(m.param2) if ardupilot else mode(int(m.param2), int(m.param3))
                        landing_mode = LAND if ardupilot else mode(AUTO, PRECLAND)
                        if wanted != landing_mode:
                            how = "accept"
                        if how == "ignore":
                            continue
                        if how == "deny":
                            result = 2
                        elif how != "accept_no_effect":
                            custom = wanted
                            landing = custom == landing_mode
                            if ardupilot and custom == GUIDED and not flipped and script.get("rc_flip_s"):
                                flip_at, flipped = now + float(script["rc_flip_s"]), True
                            if landing and script.get("statustext_at_land"):
                                link.statustext_send(4, script["statustext_at_land"].encode())
                            if how == "undo":
                                undo_at = now + 0.3
                    link.command_ack_send(m.command, result)
                elif t == "SETUP_SIGNING" and script.get("signing", "take") == "take":
                    # As ArduPilot: from now on every message it sends is signed with that key.
                    link.signing.secret_key = bytes(m.secret_key)
                    link.signing.sign_outgoing = True
                    link.signing.link_id = 0
                    link.signing.timestamp = int(m.initial_timestamp)
                    link.signing.allow_unsigned_callback = lambda _mav, _msg_id: True  # channel 0 takes unsigned
                elif t == "PARAM_REQUEST_READ":
                    name = m.param_id.rstrip("\0") if isinstance(m.param_id, str) else m.param_id.decode()
                    if name in params and name not in unknown:
                        link.param_value_send(name.encode(), params[name], 9, len(params), 0)
        if flip_at is not None and now >= flip_at:
            custom, flip_at = STABILIZE, None
        if undo_at is not None and now >= undo_at:
            custom, undo_at, landing = (GUIDED if ardupilot else mode(AUTO, LOITER)), None, False
        vd = 0.0  # the simulator's own vertical speed (down), as SIM_STATE carries it
        if armed and climbing and not landing:
            height = min(climb_to, height + speed * dt)
            vd = -speed if height < climb_to else 0.0
            if height >= climb_to:
                climbing = False
                custom = custom if ardupilot else mode(AUTO, LOITER)
        if landing:
            vd = speed if height > 0.0 else 0.0
            height = max(0.0, height - speed * dt)
        if now >= next_hb:
            next_hb = now + 0.2
            link.heartbeat_send(2, 3 if ardupilot else 12, (128 if armed else 0) | 1, custom, 4)
            link.extended_sys_state_send(0, 1 if height <= 0.0 and landing else (2 if armed else 1))
        lat = int(HOME[0] * 1e7)
        lon = int(HOME[1] * 1e7)
        if ardupilot:
            link.sim_state_send(1, 0, 0, 0, 0, 0, 0, 0, 0, -9.8, 0, 0, 0, lat, lon, HOME[2] + height, 0, 0, 0, 0, vd,
                                lat, lon)  # fmt: skip
            with contextlib.suppress(BlockingIOError):
                companions.append(servers[1].accept()[0])  # the companion's link: accepted, not read
        if not lose_sensors:
            if not ardupilot:
                link.hil_state_quaternion_send(int(now * 1e6), [1.0, 0.0, 0.0, 0.0], 0, 0, 0, lat, lon,
                                               int((HOME[2] + height) * 1000), 0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
            link.global_position_int_send(int(now * 1e3), lat, lon, int((HOME[2] + height) * 1000),
                                          int(height * 1000), 0, 0, 0, 0)  # fmt: skip
        if landing and height <= 0.0 and math.isfinite(height):
            time.sleep(0.5)
            armed = False
        time.sleep(0.02)
    return 0


if __name__ == "__main__":
    sys.exit(main())
