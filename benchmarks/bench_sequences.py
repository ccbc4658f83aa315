"""Every real sequence replayed tracked and with a full search per frame: what tracking misses.

For each sequence of ``../shared/corpus/real`` (videos, and every image series in name order;
see landing_target/sequences.py) and each backend: frames, markers reported by the tracked run
and by the full-search run, markers the tracked run missed (``absent``: not reported at all;
the rest had a corner more than 0.5 px from the full search's), the largest corner gap of a
board marker both reported, and the speed ratio (tracked over full-search detect+pose CPU
time, all threads; below 1 is faster). Target: 0 missed everywhere.

    nice -n 10 .venv/bin/python benchmarks/bench_sequences.py [--corpus DIR] [--max-frames N]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from landing_target.config.model import DetectorConfig
from landing_target.sequences import compare_sequence, corpus_sequences


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    p.add_argument("--corpus", type=Path, default=here / ".." / "shared" / "corpus" / "real")
    p.add_argument("--max-frames", type=int, default=None, help="at most this many frames of each sequence")
    p.add_argument("--backend", choices=("opencv", "native"), action="append", help="default: both")
    p.add_argument("--only", default="", help="only sequences whose name contains this")
    args = p.parse_args()
    if not (args.corpus / "reference_detections.json").exists():
        print(f"bench_sequences: no corpus at {args.corpus}", file=sys.stderr)
        return 2
    backends = args.backend or ["opencv", "native"]
    print(f"{'sequence':<34}{'backend':>8}{'frames':>7}{'tracked':>9}{'full':>7}{'missed':>7}{'absent':>7}"
          f"{'gap px':>8}{'speed':>7}  paths")
    total_missed = 0
    for seq in corpus_sequences(args.corpus):
        if args.only not in seq.name:
            continue
        for backend in backends:
            r = compare_sequence(seq, replace(DetectorConfig(), backend=backend), args.max_frames)
            total_missed += r.missed
            paths = ", ".join(f"{k} {v}" for k, v in sorted(r.paths.items()))
            print(f"{seq.name:<34}{backend:>8}{r.frames:>7}{r.found_tracked:>9}{r.found_full:>7}{r.missed:>7}{r.absent:>7}"
                  f"{r.worst_gap_px:>8.2f}{r.speed_ratio:>7.2f}  {paths}", flush=True)
            if r.missed:
                print(f"{'':<34}missed (frame, id): {r.missed_frames[:12]}", flush=True)
    print(f"total missed: {total_missed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
