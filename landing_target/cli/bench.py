"""``landing-target bench``: per-stage medians, ours against a plain OpenCV baseline."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from landing_target.bench import run_bench
from landing_target.config import load_config
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.render import Appearance


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("bench", help="benchmark the pipeline against OpenCV defaults on a synthetic descent")
    p.add_argument("--config", type=Path, default=Path("configs/nested_pad.toml"))
    p.add_argument("--recording", type=Path, help="use this recording instead of rendering a descent")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--block", type=int, default=20, metavar="N",
                   help="ours and the baseline take turns every N frames (1: every frame, the cold-cache case)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.block < 1 or args.frames < 2:
        print("landing-target bench: --block must be at least 1 and --frames at least 2", file=sys.stderr)
        return 2
    config = load_config(args.config)
    with tempfile.TemporaryDirectory(prefix="lt-bench-") as tmp:
        rec = args.recording
        if rec is None:
            rec = Path(tmp) / "descent"
            look = Appearance(noise_sigma=3.0, blur_sigma_px=0.8)
            spec = DescentSpec(start_alt_m=15.0, end_alt_m=0.7, frames=args.frames, seed=args.seed, look=look)
            print(f"rendering a {args.frames}-frame descent 15 m -> 0.7 m (noise 3, blur 0.8 px) ...", flush=True)
            write_descent(config, spec, rec)
        r = run_bench(config, rec, args.block)
    cam = config.camera.model
    print(f"\n{r.frames} frames at {cam.width_px}x{cam.height_px}, board {config.board.dictionary} "
          f"with {len(config.board.markers)} markers")
    print(f"{'stage median (ms)':<22}{'ours':>10}{'baseline':>10}")
    print(f"{'decode':<22}{r.ours.decode_ms:>10.2f}{r.baseline.decode_ms:>10.2f}")
    print(f"{'detect':<22}{r.ours.detect_ms:>10.2f}{r.baseline.detect_ms:>10.2f}")
    print(f"{'pose':<22}{r.ours.pose_ms:>10.2f}{r.baseline.pose_ms:>10.2f}")
    print(f"{'detect+pose':<22}{r.ours.detect_pose_ms:>10.2f}{r.baseline.detect_pose_ms:>10.2f}")
    print(f"ratio ours/baseline (median per-frame detect+pose, wall clock; turns every {args.block} frames): "
          f"{r.detect_pose_ratio:.3f}")
    print(f"CPU time per frame (process, all threads): ours {r.ours_cpu_ms:.2f} ms, baseline "
          f"{r.baseline_cpu_ms:.2f} ms, ratio {r.cpu_ratio:.3f}")
    if r.ours_paths:
        spread = ", ".join(f"{k} {v}" for k, v in sorted(r.ours_paths.items()))
        print(f"our frames by detection path: {spread} (corners: confirmed at the tracked corners, no search)")
    for name, acc in (("ours", r.ours_accuracy), ("baseline", r.baseline_accuracy)):
        print(f"\n[{name}]")
        for line in acc.lines():
            print("  " + line)
    return 0
