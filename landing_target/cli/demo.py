"""``landing-target demo``: a synthetic flight, no hardware: synth, then replay, then accuracy."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.evaluate import summarize
from landing_target.replay import replay
from landing_target.synth.descent import DescentSpec, write_descent
from landing_target.synth.render import Appearance


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="render a synthetic descent, replay it and print the accuracy")
    p.add_argument("--config", type=Path, default=Path("configs/nested_pad.toml"))
    p.add_argument("--frames", type=int, default=90)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--keep", type=Path, help="keep the rendered recording in this folder")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    with tempfile.TemporaryDirectory(prefix="lt-demo-") as tmp:
        rec = args.keep or Path(tmp) / "descent"
        spec = DescentSpec(frames=args.frames, seed=args.seed, look=Appearance(noise_sigma=3.0, blur_sigma_px=0.8))
        print(f"rendering {args.frames} frames of a descent from 15 m to 0.7 m over {args.config} ...", flush=True)
        write_descent(config, spec, rec)
        source = RecordingSource(rec)
        results = list(replay(config, source))
        s = summarize(results, read_truth(rec), config.camera.model, config.board)
    for line in s.lines():
        print(line)
    return 0
