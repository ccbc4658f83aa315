"""MAVLink 2 signing: the maths against pymavlink's own implementation, the key file, the
timestamp store, the framer on signed frames, and the component dropping what is not signed."""

from __future__ import annotations

import hashlib
import itertools
import logging
import os
import random
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as dialect

from landing_target.clock import SystemClock
from landing_target.config.model import MavlinkConfig
from landing_target.config.signing_key import key_from_bytes, load_signing_key
from landing_target.errors import ConfigError
from landing_target.mavlink.component import MavlinkComponent
from landing_target.mavlink.framing import Framer
from landing_target.mavlink.signing import (
    NEW_STREAM_SLACK,
    Verifier,
    is_signed,
    sign_frame,
    signature_fields,
    signature_ok,
    timestamp_from_unix_ns,
)
from landing_target.mavlink.signing_clock import SigningClock
from landing_target.mavlink.transport import Link

KEY = bytes(range(32))
OTHER = hashlib.sha256(b"another key").digest()


def pymavlink_signed(msg_factory: Any, key: bytes, link_id: int, timestamp: int, sysid: int = 1,
                     compid: int = 1) -> bytes:
    """A frame signed by pymavlink itself (the reference implementation)."""
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return bytes(msg_factory(mav).pack(mav))


def ours_signed(msg_factory: Any, key: bytes, link_id: int, timestamp: int, sysid: int = 1, compid: int = 1) -> bytes:
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    msg = msg_factory(mav)
    return sign_frame(key, msg.pack(mav), msg.crc_extra, link_id, timestamp)


def heartbeat(mav: Any) -> Any:
    return mav.heartbeat_encode(18, 8, 0, 0, 4)


def landing_target(mav: Any) -> Any:
    return mav.landing_target_encode(123456789, 0, 12, 0.01, -0.02, 5.5, 0.1, 0.1, 0.3, -0.4, 5.0,
                                     [1, 0, 0, 0], 2, 1)


def statustext(n: int) -> Any:
    # STATUSTEXT's text field trims to any length 1..50 (+ id fields): frames of many lengths.
    return lambda mav: mav.statustext_encode(6, b"x" * n)


def param_value(mav: Any) -> Any:
    return mav.param_value_encode(b"PLND_ENABLED", 1.0, 9, 900, 12)


FACTORIES = [heartbeat, landing_target, param_value, *(statustext(n) for n in (1, 7, 33, 50))]


# -- the maths: known answers from pymavlink -------------------------------------------------------
@pytest.mark.parametrize("factory", FACTORIES)
@pytest.mark.parametrize(("link_id", "timestamp"), [(0, 0), (3, 123456789), (255, (1 << 48) - 1)])
def test_signing_matches_pymavlink_byte_for_byte(factory: Any, link_id: int, timestamp: int) -> None:
    ref = pymavlink_signed(factory, KEY, link_id, timestamp)
    ours = ours_signed(factory, KEY, link_id, timestamp)
    assert ours == ref
    assert is_signed(ours) and signature_ok(KEY, ours) and not signature_ok(OTHER, ours)
    assert signature_fields(ours) == (link_id, timestamp)


def test_known_answer_vector_fixed_in_hex() -> None:
    """A vector written down once from pymavlink: catches both sides changing together."""
    frame = ours_signed(heartbeat, KEY, 3, 123456789)
    assert frame == pymavlink_signed(heartbeat, KEY, 3, 123456789)
    assert frame.hex() == HEARTBEAT_VECTOR


HEARTBEAT_VECTOR = "fd090100000101000000000000001208000403f12a0315cd5b0700009f8b0774ca42"


@given(st.binary(min_size=32, max_size=32), st.integers(0, 255), st.integers(0, (1 << 48) - 1),
       st.integers(1, 50))
@settings(max_examples=60, deadline=None)
def test_signing_matches_pymavlink_for_any_key(key: bytes, link_id: int, ts: int, n: int) -> None:
    assert ours_signed(statustext(n), key, link_id, ts) == pymavlink_signed(statustext(n), key, link_id, ts)


@given(st.data())
@settings(max_examples=80, deadline=None)
def test_every_bit_flip_breaks_the_signature(data: st.DataObject) -> None:
    frame = bytearray(ours_signed(data.draw(st.sampled_from(FACTORIES)), KEY, 1, 1000))
    bit = data.draw(st.integers(0, len(frame) * 8 - 1))
    frame[bit // 8] ^= 1 << (bit % 8)
    # Every byte is covered: header and flags, payload, CRC, link id, timestamp, signature.
    assert not signature_ok(KEY, frame)


def test_timestamp_epoch_is_2015_in_10us_units() -> None:
    assert timestamp_from_unix_ns(1_420_070_400 * 10**9) == 0
    assert timestamp_from_unix_ns(1_420_070_401 * 10**9) == 100_000
    assert timestamp_from_unix_ns(0) == 0


# -- the receiving rules ----------------------------------------------------------------------------
def test_verifier_rules() -> None:
    v = Verifier(KEY)
    now = 10 * NEW_STREAM_SLACK
    f1 = ours_signed(heartbeat, KEY, 0, now)
    f2 = ours_signed(heartbeat, KEY, 0, now + 1)
    assert v.check(f1, 1, 1, now) is None
    assert v.check(f1, 1, 1, now) == Verifier.REPLAYED  # the same frame again
    assert v.check(f2, 1, 1, now) is None
    assert v.check(pymavlink_unsigned(), 1, 1, now) == Verifier.UNSIGNED
    assert v.check(ours_signed(heartbeat, OTHER, 0, now + 5), 1, 1, now) == Verifier.BAD_SIGNATURE
    # A new stream more than a minute behind our clock is a replay of an old recording.
    assert v.check(ours_signed(heartbeat, KEY, 7, now - NEW_STREAM_SLACK - 1), 1, 1, now) == Verifier.REPLAYED
    assert v.check(ours_signed(heartbeat, KEY, 8, now - NEW_STREAM_SLACK + 10), 1, 1, now) is None
    assert "00 01 02" not in repr(v) and KEY.hex() not in repr(v)


def test_forged_far_future_timestamp_does_not_silence_the_real_stream() -> None:
    v = Verifier(KEY)
    now = 10 * NEW_STREAM_SLACK
    forged = ours_signed(heartbeat, OTHER, 0, (1 << 48) - 1)
    assert v.check(forged, 1, 1, now) == Verifier.BAD_SIGNATURE
    assert v.check(ours_signed(heartbeat, KEY, 0, now), 1, 1, now) is None


def pymavlink_unsigned(factory: Any = heartbeat) -> bytes:
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(factory(mav).pack(mav))


# -- the framer on signed frames ----------------------------------------------------------------------
def signed_frames_of_every_length(rng: random.Random) -> list[bytes]:
    frames = []
    for msg_id, cls in sorted(dialect.mavlink_map.items()):
        if msg_id > 0xFFFFFF:
            continue
        size = cls.unpacker.size
        payload = bytes(rng.randrange(256) for _ in range(size))
        if payload[-1] == 0:
            payload = payload[:-1] + b"\x01"
        header = bytes([0xFD, size, 0, 0, rng.randrange(256), 1, 1, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
        from pymavlink.generator.mavcrc import x25crc

        crc = x25crc(header[1:] + payload + bytes([cls.crc_extra])).crc
        frame = header + payload + bytes((crc & 0xFF, crc >> 8))
        frames.append(sign_frame(KEY, frame, cls.crc_extra, 1, 1000 + len(frames)))
    return frames


def test_framer_takes_signed_frames_of_every_message_and_length_in_any_chunking() -> None:
    rng = random.Random(14)
    frames = signed_frames_of_every_length(rng)
    assert len({len(f) for f in frames}) > 60
    stream = b"".join(frames)
    framer = Framer(dialect.MAVLink(None))
    got: list[bytes] = []
    i = 0
    while i < len(stream):
        n = rng.randrange(1, 300)
        got += [bytes(m.get_msgbuf()) for m in framer.feed(stream[i : i + n])]
        i += n
    # Every frame pymavlink can decode comes out whole, signature included.
    assert len(got) >= 0.95 * len(frames)
    assert all(signature_ok(KEY, g) for g in got)
    assert set(got) <= set(frames)


@given(st.data())
@settings(max_examples=150, deadline=None)
def test_signed_frame_cut_or_corrupted_anywhere(data: st.DataObject) -> None:
    """A signed frame cut or with one byte changed, between good ones: the good ones come out
    verified, and the damaged one is never accepted by the verifier."""
    ts = 10 * NEW_STREAM_SLACK
    before = ours_signed(heartbeat, KEY, 0, ts, sysid=1)
    victim = bytearray(ours_signed(data.draw(st.sampled_from(FACTORIES)), KEY, 0, ts + 1, sysid=1))
    after = ours_signed(landing_target, KEY, 0, ts + 2, sysid=1)
    if data.draw(st.booleans()):
        victim = victim[: data.draw(st.integers(0, len(victim) - 1))]
    else:
        i = data.draw(st.integers(0, len(victim) - 1))
        victim[i] ^= data.draw(st.integers(1, 255))
    stream = before + bytes(victim) + after
    cut = data.draw(st.integers(0, len(stream)))
    framer = Framer(dialect.MAVLink(None), lambda f: signature_ok(KEY, f))
    out = framer.feed(stream[:cut]) + framer.feed(stream[cut:])
    v = Verifier(KEY)
    accepted = [bytes(m.get_msgbuf()) for m in out if v.check(m.get_msgbuf(), m.get_srcSystem(),
                                                               m.get_srcComponent(), ts) is None]
    assert before in accepted and after in accepted
    assert all(a in (before, after) for a in accepted)


# -- the key file ----------------------------------------------------------------------------------------
def write_key(path: Path, data: bytes, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_key_forms(tmp_path: Path) -> None:
    raw = os.urandom(32)
    assert load_signing_key(write_key(tmp_path / "raw", raw)).secret == raw
    assert load_signing_key(write_key(tmp_path / "hex", raw.hex().encode() + b"\n")).secret == raw
    k = load_signing_key(write_key(tmp_path / "pass", b"correct horse battery staple\n"))
    # MAVProxy's `signing setup PASSPHRASE`: SHA-256 of the passphrase's bytes.
    assert k.secret == hashlib.sha256(b"correct horse battery staple").digest() and k.form == "passphrase"
    assert key_from_bytes(raw.hex().upper().encode()) == (raw, "hex")


def test_key_never_in_repr_str_or_errors(tmp_path: Path) -> None:
    raw = bytes(range(100, 132))
    k = load_signing_key(write_key(tmp_path / "k", raw.hex().encode()))
    for text in (repr(k), str(k)):
        assert raw.hex() not in text and repr(raw) not in text and "secret" not in text
    with pytest.raises(ConfigError) as exc:
        load_signing_key(write_key(tmp_path / "open", raw.hex().encode(), 0o644))
    assert raw.hex() not in str(exc.value) and exc.value.__cause__ is None and exc.value.__context__ is None


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660, 0o606])
def test_key_readable_by_group_or_others_is_refused(tmp_path: Path, mode: int) -> None:
    with pytest.raises(ConfigError, match="chmod 600"):
        load_signing_key(write_key(tmp_path / "k", os.urandom(32), mode))


def test_key_owned_by_another_user_is_refused(tmp_path: Path) -> None:
    path = write_key(tmp_path / "k", os.urandom(32))
    with pytest.raises(ConfigError, match=r"owned by uid .* expected the service user"):
        load_signing_key(path, uid=os.geteuid() + 1)


def config_with_key(tmp_path: Path, key: Path, extra: str = "") -> Path:
    configs = Path(__file__).resolve().parents[1] / "configs"
    base = (configs / "nested_pad.toml").read_text()
    base = base.replace('calibration = "camera_1280x720.yaml"', f'calibration = "{configs / "camera_1280x720.yaml"}"')
    cfg = tmp_path / "c.toml"
    cfg.write_text(base + f'\n[mavlink]\nsigning_key_file = "{key}"\n{extra}')
    return cfg


def test_bad_key_file_exits_2_with_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    key = write_key(tmp_path / "k", os.urandom(32).hex().encode(), 0o644)
    cfg = config_with_key(tmp_path, key)
    proc = subprocess.run([sys.executable, "-m", "landing_target", "doctor", "--config", str(cfg)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "signing_key_file" in lines[0] and "chmod 600" in lines[0]
    assert "Traceback" not in proc.stderr


# -- the timestamp store --------------------------------------------------------------------------------
def test_timestamp_never_goes_back_when_the_wall_clock_does(tmp_path: Path) -> None:
    wall = [1_700_000_000 * 10**9]
    clock = SigningClock(tmp_path / "ts", wall_ns=lambda: wall[0])
    seen = [clock.next() for _ in range(5)]
    wall[0] -= 3600 * 10**9  # an hour back (NTP, a Pi without RTC)
    seen += [clock.next() for _ in range(5)]
    assert all(b > a for a, b in itertools.pairwise(seen))
    assert clock.writes == 1  # one reserved block, not one write per message


def test_timestamp_after_a_power_cut_is_ahead_of_everything_sent(tmp_path: Path) -> None:
    wall = [1_700_000_000 * 10**9]
    path = tmp_path / "ts"
    clock = SigningClock(path, wall_ns=lambda: wall[0], block_s=1.0)
    used = []
    for _ in range(300):
        used.append(clock.next())
        wall[0] += 10_000_000  # 10 ms per message: several blocks
    # Power cut: no orderly shutdown; the process is gone. The board boots with its clock in the past.
    wall[0] = 1_600_000_000 * 10**9
    again = SigningClock(path, wall_ns=lambda: wall[0], block_s=1.0)
    assert again.next() > max(used)
    assert clock.writes > 1 and not (tmp_path / "ts.tmp").exists()


def test_unwritable_state_is_said_once_and_timestamps_still_increase(tmp_path: Path,
                                                                     caplog: pytest.LogCaptureFixture) -> None:
    clock = SigningClock(tmp_path / "missing-dir" / "ts", block_s=0.0)
    stamps = [clock.next() for _ in range(3)]
    assert stamps == sorted(set(stamps))
    assert sum("cannot save the signing timestamp" in r.message for r in caplog.records) == 1


def test_corrupt_timestamp_file_starts_from_the_wall_clock(tmp_path: Path) -> None:
    (tmp_path / "ts").write_text("garbage")
    before = timestamp_from_unix_ns(time.time_ns())
    assert SigningClock(tmp_path / "ts").next() >= before


# -- the component over a real UDP socket -----------------------------------------------------------------
def component_with_key(tmp_path: Path, key: bytes, required: bool | None = None) -> tuple[MavlinkComponent, int]:
    kf = write_key(tmp_path / "key", key)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    cfg = MavlinkConfig(url=f"udpin:127.0.0.1:{port}", signing_key_file=kf, require_signed_incoming=required,
                        signing_state_dir=tmp_path)
    comp = MavlinkComponent(cfg, Link(cfg.url or ""), SystemClock())
    comp.poll()
    return comp, port


def send_and_poll(comp: MavlinkComponent, port: int, frames: list[bytes]) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for f in frames:
        s.sendto(f, ("127.0.0.1", port))
    s.close()
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline:
        comp.poll()
        st_ = comp.stats()
        seen = st_.messages_received + st_.unsigned_ignored + st_.bad_signature_ignored + st_.replayed_ignored
        if seen >= len(frames):
            break
        time.sleep(0.005)


def now_ts() -> int:
    return timestamp_from_unix_ns(time.time_ns())


def test_component_drops_unsigned_and_wrongly_signed_and_takes_signed(tmp_path: Path,
                                                                        caplog: pytest.LogCaptureFixture) -> None:
    comp, port = component_with_key(tmp_path, KEY)
    t = now_ts()
    frames = [pymavlink_unsigned() for _ in range(3)] + [ours_signed(heartbeat, OTHER, 0, t + i) for i in range(3)]
    frames += [pymavlink_signed(heartbeat, KEY, 0, t + 10 + i) for i in range(4)]
    frames += [pymavlink_signed(heartbeat, KEY, 0, t + 10)]  # a replay
    send_and_poll(comp, port, frames)
    s = comp.stats()
    comp.close()
    assert (s.unsigned_ignored, s.bad_signature_ignored, s.replayed_ignored) == (3, 3, 1)
    assert s.signed_verified == 4 and s.heartbeats_received == 4 and s.signing
    warnings = [r.message for r in caplog.records if "MAVLink signing:" in r.message]
    assert len(warnings) == 1 and "unsigned" in warnings[0]  # said once, not per packet (5 s limit)
    assert all(KEY.hex() not in r.getMessage() for r in caplog.records)


def test_component_accepts_unsigned_when_not_required_but_never_a_bad_signature(tmp_path: Path) -> None:
    comp, port = component_with_key(tmp_path, KEY, required=False)
    send_and_poll(comp, port, [pymavlink_unsigned(), pymavlink_unsigned(), ours_signed(heartbeat, OTHER, 0, now_ts())])
    s = comp.stats()
    comp.close()
    assert s.unsigned_accepted == 2 and s.heartbeats_received == 2 and s.bad_signature_ignored == 1


def test_component_signs_what_it_sends(tmp_path: Path) -> None:
    comp, _ = component_with_key(tmp_path, KEY)
    frame = comp.pack(comp._mav.heartbeat_encode(18, 8, 0, 0, 4))
    later = comp.pack(comp._mav.heartbeat_encode(18, 8, 0, 0, 4))
    comp.close()
    assert signature_ok(KEY, frame) and signature_fields(later)[1] > signature_fields(frame)[1]
    rx = dialect.MAVLink(None)
    rx.signing.secret_key = KEY
    assert rx.decode(bytearray(frame)).get_signed()
    assert (tmp_path / "signing_timestamp").exists()


# -- the contract: `replay --config FILE --mavlink URL` signs; pymavlink verifies with the key ------------
@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from landing_target.cli.main import main

    rec = tmp_path_factory.mktemp("rec") / "rec"
    cfg = str(Path(__file__).resolve().parents[1] / "configs" / "nested_pad.toml")
    assert main(["synth", "--config", cfg, "--out", str(rec), "--frames", "5", "--start-alt", "6", "--end-alt", "2",
                 "--seed", "14", "--supersample", "1"]) == 0
    return rec


def pymavlink_receiver(key: bytes) -> Any:
    """pymavlink's own signing, independent of ours: unsigned and wrongly signed are refused."""
    mav = dialect.MAVLink(None)
    mav.signing.secret_key = key
    mav.signing.allow_unsigned_callback = None
    # As mavutil's setup_signing does: new streams may be at most a minute behind this clock.
    mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    return mav


@pytest.mark.parametrize("same_key", [True, False])
def test_replay_signs_and_pymavlink_verifies_with_the_same_key_only(recording: Path, tmp_path: Path, same_key: bool,
                                                                      capfd: pytest.CaptureFixture[str]) -> None:
    from landing_target.cli.main import main

    key = os.urandom(32)
    cfg = config_with_key(tmp_path, write_key(tmp_path / "key", key.hex().encode()))
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    port = rx.getsockname()[1]
    code = main(["replay", str(recording), "--config", str(cfg), "--mavlink", f"udpout:127.0.0.1:{port}",
                 "--autopilot", "ardupilot"])
    assert code == 0
    mav = pymavlink_receiver(key if same_key else OTHER)
    verified: list[str] = []
    refused = 0
    seen: list[str] = []
    while True:
        try:
            data = rx.recv(65535)
        except TimeoutError:
            break
        seen.append(Framer(dialect.MAVLink(None)).feed(data)[0].get_type())
        try:
            msg = mav.decode(bytearray(data))
            assert msg.get_signed()
            verified.append(msg.get_type())
        except dialect.MAVError:
            refused += 1
    rx.close()
    out, err = capfd.readouterr()
    assert key.hex() not in out + err
    assert seen.count("LANDING_TARGET") == 5 and "HEARTBEAT" in seen
    if same_key:
        assert verified == seen and refused == 0
    else:
        assert verified == [] and refused == len(seen)


def test_component_says_whether_the_autopilot_signs_and_whether_our_key_matches(tmp_path: Path) -> None:
    comp, port = component_with_key(tmp_path, KEY)
    t = now_ts()
    send_and_poll(comp, port, [pymavlink_signed(heartbeat, KEY, 0, t, sysid=1), pymavlink_unsigned(),
                               pymavlink_signed(heartbeat, OTHER, 0, t, sysid=3)])
    time.sleep(0.05)
    comp.poll()
    report = comp.signing_report()
    comp.close()
    # system 1 sent a signed and an unsigned heartbeat: the last one heard is what is said
    assert report[0] == "system 1: does not sign (its HEARTBEAT is unsigned)"
    assert report[1] == "system 3: signs; our key does NOT match (its signed HEARTBEAT fails our key)"
    assert report[2].startswith("we sign with link id 0; unsigned input dropped")
    (tmp_path / "second").mkdir()
    comp2, port2 = component_with_key(tmp_path / "second", KEY)
    send_and_poll(comp2, port2, [pymavlink_signed(heartbeat, KEY, 0, t, sysid=1)])
    assert comp2.signing_report()[0] == "system 1: signs; our key matches (a signed HEARTBEAT verified)"
    comp2.close()


class PymavlinkAutopilot:
    """A UDP peer built on pymavlink that behaves as ArduPilot does with SETUP_SIGNING: it takes
    the key and the initial timestamp and signs from then on."""

    def __init__(self) -> None:
        import threading

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mav = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
        self.peer: tuple[str, int] | None = None
        self.key: bytes | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop:
            try:
                data, self.peer = self.sock.recvfrom(65535)
                msg = dialect.MAVLink(None).decode(bytearray(data))
                if msg.get_type() == "SETUP_SIGNING":
                    self.key = bytes(msg.secret_key)
                    self.mav.signing.secret_key = self.key
                    self.mav.signing.sign_outgoing = True
                    self.mav.signing.timestamp = msg.initial_timestamp
            except (TimeoutError, dialect.MAVError):
                pass
            if self.peer is not None and time.monotonic() > next_hb:
                next_hb = time.monotonic() + 0.1
                self.sock.sendto(self.mav.heartbeat_encode(2, 3, 0, 0, 4).pack(self.mav), self.peer)

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        self.sock.close()


def test_signing_command_puts_our_key_on_the_autopilot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from landing_target.cli.main import main

    key = os.urandom(32)
    cfg = config_with_key(tmp_path, write_key(tmp_path / "key", key))
    ap = PymavlinkAutopilot()
    try:
        code = main(["signing", "--config", str(cfg), "--mavlink", f"udpout:127.0.0.1:{ap.port}", "--yes"])
    finally:
        ap.close()
    out = capsys.readouterr().out
    assert code == 0, out
    assert ap.key == key and key.hex() not in out
    assert "does not sign" in out and "after SETUP_SIGNING the autopilot signs; our key matches" in out


def test_signing_command_without_yes_and_no_terminal_sends_nothing(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from landing_target.cli.main import main

    cfg = config_with_key(tmp_path, write_key(tmp_path / "key", os.urandom(32)))
    ap = PymavlinkAutopilot()
    try:
        code = main(["signing", "--config", str(cfg), "--mavlink", f"udpout:127.0.0.1:{ap.port}"])
    finally:
        ap.close()
    assert code == 1 and ap.key is None and "not sent" in capsys.readouterr().out


def test_doctor_signing_line(tmp_path: Path) -> None:
    from landing_target.service.doctor import signing_check

    t = now_ts()
    cases = [(pymavlink_signed(heartbeat, KEY, 0, t), "PASS", "signs; our key matches"),
             (pymavlink_signed(heartbeat, OTHER, 0, t), "FAIL", "each side drops"),
             (pymavlink_unsigned(), "FAIL", "we drop its unsigned messages")]
    for i, (frame, verdict, text) in enumerate(cases):
        (tmp_path / str(i)).mkdir()
        comp, port = component_with_key(tmp_path / str(i), KEY)
        assert signing_check(comp).verdict == "SKIP"
        send_and_poll(comp, port, [frame])
        time.sleep(0.05)
        comp.poll()
        check = signing_check(comp)
        comp.close()
        assert check.verdict == verdict and text in check.detail, check


def px4_heartbeat(mav: Any) -> Any:
    return mav.heartbeat_encode(2, 12, 0, 0, 3)  # a PX4 quadrotor


@pytest.mark.parametrize("required", [True, False])
def test_px4_cannot_sign_and_the_component_says_what_to_do(tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                          required: bool) -> None:
    """PX4 (v1.16 and after) never signs (docs/mavlink.md): with a key, its unsigned HEARTBEAT is
    reported as such, and while unsigned input is refused, that is said once, with the fix."""
    comp, port = component_with_key(tmp_path, KEY, required=required)
    with caplog.at_level(logging.WARNING, logger="landing_target.mavlink.component"):
        send_and_poll(comp, port, [pymavlink_unsigned(px4_heartbeat) for _ in range(3)])
    from landing_target.service.doctor import signing_check

    report = comp.signing_report()
    taken = comp.autopilot is not None
    check = signing_check(comp)
    comp.close()
    assert (check.verdict, "require_signed_incoming = false" in check.detail) == (
        ("FAIL", True) if required else ("WARN", False))
    assert report[0] == ("system 1: does not sign (px4 has no MAVLink signing: it takes our signed messages "
                         "without checking them)")
    said = [r.getMessage() for r in caplog.records if "cannot sign" in r.getMessage()]
    if required:
        assert said == ["system 1 is px4, which cannot sign: all its messages are dropped because [mavlink] "
                        "require_signed_incoming is true; set it false to fly with it"]
        assert not taken
    else:
        assert said == [] and taken
