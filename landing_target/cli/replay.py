"""``landing-target replay SOURCE --config FILE [--json-out FILE] [--fps N]
[--mavlink URL [--autopilot auto|ardupilot|px4] [--realtime]]``.

With ``--mavlink`` every frame's LANDING_TARGET also goes to that link (SITL, a bench autopilot),
through the same sender the daemon uses (:mod:`landing_target.mavlink.cli_replay`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import TextIO

from landing_target.camera.recording import read_truth
from landing_target.camera.sources import RecordingSource, open_recorded_source
from landing_target.config import load_config
from landing_target.errors import InputError, LandingTargetError
from landing_target.evaluate import summarize
from landing_target.model.autopilots import AUTOPILOT_CHOICES
from landing_target.replay import replay, result_to_json
from landing_target.types import FrameResult


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "replay",
        help="run recorded frames through the pipeline; one JSON object per frame",
        description="Replay a recording folder, image folder or video file; writes one JSON object per frame.",
    )
    p.add_argument("source", type=Path, help="recording folder, image folder, image or video file")
    p.add_argument("--config", type=Path, required=True, help="config TOML")
    p.add_argument("--json-out", type=Path, help="write the per-frame JSON lines here (default: stdout)")
    p.add_argument("--fps", type=float, help="frame rate for sources without timestamps (default 30)")
    p.add_argument("--summary", action="store_true", help="print an accuracy summary (needs truth.csv) to stderr")
    p.add_argument("--mavlink", metavar="URL", help="also send LANDING_TARGET there (serial:/udpout:/udpin:/tcp:)")
    p.add_argument("--autopilot", choices=AUTOPILOT_CHOICES, help="encoder (default: [mavlink] autopilot)")
    p.add_argument("--realtime", action="store_true", help="with --mavlink: pace frames at their recorded times")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.fps is not None and not 0.01 <= args.fps <= 1000:
        print(f"landing-target replay: --fps {args.fps:g} is out of range [0.01, 1000]", file=sys.stderr)
        return 2
    if args.mavlink is None and (args.autopilot is not None or args.realtime):
        print("landing-target replay: --autopilot and --realtime need --mavlink URL", file=sys.stderr)
        return 2
    config = load_config(args.config)
    link = None
    if args.mavlink is not None:
        from landing_target.mavlink.cli_replay import ReplayLink

        link = ReplayLink.open(config, args.mavlink, args.autopilot, args.realtime)
    source = open_recorded_source(args.source, args.fps)
    out: TextIO
    if args.json_out is not None:
        try:
            out = args.json_out.open("w", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"{args.json_out}: cannot write ({exc.strerror})") from exc
    else:
        out = sys.stdout
    results: list[FrameResult] = []
    where = str(args.json_out) if args.json_out is not None else "stdout"
    try:
        for result in replay(config, source):
            try:
                out.write(json.dumps(result_to_json(result)) + "\n")
                out.flush()
            except BrokenPipeError:
                raise
            except OSError as exc:  # /dev/full, a full disk
                raise LandingTargetError(f"{where}: cannot write ({exc.strerror})") from exc
            results.append(result)
            if link is not None:
                link.send(result)
    finally:
        if out is not sys.stdout:
            with contextlib.suppress(OSError):
                out.close()
        source.close()
        if link is not None:
            for line in link.close():
                print(line, file=sys.stderr)
    skipped = getattr(source, "skipped", None)
    if skipped is not None and skipped.count:
        if not results:
            raise InputError(f"{args.source}: no readable frame ({skipped.count} unreadable)")
        if skipped.count > 1:
            print(f"landing-target replay: {skipped.count} unreadable frames skipped", file=sys.stderr)
    if args.summary:
        if not isinstance(source, RecordingSource):
            print("no ground truth for this source", file=sys.stderr)
        else:
            truth = read_truth(source.folder)
            cam = config.camera.model
            s = summarize(results, truth, cam, config.board)
            for line in s.lines():
                print(line, file=sys.stderr)
    return 0
