"""``landing-target doctor`` against a recorded flight as the camera and the simulated autopilot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from tests.service_util import ROOT, write_config


def _doctor(config: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "landing_target", "doctor", "--config", str(config), "--seconds", "1",
         "--link-timeout", "3"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def _rows(out: str) -> dict[str, str]:
    rows = {}
    for line in out.splitlines()[2:]:
        parts = line.split()
        for verdict in ("PASS", "WARN", "FAIL", "SKIP"):
            if verdict in parts:
                i = parts.index(verdict)
                rows.setdefault(" ".join(parts[:i]), verdict)
                break
    return rows


def test_doctor_passes_with_camera_board_and_autopilot(tmp_path: Path, flight720: Path) -> None:
    (tmp_path / "dev").mkdir()
    with MavlinkSimAutopilot("ardupilot", "pty", device_dir=tmp_path / "dev") as sim:
        sim.start()
        config = write_config(
            tmp_path,
            flight720,
            sim.url,
            f'[recording]\nmode = "always"\ndirectory = "{tmp_path / "r"}"\nbudget_mb = 10\n',
        )
        proc = _doctor(config)
    rows = _rows(proc.stdout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name in ("camera opens", "camera frame rate", "calibration size", "board in view", "link opens",
                 "autopilot", "recording disk"):  # fmt: skip
        assert rows.get(name) == "PASS", (name, proc.stdout)
    assert "all checks passed" in proc.stdout
    # It names the vehicle it chose and why (issue 16).
    line = next(x for x in proc.stdout.splitlines() if x.startswith("autopilot "))
    assert "ardupilot quadrotor (system 1, component 1)" in line, line
    assert "chosen because the only autopilot heartbeat on a point-to-point serial port" in line
    assert "verified: it answers our parameter reads" in line


def test_doctor_fails_without_an_autopilot(tmp_path: Path, flight720: Path) -> None:
    config = write_config(tmp_path, flight720, f"serial:{tmp_path / 'ttyNone'}:115200")
    proc = _doctor(config)
    rows = _rows(proc.stdout)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert rows["camera opens"] == "PASS" and rows["link opens"] == "FAIL" and rows["autopilot"] == "FAIL"
    assert rows["recording disk"] == "SKIP"
