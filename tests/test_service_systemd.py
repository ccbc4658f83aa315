"""The systemd unit: the settings the daemon relies on, and systemd's own checks of it."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[1] / "systemd" / "landing-target.service"


def _unit() -> configparser.RawConfigParser:
    parser = configparser.RawConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string(UNIT.read_text())
    return parser


def test_unit_has_what_the_daemon_relies_on() -> None:
    s = _unit()["Service"]
    assert s["Type"] == "notify"
    assert int(s["WatchdogSec"]) > 0
    assert s["Restart"] == "on-failure"
    assert s["RestartPreventExitStatus"] == "2", "a bad config (exit 2) must not restart in a loop"
    assert set(s["SupplementaryGroups"].split()) == {"video", "dialout"}
    assert s["StateDirectory"] == "landing-target"
    assert "run --config /etc/landing-target/config.toml" in s["ExecStart"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_and_security(tmp_path: Path) -> None:
    # verify insists the ExecStart binary exists; point it at one that does for the check.
    unit = tmp_path / "landing-target.service"
    unit.write_text(
        UNIT.read_text().replace(
            "ExecStart=/opt/landing-target/venv/bin/landing-target", "ExecStart=/usr/bin/env landing-target"
        )
    )
    verify = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    assert verify.returncode == 0 and verify.stderr.strip() == "", verify.stderr
    sec = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", sec.stdout + sec.stderr)
    assert m is not None, sec.stdout + sec.stderr
    print(f"\nsystemd-analyze security --offline=true: exposure {m.group(1)}")
    assert float(m.group(1)) <= 2.5
