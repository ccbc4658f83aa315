"""Config validation: every error names the file, the key, the bad value and what is allowed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from landing_target.config import load_config
from landing_target.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CALIB = (ROOT / "configs" / "camera_1280x720.yaml").read_text()

GOOD = """
[camera]
calibration = "cam.yaml"
[board]
dictionary = "DICT_4X4_50"
[[board.markers]]
id = 3
center_m = [0.0, 0.0]
size_m = 0.2
"""


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "cam.yaml").write_text(CALIB)
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_good_config_loads_with_paths_relative_to_the_file(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, GOOD))
    assert cfg.camera.calibration_file == (tmp_path / "cam.yaml").resolve()
    assert cfg.camera.model.width_px == 1280
    assert cfg.board.ids == {3}
    assert cfg.detector.backend == "opencv"
    assert cfg.detector.track_corners
    assert not load_config(write(tmp_path, GOOD + "[detector]\ntrack_corners = false\n")).detector.track_corners
    assert cfg.board.marker(3) is not None and cfg.board.marker(3).size_m == 0.2  # type: ignore[union-attr]


def test_grid_board_ids_and_layout(tmp_path: Path) -> None:
    text = GOOD.split("[[board.markers]]")[0] + (
        "[board.grid]\nmarkers_x = 3\nmarkers_y = 2\nmarker_size_m = 0.1\ngap_m = 0.02\nfirst_id = 10\n"
    )
    cfg = load_config(write(tmp_path, text))
    ids = [m.marker_id for m in cfg.board.markers]
    assert ids == [10, 11, 12, 13, 14, 15]
    top_left = cfg.board.markers[0]
    # Row 0 is the top (+y), ids increase to the right (+x), centred on the landing point.
    assert top_left.center_m == pytest.approx((-0.12, 0.06))
    assert cfg.board.extent_m() == pytest.approx((-0.17, 0.17, -0.11, 0.11))


@pytest.mark.parametrize(
    ("edit", "key", "fragment"),
    [
        (("size_m = 0.2", "size_m = -1"), "board.markers[0].size_m", "out of range"),
        (("size_m = 0.2", 'size_m = "big"'), "board.markers[0].size_m", "expected a number"),
        (("id = 3", "id = 50"), "board.markers[0].id", "out of range"),
        (('"DICT_4X4_50"', '"DICT_9X9"'), "board.dictionary", "not a predefined dictionary"),
        (('"cam.yaml"', '"missing.yaml"'), "camera.calibration", "not found"),
        (("[board]", "[board]\ncolour = 1"), "board.colour", "unknown key"),
        (("[board]", "[detector]\nbackend = \"cuda\"\n[board]"), "detector.backend", "not one of"),
        (("[board]", "[pose]\nmax_reproj_rms_px = 0\n[board]"), "pose.max_reproj_rms_px", "must be > 0"),
        (("[board]", "[camera.mount]\noffset_frd_m = [0, 0]\n[board]"), "camera.mount.offset_frd_m", "3 finite"),
        (("[board]", "[detector]\ntrack_corners = 1\n[board]"), "detector.track_corners", "expected"),
        (("[board]", "[detector]\nmax_refine_shift_px = 0.1\n[board]"), "detector.max_refine_shift_px", "out of range"),
    ],
)
def test_bad_values_name_file_key_and_value(tmp_path: Path, edit: tuple[str, str], key: str, fragment: str) -> None:
    path = write(tmp_path, GOOD.replace(*edit, 1))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert str(path.resolve()) in msg or str(path) in msg
    assert key in msg
    assert fragment in msg


def test_duplicate_and_overlapping_markers_are_rejected(tmp_path: Path) -> None:
    dup = GOOD + "[[board.markers]]\nid = 3\ncenter_m = [1.0, 0.0]\nsize_m = 0.2\n"
    with pytest.raises(ConfigError, match="appears twice"):
        load_config(write(tmp_path, dup))
    overlap = GOOD + "[[board.markers]]\nid = 4\ncenter_m = [0.15, 0.0]\nsize_m = 0.2\n"
    with pytest.raises(ConfigError, match="overlap"):
        load_config(write(tmp_path, overlap))
    nested = GOOD + "[[board.markers]]\nid = 4\ncenter_m = [0.05, 0.05]\nsize_m = 0.05\n"
    assert load_config(write(tmp_path, nested)).board.ids == {3, 4}


def test_not_toml_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(tmp_path, "[camera\n"))


def test_cli_prints_one_line_and_exits_2(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("size_m = 0.2", "size_m = 0"))
    proc = subprocess.run(
        [sys.executable, "-m", "landing_target", "replay", str(tmp_path), "--config", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "board.markers[0].size_m" in lines[0] and "Traceback" not in proc.stderr


def test_cli_unreadable_input_exits_3(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD)
    proc = subprocess.run(
        [sys.executable, "-m", "landing_target", "replay", str(tmp_path / "nope.avi"), "--config", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 3
    assert len(proc.stderr.strip().splitlines()) == 1 and "nope.avi" in proc.stderr


def test_custom_dictionary_file_board(tmp_path: Path, corpus: Path) -> None:
    custom = corpus / "dicts" / "ocv_tutorial_dict.yml"
    text = GOOD.replace('dictionary = "DICT_4X4_50"', f'dictionary_file = "{custom}"')
    cfg = load_config(write(tmp_path, text))
    assert cfg.board.dictionary_file is not None and cfg.board.ids == {3}
    bad = GOOD.replace('dictionary = "DICT_4X4_50"', 'dictionary_file = "cam.yaml"')
    with pytest.raises(ConfigError, match="not a dictionary file"):
        load_config(write(tmp_path, bad))
