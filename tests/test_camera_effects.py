"""The camera-effects model does what its physics says: the rolling shutter skews a panning
camera's vertical edge by rate x readout, the motion blur is speed x exposure long, shot noise
grows with signal and gain, auto-exposure follows a brightness step with its lag and limits,
vibration through the rolling shutter wobbles an edge (jello), and the scenario / CLI inputs
are validated with one line naming the key."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.recording import read_metadata, read_truth
from landing_target.config import load_config
from landing_target.errors import ConfigError
from landing_target.model.camera import CameraModel
from landing_target.sim.scenario import load_scenario
from landing_target.synth.effects import CAMERA_MODULE_3, CameraEffects, EffectsError
from landing_target.synth.exposure import AutoExposure
from landing_target.synth.realcam import EffectsCamera
from landing_target.synth.render import BoardRenderer
from landing_target.synth.sensor import defocus, expose, vignette_map
from landing_target.types import FloatArray

ROOT = Path(__file__).resolve().parent.parent
PAD = ROOT / "sitl" / "pad_640x360.toml"
F, W, H = 532.0, 640, 360
Z = 3.0  # camera height over the pad, m
R_DOWN = np.diag([1.0, -1.0, -1.0])  # camera x east, y south, z down


def _pinhole() -> CameraModel:
    k = np.array([[F, 0.0, (W - 1) / 2], [0.0, F, (H - 1) / 2], [0.0, 0.0, 1.0]])
    return CameraModel(k, np.zeros(5), W, H)


def _renderer(supersample: int = 2) -> BoardRenderer:
    return BoardRenderer(_pinhole(), load_config(PAD).board, supersample=supersample)


def _pose(r_cam_board: FloatArray, centre_board: FloatArray) -> tuple[FloatArray, FloatArray]:
    rvec, _ = cv2.Rodrigues(r_cam_board)
    return np.asarray(rvec, dtype=np.float64).reshape(3), -r_cam_board @ centre_board


def _panning(rate_rad_s: float):  # type: ignore[no-untyped-def]
    """A camera above the pad turning about its own y axis (the image pans sideways)."""

    def at(t: float) -> tuple[FloatArray, FloatArray]:
        ry, _ = cv2.Rodrigues(np.array([0.0, rate_rad_s * t, 0.0]))
        return _pose(ry @ R_DOWN, np.array([0.0, 0.0, Z]))

    return at


def _sliding(speed_m_s: float):  # type: ignore[no-untyped-def]
    return lambda t: _pose(R_DOWN, np.array([speed_m_s * t, 0.0, Z]))


def _edge_cols(img: FloatArray, rows: range, lo: int, hi: int, level: float) -> FloatArray:
    """Sub-pixel column where each row first rises through ``level`` within [lo, hi)."""
    out = []
    for r in rows:
        p = img[r, lo:hi]
        i = int(np.argmax(p >= level))
        out.append(lo + i - 1 + (level - p[i - 1]) / (p[i] - p[i - 1]))
    return np.array(out)


def _fx(**kw: object) -> CameraEffects:
    base = dict(exposure_ms=0.01, reference_exposure_ms=0.01)
    base.update(kw)
    return CameraEffects(**base)  # type: ignore[arg-type]


SHEET_ROWS = range(110, 250)  # rows where the sheet's left edge (x = -0.62 m, col ~209) is seen


def test_rolling_shutter_skews_a_panning_cameras_edge_by_rate_times_readout() -> None:
    rate, readout_ms = math.radians(60.0), 25.0
    rs = _renderer()
    for readout in (0.0, readout_ms):
        cam = EffectsCamera(rs, _fx(readout_ms=readout), np.random.default_rng(0))
        refl, bands, _ = cam.reflectance(_panning(rate), 0.0, 1e-5)
        cols = _edge_cols(refl, SHEET_ROWS, 170, 250, 0.75)
        slope = np.polyfit(np.array(SHEET_ROWS, dtype=float), cols, 1)[0]  # px of column per row
        # Each row r is exposed (r - H/2) / H * readout after the frame's instant, when the
        # image has moved F * rate * dt (the scene's points turn by +rate*dt about the camera's
        # y axis: toward +x).
        expected = F * rate * readout / 1000.0 / H
        assert slope == pytest.approx(expected, abs=0.004)
        if readout:
            assert bands > 10
            # The frame's centre row is at the frame's instant: there the edge is where a global
            # shutter has it.
            assert abs(cols[len(cols) // 2] - _edge_cols(rs.render_linear(*_panning(rate)(0.0)), range(180, 181),
                                                         170, 250, 0.75)[0]) < 0.6


def test_motion_blur_is_speed_times_exposure_long() -> None:
    speed, exposure_ms = 3.0, 20.0
    rs = _renderer()
    cam = EffectsCamera(rs, _fx(exposure_ms=exposure_ms), np.random.default_rng(0))
    refl, _, samples = cam.reflectance(_sliding(speed), 0.0, exposure_ms / 1000.0)
    sharp, _, _ = EffectsCamera(rs, _fx(), np.random.default_rng(0)).reflectance(_sliding(speed), 0.0, 1e-5)
    length = F * speed * exposure_ms / 1000.0 / Z  # px: 10.6
    assert samples >= math.ceil(length / 1.5)

    def ramp(img: FloatArray) -> float:
        # 10 %-90 % width of the sheet's left edge, averaged over rows.
        widths = []
        for r in SHEET_ROWS:
            p = img[r, 150:260]
            lo, hi = np.median(img[r, 150:165]), 1.0
            a = np.argmax(p >= lo + 0.1 * (hi - lo))
            b = np.argmax(p >= lo + 0.9 * (hi - lo))
            widths.append(b - a)
        return float(np.median(widths))

    # A box of length L rises from 10 % to 90 % over 0.8 L (plus the ground texture's spread).
    assert ramp(refl) == pytest.approx(0.8 * length, abs=1.5)
    assert ramp(sharp) <= 2


def test_shot_noise_variance_grows_with_signal_and_gain_read_noise_with_gain() -> None:
    fx = CameraEffects(electrons_per_dn=24.0, read_noise_e=6.0)
    rng = np.random.default_rng(0)
    for level in (40.0, 160.0):
        for gain in (1.0, 4.0):
            img = np.full((400, 400), level, dtype=np.float32)
            out = expose(img, fx, gain, rng, 0.0).astype(np.float64)
            expected = level * gain / 24.0 + (6.0 * gain / 24.0) ** 2 + 1 / 12  # + rounding
            assert out.var() == pytest.approx(expected, rel=0.06), (level, gain)
            assert out.mean() == pytest.approx(level, abs=0.1)
    # Saturation: the full well clips glare at 255, and the noise is gone there too.
    assert int(expose(np.full((8, 8), 900.0, dtype=np.float32), fx, 8.0, rng, 0.0).min()) == 255


def test_auto_exposure_follows_a_brightness_step_with_its_lag_and_limits() -> None:
    fx = replace(CAMERA_MODULE_3, exposure_ms=4.0, ae_time_constant_s=0.2, ae_delay_frames=2)
    ae = AutoExposure(fx)
    dt = 1 / 15
    scene = 110.0 / 4.0  # grey per ms at gain 1: 4 ms is right
    history = []
    for i in range(60):
        s = ae.settings()
        light = scene * (2.0 if i >= 10 else 1.0)  # the bright pad fills the view at frame 10
        ae.meter(min(light * s.total, 255.0), dt)
        history.append(s.total)
    assert history[9] == pytest.approx(4.0, rel=0.01)
    assert history[12] == pytest.approx(4.0, rel=0.01)  # two frames before a new setting lands
    assert 2.0 < history[14] < 3.9  # part of the way after a frame or two: the lag
    assert history[-1] == pytest.approx(2.0, rel=0.02)  # settled: the target again
    # Dark: the exposure runs to its limit first, then the gain, which stops at its own.
    dark = AutoExposure(fx)
    for _ in range(200):
        s = dark.settings()
        dark.meter(0.05 * s.total, dt)
    assert dark.settings().exposure_ms == fx.ae_max_exposure_ms
    assert dark.settings().gain == pytest.approx(fx.ae_max_gain)
    # Off: fixed.
    fixed = AutoExposure(replace(fx, auto_exposure=False))
    fixed.meter(5.0, dt)
    assert fixed.settings().total == pytest.approx(4.0)


def test_vibration_through_the_rolling_shutter_wobbles_an_edge_and_a_global_shutter_does_not() -> None:
    rs = _renderer()
    still = _panning(0.0)
    t0 = 0.0123
    x = np.array(SHEET_ROWS, dtype=float)
    base = _edge_cols(rs.render_linear(*still(t0)), SHEET_ROWS, 170, 250, 0.75)
    r_still = cv2.Rodrigues(still(t0)[0])[0]
    bends = {}
    for readout in (0.0, 25.0):
        cam = EffectsCamera(rs, _fx(readout_ms=readout, vibration_hz=150.0, vibration_deg=0.3),
                            np.random.default_rng(1))
        refl, _, _ = cam.reflectance(still, t0, 1e-5)
        shift = _edge_cols(refl, SHEET_ROWS, 170, 250, 0.75) - base
        # Each row sees the camera turned about its y axis by the jitter at the row's instant:
        # the edge moves F * angle there.
        t_rows = t0 + ((x + 0.5) / H - 0.5) * readout / 1000.0
        angle_y = [cv2.Rodrigues(cv2.Rodrigues(cam.pose(still, float(t))[0])[0] @ r_still.T)[0][1, 0] for t in t_rows]
        # (Rows come in bands about a pixel of motion apart: steps of up to ~0.6 px.)
        assert np.sqrt(np.mean((shift - F * np.array(angle_y)) ** 2)) < 0.45
        bends[readout] = float(np.ptp(shift - np.polyval(np.polyfit(x, shift, 1), x)))
    # 0.3 deg at f = 532 px is 2.8 px; 150 Hz over a 25 ms readout is 3.75 cycles down the
    # frame, about 1.5 of them along the edge's 140 rows: jello. A global shutter moves the
    # whole frame at once: the edge stays straight.
    assert bends[0.0] < 0.5
    assert bends[25.0] > 4.0


def test_vignetting_defocus_jpeg_and_glare() -> None:
    v = vignette_map(W, H, 0.3)
    assert v[H // 2, W // 2] == pytest.approx(1.0, abs=0.01)
    assert v[0, 0] == pytest.approx(0.7, abs=0.02)
    step = np.zeros((40, 80), dtype=np.float32)
    step[:, 40:] = 100.0
    blurred = defocus(step, 8.0)
    assert blurred.sum() == pytest.approx(step.sum(), rel=1e-3)
    ramp = blurred[20]
    assert int(np.sum((ramp > 1) & (ramp < 99))) in range(7, 10)  # a disc of 8 px spreads the edge over 8
    img = (np.random.default_rng(0).random((64, 64)) * 200).astype(np.float32)
    errs = [np.abs(expose(img, CameraEffects(jpeg_quality=q), 1.0, np.random.default_rng(0), 0.0) -
                   np.rint(img)).mean() for q in (95, 30)]
    assert 0 < errs[0] < errs[1]
    # Glare: the sun straight up, the camera straight above the pad: the highlight sits where the
    # mirrored sun is seen, the principal point; it brightens the sheet only.
    rs = _renderer(1)
    rvec, tvec = _panning(0.0)(0.0)
    cam = EffectsCamera(rs, _fx(glare=2.0, sun_elevation_deg=90.0, glare_spread_deg=3.0), np.random.default_rng(0))
    lit, _, _ = cam.reflectance(_panning(0.0), 0.0, 1e-5)
    extra = lit - rs.render_linear(rvec, tvec)
    peak = np.unravel_index(int(np.argmax(extra)), extra.shape)
    assert abs(peak[0] - (H - 1) / 2) < 3 and abs(peak[1] - (W - 1) / 2) < 3
    assert extra.max() == pytest.approx(2.0, rel=0.05)
    # A ray alpha off the nadir reflects alpha off the zenith: the lobe's sigma is 3 deg in the image.
    sigma_px = F * math.tan(math.radians(3.0))
    assert extra[int(H / 2), int(W / 2 + sigma_px)] == pytest.approx(2.0 * math.exp(-0.5), rel=0.08)
    assert extra[int(H / 2), int(W / 2 + 4 * sigma_px)] < 0.01


def test_effects_validate_their_ranges() -> None:
    with pytest.raises(EffectsError, match=r"readout_ms: 200 is out of range \[0, 100\]"):
        CameraEffects(readout_ms=200.0)
    with pytest.raises(EffectsError, match="ae_min_exposure_ms"):
        CameraEffects(ae_min_exposure_ms=30.0, ae_max_exposure_ms=20.0)
    with pytest.raises(EffectsError, match=r"readout_ms: 40 ms is longer than the frame period 33\.3 ms"):
        CameraEffects(readout_ms=40.0).check_rate(30.0)


def _scenario(tmp_path: Path, effects: str, camera: str = "") -> Path:
    f = tmp_path / "s.toml"
    f.write_text(f'config = "{PAD.as_posix()}"\n[camera]\n{camera}\n[camera_effects]\n{effects}\n', encoding="utf-8")
    return f


def test_scenario_camera_effects_table(tmp_path: Path) -> None:
    sc = load_scenario(_scenario(tmp_path, 'preset = "camera_module_3"\nreadout_ms = 15.0\njpeg_quality = 80'))
    fx = sc.camera.effects
    assert fx is not None and fx.readout_ms == 15.0 and fx.jpeg_quality == 80 and fx.auto_exposure
    for body, camera, match in (
        ("readout_ms = 300.0", "", r"s\.toml: camera_effects\.readout_ms: 300 is out of range"),
        ("shutter = 1", "", r"camera_effects\.shutter: unknown key"),
        ('preset = "hq"', "", r"camera_effects\.preset: 'hq' is not one of"),
        ("readout_ms = 80.0", "fps = 15.0", r"camera_effects\.readout_ms: 80 ms is longer than the frame period"),
        ("auto_exposure = 1", "", r"camera_effects\.auto_exposure: expected true or false"),
        ("exposure_ms = 5.0", "exposure_ms = 5.0", r"camera\.exposure_ms: not used with \[camera_effects\]"),
    ):
        with pytest.raises(ConfigError, match=match):
            load_scenario(_scenario(tmp_path, body, camera))
    for f in sorted((ROOT / "sitl" / "scenarios").glob("*.toml")):
        fx = load_scenario(f).camera.effects
        assert fx is not None and fx.auto_exposure and fx.vibration_deg > 0, f.name
        assert 15.0 <= fx.readout_ms <= 30.0 or f.stem.endswith("global_shutter"), f.name


def test_synth_cli_renders_a_rolling_shutter_descent(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from landing_target.cli.main import main

    out = tmp_path / "rec"
    args = ["synth", "--config", str(PAD), "--out", str(out), "--frames", "4", "--supersample", "1"]
    args += ["--start-alt", "3", "--end-alt", "2.5"]
    assert main([*args, "--camera-preset", "camera_module_3", "--readout-ms", "25", "--jpeg-quality", "85"]) == 0
    meta = read_metadata(out)
    assert meta["camera_effects"]["readout_ms"] == 25.0 and meta["camera_effects"]["jpeg_quality"] == 85
    assert len(read_truth(out)) == 4
    capsys.readouterr()
    assert main(["synth", "--config", str(PAD), "--out", str(tmp_path / "bad"), "--vibration-deg", "9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["landing-target synth: --vibration-deg: 9 is out of range [0, 5]"]
