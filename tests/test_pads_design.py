"""The nested pad designer: a design that loads, prints, and keeps a pose through a descent."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from pads_helpers import run_cli

from landing_target.camera.calibration import load_calibration, write_calibration
from landing_target.config import load_config
from landing_target.model.board import overlapping_pair
from landing_target.model.dictionaries import load_dictionary, marker_bits
from landing_target.pads.design import (
    DesignError,
    DesignSpec,
    check_descent,
    config_toml,
    design_pad,
    expected_accuracy,
    usable_fraction,
    white_centre_ids,
)

SPEC = DesignSpec(0.5, 8.0, 1.0)


@pytest.fixture(scope="module")
def small_camera(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # The shipped camera at 3/4 resolution: the same lens, cheaper to render.
    cam = load_calibration(Path(__file__).resolve().parents[1] / "configs" / "camera_1280x720.yaml")
    path = tmp_path_factory.mktemp("cam") / "camera_960x540.yaml"
    write_calibration(cam.scaled_to(960, 540), path)
    return path


def test_white_centre_ids_can_hold_a_marker() -> None:
    d = load_dictionary("DICT_4X4_50", None)
    ids = white_centre_ids(d)
    assert ids == [16, 45]
    for i in ids:
        assert marker_bits(d, i)[1:3, 1:3].all()


def test_design_covers_the_range_and_descends(small_camera: Path, tmp_path: Path) -> None:
    camera = load_calibration(small_camera)
    design = design_pad(SPEC, camera)
    sizes = [m.size_m for m in design.markers]
    assert sizes == sorted(sizes, reverse=True) and len(sizes) >= 2
    assert design.sheet_m <= SPEC.max_size_m
    assert [m.marker_id for m in design.markers][:-1] == [16, 45][: len(sizes) - 1]
    # Every altitude of the range has a usable marker in most of the worst-case envelope.
    for alt in (0.5, 1.0, 3.0, 8.0):
        assert usable_fraction(SPEC, camera, design.markers, alt, design.min_side_px) >= SPEC.min_coverage
    # Below the range the smallest marker is too small to help, and above it the largest is.
    assert usable_fraction(SPEC, camera, design.markers, 60.0, design.min_side_px) == 0.0
    out = tmp_path / "pad.toml"
    out.write_text(config_toml(design, small_camera, out))
    config = load_config(out)
    assert overlapping_pair(config.board.markers) is None
    assert {m.marker_id for m in config.board.markers} == {m.marker_id for m in design.markers}
    mid, side, acc, prec = expected_accuracy(design, camera, 2.0)
    assert mid in config.board.ids and side > design.min_side_px and 0 < acc < 0.05 and 0 < prec < acc
    check = check_descent(config, SPEC, frames=40, seed=3)
    # 38/40 at this resolution: two frames at the one hand-over (2.6-2.8 m, where the embedded
    # marker is 10-12 px) lose the outer marker too. bench_pads.py measures the full-size case.
    assert check.pose_fraction >= 0.95, check.worst_gap_alt_m
    assert all(2.0 < a < 3.5 for a in check.worst_gap_alt_m)


def test_infeasible_requests_say_why(small_camera: Path) -> None:
    camera = load_calibration(small_camera)
    with pytest.raises(DesignError, match="--max-size"):
        design_pad(replace(SPEC, max_size_m=0.2), camera)
    with pytest.raises(DesignError, match="narrow the range"):
        design_pad(replace(SPEC, altitude_min_m=0.05, altitude_max_m=60.0, max_size_m=20.0), camera)


def test_design_cli_writes_a_config_board_reads(
    small_camera: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "designed.toml"
    args = ["--camera", str(small_camera), "--altitude", "0.5:8", "--max-size", "1.0", "--out", str(out)]
    assert run_cli(monkeypatch, "design", [*args, "--check-frames", "1"]) == 0
    text = capsys.readouterr().out
    assert "expected accuracy" in text and f"wrote {out}" in text
    assert run_cli(monkeypatch, "board", ["--config", str(out), "--out", str(tmp_path / "pad.svg")]) == 0
    # The other commands take the designed config as it is.
    rec = tmp_path / "rec"
    synth = ["--config", str(out), "--out", str(rec), "--frames", "3", "--start-alt", "3", "--end-alt", "1"]
    assert run_cli(monkeypatch, "synth", synth) == 0
    assert run_cli(monkeypatch, "replay", ["--config", str(out), "--summary", str(rec)]) == 0
    assert run_cli(monkeypatch, "design", [*args[:2], "--altitude", "30:3", *args[4:]]) == 2
    assert run_cli(monkeypatch, "design", [*args[:4], "--max-size", "0.1", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "LOW < HIGH" in err and "--max-size" in err and "Traceback" not in err
