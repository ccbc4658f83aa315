"""The PX4 touchdown breakdown: its parts add up to the contact error, and the contact is where
the vehicle met the pad's plane (SIH's soft ground lets it sink on through it), or where it came
to rest when that is above the plane."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from landing_target.sim.sitl_breakdown import SentTarget, TraceRow, breakdown, write_trace

PAD = (4.0, -1.0)


def _row(t: float, truth: tuple[float, float], h: float, e: tuple[float, float], sp: tuple[float, float]) -> TraceRow:
    est = (truth[0] + e[0], truth[1] + e[1])
    return TraceRow(t, truth, h, est, sp)


def _flight() -> tuple[list[TraceRow], list[SentTarget]]:
    e_sent = (0.30, -0.20)
    e_late = (0.36, -0.17)  # the EKF's error moves after the last target
    target = (PAD[0] + e_sent[0] + 0.01, PAD[1] + e_sent[1] - 0.02)  # 1 cm N, 2 cm W of the pad, in PX4's frame
    sent = [SentTarget(9.0, target, (4.05, -1.0), (4.05 + e_sent[0], -1.0 + e_sent[1]), 0.40)]
    sp = (target[0] + 0.03, target[1])  # PX4's setpoint trails our target by 3 cm north
    rows = [_row(8.0 + 0.1 * i, (4.05, -1.0), 1.0 - 0.1 * i, e_sent, sp) for i in range(10)]
    # Height zero at 10.0 s, but the vehicle sinks on to -0.12 m before it stops (at 10.3 s).
    for i, h in enumerate((0.0, -0.05, -0.10, -0.12, -0.12, -0.12)):
        truth = (4.04, -0.95) if i < 3 else (4.03, -0.94)
        rows.append(_row(10.0 + 0.1 * i, truth, h, e_late, sp))
    return rows, sent


def test_the_parts_add_up_to_the_contact_error_and_the_contact_is_at_the_pads_plane() -> None:
    rows, sent = _flight()
    b = breakdown(rows, sent, PAD)
    assert b is not None
    assert b["contact_height_m"] == 0.0 and b["sank_below_pad_m"] == 0.12
    assert abs(b["land_detected_after_contact_s"] - 0.5) < 1e-6
    total = sum(np.array(b[k]["ne_m"]) for k in ("control", "setpoint_vs_last_target", "last_target", "estimate_drift"))
    assert np.allclose(total, b["contact_error"]["ne_m"], atol=2e-4)
    assert np.allclose(b["contact_error"]["ne_m"], [0.04, 0.05], atol=1e-4)
    assert np.allclose(b["last_target"]["ne_m"], [0.01, -0.02], atol=1e-4)
    assert np.allclose(b["setpoint_vs_last_target"]["ne_m"], [0.03, 0.0], atol=1e-4)
    assert np.allclose(b["estimate_drift"]["ne_m"], [-0.06, -0.03], atol=1e-4)
    assert np.allclose(b["slide_after_contact"]["ne_m"], [-0.01, 0.01], atol=1e-4)  # sinking, sideways
    assert b["last_target_height_m"] == 0.4


def test_a_vehicle_resting_above_the_plane_touched_down_where_it_rests() -> None:
    rows, sent = _flight()
    lifted = [TraceRow(r.t_s, r.truth_ne_m, r.height_m + 0.2, r.est_ne_m, r.setpoint_ne_m) for r in rows]
    b = breakdown(lifted, sent, PAD)
    assert b is not None and abs(b["contact_height_m"] - 0.08) < 1e-9 and b["sank_below_pad_m"] == 0.0


def test_no_breakdown_without_a_target_before_contact_or_without_rows(tmp_path: Path) -> None:
    rows, sent = _flight()
    assert breakdown(rows, [], PAD) is None
    assert breakdown([], sent, PAD) is None
    path = tmp_path / "trace.json"
    write_trace(path, rows, sent, PAD)
    doc = json.loads(path.read_text())
    assert len(doc["rows"]) == len(rows) and doc["sent"][0]["height_m"] == 0.4 and doc["pad_ne_m"] == list(PAD)
