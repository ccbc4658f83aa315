"""The native detector beside cv2.aruco: synthetic descents, the real corpus, speed and memory.

    .venv/bin/python benchmarks/bench_native.py [--frames 100] [--no-corpus] [--no-memory]

Prints, for each synthetic 1280x720 descent (rendered once into benchmarks/out/native/, with
ground truth), every detector's recall of the board markers fully in view at 20 px or more,
false ids (a wrong id, or a right id more than 3 px from the truth), median and 95th
percentile corner error, and per-frame detection time (wall and CPU; every detector runs on
the same frame in turn, so load on the machine hits them alike). The native detector runs
with its speed-ups switched on one by one ("+tracking window" searches the predicted window
every tracked frame; the rows after it first confirm the markers at their predicted corners).
Then the real corpus per image (hand-labelled
swatbotics ids, cv2.aruco with the project's settings and with defaults, native), and the
peak memory of a replay with each backend, each in its own subprocess, measured alike.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera.recording import read_truth  # noqa: E402
from landing_target.camera.sources import RecordingSource  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.config.model import Config, DetectorConfig, NativeConfig  # noqa: E402
from landing_target.corpus import hand_labels, scene_ids, scene_of  # noqa: E402
from landing_target.model.board import BoardSpec, MarkerSpec  # noqa: E402
from landing_target.model.camera import project_points  # noqa: E402
from landing_target.synth.descent import DescentSpec, write_descent  # noqa: E402
from landing_target.synth.render import Appearance, marker_visibility  # noqa: E402
from landing_target.vision.detect_opencv import OpenCvDetector, baseline_detector  # noqa: E402
from landing_target.vision.native import NativeDetector  # noqa: E402

OUT = ROOT / "benchmarks" / "out" / "native"

DESCENTS = (
    ("nested_pad.toml", 3, Appearance(noise_sigma=2.5, blur_sigma_px=0.7)),
    ("grid_pad.toml", 11, Appearance(noise_sigma=3.0, blur_sigma_px=0.9, gradient=0.4)),
    ("nested_pad.toml", 41, Appearance(brightness=0.45, noise_sigma=3.0, blur_sigma_px=0.8)),
)

# (label, detector-wide keys, [detector.native] keys); the first OpenCV row is the reference
# the speed ratios are taken against: cv2.aruco with the project's settings on the full frame.
OPENCV_VARIANTS = (
    ("cv2.aruco full", dict(track_roi=False, decimate=False)),
    ("cv2.aruco full subpix", dict(track_roi=False, decimate=False, corner_refinement="subpix")),
    ("cv2.aruco tracking", dict()),
)
NATIVE_VARIANTS = (
    ("native plain", dict(track_roi=False, decimate=False), dict(board_ids_only=False)),
    ("+board ids", dict(track_roi=False, decimate=False), dict()),
    ("+decimated passes", dict(track_roi=False, decimate=True), dict()),
    ("+tracking window", dict(track_roi=True, decimate=True), dict(track_corners=False)),
    ("+tracking (no dec.)", dict(track_roi=True, decimate=False), dict()),
    ("native all on", dict(track_roi=True, decimate=True), dict()),
)


def render(frames: int) -> list[tuple[Config, Path]]:
    out = []
    for name, seed, look in DESCENTS:
        cfg = load_config(ROOT / "configs" / name)
        folder = OUT / f"{name.split('.')[0]}_s{seed}_f{frames}"
        if not (folder / "truth.csv").exists():
            t = time.perf_counter()
            write_descent(cfg, DescentSpec(frames=frames, seed=seed, look=look), folder)
            print(f"rendered {folder.name} in {time.perf_counter() - t:.0f} s")
        out.append((cfg, folder))
    return out


def bench_descent(cfg: Config, folder: Path) -> dict[str, float]:
    cam = cfg.camera.model
    truth = read_truth(folder)
    dets: dict[str, object] = {}
    for label, kw in OPENCV_VARIANTS:
        dets[label] = OpenCvDetector(replace(cfg.detector, **kw), cfg.board, cam)  # type: ignore[arg-type]
    for label, shared, own in NATIVE_VARIANTS:
        native = replace(cfg.detector.native, **own)  # type: ignore[arg-type]
        dets[label] = NativeDetector(replace(cfg.detector, native=native, **shared), cfg.board, cam)  # type: ignore[arg-type]
    names = list(dets)
    empty = {"found": 0, "false": 0, "err": [], "wall": [], "cpu": [], "kinds": {}, "stages": {}}
    stats = {n: {k: (v.copy() if isinstance(v, list | dict) else v) for k, v in empty.items()} for n in names}
    visible = 0
    for i, frame in enumerate(RecordingSource(folder)):
        t = truth[frame.seq]
        vis = {k for k, v in marker_visibility(cam, cfg.board, t.rvec, t.tvec_m).items() if v >= 20}
        visible += len(vis)
        r, _ = cv2.Rodrigues(t.rvec)
        order = names[i % len(names) :] + names[: i % len(names)]  # nobody always runs first
        for n in order:
            det = dets[n]
            c0 = time.process_time_ns()
            w0 = time.perf_counter_ns()
            found = det.detect(frame.image)  # type: ignore[attr-defined]
            s = stats[n]
            s["wall"].append(time.perf_counter_ns() - w0)
            s["cpu"].append(time.process_time_ns() - c0)
            ids = {d.marker_id for d in found}
            s["found"] += len(vis & ids)
            for d in found:
                m = cfg.board.marker(d.marker_id)
                if m is None:
                    s["false"] += 1
                    continue
                true_px = project_points(cam, m.corners_board_m() @ r.T + t.tvec_m)
                e = np.linalg.norm(d.corners_px - true_px, axis=1)
                if e.max() > 3.0:
                    s["false"] += 1
                else:
                    s["err"].extend(e.tolist())
            if isinstance(det, NativeDetector):
                s["kinds"][det.last_search] = s["kinds"].get(det.last_search, 0) + 1
                for k, v in det.last_stage_times_ns.items():
                    s["stages"].setdefault(k, []).append(v)
    base = stats[names[0]]
    base_wall = float(np.median(base["wall"]))
    base_cpu = float(np.median(base["cpu"]))
    print(f"\n== {folder.name}: {len(truth)} frames 1280x720, {visible} board markers visible at >= 20 px")
    print(
        f"{'detector':22s} {'recall%':>8s} {'false':>5s} {'corner med':>10s} {'p95':>6s} "
        f"{'wall med ms':>11s} {'mean':>6s} {'x faster':>8s} {'cpu med ms':>10s} {'x faster':>8s}"
    )
    summary = {}
    for n in names:
        s = stats[n]
        wall = float(np.median(s["wall"]))
        cpu = float(np.median(s["cpu"]))
        recall = 100.0 * s["found"] / max(visible, 1)
        print(
            f"{n:22s} {recall:8.2f} {s['false']:5d} {np.median(s['err']):10.4f} "
            f"{np.percentile(s['err'], 95):6.3f} "
            f"{wall / 1e6:11.2f} {np.mean(s['wall']) / 1e6:6.2f} {base_wall / wall:8.2f} "
            f"{cpu / 1e6:10.2f} {base_cpu / cpu:8.2f}"
        )
        summary[n] = recall
    for n in names[len(OPENCV_VARIANTS) :]:
        s = stats[n]
        stages = {k: round(float(np.median(v)) / 1e6, 2) for k, v in s["stages"].items()}
        print(f"  {n:20s} searches {dict(sorted(s['kinds'].items()))}")
        print(f"  {'':20s} stage medians ms {stages}")
    return summary


# --- real corpus -----------------------------------------------------------------------------

_PREFIX_DICT = (
    ("ocv_gridboard", "dicts/ocv_tutorial_dict.yml"),
    ("ocv_diamonds", "dicts/ocv_tutorial_dict.yml"),
    ("aruco1_hrm4x4", "dicts/aruco1_hrm_d4x4_100.yml"),
    ("ocv_singlemarkers", "DICT_6X6_250"),
    ("ocv_charuco", "DICT_6X6_250"),
    ("aruco1", "DICT_ARUCO_ORIGINAL"),
    ("ubiq", "DICT_5X5_1000"),
    ("swat", "DICT_APRILTAG_36h11"),
    ("jl", "DICT_APRILTAG_36h11"),
    ("duckie", "DICT_APRILTAG_36h11"),
    ("dc", "DICT_4X4_50"),
)


def _board_for(corpus: Path, name: str) -> BoardSpec:
    spec = next(d for p, d in _PREFIX_DICT if name.startswith(p))
    if spec.endswith(".yml"):
        return BoardSpec(str(corpus / spec), corpus / spec, (MarkerSpec(0, (0.0, 0.0), 1.0),), "markers")
    return BoardSpec(spec, None, (MarkerSpec(0, (0.0, 0.0), 1.0),), "markers")




def bench_corpus(corpus: Path) -> None:
    ref = json.loads((corpus / "reference_detections.json").read_text())["files"]
    labels = hand_labels(corpus)
    known = scene_ids(corpus)
    general = DetectorConfig(track_roi=False, native=NativeConfig(board_ids_only=False))
    totals = {"cv2.aruco project": [0, 0], "cv2.aruco default": [0, 0], "native": [0, 0]}
    false = {k: 0 for k in totals}
    times = {k: [] for k in totals}
    n_label = 0
    print("\n== real corpus (grayscale; ids per detector; images where they differ, and labelled ones)")
    for rel in sorted(r for r in ref if r.startswith("images/")):
        name = Path(rel).name
        board = _board_for(corpus, name)
        img = cv2.imread(str(corpus / rel), cv2.IMREAD_GRAYSCALE)
        got = {}
        t = time.perf_counter()
        project = OpenCvDetector(DetectorConfig(track_roi=False), board)
        got["cv2.aruco project"] = {d.marker_id for d in project.detect(img)}
        times["cv2.aruco project"].append(time.perf_counter() - t)
        t = time.perf_counter()
        default = baseline_detector(board)
        _, ids, _ = default.detectMarkers(img)
        got["cv2.aruco default"] = set() if ids is None else {int(i) for i in ids.ravel()}
        times["cv2.aruco default"].append(time.perf_counter() - t)
        native = NativeDetector(general, board)  # its codebook is built here, once per dictionary
        t = time.perf_counter()
        got["native"] = {d.marker_id for d in native.detect(img)}
        times["native"].append(time.perf_counter() - t)
        fam_ids = known[scene_of(rel)]
        for k in totals:
            false[k] += len(got[k] - fam_ids)
        lab = labels.get(rel) if "_mapping_" in name else None
        if lab is not None:
            n_label += len(lab)
            for k in totals:
                totals[k][0] += len(got[k] & lab)
                totals[k][1] += len(got[k] - lab)
        if lab is not None or len({frozenset(v) for v in got.values()}) > 1:
            line = f"{name[:46]:46s}"
            if lab is not None:
                line += f" labels {sorted(lab)}"
            line += f" | project {sorted(got['cv2.aruco project'])}"
            line += f" | default {sorted(got['cv2.aruco default'])}"
            line += f" | native {sorted(got['native'])}"
            only = got["native"] - got["cv2.aruco project"]
            lost = got["cv2.aruco project"] - got["native"]
            if only or lost:
                line += f"  (native +{sorted(only)} -{sorted(lost)})"
            print(line)
    print(f"\nswatbotics hand-labelled tags: {n_label} in the 20 images")
    for k, (found, bad) in totals.items():
        print(
            f"  {k:18s} found {found:3d} ({100.0 * found / n_label:.1f}%), ids not in the labels {bad}; "
            f"ids outside each scene's id set (all images) {false[k]}; "
            f"median time {np.median(times[k]) * 1e3:.1f} ms"
        )


# --- memory ----------------------------------------------------------------------------------

_MEMORY_CHILD = r"""
import sys, time, tracemalloc
from dataclasses import replace
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from landing_target.camera.sources import RecordingSource
from landing_target.config import load_config
from landing_target.pipeline import Pipeline
cfg = load_config(sys.argv[2])
cfg = replace(cfg, detector=replace(cfg.detector, backend=sys.argv[4]))
def hwm_kib():
    # VmHWM is this process's own peak resident set; ru_maxrss would carry the parent's over
    # fork + exec on Linux.
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0
rss0 = hwm_kib()
tracemalloc.start()
pipe = Pipeline(cfg)
n = poses = 0
for frame in RecordingSource(Path(sys.argv[3])):
    res = pipe.process(frame)
    n += 1
    poses += res.pose is not None
_, peak = tracemalloc.get_traced_memory()
rss = hwm_kib()
print(n, poses, peak, rss0, rss)
"""


def bench_memory(cfg: Config, folder: Path) -> None:
    print(f"\n== peak memory of a replay of {folder.name} (one subprocess per backend, measured alike)")
    for backend in ("opencv", "native"):
        out = subprocess.run(
            [sys.executable, "-c", _MEMORY_CHILD, str(ROOT), str(cfg.file), str(folder), backend],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        n, poses, peak, rss0, rss = (int(v) for v in out)
        print(
            f"  {backend:7s} frames {n} poses {poses}: tracemalloc peak {peak / 2**20:6.2f} MiB "
            f"(Python/numpy allocations), peak RSS (VmHWM) {rss / 1024:6.1f} MiB, "
            f"{rss0 / 1024:6.1f} MiB before the replay"
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=100, help="frames per synthetic descent (default 100)")
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared" / "corpus" / "real")
    ap.add_argument("--no-corpus", action="store_true")
    ap.add_argument("--no-memory", action="store_true")
    ap.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's own)")
    args = ap.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads; numpy {np.__version__}")
    descents = render(args.frames)
    for cfg, folder in descents:
        bench_descent(cfg, folder)
    if not args.no_corpus and (args.corpus / "reference_detections.json").is_file():
        bench_corpus(args.corpus)
    if not args.no_memory:
        bench_memory(*descents[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
