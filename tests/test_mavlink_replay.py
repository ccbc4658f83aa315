"""``landing-target replay REC --mavlink URL``: a synthetic recording played into the simulated
autopilot (ArduPilot over a pty in real time, PX4 over UDP as fast as possible)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from landing_target.cli.main import main
from landing_target.mavlink.sim_autopilot import SimAutopilot

ROOT = Path(__file__).resolve().parents[1]
CFG = str(ROOT / "configs" / "nested_pad.toml")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = tmp_path_factory.mktemp("rec") / "rec"
    args = ["synth", "--config", CFG, "--out", str(rec), "--frames", "8", "--start-alt", "6", "--end-alt", "2"]
    assert main([*args, "--supersample", "2", "--seed", "5"]) == 0
    return rec


def test_replay_realtime_into_ardupilot_over_pty(recording: Path, tmp_path: Path) -> None:
    with SimAutopilot("ardupilot", "pty") as sim:
        sim.start()
        out = tmp_path / "poses.jsonl"
        code = main(["replay", str(recording), "--config", CFG, "--json-out", str(out), "--mavlink", sim.url,
                     "--realtime"])
        sim.stop()
    assert code == 0
    got = [m.msg for m in sim.messages("LANDING_TARGET")]
    assert len(got) == 8 == len(out.read_text().splitlines())
    stamps = [m.time_usec for m in got]
    gaps_ms = [(b - a) / 1e3 for a, b in itertools.pairwise(stamps)]
    assert all(g == pytest.approx(1000 / 30, abs=1.0) for g in gaps_ms)  # the recording's 30 fps
    assert all(m.frame == 12 and m.distance > 1.5 for m in got)


def test_replay_into_px4_over_udp(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with SimAutopilot("px4", "udp") as sim:
        sim.start()
        code = main(["replay", str(recording), "--config", CFG, "--mavlink", sim.url, "--autopilot", "px4"])
        sim.stop()
    assert code == 0
    got = [m.msg for m in sim.messages("LANDING_TARGET")]
    assert len(got) == 8 and all(m.frame == 1 and m.position_valid == 1 for m in got)
    assert all(np.isfinite([m.x, m.y, m.z]).all() for m in got)
    assert "mavlink: 8 LANDING_TARGET sent" in capsys.readouterr().err


def test_replay_mavlink_arguments(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(recording), "--config", CFG, "--realtime"]) == 2
    assert main(["replay", str(recording), "--config", CFG, "--mavlink", "udp:1.2.3.4:5"]) == 2
    err = capsys.readouterr().err
    assert "--realtime need --mavlink" in err and "--mavlink" in err and "Traceback" not in err
