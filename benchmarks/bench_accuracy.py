"""Pose accuracy on rendered descents, with and without the pose filter, and its step response
(issue 12, item 4). Run from the project root:

    nice -n 10 python benchmarks/bench_accuracy.py [--seeds 11,12,13] [--frames 150] [--cache DIR]

Three descents, none of them used to choose the filter's or the solver's settings:

* ``nested``: the nested pad of ``configs/nested_pad.toml``, 1280x720, 70 degrees horizontal
  field of view, mild barrel distortion, 14 m to 0.7 m;
* ``grid``: a 3x3 grid of 5x5 markers given as a marker list, 1920x1080, 84 degrees, strong
  barrel distortion, soft shadow bands across the image, 11 m to 0.9 m;
* ``pi``: a 2x3 grid of 6x6 markers, 1640x1232 (a Pi camera v2 binned mode), 62 degrees, mild
  pincushion-then-barrel distortion, a shifted principal point, 12 m to 0.8 m.

All with sensor noise sigma 2 and blur 0.6 px. Each frame goes through the daemon's own
:class:`~landing_target.pipeline.Pipeline` in order (tracking and all). Position error is
|t_est - t_true| / |t_true| over frames where a marker of 20 px or more is fully in view.

The step response: the same pipeline's filter fed a board that jumps 1 m sideways (and, as a
second case, 2 m closer) between two frames; it prints the error in the frames after the jump.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera.calibration import write_calibration  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.model.camera import CameraModel  # noqa: E402
from landing_target.pipeline import Pipeline  # noqa: E402
from landing_target.synth.descent import DescentSpec, camera_pose, descent_poses, frame_look  # noqa: E402
from landing_target.synth.render import Appearance, BoardRenderer, marker_visibility  # noqa: E402
from landing_target.types import FloatArray, Frame, ImageU8  # noqa: E402


@dataclass(frozen=True)
class Case:
    name: str
    board_toml: str
    width_px: int
    height_px: int
    hfov_deg: float
    dist: tuple[float, ...]
    start_alt_m: float
    end_alt_m: float
    shadow_bands: bool = False
    principal_shift_px: tuple[float, float] = (0.0, 0.0)


def _marker_list(dictionary: str, ids_xy_size: list[tuple[int, float, float, float]]) -> str:
    out = f'[board]\ndictionary = "{dictionary}"\n'
    for i, x, y, s in ids_xy_size:
        out += f"\n[[board.markers]]\nid = {i}\ncenter_m = [{x:.4f}, {y:.4f}]\nsize_m = {s:.4f}\n"
    return out


def _grid_list(dictionary: str, nx: int, ny: int, size_m: float, gap_m: float) -> str:
    pitch = size_m + gap_m
    items = []
    for r in range(ny):
        for c in range(nx):
            items.append((r * nx + c, (c - (nx - 1) / 2) * pitch, ((ny - 1) / 2 - r) * pitch, size_m))
    return _marker_list(dictionary, items)


def _nested_board() -> str:
    text = (ROOT / "configs" / "nested_pad.toml").read_text(encoding="utf-8")
    start = text.index("[board]")
    end = text.index("[detector]")
    return text[start:end]


CASES = (
    Case("nested", _nested_board(), 1280, 720, 70.0, (-0.05, 0.02, 0.0, 0.0, 0.0), 14.0, 0.7),
    Case(
        "grid",
        _grid_list("DICT_5X5_100", 3, 3, 0.28, 0.06),
        1920, 1080, 84.0, (-0.32, 0.12, 0.0, 0.0, -0.02), 11.0, 0.9, shadow_bands=True,
    ),
    Case(
        "pi",
        _grid_list("DICT_6X6_50", 3, 2, 0.22, 0.05),
        1640, 1232, 62.0, (0.09, -0.21, 0.0005, -0.0004, 0.1), 12.0, 0.8, principal_shift_px=(9.0, -6.0),
    ),
)


def case_camera(case: Case) -> CameraModel:
    f = (case.width_px / 2.0) / math.tan(math.radians(case.hfov_deg) / 2.0)
    cx = (case.width_px - 1) / 2.0 + case.principal_shift_px[0]
    cy = (case.height_px - 1) / 2.0 + case.principal_shift_px[1]
    k = np.array([[f, 0.0, cx], [0.0, f * 1.001, cy], [0.0, 0.0, 1.0]])
    return CameraModel(k, np.array(case.dist, dtype=np.float64), case.width_px, case.height_px)


def case_config(case: Case, folder: Path, filter_on: bool, reweight: bool = True) -> Config:
    write_calibration(case_camera(case), folder / f"{case.name}.yaml")
    toml = (
        f'[camera]\ncalibration = "{case.name}.yaml"\n\n{case.board_toml}\n'
        f'[detector]\nbackend = "opencv"\n\n[pose]\nfilter = {"true" if filter_on else "false"}\n'
        f'reweight_markers = {"true" if reweight else "false"}\n'
    )
    path = folder / f"{case.name}_{int(filter_on)}{int(reweight)}.toml"
    path.write_text(toml, encoding="utf-8")
    return load_config(path)


def shadow_bands(shape: tuple[int, int], rng: np.random.Generator) -> FloatArray:
    """A soft shadow: two or three dark bands (40 % darker at most) with 30-60 px soft edges."""
    h, w = shape
    angle = rng.uniform(0, math.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    d = xx * math.cos(angle) + yy * math.sin(angle)
    out = np.ones(shape)
    for _ in range(int(rng.integers(2, 4))):
        c = rng.uniform(d.min(), d.max())
        half = rng.uniform(40, 160)
        soft = rng.uniform(30, 60)
        inside = 1.0 / (1.0 + np.exp(-(half - np.abs(d - c)) / (soft / 4.0)))
        out *= 1.0 - rng.uniform(0.25, 0.4) * inside
    return out


@dataclass(frozen=True)
class RenderedFrame:
    image: ImageU8
    rvec: FloatArray
    tvec_m: FloatArray
    eligible: bool


def render_descent(case: Case, config: Config, seed: int, frames: int, cache: Path | None) -> list[RenderedFrame]:
    file = cache / f"{case.name}_s{seed}_n{frames}.npz" if cache is not None else None
    camera = config.camera.model
    spec = DescentSpec(
        start_alt_m=case.start_alt_m,
        end_alt_m=case.end_alt_m,
        frames=frames,
        seed=seed,
        look=Appearance(noise_sigma=2.0, blur_sigma_px=0.6),
    )
    fov_half = math.atan2(min(camera.width_px, camera.height_px) / 2.0, max(camera.fx, camera.fy))
    poses = [camera_pose(config, v) for v in descent_poses(spec, fov_half)]
    if file is not None and file.is_file():
        data = np.load(file)
        images = list(data["images"])
    else:
        renderer = BoardRenderer(camera, config.board)
        rng = np.random.default_rng(seed + 1)
        images = []
        for i, (rvec, tvec) in enumerate(poses):
            look = frame_look(spec, i, rng)
            refl = renderer.render_linear(rvec, tvec)
            if case.shadow_bands:
                # Darken the lit surface, black and white alike (what a shadow does).
                band = shadow_bands(refl.shape, rng).astype(np.float32)
                k = look.black / (look.white - look.black)
                refl = refl * band - (1.0 - band) * np.float32(k)
            images.append(renderer.shade(refl, rvec, tvec, look, rng))
        if file is not None:
            file.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(file, images=np.stack(images))
    out = []
    for img, (rvec, tvec) in zip(images, poses, strict=True):
        vis = marker_visibility(camera, config.board, rvec, tvec)
        out.append(RenderedFrame(img, rvec, tvec, any(s >= 20.0 for s in vis.values())))
    return out


def errors_pct(config: Config, frames: list[RenderedFrame], fps: float = 30.0) -> tuple[list[float], int]:
    """Position error / range (%) of every eligible frame with a pose, and eligible frames."""
    pipe = Pipeline(config)
    period = round(1e9 / fps)
    errs = []
    eligible = 0
    for i, f in enumerate(frames):
        res = pipe.process(Frame(f.image, i * period, i))
        if not f.eligible:
            continue
        eligible += 1
        if res.target is not None:
            est = res.target.camera_xyz_m
            errs.append(100.0 * float(np.linalg.norm(est - f.tvec_m)) / float(np.linalg.norm(f.tvec_m)))
    return errs, eligible


def step_response(config: Config, jump_m: FloatArray, frames_before: int = 30, frames_after: int = 6) -> Iterator[str]:
    """Render a hover at 5 m, then the board jumping by ``jump_m`` (camera frame) between frames."""
    camera = config.camera.model
    renderer = BoardRenderer(camera, config.board)
    rng = np.random.default_rng(99)
    look = Appearance(noise_sigma=2.0, blur_sigma_px=0.6)
    rvec = np.array([math.pi - 0.05, 0.03, 0.4])  # looking down at the pad, a little tilted
    t0 = np.array([0.2, -0.1, 5.0])
    base = renderer.render_linear(rvec, t0)
    jumped = renderer.render_linear(rvec, t0 + jump_m)
    pipe = Pipeline(config)
    period = round(1e9 / 30.0)
    for i in range(frames_before + frames_after):
        after = i >= frames_before
        truth = t0 + jump_m if after else t0
        img = renderer.shade(jumped if after else base, rvec, truth, look, rng)
        res = pipe.process(Frame(img, i * period, i))
        if i < frames_before - 2:
            continue
        k = i - frames_before
        if res.target is None:
            yield f"  frame {k:+d}: no pose"
            continue
        err = float(np.linalg.norm(res.target.camera_xyz_m - truth))
        rel = 100 * err / float(np.linalg.norm(truth))
        yield f"  frame {k:+d}: error {1000 * err:8.2f} mm ({rel:.4f} % of range)  filter: {res.pose_filter}"


# -- real sequences: no ground truth, so consistency ---------------------------------------------

REAL = ROOT.parent / "shared" / "corpus" / "real"
REAL_SEQUENCES = (
    # (name, video or image-name prefix, dictionary, board (an ArUco-1 file, or "charuco"), calibration)
    ("aruco1 chessboard video", "videos/aruco1_chessboard_original.avi", "DICT_ARUCO_ORIGINAL",
     "boards/aruco1_chessboardinfo_meters.yml", "calib/aruco1_chessboard_intrinsics.yml"),
    ("ChArUco series (4 views)", "images/ocv_charuco_5x7_6x6_250_calib_0", "DICT_6X6_250", "charuco",
     "calib/ocv_tutorial_camera_charuco.yml"),
)


def real_config(folder: Path, dictionary: str, board_file: str, calib: Path, filter_on: bool) -> Config:
    """A config for a corpus board: its marker corners (image-style, y down) as a marker list in
    our board frame (y up)."""
    from landing_target.camera.calibration import load_calibration
    from landing_target.corpus import aruco1_board, charuco_board

    write_calibration(load_calibration(calib), folder / "real.yaml")
    board = charuco_board() if board_file == "charuco" else aruco1_board(REAL / board_file)
    items = []
    for marker_id, c in sorted(board.items()):
        centre = c.mean(axis=0)
        side = float(np.linalg.norm(c[1] - c[0]))
        items.append((marker_id, float(centre[0]), -float(centre[1]), side))
    toml = (
        f'[camera]\ncalibration = "real.yaml"\n\n{_marker_list(dictionary, items)}\n'
        f'[detector]\nbackend = "opencv"\n\n[pose]\nfilter = {"true" if filter_on else "false"}\n'
    )
    path = folder / f"real_{int(filter_on)}.toml"
    path.write_text(toml, encoding="utf-8")
    return load_config(path)


def held_out_px(config: Config, dets: tuple, reweight: bool) -> list[float]:
    """Leave one marker out: fit the board pose to the others, project the left-out marker's
    corners and compare them with where they were detected (RMS px per marker). With no ground
    truth, this is how far the pose is off, as the board's own geometry judges it."""
    import cv2

    from landing_target.model.camera import project_points
    from landing_target.vision.pose import estimate_pose

    camera = config.camera.model
    pose_cfg = replace(config.pose, reweight_markers=reweight)
    on_board = [d for d in dets if config.board.marker(d.marker_id) is not None]
    out = []
    if len(on_board) < 4:
        return out
    for k, d in enumerate(on_board):
        rest = on_board[:k] + on_board[k + 1 :]
        res = estimate_pose(rest, config.board, camera, pose_cfg)
        if res.pose is None:
            continue
        r, _ = cv2.Rodrigues(res.pose.rvec)
        m = config.board.marker(d.marker_id)
        assert m is not None
        px = project_points(camera, m.corners_board_m() @ r.T + res.pose.tvec_m)
        out.append(float(np.sqrt(np.mean(np.sum((px - d.corners_px) ** 2, axis=1)))))
    return out


def real_report() -> Iterator[str]:
    from landing_target.camera.sources import FrameSource, ImageFolderSource, VideoFileSource
    from landing_target.replay import replay

    if not (REAL / "MANIFEST.md").is_file():
        yield f"{REAL}: no corpus here; real sequences skipped"
        return
    with tempfile.TemporaryDirectory(prefix="lt-acc-real-") as tmp:
        for name, video, dictionary, board_file, calib in REAL_SEQUENCES:
            runs = {}
            for on in (False, True):
                cfg = real_config(Path(tmp), dictionary, board_file, REAL / calib, on)
                source: FrameSource
                if video.startswith("videos/"):
                    source = VideoFileSource(REAL / video)
                else:  # an image series in name order, linked into a folder of its own
                    series = Path(tmp) / name.split()[0]
                    if not series.is_dir():
                        series.mkdir()
                        for f in sorted((REAL / "images").glob(Path(video).name + "*")):
                            (series / f.name).symlink_to(f)
                    source = ImageFolderSource(series)
                runs[on] = (cfg, list(replay(cfg, source)))
            cfg, raw = runs[False]
            _, filt = runs[True]
            plain: list[float] = []
            weighted: list[float] = []
            for r in raw:
                plain += held_out_px(cfg, r.detections, False)
                weighted += held_out_px(cfg, r.detections, True)
            both = zip(raw, filt, strict=True)
            with_pose = [(a, b) for a, b in both if a.target is not None and b.target is not None]
            yield f"{name}: {len(raw)} frames, {len(with_pose)} with a pose"
            yield (f"  held-out marker (pose from the others, its corners predicted), RMS px over {len(plain)} "
                   f"markers: plain LM median {np.median(plain):.3f} p95 {np.percentile(plain, 95):.3f}; "
                   f"re-weighted median {np.median(weighted):.3f} p95 {np.percentile(weighted, 95):.3f}")  # fmt: skip
            if not video.startswith("videos/"):
                continue  # separate views, not a motion: jitter and filtering mean nothing there
            # Jitter: frame-to-frame second difference of the landing point over runs of
            # consecutive frames with a pose (true motion at 30 fps is smooth; noise is not).
            for label, seq in (("raw", [a for a, _ in with_pose]), ("filtered", [b for _, b in with_pose])):
                xs = [(r.frame_seq, r.target.camera_xyz_m) for r in seq if r.target is not None]
                d2 = []
                for (f0, a), (f1, b), (f2, c) in zip(xs, xs[1:], xs[2:], strict=False):
                    if f1 == f0 + 1 and f2 == f1 + 1:
                        d2.append(100.0 * float(np.linalg.norm(a - 2 * b + c)) / float(np.linalg.norm(b)))
                yield (f"  {label:<8} jitter (2nd difference / range): median {np.median(d2):.4f}% "
                       f"p95 {np.percentile(d2, 95):.4f}%")  # fmt: skip
            dev = [100.0 * float(np.linalg.norm(b.target.camera_xyz_m - a.target.camera_xyz_m))
                   / float(np.linalg.norm(a.target.camera_xyz_m)) for a, b in with_pose]  # fmt: skip
            events: dict[str, int] = {}
            for _, b in with_pose:
                events[b.pose_filter] = events.get(b.pose_filter, 0) + 1
            yield (f"  filtered - raw / range: median {np.median(dev):.4f}% p95 {np.percentile(dev, 95):.4f}% "
                   f"max {max(dev):.4f}%; filter events {events}")  # fmt: skip


def pose_cpu_report(frames: list[RenderedFrame], config: Config) -> Iterator[str]:
    """CPU time of the pose step (plain and re-weighted) and of the filter step, per frame, on
    one descent's detections (process CPU time, so other jobs on the machine do not count)."""
    from landing_target.vision import pose_filter
    from landing_target.vision.pose import estimate_pose

    pipe = Pipeline(config)
    dets = [pipe.process(Frame(f.image, i * 33_333_333, i)).detections for i, f in enumerate(frames)]
    camera = config.camera.model
    for label, reweight in (("plain SQPNP+LM", False), ("re-weighted", True)):
        pc = replace(config.pose, reweight_markers=reweight)
        t = time.process_time()
        for _ in range(3):
            for d in dets:
                estimate_pose(d, config.board, camera, pc)
        yield f"  pose step, {label}: {(time.process_time() - t) / (3 * len(dets)) * 1e3:.3f} ms CPU per frame"
    poses = [estimate_pose(d, config.board, camera, config.pose).pose for d in dets]
    params = pose_filter.FilterParams()
    t = time.process_time()
    for _ in range(3):
        state = None
        for i, p in enumerate(poses):
            if p is not None:
                state = pose_filter.step(state, i * 33_333_333, p.tvec_m, p.solution.cov_tvec_m2, params).state
    yield f"  filter step: {(time.process_time() - t) / (3 * len(poses)) * 1e3:.3f} ms CPU per frame"


def _cells(errs: list[list[float]]) -> str:
    widths = (11, 9, 10)
    return "   ".join(f"{np.median(e):{w}.4f}% {np.percentile(e, 95):7.4f}%" for e, w in zip(errs, widths, strict=True))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="11,12,13")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--cases", default=",".join(c.name for c in CASES))
    ap.add_argument("--cache", type=Path, help="keep rendered frames here and reuse them")
    ap.add_argument("--no-step", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--cpu", action="store_true", help="also the pose and filter steps' CPU time per frame")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    wanted = args.cases.split(",")
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="lt-acc-") as tmp:
        folder = Path(tmp)
        print(f"position error / range, eligible frames; {args.frames} frames per descent at 30 fps")
        print("columns: plain = SQPNP + LM over every corner (before issue 12), no filter; raw = the pose step")
        print("as configured (per-marker re-weighting), no filter; filtered = raw + the pose filter (the default)")
        print(f"{'descent':<8} {'seed':>4} {'frames':>6} {'poses':>5}   {'plain median':>12} {'p95':>8}   "
              f"{'raw median':>10} {'p95':>8}   {'filt median':>11} {'p95':>8}")  # fmt: skip
        for case in CASES:
            if case.name not in wanted:
                continue
            configs = (case_config(case, folder, False, False), case_config(case, folder, False),
                       case_config(case, folder, True))  # fmt: skip
            every: list[list[float]] = [[], [], []]
            for seed in seeds:
                frames = render_descent(case, configs[0], seed, args.frames, args.cache)
                row = []
                eligible = 0
                for k, cfg in enumerate(configs):
                    errs, eligible = errors_pct(cfg, frames)
                    every[k] += errs
                    row.append(errs)
                print(f"{case.name:<8} {seed:>4} {eligible:>6} {len(row[2]):>5}   " + _cells(row), flush=True)
            print(f"{case.name:<8} {'all':>4} {'':>6} {len(every[2]):>5}   " + _cells(every), flush=True)
            if args.cpu:
                for line in pose_cpu_report(frames, configs[2]):
                    print(line, flush=True)
        if not args.no_step:
            cfg = case_config(CASES[0], folder, True)
            raw_cfg = replace(cfg, pose=replace(cfg.pose, filter=False))
            jumps = (
                ("1 m sideways", np.array([1.0, 0.0, 0.0])),
                ("2 m closer", np.array([0.0, 0.0, -2.0])),
                ("5 cm closer", np.array([0.0, 0.0, -0.05])),
            )
            for label, jump in jumps:
                for name, c in (("filtered", cfg), ("raw", raw_cfg)):
                    print(f"step response, nested pad at 5 m, board jumps {label} at frame 0 ({name}):")
                    for line in step_response(c, jump):
                        print(line)
    if not args.no_real:
        for line in real_report():
            print(line, flush=True)
    print(f"({time.perf_counter() - t_start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
