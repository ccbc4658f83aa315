"""A pose through a rolling shutter on a turning vehicle (issue 13, item 3).

    nice -n 10 .venv/bin/python benchmarks/bench_rolling.py [--seeds 3] [--frames 90]

Renders descents of a vehicle that turns and tilts quickly (12 m to 1 m in 3 s at 30 fps, rolling
and pitching up to 12 deg at ~50 deg/s, yawing at ~40 deg/s) through a camera with a 22 ms
rolling-shutter readout, an 8 ms exposure, light vibration (0.05 deg at 120 Hz) and JPEG
(quality 85), on the simulator's pad and 640x360 camera. Each descent is played frame after
frame through

* ours with ``[camera] readout_ms = 0`` (the pose of a global shutter: a rigid board, 2 px gate),
* ours with ``[camera] readout_ms = 22`` (the rolling-shutter pose, landing_target/vision/pose_rolling.py),
* the baseline: OpenCV's ``ArucoDetector`` defaults + ``solvePnP`` (SQPNP), frame by frame;

and prints, over the eligible frames (a marker of >= 20 px fully in view), the share with a
pose and the median / p95 position error / range. Target: ours >= 90 % and never below the
baseline, median error <= 0.25 % of range. No attitude stream is used: the replay is of plain
frames, as the ``readout_ms`` contract asks.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_degradation import CONFIG, baseline_frame  # noqa: E402

from landing_target.camera.recording import read_truth  # noqa: E402
from landing_target.camera.sources import RecordingSource  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.evaluate import summarize  # noqa: E402
from landing_target.pipeline import Pipeline  # noqa: E402
from landing_target.synth.descent import DescentSpec, write_descent  # noqa: E402
from landing_target.synth.effects import CameraEffects  # noqa: E402
from landing_target.synth.render import Appearance  # noqa: E402
from landing_target.types import FrameResult  # noqa: E402
from landing_target.vision.detect_opencv import baseline_detector  # noqa: E402

READOUT_MS = 22.0
TURNING = CameraEffects(
    readout_ms=READOUT_MS,
    exposure_ms=8.0,
    reference_exposure_ms=8.0,
    vibration_hz=120.0,
    vibration_deg=0.05,
    jpeg_quality=85,
)


def with_readout(config: Config, readout_ms: float) -> Config:
    return replace(config, camera=replace(config.camera, readout_ms=readout_ms))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=100, help="seeds first..first+N-1 (not the tests')")
    ap.add_argument("--frames", type=int, default=90, help="frames per descent (30 fps)")
    ap.add_argument("--tilt-deg", type=float, default=12.0)
    args = ap.parse_args()
    config = load_config(CONFIG)
    variants = {
        "ours, readout 0": with_readout(config, 0.0),
        f"ours, readout {READOUT_MS:g}": with_readout(config, READOUT_MS),
    }
    results: dict[str, list[FrameResult]] = {k: [] for k in [*variants, "baseline"]}
    truth_all = {}
    det = baseline_detector(config.board)
    offset = 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            rec = Path(tmp) / f"s{seed}"
            spec = DescentSpec(start_alt_m=12.0, end_alt_m=1.0, frames=args.frames, fps=30.0, seed=seed,
                               max_tilt_deg=args.tilt_deg, look=Appearance(noise_sigma=2.0, blur_sigma_px=0.6),
                               effects=TURNING)
            write_descent(config, spec, rec, supersample=1)
            truth = read_truth(rec)
            pipes = {k: Pipeline(c) for k, c in variants.items()}
            for frame in RecordingSource(rec):
                for k, p in pipes.items():
                    r = p.process(frame)
                    results[k].append(replace(r, frame_seq=r.frame_seq + offset))
                b = baseline_frame(det, config, frame.image, frame.seq, frame.t_capture_ns)
                results["baseline"].append(replace(b, frame_seq=b.frame_seq + offset))
            truth_all.update({k + offset: v for k, v in truth.items()})
            offset += args.frames
    cam = config.camera.model
    print(f"{args.seeds} descents (seeds {args.first_seed}..{args.first_seed + args.seeds - 1}) x {args.frames} "
          f"frames at 30 fps, 12 m -> 1 m, tilt {args.tilt_deg:g} deg; readout {READOUT_MS:g} ms, exposure 8 ms, "
          f"vibration 0.05 deg at 120 Hz, JPEG 85 ({time.perf_counter() - t0:.0f} s)")
    print(f"{'':22} {'eligible':>8} {'pose':>7} {'median':>8} {'p95':>8}")
    for k, res in results.items():
        s = summarize(res, truth_all, cam, config.board)
        print(f"{k:22} {s.eligible:8d} {100 * s.recall:6.1f}% {s.median_error_pct:7.3f}% {s.p95_error_pct:7.3f}%")
    for k in variants:
        reasons: dict[str, int] = {}
        for r in results[k]:
            if r.pose is None:
                key = r.rejected_reason or ("no marker" if not r.board_marker_ids else "?")
                key = "reprojection error > gate" if key.startswith("reprojection") else key
                reasons[key] = reasons.get(key, 0) + 1
        print(f"{k}: frames without a pose by reason: {dict(sorted(reasons.items()))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
