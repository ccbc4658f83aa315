"""Fuzz: configs and calibrations (issue 16, "keep it fixed").

Property: a mutated config or calibration is either refused with a ConfigError (one line naming
the file and key) or accepted, and an accepted one runs every test frame through the pipeline
without an exception ("a config that validates must run"). Bounded for CI: derandomized,
a fixed number of examples each. ``benchmarks/fuzz_campaign.py`` runs the same cases longer.
"""

from __future__ import annotations

import random
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from landing_target.config import load_config
from landing_target.config.opencv_ranges import OPENCV_PARAM_RANGES, REFUSED
from landing_target.errors import ConfigError
from landing_target.service.selfcheck import check_pipeline
from tests import fuzz_cases as fc

FUZZ = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _check(tmp_path: Path, seed: int, make: object, check: object) -> None:
    """One case from a seed (the seed, not hypothesis's own draws, makes the case: the
    benchmark replays the same seeds)."""
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    outcome = check(make(random.Random(seed), folder))  # type: ignore[operator]
    assert not outcome.defect, f"seed {seed}: {outcome.detail}"


@FUZZ
@given(st.integers(0, 2**32 - 1))
def test_fuzz_configs(tmp_path: Path, seed: int) -> None:
    _check(tmp_path, seed, fc.config_case, fc.check_config)


@FUZZ
@given(st.integers(0, 2**32 - 1))
def test_fuzz_opencv_parameters_that_validate_run(tmp_path: Path, seed: int) -> None:
    _check(tmp_path, seed, fc.opencv_case, fc.check_config)


@FUZZ
@given(st.integers(0, 2**32 - 1))
def test_fuzz_calibrations(tmp_path: Path, seed: int) -> None:
    _check(tmp_path, seed, fc.calibration_case, fc.check_calibration)


# -- the cases the issue names, each one explicit -----------------------------------------------
def _config_with(tmp_path: Path, extra: str, calib: str | None = None) -> Path:
    text = fc.BASE_CONFIG.read_text(encoding="utf-8").replace(
        'calibration = "camera_640x360.yaml"', f'calibration = "{calib or fc.BASE_CALIBRATION}"'
    )
    path = tmp_path / "config.toml"
    path.write_text(text + "\n" + extra, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "key, value",
    [("adaptiveThreshWinSizeMin", "2"), ("adaptiveThreshWinSizeMax", "10000000"), ("markerBorderBits", "0"),
     ("cornerRefinementWinSize", "0"), ("perspectiveRemovePixelPerCell", "0"), ("polygonalApproxAccuracyRate", "0.0"),
     ("minSideLengthCanonicalImg", "0"), ("errorCorrectionRate", "-1.0"), ("cornerRefinementMethod", "7"),
     ("aprilTagMaxNmaxima", "0"), ("cornerRefinementMaxIterations", "0"), ("minMarkerPerimeterRate", "0.0")],
)
def test_out_of_range_opencv_values_are_refused_naming_the_key(tmp_path: Path, key: str, value: str) -> None:
    # Before: accepted (type-checked only), then cv2.error on every frame, or a hang.
    with pytest.raises(ConfigError) as info:
        load_config(_config_with(tmp_path, f"[detector.opencv]\n{key} = {value}\n"))
    assert info.value.key == f"detector.opencv.{key}" and str(info.value).count("\n") == 0


def test_every_opencv_field_has_a_range_and_both_ends_run() -> None:
    """The table covers every DetectorParameters field; the detector runs at both ends of each."""
    from landing_target.types import Frame

    fields = set(fc.OPENCV_FIELDS)
    assert fields == set(OPENCV_PARAM_RANGES) | set(REFUSED), fields ^ (set(OPENCV_PARAM_RANGES) | set(REFUSED))
    base = load_config(fc.BASE_CONFIG)
    image = fc.sample_frames()[0]
    for name, spec in OPENCV_PARAM_RANGES.items():
        ends: list[float | int | bool]
        if spec.kind == "bool":
            ends = [True, False]
        else:
            lo = spec.lo + (1e-6 if spec.lo_open else 0.0)
            ends = [int(lo), int(spec.hi)] if spec.kind == "int" else [lo, spec.hi]
        for value in ends:
            config = replace(base, detector=replace(base.detector, opencv_params=((name, value),)))
            from landing_target.pipeline import Pipeline

            pipe = Pipeline(config)
            pipe.process(Frame(image, 0, 0))
            pipe.process(Frame(image, 33_000_000, 1))


@pytest.mark.parametrize(
    "edit, key",
    [(("532.5,", "1e-300,"), "camera_matrix"), (("320.4,", "1e300,"), "camera_matrix"),
     (("[ 0.12, -0.25", "[ 1e30, -0.25"), "distortion_coefficients"),
     (("image_width: 640", "image_width: .nan"), "image_width"),
     (("image_width: 640", "image_width: .inf"), "image_width"),
     (("image_width: 640", "image_width: abc"), "image_width"), (("rows: 3", "rows: 2"), "camera_matrix"),
     (("dt: d", "dt: q"), "camera_matrix"), (("image_width: 640", "\timage_width: 640"), "")],
)
def test_degenerate_calibrations_are_config_errors_naming_the_key(
    tmp_path: Path, edit: tuple[str, str], key: str
) -> None:
    text = fc.BASE_CALIBRATION.read_text(encoding="utf-8")
    assert edit[0] in text, edit
    path = tmp_path / "calib.yaml"
    path.write_text(text.replace(edit[0], edit[1], 1), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        from landing_target.camera.calibration import load_calibration

        load_calibration(path)
    assert info.value.key == key and info.value.file == str(path) and "\n" not in str(info.value)


def test_a_marker_centre_of_1e300_is_refused(tmp_path: Path) -> None:
    text = _config_with(tmp_path, "").read_text(encoding="utf-8")
    text = text.replace("center_m = [0.0, 0.0]", "center_m = [1e300, 0.0]", 1)
    (tmp_path / "config.toml").write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"board\.markers\[0\]\.center_m"):
        load_config(tmp_path / "config.toml")


@pytest.mark.parametrize("name", ["GridBoard", "__doc__", "CharucoBoard", "Dictionary"])
def test_dictionary_names_that_are_other_attributes_are_refused_with_the_list(tmp_path: Path, name: str) -> None:
    text = _config_with(tmp_path, "").read_text(encoding="utf-8").replace('"DICT_4X4_50"', f'"{name}"')
    (tmp_path / "config.toml").write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match="DICT_4X4_50") as info:
        load_config(tmp_path / "config.toml")
    assert info.value.key == "board.dictionary"


@pytest.mark.parametrize("content", ["tab", "truncated", "nonutf8", "deep", "devnull", "directory"])
def test_bad_dictionary_files_are_config_errors(tmp_path: Path, content: str) -> None:
    import cv2

    good = tmp_path / "good.yml"
    fs = cv2.FileStorage(str(good), cv2.FILE_STORAGE_WRITE)
    cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50).writeDictionary(fs)
    fs.release()
    text = good.read_text(encoding="utf-8")
    target = tmp_path / "dict.yml"
    if content == "tab":
        target.write_text(text.replace("nmarkers", "\tnmarkers"), encoding="utf-8")
    elif content == "truncated":
        target.write_text(text[: len(text) // 2], encoding="utf-8")
    elif content == "nonutf8":
        target.write_bytes(text.encode().replace(b"nmarkers", b"nmark\xff\xfeers"))
    elif content == "deep":
        target.write_text("a: " + "[" * 3000 + "]" * 3000 + "\n", encoding="utf-8")
    elif content == "devnull":
        target = Path("/dev/null")
    else:
        target = tmp_path
    cfg = _config_with(tmp_path, "").read_text(encoding="utf-8").replace(
        'dictionary = "DICT_4X4_50"', f'dictionary_file = "{target}"'
    )
    (tmp_path / "config.toml").write_text(cfg, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "config.toml")
    assert str(target) in str(info.value) and "\n" not in str(info.value)


def test_the_start_up_check_catches_a_config_that_fails_on_every_frame() -> None:
    """What validation cannot see, the daemon's start-up frame does (exit 2 before READY)."""
    base = load_config(fc.BASE_CONFIG)
    bad = replace(base, detector=replace(base.detector, opencv_params=(("markerBorderBits", 0),)))
    with pytest.raises(ConfigError, match="test frame"):
        check_pipeline(bad)
    assert "board found in 2 of 2" in check_pipeline(base)


# -- the daemon and the CLI, as a user runs them --------------------------------------------------
def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "landing_target", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=fc.ROOT)  # fmt: skip


def test_the_daemon_refuses_an_out_of_range_value_with_one_line_and_exit_2(tmp_path: Path) -> None:
    cfg = _config_with(tmp_path, '[mavlink]\nurl = "udpout:127.0.0.1:9"\n[detector.opencv]\nmarkerBorderBits = 0\n')
    p = _cli("run", "--config", str(cfg), timeout=30)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "detector.opencv.markerBorderBits" in lines[0] and str(cfg) in lines[0], p.stderr


@pytest.mark.parametrize("what", ["deep_toml", "big_int", "dev_zero", "fifo", "nul_path", "directory"])
def test_hostile_config_files_are_one_line_and_exit_2(tmp_path: Path, what: str) -> None:
    import os

    path = tmp_path / "config.toml"
    if what == "deep_toml":
        path.write_text("a = " + "[" * 1000 + "]" * 1000 + "\n", encoding="utf-8")
    elif what == "big_int":
        path.write_text("a = " + "7" * 5000 + "\n", encoding="utf-8")
    elif what == "dev_zero":
        path = Path("/dev/zero")
    elif what == "fifo":
        os.mkfifo(path)
    elif what == "nul_path":
        path = _config_with(tmp_path, "")
        path.write_text(path.read_text(encoding="utf-8").replace(str(fc.BASE_CALIBRATION), "calib\\u0000.yaml"),
                        encoding="utf-8")  # fmt: skip
    else:
        path = tmp_path
    p = _cli("replay", str(fc.ROOT / "sitl"), "--config", str(path), timeout=30)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
