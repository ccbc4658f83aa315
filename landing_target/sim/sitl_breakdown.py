"""Where a PX4 SITL touchdown error comes from, split into parts that add up to it exactly.

Frames: ``truth_ne`` is the simulator's own position (HIL_STATE_QUATERNION) in north/east metres
from home, the frame the pad is placed in; ``est_ne``, ``setpoint_ne`` and the targets we send
are in PX4's local NED frame (LOCAL_POSITION_NED, POSITION_TARGET_LOCAL_NED, our LANDING_TARGET
x/y). The two frames differ by the EKF's error ``e = est - truth`` (its origin offset included),
so the pad sits at ``pad + e(t)`` in PX4's frame at time t. At the contact instant c, with the
last target T sent at time s before it::

    truth(c) - pad = (est(c) - sp(c))         control: the vehicle off its own setpoint
                   + (sp(c) - T)              setpoint: PX4's setpoint off our last target
                   + (T - pad - e(s))         target: our target off the pad, in PX4's frame
                   + (e(s) - e(c))            drift: the EKF's error moving after the last target

and the position at land detection adds the slide on the ground after contact.

The contact instant is the first sample within ``CONTACT_BAND_M`` of the pad's plane (height 0)
or of the height the vehicle rests at when PX4 detects the landing, whichever is higher. SIH's
ground is soft: a quadcopter that meets it while its net force is upward is not stopped and
sinks on through it (0.1-0.6 m with PX4's 0.7 m/s landing speed) while it still moves
sideways; a real pad stops it at its plane, so that is where it touched down.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

CONTACT_BAND_M = 0.01


@dataclass(frozen=True)
class TraceRow:
    """One simulator truth sample during the landing, with PX4's latest estimate and setpoint."""

    t_s: float
    truth_ne_m: tuple[float, float]
    height_m: float  # true height above the pad's plane
    est_ne_m: tuple[float, float] | None  # LOCAL_POSITION_NED x/y
    setpoint_ne_m: tuple[float, float] | None  # POSITION_TARGET_LOCAL_NED x/y


@dataclass(frozen=True)
class SentTarget:
    """One LANDING_TARGET sent: its x/y (PX4's local NED) and the truth and estimate then."""

    t_s: float
    target_ne_m: tuple[float, float]
    truth_ne_m: tuple[float, float]
    est_ne_m: tuple[float, float]
    height_m: float


def _v(x: tuple[float, float]) -> np.ndarray[Any, np.dtype[np.float64]]:
    return np.array(x, dtype=np.float64)


def _part(d: np.ndarray[Any, np.dtype[np.float64]]) -> dict[str, Any]:
    return {"ne_m": [round(float(d[0]), 4), round(float(d[1]), 4)], "m": round(float(np.linalg.norm(d)), 4)}


def target_error_ne_m(s: SentTarget, pad_ne_m: tuple[float, float]) -> np.ndarray[Any, np.dtype[np.float64]]:
    """Our target against the pad's position in PX4's frame at the time it was sent."""
    e = _v(s.est_ne_m) - _v(s.truth_ne_m)
    return _v(s.target_ne_m) - _v(pad_ne_m) - e


def contact_row(rows: Sequence[TraceRow]) -> TraceRow | None:
    """The touchdown: the first sample at the pad's plane, or at rest above it (module docstring)."""
    if not rows:
        return None
    rest_m = rows[-1].height_m
    return next((r for r in rows if r.height_m <= max(rest_m, 0.0) + CONTACT_BAND_M), rows[-1])


def breakdown(
    rows: Sequence[TraceRow], sent: Sequence[SentTarget], pad_ne_m: tuple[float, float]
) -> dict[str, Any] | None:
    """The touchdown error's parts (module docstring); None without a contact, an estimate, a
    setpoint and a target sent before it. The last row is the land detection."""
    contact = contact_row(rows)
    if contact is None or contact.est_ne_m is None or contact.setpoint_ne_m is None:
        return None
    before = [s for s in sent if s.t_s <= contact.t_s]
    if not before:
        return None
    last = before[-1]
    pad = _v(pad_ne_m)
    est, sp, tgt = _v(contact.est_ne_m), _v(contact.setpoint_ne_m), _v(last.target_ne_m)
    e_c = est - _v(contact.truth_ne_m)
    e_s = _v(last.est_ne_m) - _v(last.truth_ne_m)
    detected = rows[-1]

    def median_target_error(below_m: float) -> float | None:
        errs = [float(np.linalg.norm(target_error_ne_m(s, pad_ne_m))) for s in before if s.height_m < below_m]
        return round(float(np.median(errs)), 4) if errs else None

    return {
        "contact_error": _part(_v(contact.truth_ne_m) - pad),
        "control": _part(est - sp),
        "setpoint_vs_last_target": _part(sp - tgt),
        "last_target": _part(tgt - pad - e_s),
        "estimate_drift": _part(e_s - e_c),
        "last_target_height_m": round(last.height_m, 3),
        "last_target_before_contact_s": round(contact.t_s - last.t_s, 3),
        "target_error_median_below_3m_m": median_target_error(3.0),
        "target_error_median_below_1m_m": median_target_error(1.0),
        "contact_height_m": round(contact.height_m, 3),
        "land_detected_after_contact_s": round(detected.t_s - contact.t_s, 3),
        "slide_after_contact": _part(_v(detected.truth_ne_m) - _v(contact.truth_ne_m)),
        "land_detected_error_m": round(float(np.linalg.norm(_v(detected.truth_ne_m) - pad)), 4),
        "sank_below_pad_m": round(max(0.0, -detected.height_m), 3),
    }


def write_trace(
    path: Path, rows: Sequence[TraceRow], sent: Sequence[SentTarget], pad_ne_m: tuple[float, float]
) -> None:
    """The landing's rows and targets as one JSON object (``--sitl-trace``), to look into a touchdown."""
    doc = {"pad_ne_m": list(pad_ne_m), "rows": [asdict(r) for r in rows], "sent": [asdict(s) for s in sent]}
    path.write_text(json.dumps(doc))
