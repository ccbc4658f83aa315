"""The rolling-shutter pose on real footage (issue 13, item 3's evidence beyond our renderer).

    nice -n 10 .venv/bin/python benchmarks/bench_rolling_real.py [--readouts 0,10,20,30]

The corpus's real sequence with a known board and calibration (``../shared/corpus/real``:
``videos/aruco1_chessboard_original.avi``, a 30 fps MJPEG webcam clip of the 18-marker ArUco-1
board moved by hand, 149 frames) is played as a sequence through the daemon's own path
(:func:`landing_target.replay.replay`, one pipeline, tracking across frames) with
``[camera] readout_ms`` at each value (the webcam's readout is not published; 0 is the rigid
board), and, frame by frame, through OpenCV's defaults (``ArucoDetector`` + SQPNP over every
board corner). Per setting: frames with a pose, and the held-out marker error: for every
frame with 4+ board markers, each marker in turn is left out, the pose (and, with a readout,
the board's motion) fitted to the others, and the left-out marker's corners predicted (each
at its own row's instant) and compared with where they were detected (RMS px). There is no
ground truth here; this is how well the camera model explains the real image, judged on
corners the fit did not see. The last column counts the poses the camera-jitter model
(:mod:`landing_target.vision.pose_vibration`) took.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_accuracy import REAL, real_config  # noqa: E402
from bench_degradation import baseline_frame  # noqa: E402

from landing_target.camera.sources import VideoFileSource  # noqa: E402
from landing_target.config.model import Config  # noqa: E402
from landing_target.model.camera import project_points  # noqa: E402
from landing_target.replay import replay  # noqa: E402
from landing_target.types import MarkerDetection  # noqa: E402
from landing_target.vision import pose_rolling  # noqa: E402
from landing_target.vision.detect_opencv import baseline_detector  # noqa: E402
from landing_target.vision.pose import estimate_pose, ideal_pixels  # noqa: E402

VIDEO = "videos/aruco1_chessboard_original.avi"


def held_out(config: Config, dets: tuple[MarkerDetection, ...], height: int, readout_ms: float) -> list[float]:
    """RMS px of each left-out marker's corners, predicted from a fit to the others."""
    import cv2

    camera = config.camera.model
    board = config.board
    on = [d for d in dets if board.marker(d.marker_id) is not None]
    out: list[float] = []
    if len(on) < 4:
        return out
    k = camera.camera_matrix
    for i, d in enumerate(on):
        rest = on[:i] + on[i + 1 :]
        res = estimate_pose(rest, board, camera, replace(config.pose, max_reproj_rms_px=1e9))
        if res.pose is None:
            continue
        rvec, tvec = res.pose.rvec, res.pose.tvec_m
        left = board.corners_by_id_m[d.marker_id]
        if readout_ms > 0:
            obj = np.concatenate([board.corners_by_id_m[m.marker_id] for m in rest])
            px = np.concatenate([m.corners_px for m in rest])
            fit = pose_rolling.fit(obj, ideal_pixels(camera, px), px[:, 1], height, readout_ms / 1e3, k,
                                   rvec, tvec, None, reweight=False)
            if fit is None:
                continue
            r, _ = cv2.Rodrigues(fit.rvec)
            p = left @ r.T + fit.tvec_m
            tau = pose_rolling.row_offsets_s(d.corners_px[:, 1], height, readout_ms / 1e3)
            om, v = fit.motion.omega_rad_s, fit.motion.v_m_s
            p = p + tau[:, None] * (np.cross(om, p) + v)
        else:
            r, _ = cv2.Rodrigues(rvec)
            p = left @ r.T + tvec
        pred = project_points(camera, p)
        out.append(float(np.sqrt(np.mean(np.sum((pred - d.corners_px) ** 2, axis=1)))))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--readouts", default="0,10,20,30", help="[camera] readout_ms values, ms")
    args = ap.parse_args()
    if not (REAL / VIDEO).is_file():
        print(f"{REAL / VIDEO}: not here; nothing to measure")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        base_cfg = real_config(Path(tmp), "DICT_ARUCO_ORIGINAL", "boards/aruco1_chessboardinfo_meters.yml",
                               REAL / "calib/aruco1_chessboard_intrinsics.yml", True)
        det = baseline_detector(base_cfg.board)
        n = base_pose = 0
        for f in VideoFileSource(REAL / VIDEO):
            b = baseline_frame(det, base_cfg, f.image, f.seq, f.t_capture_ns)
            n += 1
            base_pose += b.pose is not None
        print(f"{VIDEO}: {n} frames; OpenCV defaults + SQPNP: a pose in {base_pose}")
        print(f"{'readout_ms':>10} {'poses':>6} {'rejected':>8} {'held-out markers':>16} "
              f"{'median px':>10} {'p95 px':>8} {'jitter':>8}")
        for ro in (float(x) for x in args.readouts.split(",")):
            cfg = replace(base_cfg, camera=replace(base_cfg.camera, readout_ms=ro))
            results = list(replay(cfg, VideoFileSource(REAL / VIDEO)))
            poses = sum(r.pose is not None for r in results)
            rejected = sum(r.pose is None and r.rejected_reason is not None for r in results)
            errs: list[float] = []
            height = cfg.camera.model.height_px
            for r in results:
                errs += held_out(cfg, r.detections, height, ro)
            # Poses the camera's jitter model took (pose_vibration's tones, or the measured
            # jitter's allowance): a hand-held webcam has no props, so any here are suspect.
            shaken = sum(r.pose is not None and ("+vib" in r.pose.method or "+jitter" in r.pose.method)
                         for r in results)
            print(f"{ro:>10g} {poses:>6d} {rejected:>8d} {len(errs):>16d} {np.median(errs):>10.3f} "
                  f"{np.percentile(errs, 95):>8.3f} {shaken:>8d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
