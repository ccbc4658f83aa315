"""Calibration files: OpenCV FileStorage YAML/JSON, ROS camera_info, fisheye, and errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from landing_target.camera.calibration import load_calibration, write_calibration
from landing_target.errors import ConfigError
from landing_target.model.camera import CameraModel, project_points, undistort_to_normalized

ROS = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [600.0, 0.0, 320.0, 0.0, 601.0, 240.0, 0.0, 0.0, 1.0]
distortion_model: {model}
distortion_coefficients:
  rows: 1
  cols: {n}
  data: [{d}]
"""


def test_every_corpus_calibration_loads(corpus: Path) -> None:
    files = sorted((corpus / "calib").glob("*.yml"))
    assert len(files) >= 10
    for f in files:
        m = load_calibration(f)
        assert m.fx > 100 and m.fy > 100
        assert m.dist_coeffs.size in (4, 5, 8, 12, 14)
    tut = load_calibration(corpus / "calib" / "ocv_tutorial_camera_params.yml")
    assert tut.width_px == 0  # the file gives no size: the size check is skipped, not guessed
    assert tut.fx == pytest.approx(628.158)


def test_ros_camera_info_plumb_bob_and_equidistant(tmp_path: Path) -> None:
    p = tmp_path / "ros.yaml"
    p.write_text(ROS.format(model="plumb_bob", n=5, d="0.1, -0.2, 0.001, 0.002, 0.0"))
    m = load_calibration(p)
    assert (m.width_px, m.height_px, m.lens) == (640, 480, "pinhole")
    assert m.fy == 601.0 and m.dist_coeffs.tolist() == [0.1, -0.2, 0.001, 0.002, 0.0]
    p.write_text(ROS.format(model="equidistant", n=4, d="0.01, -0.002, 0.0003, 0.0"))
    f = load_calibration(p)
    assert f.lens == "fisheye" and f.dist_coeffs.size == 4


def test_round_trip_yaml_and_json(tmp_path: Path) -> None:
    m = CameraModel(np.array([[900.0, 0, 640], [0, 905.0, 360], [0, 0, 1]]), np.array([0.1, -0.05, 0, 0, 0.01]),
                    1280, 720)
    for name in ("c.yaml", "c.json"):
        write_calibration(m, tmp_path / name)
        back = load_calibration(tmp_path / name)
        assert np.allclose(back.camera_matrix, m.camera_matrix)
        assert np.allclose(back.dist_coeffs, m.dist_coeffs)
        assert (back.width_px, back.height_px) == (1280, 720)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("image_width: 640\n", "camera_matrix"),
        (ROS.format(model="plumb_bob", n=3, d="0.1, 0.2, 0.3"), "distortion_coefficients"),
        (ROS.format(model="wobbly", n=5, d="0, 0, 0, 0, 0"), "distortion_model"),
        (ROS.format(model="equidistant", n=5, d="0, 0, 0, 0, 0"), "distortion_coefficients"),
    ],
)
def test_bad_calibrations_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_calibration(p)
    assert key in str(info.value) and str(p) in str(info.value)


@pytest.mark.parametrize("lens", ["pinhole", "fisheye"])
def test_undistort_inverts_projection(lens: str) -> None:
    k = np.array([[800.0, 0, 640], [0, 800.0, 360], [0, 0, 1]])
    d = np.array([0.05, -0.01, 0.002, -0.0005]) if lens == "fisheye" else np.array([0.2, -0.3, 0.001, 0.001, 0.1])
    m = CameraModel(k, d, 1280, 720, lens)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.7, 0.7, 200), rng.uniform(-0.4, 0.4, 200), np.ones(200)])
    px = project_points(m, pts)
    back = undistort_to_normalized(m, px)
    assert np.abs(back - pts[:, :2]).max() < 1e-7


def test_scaled_intrinsics_keep_pixel_centres() -> None:
    k = np.array([[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]])
    m = CameraModel(k, np.zeros(5), 1280, 720).scaled_to(640, 360)
    # The optical centre at the image centre stays at the image centre.
    assert m.cx == pytest.approx(319.5) and m.cy == pytest.approx(179.5) and m.fx == pytest.approx(500.0)
