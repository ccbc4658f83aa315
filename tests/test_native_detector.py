"""The native detector as a whole: against cv2.aruco on synthetic descents with ground truth
and on the real-photo corpus, its board-aware speed-ups, its timing and its config."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.config.model import Config, DetectorConfig, NativeConfig
from landing_target.corpus import hand_labels, scene_ids, scene_of
from landing_target.errors import ConfigError
from landing_target.model.board import BoardSpec, MarkerSpec
from landing_target.model.camera import project_points
from landing_target.pipeline import Pipeline
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.render import Appearance, marker_visibility
from landing_target.types import MarkerDetection
from landing_target.vision import native as native_pkg
from landing_target.vision.detect import make_detector
from landing_target.vision.detect_opencv import OpenCvDetector
from landing_target.vision.native import NativeDetector
from landing_target.vision.native.detector import STAGES
from landing_target.vision.native.tracking import (
    Region,
    board_geometry,
    choose_decimation,
    image_shift,
    predict_board,
)

_SHARED = {"track_roi", "full_search_interval", "decimate", "decimated_min_side_px"}


def _native(cfg: Config, **kw: object) -> NativeDetector:
    """The native detector with detector-wide keys (tracking, decimation) or [detector.native] ones."""
    shared = {k: v for k, v in kw.items() if k in _SHARED}
    own = {k: v for k, v in kw.items() if k not in _SHARED}
    det = replace(cfg.detector, native=replace(cfg.detector.native, **own), **shared)  # type: ignore[arg-type]
    return NativeDetector(det, cfg.board, cfg.camera.model)


def _opencv(cfg: Config, **kw: object) -> OpenCvDetector:
    return OpenCvDetector(replace(cfg.detector, **kw), cfg.board, cfg.camera.model)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def descents(tmp_path_factory: pytest.TempPathFactory, configs: Path) -> list[tuple[Config, Path]]:
    """Two short 1280x720 descents (different pads, seeds and looks), rendered once."""
    out = []
    for name, seed, frames, look in (
        ("nested_pad.toml", 17, 6, Appearance(noise_sigma=2.5, blur_sigma_px=0.7)),
        ("grid_pad.toml", 29, 5, Appearance(noise_sigma=3.0, blur_sigma_px=0.9, gradient=0.4)),
    ):
        cfg = load_config(configs / name)
        folder = tmp_path_factory.mktemp(name.split(".")[0])
        spec = DescentSpec(start_alt_m=12.0, end_alt_m=0.8, frames=frames, seed=seed, look=look)
        write_descent(cfg, spec, folder, supersample=2)
        out.append((cfg, folder))
    return out


def _score(cfg: Config, folder: Path, detector: object) -> tuple[int, int, int, list[float]]:
    """(visible board markers of >= 20 px, found, false ids or misplaced, corner errors px)."""
    cam = cfg.camera.model
    truth = read_truth(folder)
    visible = found = false = 0
    errors: list[float] = []
    for frame in RecordingSource(folder):
        t = truth[frame.seq]
        vis = {k for k, v in marker_visibility(cam, cfg.board, t.rvec, t.tvec_m).items() if v >= 20}
        dets: tuple[MarkerDetection, ...] = detector.detect(frame.image)  # type: ignore[attr-defined]
        r, _ = cv2.Rodrigues(t.rvec)
        ids = {d.marker_id for d in dets}
        visible += len(vis)
        found += len(vis & ids)
        for d in dets:
            m = cfg.board.marker(d.marker_id)
            if m is None:
                false += 1
                continue
            true_px = project_points(cam, m.corners_board_m() @ r.T + t.tvec_m)
            e = np.linalg.norm(d.corners_px - true_px, axis=1)
            if e.max() > 3.0:
                false += 1  # right id, wrong place: as bad as a wrong id for the pose
            else:
                errors.extend(e.tolist())
    return visible, found, false, errors


def test_descents_recall_false_ids_and_corner_error_against_cv2_aruco(
    descents: list[tuple[Config, Path]],
) -> None:
    for cfg, folder in descents:
        # Recall against cv2.aruco with the project's settings, full frame; corner error against
        # OpenCV's own sub-pixel refinement (cornerSubPix).
        vis, ocv_found, ocv_false, _ = _score(cfg, folder, _opencv(cfg, track_roi=False, decimate=False))
        _, _, subpix_false, subpix_err = _score(
            cfg, folder, _opencv(cfg, track_roi=False, decimate=False, corner_refinement="subpix")
        )
        for variant in ({"track_roi": False, "decimate": False}, {}):
            v, found, false, err = _score(cfg, folder, _native(cfg, **variant))
            assert v == vis and vis > 20
            assert found / vis >= ocv_found / vis - 0.005, (cfg.file.name, variant, found, ocv_found, vis)
            assert false == 0 and ocv_false == 0 and subpix_false == 0
            # Aim: half of OpenCV's sub-pixel refinement. Held with margin on these few frames.
            assert np.median(err) <= 0.5 * np.median(subpix_err), (np.median(err), np.median(subpix_err))


def test_every_frame_records_stage_times(descents: list[tuple[Config, Path]]) -> None:
    cfg, folder = descents[0]
    det = _native(cfg)
    kinds = []
    for frame in RecordingSource(folder):
        det.detect(frame.image)
        times = det.last_stage_times_ns
        assert set(times) == {*STAGES, "total"}
        assert times["total"] > 0
        if not det.last_search.startswith("corners"):
            assert times["threshold"] > 0 and times["quads"] > 0
        assert times["total"] >= max(v for k, v in times.items() if k != "total")
        kinds.append(det.last_search)
    # First frame: nothing known, full search; afterwards the board's predicted corners or window.
    assert kinds[0] == "full" and all(k.startswith(("window", "corners")) for k in kinds[1:]), kinds


def test_tracking_reports_full_search_on_schedule_and_when_lost(descents: list[tuple[Config, Path]]) -> None:
    cfg, folder = descents[0]
    frames = list(RecordingSource(folder))
    det = _native(cfg, full_search_interval=2)
    kinds = []
    # A hovering vehicle: the same view four times (the test descent moves too far per frame).
    for f in [frames[2]] * 4:
        assert det.detect(f.image)
        kinds.append(det.last_search)
    assert kinds[0] == "full" and kinds[3] == "full", kinds  # two tracked frames between full ones
    # The board where it was: confirmed at its predicted corners, no search.
    assert kinds[1] == "corners" and kinds[2] == "corners", kinds
    # The board vanishes: the window finds nothing and the same frame is searched in full.
    blank = np.full_like(frames[0].image, 128)
    assert det.detect(blank) == ()
    det2 = _native(cfg)
    det2.detect(frames[0].image)
    det2.detect(blank)
    assert det2.last_search.endswith("+full")


def test_board_ids_only_rejects_other_markers(descents: list[tuple[Config, Path]]) -> None:
    cfg, folder = descents[0]
    frame = next(iter(RecordingSource(folder)))
    others = BoardSpec(cfg.board.dictionary, None, (MarkerSpec(40, (0.0, 0.0), 0.2),), "markers")
    only = NativeDetector(cfg.detector, others, cfg.camera.model)
    assert only.detect(frame.image) == ()
    assert len(only.codebook.ids) == 1
    general = replace(cfg.detector, native=NativeConfig(board_ids_only=False))
    every = NativeDetector(general, others, cfg.camera.model)
    assert {d.marker_id for d in every.detect(frame.image)} & cfg.board.ids
    assert len(every.codebook.ids) == 50


def test_codebook_is_built_once_not_per_frame(
    descents: list[tuple[Config, Path]], monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg, folder = descents[0]
    det = _native(cfg)
    book = det.codebook

    def fail(*args: object, **kw: object) -> None:
        raise AssertionError("codebook rebuilt during detection")

    monkeypatch.setattr("landing_target.vision.native.detector.build_codebook", fail)
    for frame in list(RecordingSource(folder))[:2]:
        det.detect(frame.image)
    assert det.codebook is book


def test_prediction_window_and_decimation() -> None:
    board = BoardSpec(
        "DICT_4X4_50",
        None,
        (MarkerSpec(0, (0.0, 0.0), 0.1), MarkerSpec(1, (0.3, 0.0), 0.2)),
        "markers",
    )
    geom = board_geometry(board)

    # Board plane -> image: 500 px per metre, origin at (600, 300), y up on the board.
    def to_px(xy: np.ndarray) -> np.ndarray:
        return np.column_stack([600 + 500 * xy[:, 0], 300 - 500 * xy[:, 1]])

    seen = (MarkerDetection(0, to_px(board.markers[0].corners_board_m()[:, :2])),)
    pred = predict_board(geom, seen, 1280, 720, 12.0, 0.2)
    assert pred is not None
    r = pred.region
    big = to_px(board.markers[1].corners_board_m()[:, :2])  # not seen, still in the window
    assert r.x0 <= big[:, 0].min() and big[:, 0].max() < r.x1
    assert r.y0 <= big[:, 1].min() and big[:, 1].max() < r.y1
    assert pred.min_expected_side_px == pytest.approx(50.0, abs=0.01)
    assert pred.expected_ids == {0, 1}
    assert pred.centre_px == pytest.approx((600.0, 300.0))
    # The board moved 30 px right: the next window leads it.
    moved = (MarkerDetection(0, seen[0].corners_px + np.array([30.0, 0.0])),)
    nxt = predict_board(geom, moved, 1280, 720, 12.0, 0.2, pred)
    assert nxt is not None and nxt.region.x1 - r.x1 > 30
    assert predict_board(geom, (MarkerDetection(7, seen[0].corners_px),), 1280, 720, 12.0, 0.2) is None
    assert choose_decimation(None, 20, 8) == 1
    assert choose_decimation(39, 20, 8) == 1
    assert choose_decimation(45, 20, 8) == 2
    assert choose_decimation(500, 20, 4) == 4


def test_make_detector_and_pipeline_use_the_native_backend(descents: list[tuple[Config, Path]]) -> None:
    cfg, folder = descents[0]
    native_cfg = replace(cfg, detector=replace(cfg.detector, backend="native"))
    det = make_detector(native_cfg.detector, native_cfg.board, native_cfg.camera.model)
    assert isinstance(det, NativeDetector) and det.name == "native"
    pipe = Pipeline(native_cfg)
    truth = read_truth(folder)
    poses = 0
    for frame in RecordingSource(folder):
        res = pipe.process(frame)
        assert list(res.board_marker_ids) == sorted(res.board_marker_ids)
        if res.pose is not None:
            poses += 1
            t = truth[frame.seq].tvec_m
            assert np.linalg.norm(res.pose.tvec_m - t) < 0.01 * np.linalg.norm(t) + 0.005
    assert poses >= 5


def test_native_config_keys(tmp_path: Path, configs: Path) -> None:
    base = (configs / "nested_pad.toml").read_text()
    calib = (configs / "camera_1280x720.yaml").resolve()
    base = base.replace('calibration = "camera_1280x720.yaml"', f'calibration = "{calib}"')
    good = base.replace(
        'backend = "opencv"',
        'backend = "native"\ntrack_roi = false\n\n[detector.native]\nblur_sigma_px = 0.0\nrefine = "subpix"\n'
        "roi_margin = 0.5\nmax_decimation = 2\ntrack_corners = false",
    )
    f = tmp_path / "good.toml"
    f.write_text(good)
    cfg = load_config(f)
    n = cfg.detector.native
    assert cfg.detector.backend == "native" and not cfg.detector.track_roi and cfg.detector.decimate
    assert n.blur_sigma_px == 0.0 and n.refine == "subpix"
    assert n.roi_margin == 0.5 and n.max_decimation == 2 and n.board_ids_only and not n.track_corners
    assert load_config(configs / "nested_pad.toml").detector.native == NativeConfig()
    for bad, key in (
        ('backend = "native"\n\n[detector.native]\nspeed = 3', "speed"),
        ('backend = "native"\n\n[detector.native]\nmax_decimation = 0', "max_decimation"),
        ('backend = "native"\n\n[detector.native]\nrefine = "magic"', "refine"),
    ):
        f.write_text(base.replace('backend = "opencv"', bad))
        with pytest.raises(ConfigError, match=key):
            load_config(f)


def test_subpix_and_none_refinement_options(descents: list[tuple[Config, Path]]) -> None:
    cfg, folder = descents[0]
    _, _, false_l, err_l = _score(cfg, folder, _native(cfg, refine="lines"))
    _, _, _, err_n = _score(cfg, folder, _native(cfg, refine="none"))
    _, _, false_s, err_s = _score(cfg, folder, _native(cfg, refine="subpix"))
    assert false_l == false_s == 0
    assert np.median(err_l) < np.median(err_s) and np.median(err_l) < np.median(err_n)


# --- the real-photo corpus ------------------------------------------------------------------



_PREFIXES = ("ocv_singlemarkers", "ocv_charuco", "aruco1", "ubiq", "swat", "jl", "duckie", "dc")




def _corpus_spec(corpus: Path, rel: str) -> BoardSpec:
    n = Path(rel).name
    if n.startswith(("ocv_gridboard", "ocv_diamonds")):
        file: Path | None = corpus / "dicts" / "ocv_tutorial_dict.yml"
        name = str(file)
    elif n.startswith("aruco1_hrm4x4"):
        file = corpus / "dicts" / "aruco1_hrm_d4x4_100.yml"
        name = str(file)
    else:
        file = None
        name = {
            "ocv_singlemarkers": "DICT_6X6_250",
            "ocv_charuco": "DICT_6X6_250",
            "aruco1": "DICT_ARUCO_ORIGINAL",
            "ubiq": "DICT_5X5_1000",
            "swat": "DICT_APRILTAG_36h11",
            "jl": "DICT_APRILTAG_36h11",
            "duckie": "DICT_APRILTAG_36h11",
            "dc": "DICT_4X4_50",
        }[next(k for k in _PREFIXES if n.startswith(k))]
    return BoardSpec(name, file, (MarkerSpec(0, (0.0, 0.0), 1.0),), "markers")


def test_real_corpus_against_cv2_aruco(corpus: Path) -> None:
    ref = json.loads((corpus / "reference_detections.json").read_text())["files"]
    labels = hand_labels(corpus)
    known = scene_ids(corpus)
    general = DetectorConfig(track_roi=False, native=NativeConfig(board_ids_only=False))
    found_native = found_opencv = 0
    corner_diffs: list[float] = []
    for rel, entry in sorted(ref.items()):
        if not rel.startswith("images/") or "4032x3024" in rel:  # the 12-Mpx photo: seconds, not needed
            continue
        board = _corpus_spec(corpus, rel)
        img = cv2.imread(str(corpus / rel), cv2.IMREAD_GRAYSCALE)
        nat = NativeDetector(general, board).detect(img)
        ocv = OpenCvDetector(DetectorConfig(track_roi=False), board).detect(img)
        nat_ids = {d.marker_id for d in nat}
        ocv_ids = {d.marker_id for d in ocv}
        # No false ids: everything found belongs to the scene.
        assert nat_ids <= known[scene_of(rel)], (rel, sorted(nat_ids - known[scene_of(rel)]))
        stem = Path(rel).stem
        if "_mapping_" in stem:
            lab = labels[rel]
            assert nat_ids <= lab and ocv_ids <= lab, rel
            found_native += len(nat_ids & lab)
            found_opencv += len(ocv_ids & lab)
        ref_corners = {m["id"]: np.array(m["corners"]) for m in entry["markers"]}
        for d in nat:
            if d.marker_id in ref_corners:
                corner_diffs.append(float(np.abs(d.corners_px - ref_corners[d.marker_id]).max()))
    assert found_native >= found_opencv and found_native >= 60, (found_native, found_opencv)
    # Same corners as OpenCV's (unrefined) reference, in the same order, to its pixel grid.
    assert np.median(corner_diffs) < 1.0 and np.percentile(corner_diffs, 95) < 2.5


def test_package_exports_only_the_detector() -> None:
    assert native_pkg.__all__ == ["NativeDetector"]


def test_degenerate_images_give_no_markers(configs: Path) -> None:
    cfg = load_config(configs / "nested_pad.toml")
    det = NativeDetector(cfg.detector, cfg.board, cfg.camera.model)
    rng = np.random.default_rng(8)
    for img in (
        np.zeros((5, 5), np.uint8),  # too small for any pass
        np.full((720, 1280), 255, np.uint8),
        rng.integers(0, 256, (720, 1280)).astype(np.uint8),  # noise: no false markers
        np.zeros((240, 320, 3), np.uint8),  # colour input is converted, not rejected
    ):
        assert det.detect(img) == ()
        assert det.last_search == "full"


def test_tracking_window_costs_less_than_a_full_search(descents: list[tuple[Config, Path]]) -> None:
    """A hovering vehicle (the same view again and again): the window search must be cheaper
    than the full-frame search, and confirming the markers at their predicted corners cheaper
    than the window search, by CPU time of this process (robust to other load)."""
    import time

    cfg, folder = descents[0]
    frame = list(RecordingSource(folder))[2].image
    variants = (
        ("full", {"track_roi": False}),
        ("window", {"track_roi": True, "full_search_interval": 1000, "track_corners": False}),
        ("corners", {"track_roi": True, "full_search_interval": 1000}),
    )
    dets = {}
    for label, kw in variants:
        dets[label] = _native(cfg, **kw)
        dets[label].detect(frame)  # warm up; for tracking this is the full search that finds the board
    cost = dict.fromkeys(dets, 10**18)
    # Interleaved rounds, the cheapest of each kept: a burst of load on the shared machine
    # hits one round, not one variant.
    for _ in range(3):
        for label, det in dets.items():
            t = time.process_time_ns()
            for _ in range(6):
                assert det.detect(frame)
            cost[label] = min(cost[label], time.process_time_ns() - t)
            if label != "full":
                assert det.last_search.startswith(label)
    assert cost["window"] < 0.85 * cost["full"], cost
    assert cost["corners"] < 0.85 * cost["window"], cost


def test_tracked_corners_match_the_search_and_a_jump_falls_back(descents: list[tuple[Config, Path]]) -> None:
    """Hovering, the markers confirmed at their predicted corners are the ones the window
    search finds, at the same corners; when the board jumps further than the translation
    search reaches, the predicted corners are not trusted and the window is searched."""
    cfg, folder = descents[0]
    rec = list(RecordingSource(folder))[2]
    frame = rec.image
    t = read_truth(folder)[rec.seq]
    r, _ = cv2.Rodrigues(t.rvec)
    searched = _native(cfg, track_corners=False)
    tracked = _native(cfg)
    for _ in range(3):
        ref = searched.detect(frame)
        got = tracked.detect(frame)
    assert searched.last_search.startswith("window") and tracked.last_search == "corners"
    assert [d.marker_id for d in got] == [d.marker_id for d in ref] and len(ref) >= 3

    def errors(dets: tuple[MarkerDetection, ...]) -> np.ndarray:
        out = []
        for d in dets:
            m = cfg.board.marker(d.marker_id)
            assert m is not None
            true_px = project_points(cfg.camera.model, m.corners_board_m() @ r.T + t.tvec_m)
            out.append(np.linalg.norm(d.corners_px - true_px, axis=1))
        return np.concatenate(out)

    # The same corners to within the refinement's own spread (it is not a fixed point: a
    # different start gives a slightly different fit), and as close to the truth.
    assert max(abs(a.corners_px - b.corners_px).max() for a, b in zip(got, ref, strict=True)) < 0.5
    assert errors(got).max() < 0.6 and np.median(errors(got)) <= np.median(errors(ref)) + 0.05
    jumped = np.roll(frame, 40, axis=1)
    moved = tracked.detect(jumped)
    assert tracked.last_search.startswith("window"), tracked.last_search
    assert [d.marker_id for d in moved] == [d.marker_id for d in ref]
    for a, b in zip(moved, ref, strict=True):
        assert np.abs(a.corners_px - (b.corners_px + [40.0, 0.0])).max() < 0.1


def test_image_shift_measures_a_translation() -> None:
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur((rng.random((240, 320)) * 255).astype(np.uint8), (0, 0), 2.0)
    img = np.asarray(cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX), dtype=np.uint8)
    m = np.array([[1.0, 0.0, 7.3], [0.0, 1.0, -4.6]])
    moved = np.asarray(cv2.warpAffine(img, m, (320, 240), flags=cv2.INTER_LINEAR), dtype=np.uint8)
    box = Region(100, 80, 220, 170)
    got = image_shift(img, moved, box, (5, -5), 8)
    assert got is not None
    assert got[0] == pytest.approx(7.3, abs=0.2) and got[1] == pytest.approx(-4.6, abs=0.2)
    assert got[2] > 0.95
    # Beyond the search: the best match is at its end, which says nothing.
    far = image_shift(img, moved, box, (-5, 5), 4)
    assert far is not None and far[2] == -1.0
    assert image_shift(img, moved, Region(100, 80, 110, 90), (0, 0), 4) is None


def test_predicted_corners_carry_growth_on() -> None:
    board = BoardSpec("DICT_4X4_50", None, (MarkerSpec(0, (0.0, 0.0), 0.1), MarkerSpec(1, (0.3, 0.0), 0.2)), "markers")
    geom = board_geometry(board)

    def view(scale: float, dx: float) -> tuple[MarkerDetection, ...]:
        # Board plane -> image: `scale` px per metre about (600 + dx, 300), y up on the board.
        out = []
        for mk in board.markers:
            xy = mk.corners_board_m()[:, :2]
            out.append(
                MarkerDetection(mk.marker_id, np.column_stack([600 + dx + scale * xy[:, 0], 300 - scale * xy[:, 1]]))
            )
        return tuple(out)

    first = predict_board(geom, view(500.0, 0.0), 1280, 720, 12.0, 0.2)
    second = predict_board(geom, view(550.0, 20.0), 1280, 720, 12.0, 0.2, first)
    assert second is not None and second.quad_ids == (0, 1)
    assert second.motion_px == pytest.approx((20.0, 0.0))
    # Up to the translation (measured from the next image), the board keeps growing: 600 px/m.
    want = np.stack([d.corners_px for d in view(600.0, 20.0)])
    assert np.abs(second.quads_px - want).max() < 1e-6
    # A marker not seen yet is predicted from the homography, at its place on the board.
    only = predict_board(geom, view(500.0, 0.0)[:1], 1280, 720, 12.0, 0.2)
    assert only is not None and only.quad_ids == (0, 1) and only.found_ids == (0,)
    assert np.abs(only.quads_px[1] - view(500.0, 0.0)[1].corners_px).max() < 1e-4
