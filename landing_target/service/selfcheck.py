"""The daemon's start-up check: one rendered frame through the configured pipeline, before READY.

A config can validate key by key and still fail on every frame (an OpenCV parameter mix, a
calibration whose numbers overflow in the pose solver). This draws the configured board,
straight below the configured camera and filling about half its view, and runs it through a
fresh :class:`~landing_target.pipeline.Pipeline` twice (a full search, then the tracking path).
Any exception, or a frame slower than ``MAX_FRAME_S``, is a :class:`ConfigError`: the daemon
exits 2 with one line instead of reporting READY and failing every frame in the air.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from landing_target.config.model import Config
from landing_target.errors import ConfigError, opencv_reason
from landing_target.model.dictionaries import load_dictionary, marker_bits
from landing_target.pipeline import Pipeline
from landing_target.types import Frame

log = logging.getLogger(__name__)

MAX_FRAME_S = 5.0
DEFAULT_SIZE_PX = (640, 480)


def check_pipeline(config: Config) -> str:
    """Raise :class:`ConfigError` when the pipeline cannot process a frame; else a summary."""
    cam = config.camera.model
    cap = config.camera.capture
    width, height = cam.width_px, cam.height_px
    if width <= 0 or height <= 0:
        width, height = cap.width_px or DEFAULT_SIZE_PX[0], cap.height_px or DEFAULT_SIZE_PX[1]
    where = str(config.file)
    try:
        image = _test_image(config, width, height)
    except ConfigError:
        raise
    except Exception as exc:
        reason = _one_line(exc)
        raise ConfigError(where, "camera.calibration", f"cannot draw a test frame with it ({reason})") from exc
    pipeline = Pipeline(config)
    found = 0
    for seq in range(2):
        t0 = time.perf_counter()
        try:
            result = pipeline.process(Frame(image, seq * 33_000_000, seq))
        except Exception as exc:
            reason = f"{type(exc).__name__}: {_one_line(exc)}"
            raise ConfigError(where, "detector", f"the pipeline fails on a test frame of the board: {reason}") from exc
        took_s = time.perf_counter() - t0
        if took_s > MAX_FRAME_S:
            raise ConfigError(
                where, "detector", f"a test frame took {took_s:.1f} s (more than {MAX_FRAME_S:g} s): check [detector]"
            )
        found += int(result.target is not None)
    summary = f"start-up check: {width}x{height} test frame, board found in {found} of 2"
    log.debug(summary)
    return summary


def _test_image(config: Config, width: int, height: int) -> np.ndarray:
    """The board straight below the camera, filling about half the view: drawn flat, then
    mapped into the image through the camera model's projection of the sheet's corners (a
    homography: the lens's distortion bends the edges only, which the detector tolerates)."""
    board = config.board
    cam = config.camera.model
    dictionary = load_dictionary(None if board.dictionary_file else board.dictionary, board.dictionary_file)
    n = int(dictionary.markerSize) + 2
    x0, x1, y0, y1 = board.extent_m()
    pad = max(m.size_m for m in board.markers) / n * 1.5
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    px_per_m = 800.0 / max(x1 - x0, y1 - y0)
    sheet = np.full((round((y1 - y0) * px_per_m), round((x1 - x0) * px_per_m)), 225, np.uint8)
    for m in sorted(board.markers, key=lambda m: -m.size_m):  # embedded markers drawn last
        cells = np.zeros((n, n), np.uint8)
        cells[1:-1, 1:-1] = marker_bits(dictionary, m.marker_id)
        side = max(n, round(m.size_m * px_per_m))
        patch = cv2.resize(np.where(cells > 0, 225, 30).astype(np.uint8), (side, side), interpolation=cv2.INTER_NEAREST)
        u = round((m.center_m[0] - m.size_m / 2 - x0) * px_per_m)
        v = round((y1 - m.center_m[1] - m.size_m / 2) * px_per_m)
        sheet[max(v, 0) : v + side, max(u, 0) : u + side] = patch[max(-v, 0) :, max(-u, 0) :][
            : sheet.shape[0] - max(v, 0), : sheet.shape[1] - max(u, 0)
        ]
    distance_m = (x1 - x0) * float(cam.camera_matrix[0, 0]) / (0.5 * width)
    rvec = np.array([np.pi, 0.0, 0.0])  # board facing the camera, its top up in the image
    tvec = np.array([-(x0 + x1) / 2, (y0 + y1) / 2, distance_m])
    corners = np.array([[x0, y1, 0.0], [x1, y1, 0.0], [x1, y0, 0.0], [x0, y0, 0.0]], np.float64)
    if cam.lens == "fisheye":
        pts, _ = cv2.fisheye.projectPoints(corners.reshape(-1, 1, 3), rvec, tvec, cam.camera_matrix, cam.dist_coeffs)
    else:
        pts, _ = cv2.projectPoints(corners, rvec, tvec, cam.camera_matrix, cam.dist_coeffs)
    pts = np.asarray(pts, np.float64).reshape(4, 2)
    if not np.all(np.isfinite(pts)):
        raise ConfigError(str(config.file), "camera.calibration", "the lens projects the board to no finite point")
    h, w = sheet.shape
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    homography = cv2.getPerspectiveTransform(src, pts.astype(np.float32))
    image = cv2.warpPerspective(sheet, homography, (width, height), flags=cv2.INTER_AREA, borderValue=128)
    return np.asarray(image, np.uint8)


def _one_line(exc: BaseException) -> str:
    return opencv_reason(exc) if type(exc).__name__ == "error" else " ".join(str(exc).split())[:200]
