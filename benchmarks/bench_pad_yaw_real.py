"""The pad's heading on real videos (issue 15, item 2): what ``[landing] align_yaw`` would turn by.

Two videos of the shared corpus are played as sequences through the daemon's pipeline (OpenCV
detector backend): the aruco1 chessboard video with its whole 18-marker board as the pad, and
the aruco1 hand-held sheet video (a sheet turned and tilted by hand, motion blur) with its
single 5 cm marker 701 as the pad. For every frame with a pose, the turn the aligner computes
from it (``pad_yaw_error_deg``, heading 0: the board's +y toward the nose, the image top being
the nose) is compared with the same turn from an independent pose: OpenCV's own detections of
that frame (the corpus's ``reference_detections.json``, OpenCV 5.1) through ``cv2.solvePnP``
(the board: its marker centres; one marker: its corners, IPPE_SQUARE). Prints the frames
compared, the turns' span, the difference (median, p95, max) and the sign agreement. Run from
the project root:

    nice -n 10 .venv/bin/python benchmarks/bench_pad_yaw_real.py
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_several_pads_real import REAL, VIDEO, configs  # noqa: E402

from landing_target.camera.calibration import load_calibration, write_calibration  # noqa: E402
from landing_target.camera.sources import VideoFileSource  # noqa: E402
from landing_target.config import Config, load_config  # noqa: E402
from landing_target.mavlink.yaw_align import pad_yaw_error_deg  # noqa: E402
from landing_target.replay import replay  # noqa: E402
from landing_target.vision.geometry import R_BODY_CAM_DOWN, rotation_to_quaternion_wxyz  # noqa: E402

SHEET = REAL / "videos" / "aruco1_single_6markers_original.avi"
SHEET_MARKER, SHEET_SIZE_M = 701, 0.05


def _turn(rvec: np.ndarray) -> float:
    r_cam_board, _ = cv2.Rodrigues(rvec)
    return pad_yaw_error_deg(rotation_to_quaternion_wxyz(R_BODY_CAM_DOWN @ r_cam_board), 0.0)


def reference_rvecs(video: Path, cfg: Config) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per frame: the board's pose (rvec, tvec, camera frame) from OpenCV's reference detections
    through cv2.solvePnP (one marker: its corners, IPPE_SQUARE; a board: its marker centres)."""
    ref = json.loads((REAL / "reference_detections.json").read_text())["files"]["videos/" + video.name]
    cam = cfg.camera.model
    k, dist = np.asarray(cam.camera_matrix), np.asarray(cam.dist_coeffs)
    specs = {m.marker_id: m for m in cfg.board.markers}
    out = {}
    for fr in ref["frames"]:
        found = [m for m in fr["markers"] if m["id"] in specs]
        if len(specs) == 1 and len(found) == 1:
            obj = specs[found[0]["id"]].corners_board_m()
            img = np.asarray(found[0]["corners"], dtype=np.float64)
            ok, rvec, tvec = cv2.solvePnP(obj, img, k, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        elif len(found) >= 6:
            obj = np.array([[*specs[m["id"]].center_m, 0.0] for m in found])
            img = np.array([np.mean(np.asarray(m["corners"], dtype=np.float64), axis=0) for m in found])
            ok, rvec, tvec = cv2.solvePnP(obj, img, k, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        else:
            continue
        if ok:
            out[int(fr["frame"])] = (rvec, tvec)
    return out


def reference_turns(video: Path, cfg: Config) -> dict[int, float]:
    """Per frame: the turn from the reference pose."""
    return {i: _turn(rvec) for i, (rvec, _) in reference_rvecs(video, cfg).items()}


def sheet_config(folder: Path) -> Path:
    write_calibration(load_calibration(REAL / "calib" / "aruco1_single_intrinsics.yml"), folder / "sheet.yaml")
    path = folder / "sheet.toml"
    path.write_text(f'''[camera]
calibration = "sheet.yaml"

[board]
dictionary = "DICT_ARUCO_ORIGINAL"
[[board.markers]]
id = {SHEET_MARKER}
center_m = [0.0, 0.0]
size_m = {SHEET_SIZE_M}

[detector]
backend = "opencv"
''')
    return path


def measure(video: Path, cfg: Config, label: str) -> None:
    ref = reference_turns(video, cfg)
    ours = {}
    for i, r in enumerate(replay(cfg, VideoFileSource(video))):
        if r.target is not None:
            ours[i] = pad_yaw_error_deg(r.target.q_body_board_wxyz, 0.0)
    both = sorted(set(ours) & set(ref))
    diff = np.array([(ours[i] - ref[i] + 180.0) % 360.0 - 180.0 for i in both])
    turns = np.array([ours[i] for i in both])
    same_sign = sum(np.sign(ours[i]) == np.sign(ref[i]) for i in both)
    print(f"{video.name} ({label}): the pipeline posed {len(ours)} frames, the reference {len(ref)}; "
          f"compared {len(both)}")  # fmt: skip
    print(f"  the turn align_yaw would ask: {turns.min():+.1f} .. {turns.max():+.1f} deg "
          f"(median {np.median(turns):+.1f})")  # fmt: skip
    print(f"  against the OpenCV-reference pose: median |diff| {np.median(np.abs(diff)):.2f} deg, "
          f"p95 {np.percentile(np.abs(diff), 95):.2f}, max {np.abs(diff).max():.2f}; "
          f"same sign in {same_sign}/{len(both)}")  # fmt: skip


def main() -> int:
    if not VIDEO.is_file() or not SHEET.is_file():
        print(f"{REAL / 'videos'}: the corpus videos are not here; nothing to measure")
        return 0
    with tempfile.TemporaryDirectory(prefix="lt-yaw-real-") as tmp:
        whole_cfg, _, _ = configs(Path(tmp))
        measure(VIDEO, load_config(whole_cfg), "the 18-marker board")
        measure(SHEET, load_config(sheet_config(Path(tmp))), f"marker {SHEET_MARKER} alone")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
