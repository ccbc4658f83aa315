"""``landing-target study``: the marker number / size / layout study on rendered frames.

Renders boards with exact ground truth, runs them through the pipeline and measures accuracy
(mean relative distance error), precision (std over frames differing only in noise) and time
per frame. Prints one table per experiment and the comparison with the published trends, and
writes ``study_*.png`` plots and ``study.json`` (the designer can read it) into ``--out``.
The full study renders ~60 frames at 2028x1520 (a few minutes); ``--quick`` is a smaller run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from landing_target.errors import ConfigError
from landing_target.pads.study import (
    CaseResult,
    StudySettings,
    compare_with_published,
    format_table,
    run_study,
    study_cases,
    write_plots,
)

EXPERIMENTS = ("number", "size", "layout")


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("study", help="measure marker number, size and layout effects", description=__doc__)
    p.add_argument("--out", type=Path, default=Path("study"), help="folder for plots and study.json")
    p.add_argument("--experiments", default="number,size,layout", help="comma-separated: number,size,layout")
    p.add_argument("--poses", type=int, default=None, help="poses per case (default 3; quick 2)")
    p.add_argument("--repeats", type=int, default=None, help="noisy frames per pose (default 5; quick 3)")
    p.add_argument("--quick", action="store_true", help="fewer cases and frames (about a minute)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    chosen = tuple(e.strip() for e in args.experiments.split(",") if e.strip())
    for e in chosen:
        if e not in EXPERIMENTS:
            raise ConfigError("--experiments", "", f"{e!r} is not one of {', '.join(EXPERIMENTS)}")
    for name in ("poses", "repeats"):
        v = getattr(args, name)
        if v is not None and not 1 <= v <= 100:
            raise ConfigError(f"--{name}", "", f"{v} is out of range [1, 100]")
    quick = bool(args.quick)
    settings = StudySettings(
        poses=args.poses or (2 if quick else 3),
        repeats=max(2, args.repeats or (3 if quick else 5)),
        seed=args.seed,
    )
    if quick:
        cases = study_cases(settings, numbers=(1, 2, 3, 5, 9), sizes_px=(300, 700, 1400))
    else:
        cases = study_cases(settings)
    cases = [c for c in cases if c.experiment in chosen]
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", "", f"cannot create {args.out}: {exc.strerror}") from exc
    print(
        f"study: {len(cases)} cases x {settings.poses} poses x {settings.repeats} frames, camera "
        f"{settings.width_px}x{settings.height_px} f={settings.focal_px:g} px, "
        f"distance {settings.distance_m:g} m, {settings.dictionary}"
    )
    t0 = time.monotonic()

    def progress(r: CaseResult) -> None:
        print(f"  {r.experiment:>6} {r.series:>6} x={r.x:g}: done ({time.monotonic() - t0:.0f} s)", flush=True)

    result = run_study(settings, cases, progress)
    for name, x_name in (("number", "markers"), ("size", "side px"), ("layout", "markers")):
        rows = result.experiment(name)
        if rows:
            print(f"\n({name})")
            print(format_table(rows, x_name))
    print("('>2px': poses the default 2 px reprojection gate would have rejected)")
    print("\ncompared with the published trends:")
    for t in compare_with_published(result):
        print(f"  [{'agrees' if t.agrees else 'DIFFERS'}] {t.claim}: {t.evidence}")
    (args.out / "study.json").write_text(json.dumps(result.to_dict(), indent=1), encoding="utf-8")
    paths = write_plots(result, args.out)
    print(f"\nwrote {args.out / 'study.json'} and {', '.join(str(p) for p in paths)}")
    return 0
