"""How well detected corners fit a rigid board, on real photos of boards with known layout and
calibration: a figure that does not take OpenCV's own corners as the truth.

For each photo, one board pose is fitted (SQPNP + Levenberg-Marquardt, the photo's published
calibration) to every detected corner of the board's markers; the RMS reprojection error says
how consistent the corners are with the board (lower is better; what is left includes the
calibration's and the board file's own errors). Rows: OpenCV's reference detections (default
parameters, no corner refinement), ours as configured, and ours with the search's limit on how
far the edge fit may move a contour corner raised (``--max-refine-shift``, the config's
``[detector] max_refine_shift_px``; 1.5 px is the default).

    .venv/bin/python benchmarks/corpus_geometry.py [--corpus PATH] [--max-refine-shift 3.0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from landing_target.camera.calibration import load_calibration
from landing_target.config.model import DetectorConfig
from landing_target.corpus import aruco1_board, board_rms_px, charuco_board, detector_for, image_gray, reference_frames

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corpus", type=Path, default=ROOT.parent / "shared" / "corpus" / "real")
    ap.add_argument("--max-refine-shift", type=float, default=3.0)
    args = ap.parse_args()
    c = args.corpus
    if not (c / "reference_detections.json").is_file():
        print(f"{c}: no corpus here")
        return 2
    cases = [
        ("images/aruco1_board_24markers_original.png", "DICT_ARUCO_ORIGINAL",
         aruco1_board(c / "boards/aruco1_board_meters.yml"), "calib/aruco1_board_intrinsics.yml"),
        ("images/aruco1_chessboard_frame_original.png", "DICT_ARUCO_ORIGINAL",
         aruco1_board(c / "boards/aruco1_chessboardinfo_meters.yml"), "calib/aruco1_chessboard_intrinsics.yml"),
    ] + [
        (f"images/ocv_charuco_5x7_6x6_250_calib_0{k}.jpg", "DICT_6X6_250", charuco_board(),
         "calib/ocv_tutorial_camera_charuco.yml")
        for k in range(4)
    ]
    refs = {r.file: r for r in reference_frames(c, videos=False)}
    default_shift = DetectorConfig().max_refine_shift_px
    rows: list[tuple[str, float | None]] = [("OpenCV default (reference)", None), ("ours", default_shift),
                                            (f"ours, shift limit {args.max_refine_shift:g} px", args.max_refine_shift)]
    names = ["aruco1 board", "aruco1 chess"] + [f"charuco {k}" for k in range(4)]
    print(f"{'board-pose RMS reprojection (px)':<34}" + "".join(f"{n:>14}" for n in names))
    for label, shift in rows:
        cells = []
        for file, dictionary, board, calib in cases:
            camera = load_calibration(c / calib)
            if shift is None:
                found = {m.marker_id: m.corners_px for m in refs[file].markers}
            else:
                det = detector_for(c, dictionary, DetectorConfig(max_refine_shift_px=shift))
                found = {d.marker_id: d.corners_px for d in det.detect(image_gray(c, file))}
            rms = board_rms_px(found, board, camera)
            cells.append(f"{rms:>14.3f}" if rms is not None else f"{'-':>14}")
        print(f"{label:<34}" + "".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
