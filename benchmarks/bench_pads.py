"""Figures for the landing-pad tools (issue 6). Run from the project root:

    python benchmarks/bench_pads.py [--skip print,calib,study,design] [--full-study]

Prints: printed pads detected back at 150/200/300 dpi and SVG/PDF size errors; ChArUco
calibration on rendered frames (focal, principal point, held-out reprojection); the marker study
with the published trends; the designed 0.3-30 m pad and its rendered descent. Takes several
minutes (the study and the descent render a few hundred frames).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from landing_target.camera.calibration import load_calibration  # noqa: E402
from landing_target.config import load_config  # noqa: E402
from landing_target.model.camera import CameraModel  # noqa: E402
from landing_target.model.dictionaries import load_dictionary  # noqa: E402
from landing_target.pads.calibrate import CalibrationSession, CharucoView, reprojection_rms_px  # noqa: E402
from landing_target.pads.charuco import parse_charuco  # noqa: E402
from landing_target.pads.design import (  # noqa: E402
    DesignSpec,
    check_descent,
    config_toml,
    design_pad,
    expected_accuracy,
    spot_check,
)
from landing_target.pads.pdf import mediabox_mm  # noqa: E402
from landing_target.pads.printing import board_target, layout, write_drawing  # noqa: E402
from landing_target.pads.study import (  # noqa: E402
    StudySettings,
    compare_with_published,
    format_table,
    run_study,
    study_cases,
    write_plots,
)
from landing_target.synth.charuco import CharucoRenderer, view_poses  # noqa: E402

CONFIGS = ROOT / "configs"


def bench_print(tmp: Path) -> None:
    print("== printed pads ==")
    for name in ("grid_pad.toml", "nested_pad.toml"):
        board = load_config(CONFIGS / name).board
        drawing = layout(board_target(board))
        svg, pdf = tmp / "p.svg", tmp / "p.pdf"
        write_drawing(drawing, svg)
        write_drawing(drawing, pdf)
        text = svg.read_text()
        w = float(re.search(r'width="([0-9.]+)mm"', text).group(1))  # type: ignore[union-attr]
        h = float(re.search(r'height="([0-9.]+)mm"', text).group(1))  # type: ignore[union-attr]
        [(pw, ph)] = mediabox_mm(pdf.read_bytes())
        # Marker squares in the SVG against the config (position relative to the landing point, size).
        rects = [
            tuple(float(v) for v in m)
            for m in re.findall(
                r'<rect x="([0-9.]+)" y="([0-9.]+)" width="([0-9.]+)" height="[0-9.]+" fill="#000000"', text
            )
        ]
        ox, oy = drawing.origin_mm
        worst = 0.0
        for m in board.markers:
            x = ox + (m.center_m[0] - m.size_m / 2) * 1000
            y = oy - (m.center_m[1] + m.size_m / 2) * 1000
            err = min(max(abs(rx - x), abs(ry - y), abs(rw - m.size_m * 1000)) for rx, ry, rw in rects)
            worst = max(worst, err)
        print(
            f"{name}: sheet {drawing.width_mm:.2f} x {drawing.height_mm:.2f} mm; SVG {w:.4f} x {h:.4f} mm, "
            f"PDF {pw:.4f} x {ph:.4f} mm (errors {abs(w - drawing.width_mm):.4f}, "
            f"{abs(pw - drawing.width_mm):.4f} mm); "
            f"marker squares within {worst:.4f} mm of the config"
        )
        dictionary = load_dictionary(board.dictionary, None)
        for dpi in (150, 200, 300):
            png = tmp / "p.png"
            t0 = time.perf_counter()
            write_drawing(drawing, png, dpi=dpi)
            img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
            corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(img)
            found = set() if ids is None else set(ids.ravel().tolist())
            boxes = dict(drawing.marker_boxes_mm)
            ppmm = dpi / 25.4
            err = 0.0
            for c, i in zip(corners, [] if ids is None else ids.ravel(), strict=False):
                x0, y0, x1, y1 = boxes[int(i)]
                exp = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * ppmm - 0.5
                err = max(err, float(np.abs(c.reshape(4, 2) - exp).max()))
            print(
                f"  {dpi} dpi ({img.shape[1]}x{img.shape[0]} px): detected {len(found & board.ids)}/{len(board.ids)} "
                f"({100 * len(found & board.ids) / len(board.ids):.0f}%), corners within {err:.2f} px "
                f"[{time.perf_counter() - t0:.1f} s]"
            )
            del img


def bench_calib() -> None:
    print("\n== ChArUco calibration on rendered frames (fit 20 views, 8 held out) ==")
    spec = parse_charuco("charuco:9x6:30:22:DICT_5X5_100")
    base = load_calibration(CONFIGS / "camera_1280x720.yaml")
    cams = {
        "640x480 k1=-0.18": CameraModel(
            np.array([[620.0, 0, 322.5], [0, 618.0, 236.8], [0, 0, 1]]),
            np.array([-0.18, 0.06, 0.0008, -0.0005, -0.01]),
            640,
            480,
        ),
        "1280x720 (configs/camera_1280x720.yaml)": base,
    }
    for label, cam in cams.items():
        session0 = CalibrationSession(spec)
        renderer = CharucoRenderer(cam, session0.board, supersample=2)
        for seed in range(3):
            session = CalibrationSession(spec)
            rng = np.random.default_rng(seed)
            poses = view_poses(cam, session.board, 28, seed=seed)
            images = [renderer.render(r, t, rng) for r, t in poses]
            for i, img in enumerate(images[:20]):
                session.offer(img, f"v{i}")
            res = session.calibrate()
            held = []
            for i, img in enumerate(images[20:]):
                f = session.detect(img)
                if f is not None:
                    held.append(CharucoView(f"h{i}", f[0], f[1], 0.0))
            m = res.model
            print(
                f"{label} seed {seed}: {len(res.per_view_rms_px)} views, fx {100 * (m.fx / cam.fx - 1):+.3f}% "
                f"fy {100 * (m.fy / cam.fy - 1):+.3f}%, cx {m.cx - cam.cx:+.2f} px cy {m.cy - cam.cy:+.2f} px, "
                f"fit RMS {res.rms_px:.3f} px, held-out RMS {reprojection_rms_px(session.board, m, held):.3f} px"
            )


def bench_study(out: Path, full: bool) -> None:
    print("\n== marker study ==")
    settings = StudySettings() if full else StudySettings(poses=2, repeats=4)
    t0 = time.perf_counter()
    result = run_study(settings, study_cases(settings))
    print(
        f"{len(result.cases)} cases, {settings.poses} poses x {settings.repeats} frames each, "
        f"{time.perf_counter() - t0:.0f} s"
    )
    for name, x in (("number", "markers"), ("size", "side px"), ("layout", "markers")):
        print(f"({name})")
        print(format_table(result.experiment(name), x))
    for t in compare_with_published(result):
        print(f"  [{'agrees' if t.agrees else 'DIFFERS'}] {t.claim}: {t.evidence}")
    out.mkdir(parents=True, exist_ok=True)
    print("plots:", ", ".join(str(p) for p in write_plots(result, out)))


def bench_design(tmp: Path, frames: int) -> None:
    print("\n== designer: --altitude 0.3:30 --max-size 1.0 with configs/camera_1280x720.yaml ==")
    calib = CONFIGS / "camera_1280x720.yaml"
    camera = load_calibration(calib)
    spec = DesignSpec(0.3, 30.0, 1.0)
    t0 = time.perf_counter()
    design = design_pad(spec, camera)
    print(
        f"{len(design.markers)} markers {[(m.marker_id, round(m.size_m * 1000, 1)) for m in design.markers]} mm, "
        f"printed {design.sheet_m:.3f} m; envelope coverage {100 * design.coverage:.1f}% "
        f"(worst {100 * design.worst_coverage:.0f}% near {design.worst_altitude_m:.2f} m) "
        f"[{time.perf_counter() - t0:.1f} s]"
    )
    out = tmp / "designed.toml"
    out.write_text(config_toml(design, calib, out))
    config = load_config(out)
    alts = [float(a) for a in np.geomspace(0.3, 30, 5)]
    for a, chk in zip(alts, spot_check(config, spec, alts, frames=3), strict=True):
        mid, side, acc, _ = expected_accuracy(design, camera, a)
        print(
            f"  {a:6.2f} m: marker {mid} {side:5.0f} px, expected {100 * acc:.2f}%, rendered {chk.with_pose}/3 "
            f"{100 * chk.rel_error:.2f}%"
        )
    t0 = time.perf_counter()
    chk = check_descent(config, spec, frames=frames)
    errs = np.array([e for _, e in chk.rel_errors])
    print(
        f"rendered descent 30 -> 0.3 m, {chk.frames} frames: pose in {chk.with_pose} ({100 * chk.pose_fraction:.1f}%), "
        f"median distance error {100 * float(np.median(errs)):.2f}%, no pose at "
        f"{[round(a, 2) for a in chk.worst_gap_alt_m]} m [{time.perf_counter() - t0:.0f} s]"
    )
    if not math.isfinite(float(errs.mean())):
        print("  (no poses)")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--skip", default="", help="comma-separated: print,calib,study,design")
    p.add_argument("--full-study", action="store_true", help="3 poses x 5 frames per case (default 2 x 4)")
    p.add_argument("--descent-frames", type=int, default=150)
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "pads")
    args = p.parse_args()
    skip = set(args.skip.split(","))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "print" not in skip:
            bench_print(tmp)
        if "calib" not in skip:
            bench_calib()
        if "study" not in skip:
            bench_study(args.out, args.full_study)
        if "design" not in skip:
            bench_design(tmp, args.descent_frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
