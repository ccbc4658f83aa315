"""Logo pads (issue 17): the [board.logo] contract, the logo detector, the pose with and without
markers, and no false detections on real photos, real video frames or scenes without the logo."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.config.load import load_config
from landing_target.config.model import Config
from landing_target.errors import ConfigError
from landing_target.model.logo import artwork_symmetry, draw_h_artwork
from landing_target.pipeline import Pipeline
from landing_target.synth.effects import PRESETS
from landing_target.synth.realcam import EffectsCamera
from landing_target.synth.render import Appearance, BoardRenderer
from landing_target.types import Frame
from landing_target.vision.logo_detect import LogoDetector

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
REAL = ROOT.parent / "shared" / "corpus" / "real"

H_PAD = """
[camera]
calibration = "{calib}"

[board]
dictionary = "DICT_4X4_50"

[board.logo]
image = "{image}"
size_m = {size}
center_m = [{cx}, {cy}]
rotation_deg = {rot}
{markers}
[detector]
backend = "opencv"
"""

CORNER_MARKERS = "".join(
    f"\n[[board.markers]]\nid = {i}\ncenter_m = [{x}, {y}]\nsize_m = 0.25\n"
    for i, (x, y) in enumerate([(-0.7, 0.7), (0.7, 0.7), (0.7, -0.7), (-0.7, -0.7)])
)


def write_config(
    tmp: Path,
    *,
    calib: Path = CONFIGS / "camera_1280x720.yaml",
    image: str | Path = CONFIGS / "h_pad.png",
    size: object = 1.0,
    center: tuple[float, float] = (0.0, 0.0),
    rot: object = 0.0,
    markers: str = "",
    name: str = "pad.toml",
) -> Path:
    path = tmp / name
    path.write_text(
        H_PAD.format(
            calib=calib, image=image, size=size, cx=center[0], cy=center[1], rot=rot, markers=markers
        )
    )
    return path


def look_down(height_m: float, offset_m: tuple[float, float] = (0.0, 0.0), yaw_rad: float = 0.0,
              tilt_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Board -> camera pose of a camera ``height_m`` above the board point ``offset_m``, looking
    down, turned ``yaw_rad`` about the vertical and tilted ``tilt_rad`` about its x axis."""
    cz, sz = math.cos(yaw_rad), math.sin(yaw_rad)
    r_down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # board z up -> camera z down
    r_yaw = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    ct, st = math.cos(tilt_rad), math.sin(tilt_rad)
    r_tilt = np.array([[1.0, 0, 0], [0, ct, -st], [0, st, ct]])
    r = r_tilt @ r_down @ r_yaw.T
    centre = np.array([offset_m[0], offset_m[1], height_m])
    t = -r @ centre
    rvec, _ = cv2.Rodrigues(r)
    return rvec.reshape(3), t


def yaw_of(rvec: np.ndarray) -> float:
    """The board's yaw seen by the camera (angle of the board's x axis in the image)."""
    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return math.atan2(r[1, 0], r[0, 0])


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# -- the [board.logo] contract ------------------------------------------------------------------


def test_example_h_pad_loads_with_a_symmetric_logo() -> None:
    cfg = load_config(CONFIGS / "h_pad.toml")
    logo = cfg.board.logo
    assert logo is not None
    assert logo.size_m == 1.0 and logo.center_m == (0.0, 0.0) and logo.rotation_deg == 0.0
    assert logo.symmetry == 2  # an H turned by 180 degrees is the same H
    assert cfg.board.ids == {0, 1, 2, 3}
    # The logo is part of the pad's extent (the observation's angular size uses it).
    assert cfg.board.extent_m() == pytest.approx((-0.825, 0.825, -0.825, 0.825))


def test_committed_h_png_is_the_one_the_code_draws() -> None:
    committed = cv2.imread(str(CONFIGS / "h_pad.png"), cv2.IMREAD_GRAYSCALE)
    assert committed is not None
    assert np.array_equal(committed, draw_h_artwork(512))


def test_logo_alone_is_a_valid_board(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path))
    assert cfg.board.markers == () and cfg.board.logo is not None
    assert cfg.board.extent_m() == pytest.approx((-0.5, 0.5, -0.5, 0.5))


def test_asymmetric_artwork_is_recognised(tmp_path: Path) -> None:
    art = draw_h_artwork(256)
    art[20:60, 20:60] = 0  # a blob in one corner: no longer alike turned
    cv2.imwrite(str(tmp_path / "logo.png"), art)
    cfg = load_config(write_config(tmp_path, image="logo.png"))
    assert cfg.board.logo is not None and cfg.board.logo.symmetry == 1
    assert artwork_symmetry(np.full((64, 64), 255, np.uint8)) == 4


def _bad(tmp_path: Path, **kw: object) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(write_config(tmp_path, **kw))  # type: ignore[arg-type]
    text = str(info.value)
    assert "\n" not in text
    return text


def test_bad_logo_inputs_are_one_clear_line(tmp_path: Path) -> None:
    assert "board.logo.image" in _bad(tmp_path, image="missing.png")
    (tmp_path / "text.png").write_text("not an image")
    assert "not a PNG" in _bad(tmp_path, image="text.png")
    (tmp_path / "cut.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    assert "not a readable PNG" in _bad(tmp_path, image="cut.png")
    cv2.imwrite(str(tmp_path / "wide.png"), np.full((64, 128), 255, np.uint8))
    assert "must be square" in _bad(tmp_path, image="wide.png")
    cv2.imwrite(str(tmp_path / "white.png"), np.full((64, 64), 255, np.uint8))
    assert "no contrast" in _bad(tmp_path, image="white.png")
    inverted = 255 - draw_h_artwork(128)
    cv2.imwrite(str(tmp_path / "inv.png"), inverted)
    assert "black" in _bad(tmp_path, image="inv.png")
    (tmp_path / "dir.png").mkdir()
    assert "board.logo.image" in _bad(tmp_path, image="dir.png")
    assert "board.logo.size_m" in _bad(tmp_path, size=0.0)
    assert "board.logo.size_m" in _bad(tmp_path, size="'big'")
    assert "board.logo.rotation_deg" in _bad(tmp_path, rot=270.0)
    assert "board.logo.center_m" in _bad(tmp_path, center=(5000.0, 0.0))
    # A marker partly on the logo's square, or markers taking too much of it.
    text = _bad(tmp_path, markers="\n[[board.markers]]\nid = 0\ncenter_m = [0.45, 0.0]\nsize_m = 0.2\n")
    assert "board.logo" in text and "marker 0" in text and "partly" in text
    text = _bad(tmp_path, markers="\n[[board.markers]]\nid = 0\ncenter_m = [0.0, 0.0]\nsize_m = 0.4\n")
    assert "board.logo" in text and "at most 20%" in text


def test_unknown_logo_key_is_refused(tmp_path: Path) -> None:
    path = write_config(tmp_path)
    path.write_text(path.read_text().replace("rotation_deg = 0.0", "rotation_deg = 0.0\ncolour = 'red'"))
    with pytest.raises(ConfigError, match=r"board\.logo\.colour"):
        load_config(path)


def test_bad_logo_on_the_command_line_is_one_line_exit_2(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "wide.png"), np.full((64, 128), 255, np.uint8))
    cfg = write_config(tmp_path, image="wide.png")
    proc = subprocess.run(
        [sys.executable, "-m", "landing_target", "board", "--config", str(cfg), "--out", str(tmp_path / "p.svg")],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "board.logo.image" in lines[0] and "square" in lines[0]


# -- detection and pose on rendered frames ---------------------------------------------------------


def _frame(config: Config, rvec: np.ndarray, tvec: np.ndarray, seed: int, look: Appearance | None = None) -> np.ndarray:
    r = BoardRenderer(config.camera.model, config.board, supersample=2)
    return r.render(rvec, tvec, look or Appearance(), np.random.default_rng(seed))


def _truth_corners(config: Config, rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    assert config.board.logo is not None
    cam = config.camera.model
    proj, _ = cv2.projectPoints(config.board.logo.corners_board_m(), rvec, tvec, cam.camera_matrix, cam.dist_coeffs)
    return proj.reshape(4, 2)


@pytest.mark.parametrize(
    ("height", "offset", "yaw", "tilt", "rot", "seed"),
    [
        (8.0, (0.5, -0.3), 0.4, 0.1, 0.0, 1),
        (25.0, (-2.0, 1.0), 2.0, 0.2, 30.0, 2),
        (40.0, (3.0, 2.0), -1.2, 0.0, -75.0, 3),
    ],
)
def test_logo_corners_are_found_where_they_are(
    tmp_path: Path, height: float, offset: tuple[float, float], yaw: float, tilt: float, rot: float, seed: int
) -> None:
    cfg = load_config(write_config(tmp_path, rot=rot, center=(0.2, -0.1)))
    assert cfg.board.logo is not None
    rvec, tvec = look_down(height, offset, yaw, tilt)
    img = _frame(cfg, rvec, tvec, seed)
    det = LogoDetector(cfg.board.logo.artwork, cfg.board.logo.symmetry)
    found = det.detect(img)
    assert len(found) == 1
    truth = _truth_corners(cfg, rvec, tvec)
    # An H: the corners in either of its two alike orientations.
    err = min(float(np.abs(np.roll(found[0].corners_px, 2 * k, axis=0) - truth).max()) for k in range(2))
    side = found[0].side_px
    assert err < max(1.0, 0.03 * side), (err, side)
    assert found[0].symmetry == 2


def test_no_logo_in_scenes_without_it() -> None:
    """Rendered pads without the logo (the nested and grid pads, close and far), and plain ground."""
    art = draw_h_artwork(512)
    det = LogoDetector(art, artwork_symmetry(art))
    n = 0
    for name in ("nested_pad.toml", "grid_pad.toml"):
        cfg = load_config(CONFIGS / name)
        r = BoardRenderer(cfg.camera.model, cfg.board, supersample=1)
        for i, (h, yaw) in enumerate([(1.5, 0.2), (4.0, 1.0), (10.0, -0.5), (25.0, 2.5)]):
            rvec, tvec = look_down(h, (0.3 * i, -0.2 * i), yaw, 0.1)
            assert det.detect(r.render(rvec, tvec, Appearance(), np.random.default_rng(i))) == ()
            n += 1
    assert n == 8


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_no_logo_in_scenes_without_it_through_camera_effects(preset: str) -> None:
    """The same pads through each camera-effects preset (issue 13: rolling shutter, exposure,
    noise, blur, JPEG/MJPEG): their artefacts make no "H" either."""
    art = draw_h_artwork(512)
    det = LogoDetector(art, artwork_symmetry(art))
    n = 0
    for name in ("nested_pad.toml", "grid_pad.toml"):
        cfg = load_config(CONFIGS / name)
        cam = EffectsCamera(BoardRenderer(cfg.camera.model, cfg.board, supersample=1), PRESETS[preset],
                            np.random.default_rng(21))
        rng = np.random.default_rng(22)
        for i, (h, yaw) in enumerate([(2.0, 0.4), (6.0, -1.2), (15.0, 2.0)]):
            def pose_at(t: float, h: float = h, yaw: float = yaw, i: int = i) -> tuple[np.ndarray, np.ndarray]:
                return look_down(h - 0.5 * t, (0.2 * i + 0.8 * t, -0.1 * i), yaw + 0.1 * t, 0.08)
            frame = cam.capture(pose_at, 0.1 * i, Appearance(), rng)
            assert det.detect(frame.image) == (), (name, h)
            n += 1
    assert n == 6


def _pipeline_run(cfg: Config, poses: list[tuple[np.ndarray, np.ndarray]], seed: int) -> list:  # type: ignore[type-arg]
    pipe = Pipeline(cfg)
    r = BoardRenderer(cfg.camera.model, cfg.board, supersample=2)
    rng = np.random.default_rng(seed)
    out = []
    for i, (rvec, tvec) in enumerate(poses):
        img = r.render(rvec, tvec, Appearance(), rng)
        out.append(pipe.process(Frame(img, i * 66_666_667, i)))
    return out


def test_logo_alone_gives_the_landing_point_and_flags_the_yaw(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path))
    yaw = 0.7
    poses = [look_down(h, (1.0, -0.5), yaw, 0.05) for h in (30.0, 29.0, 28.0)]
    results = _pipeline_run(cfg, poses, seed=4)
    for res, (rvec, tvec) in zip(results, poses, strict=True):
        assert res.logo is not None and res.board_marker_ids == ()
        assert res.pose is not None and res.target is not None
        assert res.pose.method == "logo+ippe_square"
        assert res.pose.yaw_ambiguous and res.target.yaw_ambiguous
        err = float(np.linalg.norm(res.pose.tvec_m - tvec))
        assert err < 0.01 * np.linalg.norm(tvec), err
        # The yaw is one of the two alike ones (0.7 or 0.7 + pi).
        assert min(angle_diff(yaw_of(res.pose.rvec), yaw_of(rvec) + k * math.pi) for k in (0, 1)) < 0.05
    # Continuity: the same one of the two from frame to frame.
    yaws = [yaw_of(r.pose.rvec) for r in results]
    assert max(angle_diff(y, yaws[0]) for y in yaws) < 0.05


def test_off_centre_symmetric_logo_alone_is_no_guess(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path, center=(0.4, 0.0)))
    res = _pipeline_run(cfg, [look_down(20.0, (0.0, 0.0), 0.3)], seed=5)[0]
    assert res.logo is not None and res.pose is None
    assert res.rejected_reason is not None and "ambiguous" in res.rejected_reason


def test_markers_fix_the_yaw_and_join_the_logo(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path, markers=CORNER_MARKERS))
    yaw = 2.5  # the H alone could not tell this from 2.5 - pi
    poses = [look_down(h, (0.4, 0.2), yaw, 0.1) for h in (9.0, 8.5)]
    for res, (rvec, tvec) in zip(_pipeline_run(cfg, poses, seed=6), poses, strict=True):
        assert res.logo is not None and len(res.board_marker_ids) >= 3
        assert res.pose is not None and res.pose.method == "sqpnp+irls+logo"
        assert not res.pose.yaw_ambiguous
        assert angle_diff(yaw_of(res.pose.rvec), yaw_of(rvec)) < 0.02
        assert float(np.linalg.norm(res.pose.tvec_m - tvec)) < 0.005 * float(np.linalg.norm(tvec))


def test_logo_found_with_camera_effects_on_another_camera(tmp_path: Path) -> None:
    """A Camera Module 3-like camera (rolling shutter, auto-exposure, noise, vibration) and the
    640x360 SITL camera the detector was not tuned on; the vehicle drifting."""
    cfg = load_config(write_config(tmp_path, calib=ROOT / "sitl" / "camera_640x360.yaml", markers=CORNER_MARKERS))
    renderer = BoardRenderer(cfg.camera.model, cfg.board, supersample=1)
    cam = EffectsCamera(renderer, PRESETS["camera_module_3"], np.random.default_rng(7))
    found = 0
    rng = np.random.default_rng(8)
    for i, h in enumerate((22.0, 18.0, 14.0)):
        def pose_at(t: float, h: float = h) -> tuple[np.ndarray, np.ndarray]:
            return look_down(h - 0.5 * t, (0.5 + 1.0 * t, -0.3), 0.8 + 0.05 * t, 0.05)
        frame = cam.capture(pose_at, 0.1 * i, Appearance(), rng)
        res = LogoDetector(cfg.board.logo.artwork, 2).detect(frame.image) if cfg.board.logo else ()
        if res:
            truth = _truth_corners(cfg, frame.rvec, frame.tvec_m)
            err = min(float(np.abs(np.roll(res[0].corners_px, 2 * k, axis=0) - truth).max()) for k in range(2))
            assert err < max(1.5, 0.05 * res[0].side_px), err
            found += 1
    assert found == 3


# -- no false detections on the real corpus -------------------------------------------------------

needs_corpus = pytest.mark.skipif(not (REAL / "images").is_dir(), reason="../shared/corpus/real is absent")


@needs_corpus
def test_no_logo_in_any_real_photo_or_video_frame() -> None:
    """None of the corpus's photos or videos holds the logo: every photo, every 5th video frame
    (every frame is in benchmarks/bench_logo.py). The detector keeps no state between frames, so
    a stride of a video is the sequence it would see."""
    art = draw_h_artwork(512)
    det = LogoDetector(art, artwork_symmetry(art))
    t0 = time.process_time()  # CPU, not wall: the machine is shared
    images = sorted(p for p in (REAL / "images").iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    assert len(images) >= 50
    for p in images:
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        assert gray is not None
        assert det.detect(gray) == (), p.name
    frames = 0
    for v in sorted((REAL / "videos").iterdir()):
        cap = cv2.VideoCapture(str(v))
        k = 0
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            if k % 5 == 0:
                assert det.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)) == (), (v.name, k)
                frames += 1
            k += 1
        cap.release()
    assert frames > 100
    assert time.process_time() - t0 < 120


# -- tools: printing ------------------------------------------------------------------------------


@pytest.mark.parametrize("rot", [0.0, 30.0])
def test_printed_pad_holds_the_logo_at_true_scale(tmp_path: Path, rot: float) -> None:
    """`board` prints the logo from its PNG at 1:1 (turned as configured); the logo detector
    finds it in the printed page with the side and the turn the config gives."""
    cfg_path = write_config(tmp_path, rot=rot, size=0.3, markers="")
    out = tmp_path / "pad.png"
    proc = subprocess.run(
        [sys.executable, "-m", "landing_target", "board", "--config", str(cfg_path), "--out", str(out),
         "--dpi", "100", "--page", "none"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "logo h_pad.png 300 mm" in proc.stdout
    page = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert page is not None
    art = draw_h_artwork(512)
    found = LogoDetector(art, 2).detect(page)
    assert len(found) == 1
    side_px = 300.0 / 25.4 * 100
    c = found[0].corners_px
    sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
    assert sides == pytest.approx(side_px, rel=0.01)
    # The top edge (top-left -> top-right) turned counter-clockwise seen from above (page y down),
    # in one of the H's two alike orientations.
    top = c[1] - c[0]
    turn = math.atan2(-top[1], top[0])
    assert min(angle_diff(turn, math.radians(rot) + k * math.pi) for k in (0, 1)) < math.radians(1.0)


def test_marker_inside_the_logo_gets_a_quiet_zone_and_both_are_used(tmp_path: Path) -> None:
    """A small marker at the centre of the H (for the last metres): the artwork is cleared white
    around it (rendered, printed and matched alike); the logo is still found from afar and the
    pose near the ground uses both."""
    inside = "\n[[board.markers]]\nid = 7\ncenter_m = [0.0, 0.0]\nsize_m = 0.08\n"
    cfg = load_config(write_config(tmp_path, markers=inside + CORNER_MARKERS))
    logo = cfg.board.logo
    assert logo is not None
    n = logo.artwork.shape[0]
    assert logo.artwork[n // 2, n // 2] == 255  # the H's crossbar cleared at the marker
    assert draw_h_artwork(n)[n // 2, n // 2] == 0
    assert logo.symmetry == 2  # a centred marker keeps the H's symmetry
    far = look_down(35.0, (1.0, 0.5), 0.3, 0.05)
    near = look_down(3.0, (0.05, 0.05), 1.1, 0.05)
    res_far, res_near = _pipeline_run(cfg, [far, near], seed=9)
    assert res_far.logo is not None and res_far.pose is not None
    assert 7 in res_near.board_marker_ids and res_near.logo is not None
    # Close up the logo's corners (fitted on a coarse pyramid level) are looser than the markers':
    # whether they join or the re-weighted fit leaves them out, the markers carry the pose.
    assert res_near.pose is not None and res_near.pose.method.startswith("sqpnp+irls")
    assert not res_near.pose.yaw_ambiguous
    assert float(np.linalg.norm(res_near.pose.tvec_m - near[1])) < 0.01
