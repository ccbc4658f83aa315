"""How each camera effect degrades the pose, ours against OpenCV's defaults (issue 13, item 2).

    nice -n 10 .venv/bin/python benchmarks/bench_degradation.py [--seeds 2] [--frames 75] [--png out.png]

The same rendered descents (seeds 0..N-1 of ``synth``'s wobbly descent, 12 m to 1 m over the
simulator's pad and 640x360 camera, 75 frames at 15 fps: 5 s, turning at up to ~25 deg/s) are
rendered once per row: a clean camera (global shutter, 1 ms exposure, white noise sigma 2),
then the clean camera with one effect at three levels (mild, typical, severe), then the
Camera Module 3-like preset (all effects at once).
On each: frames with a pose among the eligible frames (a marker of >= 20 px fully in view),
median and p95 position error / range over them, for

* ours: the project's :class:`Pipeline` as the daemon runs it, frame after frame, one pipeline
  per descent (its tracking carries across frames), with ``[camera] readout_ms`` set to the
  row's readout (the rolling-shutter pose; ``--rigid`` leaves it at 0);
* baseline: ``cv2.aruco.ArucoDetector`` with default parameters + ``cv2.solvePnP`` (SQPNP) over
  every detected board corner, frame by frame.

Prints a table (the README's) and writes a PNG plot (drawn with OpenCV).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera.recording import read_truth  # noqa: E402
from landing_target.camera.sources import RecordingSource  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.evaluate import summarize  # noqa: E402
from landing_target.pipeline import Pipeline  # noqa: E402
from landing_target.synth.descent import DescentSpec, write_descent  # noqa: E402
from landing_target.synth.effects import CAMERA_MODULE_3, CameraEffects  # noqa: E402
from landing_target.synth.render import Appearance  # noqa: E402
from landing_target.types import BoardPose, FrameResult, MarkerDetection, PoseSolution, StageTimes  # noqa: E402
from landing_target.vision.detect_opencv import baseline_detector  # noqa: E402

CONFIG = ROOT / "sitl" / "pad_640x360.toml"
FPS = 15.0  # the simulator's camera rate: 75 frames are a 5 s descent

# The clean camera: a global shutter, a 1 ms exposure at the reference brightness, the scene's
# white noise (sigma 2) instead of a sensor model.
CLEAN = CameraEffects(exposure_ms=1.0, reference_exposure_ms=1.0)
RS = {"readout_ms": 20.0}  # vibration is seen through a rolling shutter (jello)

# (effect, {level: overrides of CLEAN})
EFFECTS: list[tuple[str, dict[str, dict[str, object]]]] = [
    ("rolling_shutter", {"mild": {"readout_ms": 10.0}, "typical": {"readout_ms": 20.0},
                         "severe": {"readout_ms": 30.0}}),
    # Longer exposures at the same image brightness (the reference scales with it).
    ("exposure", {lvl: {"exposure_ms": e, "reference_exposure_ms": e}
                  for lvl, e in (("mild", 4.0), ("typical", 10.0), ("severe", 20.0))}),
    # Auto-exposure starting 3x over-exposed (a bright pad entering the view), converging with
    # its lag; the time constant is the level.
    ("auto_exposure", {lvl: {"auto_exposure": True, "exposure_ms": 3.0, "ae_min_exposure_ms": 0.05,
                             "ae_max_exposure_ms": 20.0, "ae_time_constant_s": tc, "ae_target_grey": 110.0}
                       for lvl, tc in (("mild", 0.1), ("typical", 0.3), ("severe", 1.0))}),
    # Shot + read noise at rising gain (exposure shortened to keep the brightness: dimmer light).
    ("sensor_noise", {lvl: {"electrons_per_dn": 24.0, "read_noise_e": 3.0, "gain": g, "exposure_ms": 1.0 / g}
                      for lvl, g in (("mild", 2.0), ("typical", 6.0), ("severe", 16.0))}),
    ("jpeg", {lvl: {"jpeg_quality": q} for lvl, q in (("mild", 85), ("typical", 60), ("severe", 35))}),
    ("vignetting", {lvl: {"vignetting": v} for lvl, v in (("mild", 0.2), ("typical", 0.4), ("severe", 0.6))}),
    ("defocus", {lvl: {"defocus_px": d} for lvl, d in (("mild", 1.5), ("typical", 3.0), ("severe", 5.0))}),
    ("vibration", {lvl: {**RS, "vibration_hz": 120.0, "vibration_deg": a}
                   for lvl, a in (("mild", 0.05), ("typical", 0.15), ("severe", 0.4))}),
    ("glare", {lvl: {"glare": g, "sun_elevation_deg": 75.0, "glare_spread_deg": 4.0}
               for lvl, g in (("mild", 0.5), ("typical", 1.0), ("severe", 2.0))}),
]


@dataclass(frozen=True)
class Row:
    effect: str
    level: str
    eligible: int
    ours_pose: int
    base_pose: int
    ours_med: float
    ours_p95: float
    base_med: float
    base_p95: float


def baseline_frame(det: object, config: Config, image: np.ndarray, seq: int, t_ns: int) -> FrameResult:
    """OpenCV's defaults: ArucoDetector + SQPNP over every detected board corner."""
    corners, ids, _ = det.detectMarkers(image)  # type: ignore[attr-defined]
    found, obj, img = [], [], []
    if ids is not None:
        for c, i in zip(corners, ids.ravel(), strict=True):
            m = config.board.marker(int(i))
            pts = np.asarray(c, dtype=np.float64).reshape(4, 2)
            found.append(MarkerDetection(int(i), pts))
            if m is not None:
                obj.append(m.corners_board_m())
                img.append(pts)
    pose = None
    if obj:
        cam = config.camera.model
        o, p = np.concatenate(obj), np.concatenate(img)
        ok, rvec, tvec = cv2.solvePnP(o, p, cam.camera_matrix, cam.dist_coeffs, flags=cv2.SOLVEPNP_SQPNP)
        if ok and float(tvec[2, 0]) > 0:
            r3, t3 = np.asarray(rvec, dtype=np.float64).reshape(3), np.asarray(tvec, dtype=np.float64).reshape(3)
            sol = PoseSolution(r3, t3, 0.0)
            pose = BoardPose(sol, None, 0.0, tuple(f.marker_id for f in found), len(p), "baseline")
    board = config.board
    on = tuple(f.marker_id for f in found if f.marker_id in board.ids)
    foreign = tuple(f.marker_id for f in found if f.marker_id not in board.ids)
    return FrameResult(seq, t_ns, tuple(found), on, foreign, pose, None, None, StageTimes())


def measure(config: Config, effects: CameraEffects, seeds: range, frames: int, work: Path, tag: str,
            rigid: bool = False) -> tuple:
    ours: list[FrameResult] = []
    theirs: list[FrameResult] = []
    truth_all = {}
    det = baseline_detector(config.board)
    offset = 0
    for seed in seeds:
        rec = work / f"{tag}_{seed}"
        spec = DescentSpec(start_alt_m=12.0, end_alt_m=1.0, frames=frames, fps=FPS, seed=seed,
                           look=Appearance(noise_sigma=2.0, blur_sigma_px=0.6), effects=effects)
        write_descent(config, spec, rec, supersample=1)
        truth = read_truth(rec)
        # One per descent, as the daemon runs one flight, told its sensor's readout
        # ([camera] readout_ms, as a user who read the datasheet would; --rigid: not told).
        told = 0.0 if rigid else effects.readout_ms
        pipe = Pipeline(replace(config, camera=replace(config.camera, readout_ms=told)))
        for frame in RecordingSource(rec):
            r = pipe.process(frame)
            b = baseline_frame(det, config, frame.image, frame.seq, frame.t_capture_ns)
            # Number frames across descents so one summary covers them all.
            ours.append(replace(r, frame_seq=r.frame_seq + offset))
            theirs.append(replace(b, frame_seq=b.frame_seq + offset))
        truth_all.update({k + offset: v for k, v in truth.items()})
        offset += frames
    cam = config.camera.model
    return summarize(ours, truth_all, cam, config.board), summarize(theirs, truth_all, cam, config.board)


def plot(rows: list[Row], out: Path) -> None:
    w, h, left, top = 1200, 760, 70, 50
    img = np.full((h, w, 3), 255, np.uint8)
    n = len(rows)
    step = (w - left - 20) / n
    def recall(r: Row, o: bool) -> float:
        return 100.0 * (r.ours_pose if o else r.base_pose) / max(r.eligible, 1)

    panels = [("pose in eligible frames (%)", recall, 100.0),
              ("median position error / range (%)", lambda r, o: r.ours_med if o else r.base_med,
               max(max(r.ours_med, r.base_med) for r in rows if math.isfinite(r.ours_med + r.base_med)) * 1.1)]
    ph = (h - top - 140) // 2
    for k, (title, value, vmax) in enumerate(panels):
        y0 = top + k * (ph + 30)
        cv2.putText(img, title + "   blue: ours, orange: OpenCV defaults", (left, y0 - 10), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, (40, 40, 40), 1, cv2.LINE_AA)
        cv2.line(img, (left, y0 + ph), (w - 20, y0 + ph), (0, 0, 0), 1)
        cv2.putText(img, f"{vmax:.3g}", (5, y0 + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        for i, r in enumerate(rows):
            for j, (ours, colour) in enumerate(((True, (200, 90, 20)), (False, (0, 140, 255)))):
                v = value(r, ours)
                if not math.isfinite(v):
                    continue
                bh = int(ph * min(v / vmax, 1.0))
                x = int(left + i * step + 2 + j * (step - 4) / 2)
                cv2.rectangle(img, (x, y0 + ph - bh), (int(x + (step - 4) / 2) - 1, y0 + ph), colour, -1)
    for i, r in enumerate(rows):
        x = int(left + i * step + step / 2)
        label = f"{r.effect[:10]} {r.level[:3]}" if r.level else r.effect[:14]
        org = (x - 4, h - 130 + 0)
        # Vertical labels: draw on a small image and rotate.
        tmp = np.full((14, 130, 3), 255, np.uint8)
        cv2.putText(tmp, label, (0, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        rot = cv2.rotate(tmp, cv2.ROTATE_90_COUNTERCLOCKWISE)
        y1, x1 = org[1], org[0]
        img[y1 : y1 + 130, x1 : x1 + 14] = np.minimum(img[y1 : y1 + 130, x1 : x1 + 14], rot)
    cv2.imwrite(str(out), img)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first..first+N-1 (100+: not the table's)")
    ap.add_argument("--frames", type=int, default=75, help="frames per descent (15 fps)")
    ap.add_argument("--png", type=Path, default=Path("degradation.png"))
    ap.add_argument("--only", default="", help="comma-separated effects to run (default: all)")
    ap.add_argument("--rigid", action="store_true",
                    help="ours without [camera] readout_ms (a rigid board, as before issue 13 item 3)")
    args = ap.parse_args()
    config = load_config(CONFIG)
    plan: list[tuple[str, str, CameraEffects]] = [("clean", "", CLEAN)]
    for name, levels in EFFECTS:
        if args.only and name not in args.only.split(","):
            continue
        for lvl, over in levels.items():
            plan.append((name, lvl, replace(CLEAN, **over)))  # type: ignore[arg-type]
    plan.append(("camera_module_3", "", CAMERA_MODULE_3))
    rows: list[Row] = []
    print(f"{args.seeds} descents (seeds {args.first_seed}..{args.first_seed + args.seeds - 1}) x {args.frames} "
          f"frames, 12 m -> 1 m at {FPS:g} fps, {CONFIG.name}")
    header = (f"{'effect':16} {'level':8} {'eligible':>8} {'pose ours':>10} {'pose base':>10} "
              f"{'med ours':>9} {'p95 ours':>9} {'med base':>9} {'p95 base':>9}")
    print(header)
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, lvl, fx) in enumerate(plan):
            t0 = time.perf_counter()
            seeds = range(args.first_seed, args.first_seed + args.seeds)
            o, b = measure(config, fx, seeds, args.frames, Path(tmp), f"r{i}", args.rigid)
            row = Row(name, lvl, o.eligible, o.eligible_with_pose, b.eligible_with_pose,
                      o.median_error_pct, o.p95_error_pct, b.median_error_pct, b.p95_error_pct)
            rows.append(row)
            print(f"{name:16} {lvl:8} {row.eligible:8d} {100 * o.recall:9.1f}% {100 * b.recall:9.1f}% "
                  f"{o.median_error_pct:8.3f}% {o.p95_error_pct:8.3f}% {b.median_error_pct:8.3f}% "
                  f"{b.p95_error_pct:8.3f}%   ({time.perf_counter() - t0:.0f} s)", flush=True)
    plot(rows, args.png)
    print(f"plot: {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
