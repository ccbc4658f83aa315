"""Shared helpers for the daemon tests: recorded flights, configs, a real NOTIFY_SOCKET, and the
daemon as a real subprocess."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2

from landing_target.camera import recording
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.types import Frame

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def make_flight(
    out: Path,
    frames: int,
    fps: float = 30.0,
    start_alt_m: float = 6.0,
    end_alt_m: float = 1.2,
    jpeg: bool = True,
) -> Path:
    """A synthetic descent at 1280x720 (the shipped calibration) written as a recording.

    With ``jpeg`` the frames are stored as JPEG, as an MJPEG USB camera delivers them (and the
    daemon then records those bytes unchanged).
    """
    config = load_config(CONFIGS / "nested_pad.toml")
    spec = DescentSpec(frames=frames, fps=fps, start_alt_m=start_alt_m, end_alt_m=end_alt_m, seed=3)
    if not jpeg:
        write_descent(config, spec, out, supersample=1)
        return out
    png = out.with_name(out.name + "-png")
    write_descent(config, spec, png, supersample=1)
    meta = recording.read_metadata(png)
    meta = {k: v for k, v in meta.items() if k not in ("format", "version", "created_utc")}
    with recording.RecordingWriter(out, meta) as writer:
        for frame in RecordingSource(png):
            ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            assert ok
            data = buf.tobytes()
            image = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            writer.write_frame(Frame(image, frame.t_capture_ns, frame.seq, data, ".jpg"))
    shutil.rmtree(png)
    return out


def write_config(folder: Path, source: Path | str, url: str, extra: str = "", loop: bool = False) -> Path:
    """nested_pad.toml with a camera source, a MAVLink url and extra TOML appended."""
    text = (CONFIGS / "nested_pad.toml").read_text(encoding="utf-8")
    calib = (CONFIGS / "camera_1280x720.yaml").resolve()
    camera = f'calibration = "{calib}"\nsource = "{source}"\nloop = {"true" if loop else "false"}'
    text = text.replace('calibration = "camera_1280x720.yaml"', camera)
    text += f'\n[mavlink]\nurl = "{url}"\n' + extra
    path = folder / "config.toml"
    path.write_text(text, encoding="utf-8")
    return path


@dataclass
class NotifyListener:
    """A real AF_UNIX datagram socket standing in for systemd's notify socket."""

    address: str  # what goes into $NOTIFY_SOCKET
    sock: socket.socket
    messages: list[tuple[float, str]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    @classmethod
    def bind(cls, path: Path | None = None, abstract: str | None = None) -> NotifyListener:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        if abstract is not None:
            sock.bind(b"\0" + abstract.encode())
            address = "@" + abstract
        else:
            assert path is not None
            sock.bind(str(path))
            address = str(path)
        sock.settimeout(0.05)
        listener = cls(address, sock)
        listener._thread = threading.Thread(target=listener._run, daemon=True)
        listener._thread.start()
        return listener

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.messages.append((time.monotonic(), data.decode()))

    def with_field(self, prefix: str) -> list[tuple[float, str]]:
        return [
            (t, m) for t, m in list(self.messages) if any(line.startswith(prefix) for line in m.split("\n"))
        ]

    def first(self, prefix: str, timeout_s: float) -> float | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            hits = self.with_field(prefix)
            if hits:
                return hits[0][0]
            time.sleep(0.01)
        return None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        self.sock.close()


def start_daemon(config: Path, env_extra: dict[str, str], log: Path, *args: str) -> subprocess.Popen[bytes]:
    env = dict(os.environ)
    env.update(env_extra)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen(
        [sys.executable, "-m", "landing_target", "run", "--config", str(config), *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("wb"),
    )


def wait_for(pred: object, timeout_s: float, step_s: float = 0.01) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(step_s)
    return False
