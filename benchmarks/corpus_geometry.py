"""How well detected corners fit a rigid board, on real photos of boards with known layout and
calibration: a figure that does not take OpenCV's own corners as the truth.

For each photo, one board pose is fitted (SQPNP + Levenberg-Marquardt, the photo's published
calibration) to every detected corner of the board's markers; the RMS reprojection error says
how consistent the corners are with the board (lower is better; what is left includes the
calibration's and the board file's own errors). Rows: OpenCV's reference detections (default
parameters, no corner refinement), ours as configured, and ours with the search's limit on how
far the edge fit may move a contour corner raised (``--max-refine-shift``; 1.5 px is the default).

    .venv/bin/python benchmarks/corpus_geometry.py [--corpus PATH] [--max-refine-shift 3.0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

import landing_target.vision.detect_opencv as detect_opencv
from landing_target.camera.calibration import load_calibration
from landing_target.camera.model import CameraModel
from landing_target.config.model import DetectorConfig
from landing_target.corpus import detector_for, image_gray, reference_frames

ROOT = Path(__file__).resolve().parents[1]
Board = dict[int, np.ndarray]  # marker id -> 4x3 corners, metres


def aruco1_board(path: Path) -> Board:
    """An ArUco-1 board file (``aruco_bc_markers``: id and four 3-D corners each)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    node = fs.getNode("aruco_bc_markers")
    out: Board = {}
    for k in range(node.size()):
        item = node.at(k)
        corners = item.getNode("corners")
        out[int(item.getNode("id").real())] = np.array(
            [[corners.at(i).at(j).real() for j in range(3)] for i in range(4)]
        )
    return out


def charuco_board() -> Board:
    """OpenCV's tutorial ChArUco board: 5x7 squares of 40 mm, markers of 20 mm, DICT_6X6_250."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    b = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02, d)
    return {int(i): np.asarray(o).reshape(4, 3) for i, o in zip(b.getIds().ravel(), b.getObjPoints(), strict=True)}


def board_rms_px(found: dict[int, np.ndarray], board: Board, camera: CameraModel) -> float | None:
    """RMS reprojection error of the best board pose through ``found``'s corners. The board
    files' corner order may start at another corner than OpenCV's: all four are tried."""
    ids = [i for i in found if i in board]
    if len(ids) < 3:
        return None
    img = np.concatenate([found[i] for i in ids]).astype(np.float64)
    best = None
    for shift in range(4):
        obj = np.concatenate([np.roll(board[i], shift, axis=0) for i in ids]).astype(np.float64)
        _, rv, tv = cv2.solvePnP(obj, img, camera.camera_matrix, camera.dist_coeffs, flags=cv2.SOLVEPNP_SQPNP)
        rv, tv = cv2.solvePnPRefineLM(obj, img, camera.camera_matrix, camera.dist_coeffs, rv, tv)
        proj, _ = cv2.projectPoints(obj, rv, tv, camera.camera_matrix, camera.dist_coeffs)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        best = rms if best is None else min(best, rms)
    return best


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
    default_shift = detect_opencv.MAX_REFINE_SHIFT_PX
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
                detect_opencv.MAX_REFINE_SHIFT_PX = shift
                det = detector_for(c, dictionary, DetectorConfig())
                found = {d.marker_id: d.corners_px for d in det.detect(image_gray(c, file))}
            rms = board_rms_px(found, board, camera)
            cells.append(f"{rms:>14.3f}" if rms is not None else f"{'-':>14}")
        print(f"{label:<34}" + "".join(cells))
    detect_opencv.MAX_REFINE_SHIFT_PX = default_shift
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
