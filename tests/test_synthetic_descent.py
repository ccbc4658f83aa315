"""The core figures on synthetic descents the pipeline was not tuned on.

Different seeds, pads (nested and grid, two dictionaries) and cameras (the example pinhole
and a fisheye). Each descent is rendered into a real recording folder and read back through
the same source the CLI uses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from landing_target.camera.calibration import write_calibration
from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.config.model import Config
from landing_target.evaluate import summarize
from landing_target.model.camera import CameraModel, project_points
from landing_target.replay import replay
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.render import Appearance

ROOT = Path(__file__).resolve().parents[1]


def fisheye_config(tmp: Path) -> Config:
    cam = CameraModel(
        np.array([[520.0, 0, 401.2], [0, 519.0, 298.7], [0, 0, 1]]),
        np.array([0.03, -0.01, 0.002, -0.0004]),
        800,
        600,
        "fisheye",
    )
    write_calibration(cam, tmp / "fish.yaml")
    text = (ROOT / "configs" / "grid_pad.toml").read_text().replace('"camera_1280x720.yaml"', '"fish.yaml"')
    (tmp / "grid.toml").write_text(text)
    return load_config(tmp / "grid.toml")


def run_descent(config: Config, spec: DescentSpec, out: Path) -> tuple[list, dict]:  # type: ignore[type-arg]
    write_descent(config, spec, out, supersample=2)
    return list(replay(config, RecordingSource(out))), read_truth(out)


@pytest.mark.parametrize(
    ("which", "seed"),
    [("nested", 11), ("fisheye-grid", 5)],
)
def test_descent_recall_and_accuracy(tmp_path: Path, which: str, seed: int) -> None:
    if which == "nested":
        config = load_config(ROOT / "configs" / "nested_pad.toml")
        spec = DescentSpec(frames=24, seed=seed, look=Appearance(noise_sigma=3.0, blur_sigma_px=0.8))
    else:
        config = fisheye_config(tmp_path)
        spec = DescentSpec(start_alt_m=12.0, end_alt_m=1.2, frames=20, seed=seed,
                           look=Appearance(noise_sigma=3.0, blur_sigma_px=0.7))
    results, truth = run_descent(config, spec, tmp_path / "rec")
    s = summarize(results, truth, config.camera.model, config.board)
    assert s.eligible >= 12
    assert s.recall >= 0.98, s.lines()
    assert s.median_error_pct <= 0.05, s.lines()
    assert s.p95_error_pct <= 0.7, s.lines()
    assert s.false_ids == 0


def test_corners_match_the_rendered_truth_to_a_tenth_of_a_pixel(tmp_path: Path) -> None:
    """AprilTag-style regression: detected corners against the corners the renderer drew."""
    import cv2

    config = load_config(ROOT / "configs" / "nested_pad.toml")
    spec = DescentSpec(start_alt_m=6.0, end_alt_m=1.5, frames=6, seed=21,
                       look=Appearance(noise_sigma=1.0, blur_sigma_px=0.6, gradient=0.1))
    results, truth = run_descent(config, spec, tmp_path / "rec")
    errors = []
    for r in results:
        t = truth[r.frame_seq]
        rot, _ = cv2.Rodrigues(t.rvec)
        for d in r.detections:
            m = config.board.marker(d.marker_id)
            assert m is not None
            true_px = project_points(config.camera.model, m.corners_board_m() @ rot.T + t.tvec_m)
            errors.extend(np.linalg.norm(d.corners_px - true_px, axis=1))
    assert len(errors) >= 6 * 4 * 4
    assert float(np.median(errors)) < 0.1, np.median(errors)
    assert float(np.percentile(errors, 95)) < 0.3
