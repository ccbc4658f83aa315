"""``landing-target replay REC --mavlink URL``: a synthetic recording played into the simulated
autopilot (ArduPilot over a pty in real time, PX4 over UDP as fast as possible)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from landing_target.cli.main import main
from landing_target.config import load_config
from landing_target.mavlink.cli_replay import ReplayLink
from landing_target.sim.mavlink_autopilot import MavlinkSimAutopilot
from landing_target.types import FrameResult, StageTimes, TargetObservation

ROOT = Path(__file__).resolve().parents[1]
CFG = str(ROOT / "configs" / "nested_pad.toml")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    rec = tmp_path_factory.mktemp("rec") / "rec"
    args = ["synth", "--config", CFG, "--out", str(rec), "--frames", "5", "--start-alt", "6", "--end-alt", "2"]
    assert main([*args, "--supersample", "2", "--seed", "5"]) == 0
    return rec


def test_replay_realtime_into_ardupilot_over_pty(recording: Path, tmp_path: Path) -> None:
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sim.start()
        out = tmp_path / "poses.jsonl"
        code = main(["replay", str(recording), "--config", CFG, "--json-out", str(out), "--mavlink", sim.url,
                     "--realtime"])
        sim.stop()
    assert code == 0
    got = [m.msg for m in sim.messages("LANDING_TARGET")]
    assert len(got) == 5 == len(out.read_text().splitlines())
    stamps = [m.time_usec for m in got]
    gaps_ms = [(b - a) / 1e3 for a, b in itertools.pairwise(stamps)]
    # Never faster than the recording's 30 fps (slower if this machine's pipeline cannot keep up).
    assert all(g >= 1000 / 30 - 1.0 for g in gaps_ms)
    assert all(m.frame == 12 and m.distance > 1.5 for m in got)


def test_replay_into_px4_over_udp(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with MavlinkSimAutopilot("px4", "udp") as sim:
        sim.start()
        code = main(["replay", str(recording), "--config", CFG, "--mavlink", sim.url, "--autopilot", "px4"])
        sim.stop()
    assert code == 0
    got = [m.msg for m in sim.messages("LANDING_TARGET")]
    assert len(got) == 5 and all(m.frame == 1 and m.position_valid == 1 for m in got)
    assert all(np.isfinite([m.x, m.y, m.z]).all() for m in got)
    assert "mavlink: 5 LANDING_TARGET sent" in capsys.readouterr().err


def test_replay_mavlink_arguments(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(recording), "--config", CFG, "--realtime"]) == 2
    assert main(["replay", str(recording), "--config", CFG, "--mavlink", "udp:1.2.3.4:5"]) == 2
    err = capsys.readouterr().err
    assert "--realtime need --mavlink" in err and "--mavlink" in err and "Traceback" not in err


def _frame(seq: int, t_ns: int, proc_ms: float) -> FrameResult:
    v = np.array([0.2, -0.1, 4.0])
    obs = TargetObservation(
        v, v, v, 0.0, 0.0, float(np.linalg.norm(v)), 0.1, 0.1, np.array([1.0, 0, 0, 0]), 0.2, (0,)
    )
    times = StageTimes(decode_ns=0, detect_ns=int(proc_ms * 1e6), pose_ns=0)
    return FrameResult(seq, t_ns, (), (0,), (), None, obs, None, times)


@pytest.mark.parametrize("proc_ms", [5.0, 60.0])
def test_realtime_pacing(configs: Path, proc_ms: float) -> None:
    """Recorded at 30 fps on another clock: sent 33 ms apart, each as old as its pipeline time;
    a pipeline slower than the frame rate slips the schedule instead of sending stale frames."""
    import time

    config = load_config(configs / "nested_pad.toml")
    with MavlinkSimAutopilot("ardupilot", "pty") as sim:
        sim.start()
        link = ReplayLink.open(config, sim.url, "ardupilot", realtime=True)
        for i in range(12):
            r = _frame(i, 5_000_000_000 + i * 33_333_333, proc_ms)
            time.sleep(proc_ms / 1e3)  # the pipeline's work on this frame
            assert link.send(r)
        link.close()
        sim.stop()
    got = sim.messages("LANDING_TARGET")
    assert len(got) == 12
    gaps_ms = [(b.msg.time_usec - a.msg.time_usec) / 1e3 for a, b in itertools.pairwise(got)]
    ages_ms = [(m.t_ns - m.msg.time_usec * 1000) / 1e6 for m in got]
    if proc_ms < 33:
        assert all(g == pytest.approx(1000 / 30, abs=3.0) for g in gaps_ms)
    else:
        assert all(g >= 1000 / 30 - 1.0 for g in gaps_ms) and min(gaps_ms) > 50
    assert all(proc_ms - 1 <= a < proc_ms + 30 for a in ages_ms), ages_ms
