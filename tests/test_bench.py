"""The benchmark's bookkeeping on a short rendered descent, and its argument checks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from landing_target.bench import run_bench
from landing_target.config import load_config
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.render import Appearance

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def descent(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "rec"
    config = load_config(ROOT / "configs" / "nested_pad.toml")
    write_descent(config, DescentSpec(start_alt_m=6.0, end_alt_m=2.0, frames=12, seed=3,
                                      look=Appearance(noise_sigma=2.0, blur_sigma_px=0.7)), out)
    return out


@pytest.mark.parametrize("block", [1, 5, 50])
def test_every_frame_runs_through_both_in_any_block_size(descent: Path, block: int) -> None:
    config = load_config(ROOT / "configs" / "nested_pad.toml")
    r = run_bench(config, descent, block)
    assert r.frames == 12 and r.ours_accuracy.frames == 12 and r.baseline_accuracy.frames == 12
    assert sum(r.ours_paths.values()) == 12 and r.ours_paths.get("full", 0) >= 1
    assert r.ours_accuracy.recall == 1.0 and r.ours_accuracy.median_error_pct < 0.05
    assert r.detect_pose_ratio > 0 and r.cpu_ratio > 0


def test_bad_block_is_one_line_and_exit_2() -> None:
    p = subprocess.run([sys.executable, "-m", "landing_target", "bench", "--block", "0"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "--block" in p.stderr
