"""Replay recorded frames through the pipeline and describe each frame as JSON.

The per-frame JSON is a stable contract (README, "replay output"): ``frame``, ``t_s``,
``markers`` (board marker ids detected, whether or not a pose was accepted) and ``target``
(null, or the landing point's pose with at least camera_xyz_m, body_frd_m, angle_x_rad,
angle_y_rad, distance_m, reproj_rms_px).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from landing_target.camera.sources import FrameSource
from landing_target.config.model import Config
from landing_target.pipeline import Pipeline
from landing_target.types import FrameResult


def _r(v: float, nd: int = 6) -> float:
    return round(float(v), nd)


def result_to_json(result: FrameResult) -> dict[str, Any]:
    target: dict[str, Any] | None = None
    t = result.target
    if t is not None:
        target = {
            "camera_xyz_m": [_r(v) for v in t.camera_xyz_m],
            "body_frd_m": [_r(v) for v in t.body_frd_m],
            "angle_x_rad": _r(t.angle_x_rad, 7),
            "angle_y_rad": _r(t.angle_y_rad, 7),
            "distance_m": _r(t.distance_m),
            "size_x_rad": _r(t.size_x_rad, 7),
            "size_y_rad": _r(t.size_y_rad, 7),
            "q_body_board_wxyz": [_r(v, 7) for v in t.q_body_board_wxyz],
            "reproj_rms_px": _r(t.reproj_rms_px, 4),
            "marker_ids": list(t.marker_ids),
        }
        if result.pose is not None:
            target["rvec"] = [_r(v, 8) for v in result.pose.rvec]
            target["method"] = result.pose.method
            target["ambiguity"] = _r(result.pose.ambiguity, 4)
        if t.yaw_ambiguous:
            target["yaw_ambiguous"] = True  # the logo alone: its alike orientations (docs/logo-pads.md)
    out: dict[str, Any] = {
        "frame": result.frame_seq,
        "t_s": _r(result.t_capture_ns / 1e9, 6),
        "markers": list(result.board_marker_ids),
        "foreign_ids": list(result.foreign_ids),
        "pad": result.pad,
        "other_pad_ids": list(result.other_pad_ids),
        "target": target,
        "rejected": result.rejected_reason,
        "times_ms": {
            "decode": _r(result.times.decode_ns / 1e6, 3),
            "detect": _r(result.times.detect_ns / 1e6, 3),
            "pose": _r(result.times.pose_ns / 1e6, 3),
        },
    }
    if result.logo is not None:  # only boards with a [board.logo] have the key
        out["logo"] = {"corners_px": [[_r(v, 3) for v in c] for c in result.logo.corners_px],
                       "score": _r(result.logo.score, 4)}
    return out


def replay(config: Config, source: FrameSource, pipeline: Pipeline | None = None) -> Iterator[FrameResult]:
    """Run every frame of ``source`` through the pipeline, in order (the pipeline resets itself
    after a gap in the capture times, as it does live)."""
    pipe = pipeline or Pipeline(config)
    for frame in source:
        decode_ns = int(getattr(source, "decode_ns", 0))
        yield pipe.process(frame, decode_ns=decode_ns)


def is_finite_target(result: FrameResult) -> bool:
    t = result.target
    return t is not None and all(math.isfinite(v) for v in t.camera_xyz_m)
