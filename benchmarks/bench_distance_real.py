"""Vision distance on real videos (issue 15, item 3): the DISTANCE_SENSOR the daemon would send.

The two real videos of benchmarks/bench_pad_yaw_real.py (the chessboard with its whole board as
the pad, the hand-held sheet with its 5 cm marker 701 alone) are played as sequences through the
daemon's pipeline; for each frame with a pose, the DISTANCE_SENSOR fields
(``mavlink/distance_sensor.py``: the range along the camera's axis, the camera looking down, to
the pad's plane, and the pose's variance along the pad's normal) are compared with the same range
from an independent pose: OpenCV 5.1's reference detections of that frame through
``cv2.solvePnP``. Prints the range's span, the difference (median, p95; also in % of the range),
and how often the difference is within 2 sigma of the covariance sent (255: unknown, not
counted). Run from the project root:

    nice -n 10 .venv/bin/python benchmarks/bench_distance_real.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_pad_yaw_real import (  # noqa: E402
    SHEET,
    SHEET_MARKER,
    VIDEO,
    configs,
    reference_rvecs,
    sheet_config,
)

from landing_target.camera.sources import VideoFileSource  # noqa: E402
from landing_target.config import Config, load_config  # noqa: E402
from landing_target.mavlink.distance_sensor import distance_fields, readable_range_m  # noqa: E402
from landing_target.replay import replay  # noqa: E402


def plane_range_m(rvec: np.ndarray, tvec: np.ndarray) -> float:
    """Along the camera's axis from its centre to the board's plane (camera frame)."""
    r, _ = cv2.Rodrigues(rvec)
    n = r[:, 2]
    return float(n @ np.asarray(tvec, dtype=np.float64).reshape(3)) / float(n[2])


def measure(video: Path, cfg: Config, label: str) -> None:
    ref = reference_rvecs(video, cfg)
    rng = readable_range_m(cfg.board, cfg.camera.model, cfg.detector.min_marker_side_px)
    rows = []
    for i, r in enumerate(replay(cfg, VideoFileSource(video))):
        if r.target is None or i not in ref:
            continue
        f = distance_fields(r, rng, 0)
        if f is None:
            continue
        want = plane_range_m(*ref[i])
        rows.append((f.current_distance_cm / 100.0, want, f.covariance_cm2))
    got = np.array([g for g, _, _ in rows])
    want = np.array([w for _, w, _ in rows])
    diff = np.abs(got - want)
    known = [(abs(g - w), c) for g, w, c in rows if c != 255]
    within = sum(d <= 2.0 * max(np.sqrt(c) / 100.0, 0.005) for d, c in known)  # 1 cm^2 steps: 0.5 cm floor
    print(f"{video.name} ({label}): {len(rows)} frames with a DISTANCE_SENSOR and a reference pose")
    print(f"  range {want.min():.3f} .. {want.max():.3f} m; |sent - reference| median {100 * np.median(diff):.2f} cm "
          f"({100 * np.median(diff / want):.2f} %), p95 {100 * np.percentile(diff, 95):.2f} cm "
          f"({100 * np.percentile(diff / want, 95):.2f} %)")  # fmt: skip
    print(f"  covariance known in {len(known)}; the difference within 2 sigma of it in {within}")


def main() -> int:
    if not VIDEO.is_file() or not SHEET.is_file():
        print("the corpus videos are not here; nothing to measure")
        return 0
    with tempfile.TemporaryDirectory(prefix="lt-dist-real-") as tmp:
        whole_cfg, _, _ = configs(Path(tmp))
        measure(VIDEO, load_config(whole_cfg), "the 18-marker board")
        measure(SHEET, load_config(sheet_config(Path(tmp))), f"marker {SHEET_MARKER} alone")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
