"""Logo pads (issue 17): how high the pad is first found with its logo against its markers alone,
the pose error by range, CPU per frame of the logo detector beside the marker detector's, and
false logo detections on the real corpus and on rendered scenes without the logo.

    nice -n 10 .venv/bin/python benchmarks/bench_logo.py [--seed 0] [--closed-loop] [--no-corpus]
        [--keep DIR | --recording DIR]

1. Flies sitl/scenarios/logo_40m.toml (LAND from 40 m over configs/h_pad.toml: a 1 m "H" and four
   0.25 m markers, 1280x720, camera effects "camera_module_3") in the closed loop with the logo,
   recording the frames and the true pose. ``--closed-loop`` also flies it with the markers alone.
2. Replays that recording, in order, through the daemon's pipeline twice: with the pad's config,
   and with the same config without ``[board.logo]`` (markers alone, the same frames): the height
   of the first frame with a target, the longest height from which every later frame has one
   (within 1 s), and the median/95th percentile landing-point error by height band.
3. CPU (process time) per frame of the marker detector and of the logo detector, on those frames.
4. Logo detections (each is false) on every image and every video frame of ../shared/corpus/real
   and on rendered descents of the nested and grid pads (no logo), plain and through each
   camera-effects preset, all played as sequences through the daemon's pipeline.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from landing_target.camera.sources import FrameSource, ImageFolderSource, RecordingSource, VideoFileSource  # noqa: E402
from landing_target.config.load import load_config  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.pipeline import Pipeline  # noqa: E402
from landing_target.sim.runner import run_scenario  # noqa: E402
from landing_target.sim.scenario import load_scenario  # noqa: E402
from landing_target.synth.descent import DescentSpec, write_descent  # noqa: E402
from landing_target.synth.effects import PRESETS  # noqa: E402
from landing_target.vision.detect import make_detector, make_logo_detector  # noqa: E402

SCENARIO = ROOT / "sitl" / "scenarios" / "logo_40m.toml"
REAL = ROOT.parent / "shared" / "corpus" / "real"
BANDS_M = ((30.0, 41.0), (20.0, 30.0), (10.0, 20.0), (5.0, 10.0), (2.0, 5.0), (0.0, 2.0))


def _truth(folder: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out = {}
    with (folder / "truth.csv").open() as f:
        for row in csv.DictReader(f):
            rv = np.array([float(row[k]) for k in ("rvec_x", "rvec_y", "rvec_z")])
            tv = np.array([float(row[k]) for k in ("tx_m", "ty_m", "tz_m")])
            out[int(row["frame"])] = (rv, tv)
    return out


def _height(rvec: np.ndarray, tvec: np.ndarray) -> float:
    r, _ = cv2.Rodrigues(rvec.reshape(3, 1))
    return float((-r.T @ tvec)[2])


def replay_figures(config: Config, folder: Path, truth: dict[int, tuple[np.ndarray, np.ndarray]]) -> dict[str, object]:
    pipe = Pipeline(config)
    first_h = None
    rows = []  # (height, found, error_m, logo_found, yaw_ambiguous, method, lateral_m, range_m)
    for frame in RecordingSource(folder):
        res = pipe.process(frame)
        rv, tv = truth[frame.seq]
        h = _height(rv, tv)
        found = res.pose is not None
        err = lat = rng = math.nan
        if res.pose is not None:
            est = res.pose.tvec_m
            err = float(np.linalg.norm(est - tv))
            # Lateral: the line of sight's error times the true range (what the autopilot steers
            # by); range: along the line of sight.
            u_est, u_true = est / np.linalg.norm(est), tv / np.linalg.norm(tv)
            lat = float(np.linalg.norm(np.cross(u_est, u_true))) * float(np.linalg.norm(tv))
            rng = float(np.linalg.norm(est) - np.linalg.norm(tv))
        rows.append((h, found, err, res.logo is not None, bool(res.pose and res.pose.yaw_ambiguous),
                     res.pose.method if res.pose else "", lat, rng))
        if found and first_h is None:
            first_h = h
    # Tracked from: the highest height from which, down to the last frame with a pose, no more
    # than 15 frames (1 s) in a row lack one.
    last = max((i for i, r in enumerate(rows) if r[1]), default=None)
    tracked_from = None
    miss = 0
    for h, found, *_ in reversed(rows[: (last or 0) + 1] if last is not None else []):
        miss = 0 if found else miss + 1
        if miss > 15:
            break
        if found:
            tracked_from = h
    bands = {}
    def med(v: list[float]) -> float | None:
        return round(statistics.median(v), 4) if v else None

    def p95(v: list[float]) -> float | None:
        return round(float(np.percentile(v, 95)), 4) if v else None

    for lo, hi in BANDS_M:
        sel = [r for r in rows if lo <= r[0] < hi]
        got = [r for r in sel if r[1]]
        errs, lats, rngs = [r[2] for r in got], [r[6] for r in got], [abs(r[7]) for r in got]
        bands[f"{lo:g}-{hi:g} m"] = {
            "frames": len(sel),
            "with_pose": len(got),
            "median_err_m": med(errs),
            "p95_err_m": p95(errs),
            "median_lateral_m": med(lats),
            "p95_lateral_m": p95(lats),
            "median_range_err_m": med(rngs),
        }
    methods: dict[str, int] = {}
    for r in rows:
        m = r[5]
        if m:
            methods[m] = methods.get(m, 0) + 1
    return {
        "frames": len(rows),
        "frames_with_pose": sum(1 for r in rows if r[1]),
        "first_found_height_m": None if first_h is None else round(first_h, 2),
        "tracked_from_height_m": None if tracked_from is None else round(tracked_from, 2),
        "frames_with_logo": sum(1 for r in rows if r[3]),
        "yaw_ambiguous_poses": sum(1 for r in rows if r[4]),
        "methods": methods,
        "error_by_height": bands,
    }


def cpu_figures(config: Config, folder: Path, stride: int) -> dict[str, object]:
    """Process time per frame of the marker detector (full search every frame: reset first, the
    frame-to-frame tracking off) and of the logo detector, on the same frames."""
    camera = config.camera.model
    markers = make_detector(config.detector, config.board, camera)
    assert config.board.logo is not None
    logo = make_logo_detector(config.board.logo)
    t_m, t_l = [], []
    for i, frame in enumerate(RecordingSource(folder)):
        if i % stride:
            continue
        markers.reset()
        c0 = time.process_time()
        markers.detect(frame.image)
        c1 = time.process_time()
        logo.detect(frame.image)
        c2 = time.process_time()
        t_m.append((c1 - c0) * 1e3)
        t_l.append((c2 - c1) * 1e3)
    def stats(v: list[float]) -> dict[str, float]:
        return {"median": round(statistics.median(v), 2), "p95": round(float(np.percentile(v, 95)), 2)}

    return {"frames": len(t_m), "marker_detector_ms": stats(t_m), "logo_detector_ms": stats(t_l)}


def _logo_hits(config: Config, source: FrameSource) -> dict[str, int]:
    """The frames of ``source`` played in order through the daemon's pipeline (the tracking
    path included): frames, frames with a logo detection, and poses that used the logo."""
    pipe = Pipeline(config)
    n = logos = logo_poses = 0
    for frame in source:
        res = pipe.process(frame)
        n += 1
        logos += res.logo is not None
        logo_poses += res.pose is not None and "logo" in res.pose.method
    return {"frames": n, "logo_detections": logos, "poses_using_logo": logo_poses}


def _sum(parts: list[dict[str, int]]) -> dict[str, int]:
    return {k: sum(p[k] for p in parts) for k in ("frames", "logo_detections", "poses_using_logo")}


def false_detections(config: Config, with_corpus: bool, seed: int) -> dict[str, object]:
    """Logo detections where there is no logo: the real corpus (every photo, in name order, and
    every frame of every video, as sequences through the pipeline, intrinsics scaled to each
    frame's size), and rendered descents of the pads without a logo, plain and through each
    camera-effects preset (issue 13: rolling shutter, exposure, noise, blur, compression)."""
    assert config.board.logo is not None
    cfg = replace(config, camera=replace(config.camera, scale_intrinsics=True))
    out: dict[str, object] = {}
    if with_corpus and (REAL / "images").is_dir():
        out["real_images"] = _logo_hits(cfg, ImageFolderSource(REAL / "images"))
        videos = [_logo_hits(cfg, VideoFileSource(v)) for v in sorted((REAL / "videos").iterdir())]
        out["real_video_frames"] = {"videos": len(videos), **_sum(videos)}
    with tempfile.TemporaryDirectory() as tmp:
        for look in ("plain", *sorted(PRESETS)):
            parts = []
            for name in ("nested_pad.toml", "grid_pad.toml"):
                pad = load_config(ROOT / "configs" / name)
                folder = Path(tmp) / f"{look}-{name}"
                effects = PRESETS.get(look)
                write_descent(pad, DescentSpec(frames=60, seed=seed + 11, effects=effects), folder, supersample=1)
                parts.append(_logo_hits(cfg, RecordingSource(folder)))
            out[f"rendered_without_logo_{look}"] = _sum(parts)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--closed-loop", action="store_true", help="also fly the scenario with the markers alone")
    ap.add_argument("--no-corpus", action="store_true", help="skip the real corpus (it takes a minute)")
    ap.add_argument("--cpu-stride", type=int, default=5)
    ap.add_argument("--recording", type=Path, default=None, help="reuse a recording of the scenario")
    ap.add_argument("--keep", type=Path, default=None, help="record the flight into this folder and keep it")
    args = ap.parse_args()
    sc = load_scenario(SCENARIO)
    with_logo = sc.config
    markers_only = replace(with_logo, board=replace(with_logo.board, logo=None))
    report: dict[str, object] = {"scenario": sc.name, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.recording or args.keep or Path(tmp) / "flight"
        if args.recording is None:
            res = run_scenario(sc, seed=args.seed, record_dir=folder)
            report["closed_loop_with_logo"] = res.summary()
        if args.closed_loop:
            res = run_scenario(replace(sc, config=markers_only), seed=args.seed)
            report["closed_loop_markers_alone"] = res.summary()
        truth = _truth(folder)
        report["replay_with_logo"] = replay_figures(with_logo, folder, truth)
        report["replay_markers_alone"] = replay_figures(markers_only, folder, truth)
        report["cpu_per_frame"] = cpu_figures(with_logo, folder, args.cpu_stride)
    report["false_logo_detections"] = false_detections(with_logo, not args.no_corpus, args.seed)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
