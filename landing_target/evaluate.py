"""Accuracy of replayed poses against ground truth (synthetic recordings' truth.csv).

Pure: takes results and truth, returns a frozen summary. A frame is *eligible* when at least
one board marker of ``min_side_px`` or more is fully in view (the issue's detectability rule).
Position error is |t_est - t_true| / |t_true|, relative to the range; its statistics are over
eligible frames (the figures' definition), and again over every frame with a pose.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from landing_target.camera.recording import TruthPose
from landing_target.model.board import BoardSpec
from landing_target.model.camera import CameraModel
from landing_target.synth.render import marker_visibility
from landing_target.types import FrameResult


@dataclass(frozen=True)
class AccuracySummary:
    frames: int
    eligible: int
    with_pose: int
    eligible_with_pose: int
    recall: float
    median_error_pct: float
    p95_error_pct: float
    max_error_pct: float
    false_ids: int
    all_median_error_pct: float  # over every frame with a pose, eligible or not
    all_p95_error_pct: float

    def lines(self) -> list[str]:
        return [
            f"frames                 {self.frames}",
            f"eligible (marker >= 20 px fully visible)  {self.eligible}",
            f"pose in eligible       {self.eligible_with_pose} ({100 * self.recall:.2f}%)",
            f"poses in all frames    {self.with_pose}",
            f"position error / range (eligible frames) median {self.median_error_pct:.4f}%  "
            f"p95 {self.p95_error_pct:.4f}%  max {self.max_error_pct:.4f}%",
            f"position error / range (every pose)      median {self.all_median_error_pct:.4f}%  "
            f"p95 {self.all_p95_error_pct:.4f}%",
            f"ids not on the board   {self.false_ids}",
        ]


def position_errors_pct(
    results: Sequence[FrameResult], truth: dict[int, TruthPose], only: set[int] | None = None
) -> list[float]:
    out = []
    for r in results:
        if only is not None and r.frame_seq not in only:
            continue
        tr = truth.get(r.frame_seq)
        if r.pose is None or tr is None:
            continue
        rng = float(np.linalg.norm(tr.tvec_m))
        out.append(100.0 * float(np.linalg.norm(r.pose.tvec_m - tr.tvec_m)) / rng)
    return out


def summarize(
    results: Sequence[FrameResult],
    truth: dict[int, TruthPose],
    camera: CameraModel,
    board: BoardSpec,
    min_side_px: float = 20.0,
) -> AccuracySummary:
    eligible: set[int] = set()
    eligible_pose = 0
    for r in results:
        tr = truth.get(r.frame_seq)
        if tr is None:
            continue
        vis = marker_visibility(camera, board, tr.rvec, tr.tvec_m)
        if any(side >= min_side_px for side in vis.values()):
            eligible.add(r.frame_seq)
            eligible_pose += r.pose is not None
    errs = np.array(position_errors_pct(results, truth, eligible) or [float("nan")])
    all_errs = np.array(position_errors_pct(results, truth) or [float("nan")])
    return AccuracySummary(
        frames=len(results),
        eligible=len(eligible),
        with_pose=sum(r.pose is not None for r in results),
        eligible_with_pose=eligible_pose,
        recall=eligible_pose / len(eligible) if eligible else float("nan"),
        median_error_pct=float(np.median(errs)),
        p95_error_pct=float(np.percentile(errs, 95)),
        max_error_pct=float(np.max(errs)),
        false_ids=sum(len(r.foreign_ids) for r in results),
        all_median_error_pct=float(np.median(all_errs)),
        all_p95_error_pct=float(np.percentile(all_errs, 95)),
    )
