"""ChArUco calibration on frames rendered through a known, distorted camera."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from pads_helpers import run_cli

from landing_target.camera.calibration import load_calibration
from landing_target.clock import SystemClock
from landing_target.errors import ConfigError
from landing_target.model.camera import CameraModel
from landing_target.pads.calibrate import CalibrationSession, CharucoView, reprojection_rms_px
from landing_target.pads.charuco import make_board, parse_charuco
from landing_target.synth.charuco import CharucoRenderer, view_poses
from landing_target.types import ImageU8

SPEC = "charuco:9x6:30:22:DICT_5X5_100"
TRUE = CameraModel(
    np.array([[620.0, 0.0, 322.5], [0.0, 618.0, 236.8], [0.0, 0.0, 1.0]]),
    np.array([-0.18, 0.06, 0.0008, -0.0005, -0.01]),
    640,
    480,
)
N_FIT, N_HELD = 20, 6


@pytest.fixture(scope="module")
def frames() -> tuple[CharucoRenderer, list[ImageU8]]:
    board = make_board(parse_charuco(SPEC))
    renderer = CharucoRenderer(TRUE, board, supersample=2)
    rng = np.random.default_rng(7)
    poses = view_poses(TRUE, board, N_FIT + N_HELD, seed=3)
    return renderer, [renderer.render(r, t, rng) for r, t in poses]


def test_recovers_the_true_camera(frames: tuple[CharucoRenderer, list[ImageU8]]) -> None:
    _, images = frames
    session = CalibrationSession(parse_charuco(SPEC))
    for i, img in enumerate(images[:N_FIT]):
        assert session.offer(img, f"v{i}").accepted
    result = session.calibrate()
    m = result.model
    assert abs(m.fx / TRUE.fx - 1) < 0.005 and abs(m.fy / TRUE.fy - 1) < 0.005
    assert abs(m.cx - TRUE.cx) < 1.0 and abs(m.cy - TRUE.cy) < 1.0
    assert result.rms_px < 0.3 and len(result.per_view_rms_px) == N_FIT
    held = []
    for i, img in enumerate(images[N_FIT:]):
        found = session.detect(img)
        assert found is not None
        held.append(CharucoView(f"h{i}", found[0], found[1], 0.0))
    assert reprojection_rms_px(session.board, m, held) < 0.3
    # Distortion matters: the same held-out views through an undistorted model are far off.
    flat = CameraModel(m.camera_matrix, np.zeros(5), 640, 480)
    assert reprojection_rms_px(session.board, flat, held) > 0.6
    assert result.coverage.complete, result.coverage.summary()


def test_rejects_blurred_duplicate_and_sparse_views(frames: tuple[CharucoRenderer, list[ImageU8]]) -> None:
    renderer, images = frames
    session = CalibrationSession(parse_charuco(SPEC))
    assert session.offer(images[0], "a").accepted
    dup = session.offer(images[0], "again")
    assert not dup.accepted and dup.reason.startswith("duplicate of a")
    # The same view moved by a few pixels is still a duplicate; a new view is not.
    shifted = np.roll(images[0], 3, axis=1)
    assert not session.offer(shifted, "shifted").accepted
    assert session.offer(images[1], "b").accepted
    rng = np.random.default_rng(1)
    pose = view_poses(TRUE, renderer.board, 5, seed=11)[4]
    blurred = renderer.render(*pose, rng, blur_sigma_px=1.7)
    offer = session.offer(blurred, "blurred")
    assert not offer.accepted and offer.reason.startswith("blurred"), offer
    sharp = renderer.render(*pose, rng, blur_sigma_px=0.5)
    assert session.offer(sharp, "sharp").accepted
    assert not session.offer(np.full((480, 640), 128, np.uint8), "blank").accepted
    assert not session.offer(np.zeros((240, 320), np.uint8), "small").accepted
    assert session.rejected["duplicate"] == 2 and session.rejected["blurred"] == 1


def test_coverage_names_what_is_missing(frames: tuple[CharucoRenderer, list[ImageU8]]) -> None:
    renderer, _ = frames
    rng = np.random.default_rng(2)
    session = CalibrationSession(parse_charuco(SPEC))
    # Frontal views near the centre only: the corners and every tilt are missing.
    for i, dz in enumerate((0.55, 0.6, 0.65)):
        t = np.array([-0.14 + 0.01 * i, -0.1, dz])
        session.offer(renderer.render(np.zeros(3), t, rng), f"c{i}")
    cov = session.coverage(TRUE)
    assert "top-left" in cov.missing_regions and "bottom-right" in cov.missing_regions
    assert "centre" not in cov.missing_regions
    assert set(cov.missing_tilts) == {"tilted left", "tilted right", "tilted up", "tilted down"}
    assert not cov.complete and "regions needing views" in cov.summary()


def test_calibrate_cli_from_an_image_folder(
    tmp_path: Path,
    frames: tuple[CharucoRenderer, list[ImageU8]],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, images = frames
    folder = tmp_path / "views"
    folder.mkdir()
    for i, img in enumerate(images):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), img)
    out = tmp_path / "calib.yaml"
    code = run_cli(monkeypatch, "calibrate", ["--board", SPEC, "--source", str(folder), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    m = load_calibration(out)
    assert (m.width_px, m.height_px) == (640, 480)
    assert abs(m.fx / TRUE.fx - 1) < 0.005 and abs(m.cx - TRUE.cx) < 1.0
    assert "held-out views (5): reprojection RMS" in text and "RMS reprojection error" in text
    held = float(text.split("held-out views (5): reprojection RMS ")[1].split()[0])
    assert held < 0.3
    assert (
        run_cli(monkeypatch, "calibrate", ["--board", SPEC, "--source", str(tmp_path / "nope"), "--out", str(out)]) == 3
    )
    assert (
        run_cli(monkeypatch, "calibrate", ["--board", "charuco:7x5", "--source", str(folder), "--out", str(out)]) == 2
    )


def test_calibrate_opens_a_camera_through_the_live_sources(
    tmp_path: Path, frames: tuple[CharucoRenderer, list[ImageU8]]
) -> None:
    """The live path: a camera kind in the registry (here frames played by the recorded live
    source, paced as a camera, one of them corrupt) is read frame by frame, corrupt frames skipped."""
    from landing_target.camera.live import DRIVERS, SourceDriver, SourceOptions, SourceSpec
    from landing_target.camera.live.recorded import RecordedLiveSource
    from landing_target.pads.calibrate import calibration_frames, is_live

    _, images = frames
    folder = tmp_path / "cam"
    folder.mkdir()
    for i, img in enumerate(images[:N_FIT]):
        cv2.imwrite(str(folder / f"f{i:02d}.png"), img)
    (folder / "f05.png").write_bytes((folder / "f05.png").read_bytes()[:100])  # a corrupt frame
    opened: list[SourceOptions] = []

    def open_(spec: SourceSpec, options: SourceOptions, clock: object, sleep: object) -> RecordedLiveSource:
        opened.append(options)
        return RecordedLiveSource(folder, 400.0, False, SystemClock())

    cam = SourceDriver("testcam", lambda t, d: t if t == "testcam" else None, lambda *a: None, lambda *a: None, open_)
    drivers = (cam, *DRIVERS)
    assert is_live("testcam", drivers) and is_live("/dev/video0") and not is_live(str(folder))
    options = SourceOptions(640, 480, 400.0)
    got = list(calibration_frames("testcam", every=1, duration_s=10.0, options=options, drivers=drivers))
    assert opened == [options]
    assert len(got) == N_FIT - 1 and got[0][0] == "frame1", "the corrupt frame is skipped"
    session = CalibrationSession(parse_charuco(SPEC))
    for name, img in got:
        session.offer(img, name)
    m = session.calibrate().model
    assert abs(m.fx / TRUE.fx - 1) < 0.01 and abs(m.cx - TRUE.cx) < 1.5


def test_calibrate_cli_names_a_camera_that_is_not_there(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "calib.yaml"
    args = ["--board", SPEC, "--source", str(tmp_path / "video9"), "--out", str(out)]
    assert run_cli(monkeypatch, "calibrate", args) == 3  # a path that is not there: an input error
    args = ["--board", SPEC, "--source", "/dev/video97", "--out", str(out)]
    assert run_cli(monkeypatch, "calibrate", args) == 3
    assert "/dev/video97: cannot open the camera" in capsys.readouterr().err
    assert not out.exists()


def test_bad_specs_name_the_problem() -> None:
    for bad, words in [
        ("charuco:7x5:40:30", "not a ChArUco spec"),
        ("charuco:2x5:40:30:DICT_5X5_100", "3 to 64 squares"),
        ("charuco:7x5:40:30:DICT_NOPE", "not a predefined dictionary"),
        ("charuco:20x20:40:30:DICT_4X4_50", "200 markers needed"),
    ]:
        with pytest.raises(ConfigError, match=words):
            parse_charuco(bad)
