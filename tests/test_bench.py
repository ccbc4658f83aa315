"""The benchmark's bookkeeping on a short rendered descent, and its argument checks."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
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


def test_the_ratios_follow_a_real_difference_in_cost(descent: Path) -> None:
    """"> 0" accepted any ratio. Make ours cost several times more (nine threshold windows
    instead of three, and every frame a full search) on the same frames: both ratios must
    grow with it, the wall-clock one and the CPU one."""
    config = load_config(ROOT / "configs" / "nested_pad.toml")
    slow = replace(
        config,
        detector=replace(
            config.detector, adaptive_window_px=(3, 7, 11, 15, 19, 23, 27, 31, 35), track_roi=False, decimate=False
        ),
    )
    fast_r = run_bench(config, descent, 5)
    slow_r = run_bench(slow, descent, 5)
    assert 0.02 < fast_r.detect_pose_ratio < 50 and 0.02 < fast_r.cpu_ratio < 50
    assert slow_r.detect_pose_ratio > 1.5 * fast_r.detect_pose_ratio, (slow_r, fast_r)
    assert slow_r.cpu_ratio > 1.5 * fast_r.cpu_ratio, (slow_r, fast_r)
    assert slow_r.ours.detect_ms > 1.5 * fast_r.ours.detect_ms


def test_bad_block_is_one_line_and_exit_2() -> None:
    p = subprocess.run([sys.executable, "-m", "landing_target", "bench", "--block", "0"],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "--block" in p.stderr
