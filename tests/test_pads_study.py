"""The marker study on small rendered frames: its measurements and the published trends."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from pads_helpers import run_cli

from landing_target.model.board import BoardSpec, MarkerSpec, overlapping_pair
from landing_target.pads.study import (
    StudyCase,
    StudySettings,
    compare_with_published,
    fit_power_law,
    grid_board,
    layout_markers,
    run_study,
    write_plots,
)

SMALL = StudySettings(width_px=640, height_px=480, focal_px=560.0, distance_m=2.0, poses=2, repeats=3)


def _layout_cases(settings: StudySettings, small_px: float) -> list[StudyCase]:
    s = settings.size_m(small_px)
    sizes = [s] + [2 * s] * 4
    grid, nested = layout_markers(sizes)
    out = []
    for series, centres in (("grid", grid), ("nested", nested)):
        markers = tuple(MarkerSpec(i, c, z) for i, (c, z) in enumerate(zip(centres, sizes, strict=True)))
        out.append(StudyCase("layout", series, 5, BoardSpec(settings.dictionary, None, markers, "markers")))
    return out


@pytest.fixture(scope="module")
def small_study() -> object:
    d = SMALL.dictionary
    cases = [
        StudyCase("number", "grid", 1, grid_board(1, SMALL.size_m(50), d)),
        StudyCase("number", "grid", 5, grid_board(5, SMALL.size_m(50), d)),
        StudyCase("size", "single", 40, grid_board(1, SMALL.size_m(40), d)),
        StudyCase("size", "single", 200, grid_board(1, SMALL.size_m(200), d)),
        *_layout_cases(SMALL, 30),
    ]
    return run_study(SMALL, cases)


def test_layouts_never_overlap_and_nested_is_compact() -> None:
    for sizes in ([1.0], [1.0] + [2.0] * 4 + [4.0] * 4, [1.0] + [2.0] * 4, [0.5] + [1.0] * 4 + [1.0] * 4):
        grid, nested = layout_markers(sizes)
        for centres in (grid, nested):
            markers = tuple(MarkerSpec(i, c, s) for i, (c, s) in enumerate(zip(centres, sizes, strict=True)))
            assert overlapping_pair(markers) is None, (sizes, centres)
            # Not even touching: every pair keeps a fifth of the smaller side clear.
            for i, a in enumerate(markers):
                for b in markers[i + 1 :]:
                    gap = max(abs(a.center_m[0] - b.center_m[0]), abs(a.center_m[1] - b.center_m[1]))
                    assert gap - (a.size_m + b.size_m) / 2 >= 0.2 * min(a.size_m, b.size_m) - 1e-9
        if len(sizes) > 1 and sizes[-1] > sizes[1]:
            extent = [
                max(max(abs(c[0]), abs(c[1])) + s / 2 for c, s in zip(cs, sizes, strict=True)) for cs in (grid, nested)
            ]
            assert extent[1] < extent[0]


def test_study_measures_and_reproduces_trends(small_study: object, tmp_path: Path) -> None:
    result = small_study
    for case in result.cases:  # type: ignore[attr-defined]
        assert case.with_pose == case.frames == SMALL.poses * SMALL.repeats, case
        assert case.time_ms > 0 and case.side_px > 0
    size = {r.x: r for r in result.experiment("size")}  # type: ignore[attr-defined]
    number = {r.x: r for r in result.experiment("number")}  # type: ignore[attr-defined]
    # 5x the side: the noise-driven spread shrinks by well over 2x; so does the error.
    assert size[200].precision_rel < 0.5 * size[40].precision_rel
    assert size[200].accuracy_rel < size[40].accuracy_rel
    assert number[5].precision_rel < number[1].precision_rel
    assert number[5].markers_used == 5
    assert abs(size[200].side_px - 200) < 15 and abs(size[40].side_px - 40) < 5
    trends = {t.claim: t for t in compare_with_published(result)}  # type: ignore[arg-type]
    assert trends["precision improves with marker size"].agrees
    assert "layout matters little at equal number and size (5 markers)" in trends
    paths = write_plots(result, tmp_path)  # type: ignore[arg-type]
    assert [p.name for p in paths] == ["study_number.png", "study_size.png", "study_layout.png"]
    img = cv2.imread(str(paths[1]))
    assert img is not None and img.shape[0] > 600 and (img < 128).any()


def test_power_law_fit() -> None:
    xs = [100.0, 200.0, 400.0, 800.0]
    a, b = fit_power_law(xs, [3.0 * x**-1.5 for x in xs])
    assert a == pytest.approx(3.0) and b == pytest.approx(-1.5)
    with pytest.raises(ValueError):
        fit_power_law([1.0], [1.0])


def test_study_cli_bad_arguments(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert run_cli(monkeypatch, "study", ["--experiments", "colour", "--out", str(tmp_path)]) == 2
    assert run_cli(monkeypatch, "study", ["--poses", "0", "--out", str(tmp_path)]) == 2


def test_study_json_round_trip(small_study: object, tmp_path: Path) -> None:
    data = json.loads(json.dumps(small_study.to_dict()))  # type: ignore[attr-defined]
    assert data["settings"]["width_px"] == 640
    assert {c["experiment"] for c in data["cases"]} == {"number", "size", "layout"}
    assert np.isfinite([c["accuracy_rel"] for c in data["cases"]]).all()
