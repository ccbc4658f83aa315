"""Where the vision CPU goes per frame, stage by stage, against the OpenCV baseline, for each
OpenCV thread count (issue 12, item 3). Run from the project root:

    nice -n 10 python benchmarks/bench_vision_cpu.py [--passes 5] [--threads 0,1,2,4]
        [--recording DIR ...] [--config configs/nested_pad.toml]

Without ``--recording`` it renders the two 1280x720 descents the project measures on: ``bench``
(what ``landing-target bench`` renders: 120 frames 15 m -> 0.7 m, noise 3, blur 0.8 px, seed 7)
and ``flight720`` (what ``tests/test_service_e2e.py`` flies the daemon on: 20 frames
6 m -> 1.2 m, seed 3, stored as JPEG quality 90 like an MJPEG camera's).

Each pass replays every recording through a fresh :class:`~landing_target.pipeline.Pipeline`
(the daemon's tracking paths, frame after frame) and then through the baseline
(``ArucoDetector`` defaults + ``solvePnP`` SQPNP, :func:`landing_target.bench.baseline_frame`),
once for each thread count, the settings taking turns within the pass so that the machine's
load falls on all of them alike. Decoding is done once, before any timing (it is not vision).

Per frame it records the process CPU time (all threads: ``time.process_time_ns``) of the whole
``Pipeline.process`` call and of each stage inside it, and the wall time of the call:

* ``detect``: the detector (h12c's side: search, tracking paths, corner fits);
* ``pose``: the pose step (undistortion of the corners, the fit, its covariance, the checks);
* ``filter``: the pose filter's step;
* ``observe``: the target observation (body frame, angles, quaternion);
* ``rest``: the pipeline's own bookkeeping (id sorting, the gap rule, timers, the result).

It also prints the detector's CPU per frame by the path the frame took (``last_path``).

``total`` is the process CPU of the call (every thread), ``caller`` the calling thread's own
CPU (``time.thread_time_ns``): OpenCV's workers account for the difference. ``caller`` is the
work left on the frame's critical path when the workers have cores of their own (a 4-core Pi),
which the wall time on this shared 2-core machine cannot show: there it mostly measures the
wait for a CPU.

Figures are medians, means and 90th percentiles per frame over every pass (the frames that
are searched in full are the slow tail). The CPU ratio is ours over the
baseline's, median per frame, as ``landing-target bench`` prints it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import landing_target.pipeline as pipeline_module  # noqa: E402
from landing_target.bench import baseline_frame  # noqa: E402
from landing_target.camera import recording  # noqa: E402
from landing_target.camera.sources import RecordingSource  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.synth.descent import DescentSpec, write_descent  # noqa: E402
from landing_target.synth.render import Appearance  # noqa: E402
from landing_target.types import Frame  # noqa: E402
from landing_target.vision import pose_filter  # noqa: E402
from landing_target.vision.detect_opencv import baseline_detector  # noqa: E402
from landing_target.vision.threads import apply_thread_policy  # noqa: E402

STAGES = ("detect", "pose", "filter", "observe")


def render(config: Config, out: Path) -> list[Path]:
    """The two descents (see the module's docstring), written under ``out``."""
    bench = out / "bench"
    look = Appearance(noise_sigma=3.0, blur_sigma_px=0.8)
    write_descent(config, DescentSpec(start_alt_m=15.0, end_alt_m=0.7, frames=120, seed=7, look=look), bench)
    png = out / "flight720-png"
    write_descent(config, DescentSpec(frames=20, fps=30.0, start_alt_m=6.0, end_alt_m=1.2, seed=3), png,
                  supersample=1)  # fmt: skip
    flight = out / "flight720"
    meta = {k: v for k, v in recording.read_metadata(png).items() if k not in ("format", "version", "created_utc")}
    with recording.RecordingWriter(flight, meta) as writer:
        for frame in RecordingSource(png):
            ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            assert ok
            image = np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)
            writer.write_frame(Frame(image, frame.t_capture_ns, frame.seq, buf.tobytes(), ".jpg"))
    shutil.rmtree(png)
    return [bench, flight]


class StageClock:
    """Process CPU time spent inside each wrapped stage during the current frame."""

    def __init__(self) -> None:
        self.ns = dict.fromkeys(STAGES, 0)

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t = time.process_time_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                self.ns[name] += time.process_time_ns() - t

        return timed


# The stages the pipeline calls by module-level name: (module, attribute, stage).
_PATCHED = ((pipeline_module, "estimate_pose_with_logo", "pose"), (pose_filter, "step", "filter"),
            (pipeline_module, "observe", "observe"))  # fmt: skip


@contextmanager
def stage_clock() -> Iterator[StageClock]:
    """Time the pipeline's pose, filter and observe stages (the module-level names it calls)."""
    clock = StageClock()
    saved = [getattr(module, attr) for module, attr, _ in _PATCHED]
    for (module, attr, stage), fn in zip(_PATCHED, saved, strict=True):
        setattr(module, attr, clock.wrap(stage, fn))
    try:
        yield clock
    finally:
        for (module, attr, _), fn in zip(_PATCHED, saved, strict=True):
            setattr(module, attr, fn)


def run_ours(config: Config, frames: list[Frame], clock: StageClock, rows: list[dict[str, float]]) -> None:
    pipe = pipeline_module.Pipeline(config)
    pipe.camera_for(frames[0].width_px, frames[0].height_px)
    det = pipe.detector
    assert det is not None
    setattr(det, "detect", clock.wrap("detect", det.detect))  # noqa: B010 (an instance's method, wrapped)
    for frame in frames:
        clock.ns = dict.fromkeys(STAGES, 0)
        w0, c0, h0 = time.perf_counter_ns(), time.process_time_ns(), time.thread_time_ns()
        pipe.process(frame)
        h1, c1, w1 = time.thread_time_ns(), time.process_time_ns(), time.perf_counter_ns()
        row = {k: v / 1e3 for k, v in clock.ns.items()}
        row["total"] = (c1 - c0) / 1e3
        row["caller"] = (h1 - h0) / 1e3
        row["rest"] = row["total"] - sum(row[k] for k in STAGES)
        row["wall"] = (w1 - w0) / 1e3
        path = getattr(det, "last_path", None)
        row["path"] = path if isinstance(path, str) else "?"  # type: ignore[assignment]
        rows.append(row)


def run_base(config: Config, frames: list[Frame], rows: list[dict[str, float]]) -> None:
    det = baseline_detector(config.board)
    for frame in frames:
        w0, c0, h0 = time.perf_counter_ns(), time.process_time_ns(), time.thread_time_ns()
        baseline_frame(det, config, frame.image, frame.seq, frame.t_capture_ns)
        h1, c1, w1 = time.thread_time_ns(), time.process_time_ns(), time.perf_counter_ns()
        rows.append({"total": (c1 - c0) / 1e3, "caller": (h1 - h0) / 1e3, "wall": (w1 - w0) / 1e3})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "nested_pad.toml")
    ap.add_argument("--recording", type=Path, action="append", help="a recording (repeatable); default: render two")
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--threads", default="", help="OpenCV thread counts to compare, e.g. 0,1,2,4 "
                                                   "(default: the config's [detector] threads)")  # fmt: skip
    args = ap.parse_args()
    config = load_config(args.config)
    try:
        counts = [int(t) for t in args.threads.split(",")] if args.threads else [config.detector.threads]
    except ValueError:
        print(f"bench_vision_cpu: --threads {args.threads!r}: expected comma-separated integers", file=sys.stderr)
        return 2
    if args.passes < 1 or any(not 0 <= t <= 64 for t in counts):
        print("bench_vision_cpu: --passes must be >= 1 and each thread count 0 to 64", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="lt-vision-cpu-") as tmp:
        recs = args.recording or render(config, Path(tmp))
        sequences = {rec.name: list(RecordingSource(rec)) for rec in recs}
    ours: dict[tuple[str, int], list[dict[str, float]]] = {(n, t): [] for n in sequences for t in counts}
    base: dict[tuple[str, int], list[dict[str, float]]] = {(n, t): [] for n in sequences for t in counts}
    with stage_clock() as clock:
        for p in range(args.passes):
            # Which setting goes first turns from pass to pass.
            for t in counts[p % len(counts):] + counts[: p % len(counts)]:
                # Building a detector applies its config's policy, so the count goes in the config.
                cfg = replace(config, detector=replace(config.detector, threads=t))
                apply_thread_policy(t)
                for name, frames in sequences.items():
                    run_ours(cfg, frames, clock, ours[(name, t)])
                    assert cv2.getNumThreads() == max(t, 1), (t, cv2.getNumThreads())
                    run_base(cfg, frames, base[(name, t)])
    print(f"process CPU per frame (all threads), us; {args.passes} passes; machine load "
          f"{' / '.join(f'{x:.1f}' for x in __import__('os').getloadavg())}")
    for name, frames in sequences.items():
        f0 = frames[0]
        print(f"\n== {name}: {len(frames)} frames at {f0.width_px}x{f0.height_px}")
        cols = ["detect", "pose", "filter", "observe", "rest", "total", "caller", "wall"]
        print(f"{'threads':>7} {'':>6} " + " ".join(f"{c:>8}" for c in cols) + f" {'base cpu':>9} {'b.caller':>9} "
              f"{'base wall':>9} {'ratio':>6}")  # fmt: skip
        for t in counts:
            rows, brow = ours[(name, t)], base[(name, t)]
            p90: Callable[[list[float]], float] = lambda v: float(np.percentile(v, 90))  # noqa: E731
            for stat, fn in (("median", np.median), ("mean", np.mean), ("p90", p90)):
                vals = [float(fn([r[c] for r in rows])) for c in cols]
                b_cpu, b_caller, b_wall = (float(fn([r[c] for r in brow])) for c in ("total", "caller", "wall"))
                print(f"{t:>7} {stat:>6} " + " ".join(f"{v:>8.0f}" for v in vals) + f" {b_cpu:>9.0f} {b_caller:>9.0f} "
                      f"{b_wall:>9.0f} {vals[5] / b_cpu:>6.3f}")  # fmt: skip
    print("\ndetect CPU per frame by detection path (us, median over every pass and thread count; frames):")
    for name in sequences:
        by_path: dict[str, list[float]] = {}
        for t in counts:
            for r in ours[(name, t)]:
                by_path.setdefault(str(r["path"]), []).append(r["detect"])
        spread = ", ".join(f"{k} {np.median(v):.0f} ({len(v) // (args.passes * len(counts))})"
                           for k, v in sorted(by_path.items()))  # fmt: skip
        print(f"  {name}: {spread}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
