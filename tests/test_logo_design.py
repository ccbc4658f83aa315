"""``design --logo``: a logo + markers pad for an altitude range that loads, and whose logo is
found at the top of the range and whose markers give the pose at the bottom (rendered)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pads_helpers import run_cli

from landing_target.camera.calibration import load_calibration, write_calibration
from landing_target.config import load_config
from landing_target.pads.design import DesignError, DesignSpec
from landing_target.pads.design_logo import LOGO_MIN_SIDE_PX, design_logo_pad
from landing_target.pipeline import Pipeline
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import Frame

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
H_PNG = CONFIGS / "h_pad.png"


@pytest.fixture(scope="module")
def small_camera(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # The shipped camera at 3/4 resolution (the same lens, cheaper to render); not the camera
    # the logo detector's thresholds were set on.
    cam = load_calibration(CONFIGS / "camera_1280x720.yaml")
    path = tmp_path_factory.mktemp("cam") / "camera_960x540.yaml"
    write_calibration(cam.scaled_to(960, 540), path)
    return path


def _look_down(height_m: float, offset_m: tuple[float, float], yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    cz, sz = math.cos(yaw_rad), math.sin(yaw_rad)
    r = np.diag([1.0, -1.0, -1.0]) @ np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]]).T
    t = -r @ np.array([offset_m[0], offset_m[1], height_m])
    rvec, _ = cv2.Rodrigues(r)
    return rvec.reshape(3), t


def test_design_logo_cli_pad_is_found_at_the_top_and_read_at_the_bottom(
    small_camera: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "logo_pad.toml"
    args = ["--camera", str(small_camera), "--altitude", "0.5:25", "--max-size", "1.6", "--out", str(out)]
    assert run_cli(monkeypatch, "design", [*args, "--logo", str(H_PNG), "--check-frames", "0"]) == 0
    text = capsys.readouterr().out
    assert "logo h_pad.png" in text and f"wrote {out}" in text
    cfg = load_config(out)  # the markers' quiet zones on the logo were accepted by the loader
    logo = cfg.board.logo
    assert logo is not None and logo.symmetry == 2
    cam = cfg.camera.model
    # Sized for the top of the range: at 25 m straight down its square keeps the pixels the
    # detector is counted on for (the envelope's tilt and offset ask a little more).
    assert cam.fx * logo.size_m / 25.0 >= LOGO_MIN_SIDE_PX
    lo, hi, _, _ = cfg.board.extent_m()
    assert hi - lo <= 1.6 + 1e-9
    on_logo = [m for m in cfg.board.markers if max(abs(m.center_m[0]), abs(m.center_m[1])) < logo.size_m / 2]
    assert on_logo, "the nested markers sit on the logo"

    pipe = Pipeline(cfg)
    renderer = BoardRenderer(cam, cfg.board, supersample=2)
    rng = np.random.default_rng(3)
    for i, (height, offset, by_logo) in enumerate(
        [(25.0, (1.0, -0.6), True), (0.8, (0.03, 0.02), False), (3.0, (0.1, -0.1), False)]
    ):
        rvec, tvec = _look_down(height, offset, 0.4)
        pipe.reset()
        res = pipe.process(Frame(renderer.render(rvec, tvec, Appearance(), rng), i, i))
        assert res.pose is not None, (height, res.rejected_reason)
        err = float(np.linalg.norm(res.pose.tvec_m - tvec))
        assert err < 0.02 * float(np.linalg.norm(tvec)), (height, err)
        if by_logo:  # a corner marker may be read too on a clean render; the logo is in the fit
            assert res.logo is not None and "logo" in res.pose.method
        else:
            assert set(res.board_marker_ids) & {m.marker_id for m in on_logo}


def test_design_logo_refusals_say_why(
    small_camera: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    cam = load_calibration(small_camera)
    with pytest.raises(DesignError, match="--max-size"):
        design_logo_pad(DesignSpec(0.5, 60.0, 1.0), cam, H_PNG)
    not_png = tmp_path / "logo.png"
    not_png.write_text("not an image")
    out = tmp_path / "x.toml"
    args = ["--camera", str(small_camera), "--altitude", "0.5:25", "--max-size", "1.6", "--out", str(out)]
    assert run_cli(monkeypatch, "design", [*args, "--logo", str(not_png)]) == 2
    assert run_cli(monkeypatch, "design", [*args, "--logo", str(tmp_path / "missing.png")]) == 2
    err = capsys.readouterr().err
    assert "not a PNG file" in err and "missing.png" in err and "Traceback" not in err
    assert not out.exists()
