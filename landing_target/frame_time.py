"""The frame-time rules, each written once.

Every frame carries its capture time (``t_capture_ns``, monotonic clock of the capturing
machine); these rules read it and nothing else:

* :func:`is_gap`: the time since the previous frame that breaks the sequence. After a gap (or
  time going backwards) the previous pose, the detector's tracking and the pose filter say
  nothing about this frame. The pipeline is the one that asks (:meth:`Pipeline.process
  <landing_target.pipeline.Pipeline.process>`), so the daemon, replay and the simulation all
  reset at the same frames and a recording replays to the poses found live.
* :func:`too_old`: a frame older than the limit when it is about to be used is not used. The
  daemon's loop asks before processing and again before sending; the MAVLink sender asks
  when a result is submitted.
* :func:`row_offsets_ns` / :func:`exposure_instant_ns`: under a rolling shutter
  (``[camera] readout_ms`` > 0) row ``r`` of an ``H``-row frame is exposed
  ``((r + 0.5) / H - 0.5) * readout`` after the frame's stamp (the stamp is the mid-exposure
  of the centre row, the convention of :mod:`landing_target.synth.effects`), so a board seen
  in the top rows was exposed up to half a readout before it. The pose step uses the offsets
  for each corner; the observation of a board fitted as rigid carries the mean instant of its
  own rows (:attr:`FrameResult.t_exposure_ns <landing_target.types.FrameResult>`), which the
  MAVLink sender stamps and compensates the attitude at.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt


def frame_age_ns(t_capture_ns: int, now_ns: int) -> int:
    """How long ago the frame was captured (ns; negative if stamped in the future)."""
    return now_ns - t_capture_ns


def too_old(t_capture_ns: int, now_ns: int, max_age_ms: float) -> bool:
    """True when the frame is older than ``max_age_ms`` at ``now_ns`` (the staleness rule)."""
    return frame_age_ns(t_capture_ns, now_ns) > max_age_ms * 1e6


def is_gap(previous_ns: int | None, t_capture_ns: int, max_gap_s: float) -> bool:
    """True when this frame does not continue the sequence that ended at ``previous_ns``:
    time went backwards (or repeated), or more than ``max_gap_s`` passed."""
    if previous_ns is None:
        return False
    return t_capture_ns <= previous_ns or t_capture_ns - previous_ns > max_gap_s * 1e9


Rows = Sequence[float] | npt.NDArray[np.float64]


def row_offsets_ns(rows_px: Rows, height_px: int, readout_ms: float) -> npt.NDArray[np.float64]:
    """Each image row's exposure instant relative to the frame's stamp, ns (float)."""
    rows = np.asarray(rows_px, dtype=np.float64)
    return np.asarray(((rows + 0.5) / height_px - 0.5) * readout_ms * 1e6, dtype=np.float64)


def exposure_instant_ns(
    t_capture_ns: int, rows_px: Rows, height_px: int, readout_ms: float
) -> int:
    """When the rows ``rows_px`` (a board's corners) were exposed, on the frame's clock: the
    frame's stamp plus their mean row offset (the stamp itself under a global shutter)."""
    if readout_ms <= 0 or len(rows_px) == 0:
        return t_capture_ns
    return t_capture_ns + round(float(np.mean(row_offsets_ns(rows_px, height_px, readout_ms))))
