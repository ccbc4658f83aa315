"""What the page derives from a :class:`~.status.LiveStatus`: the parameter table with the
PLND_LAG advice, and the doctor's table from the running daemon (pure; the web thread calls them).

The running daemon owns the camera and the link, so the doctor on demand does not open them
again as ``landing-target doctor`` does: it judges what the daemon measures (rate, sizes, the
board, latency, the autopilot, its parameters, signing) and checks the disk the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from landing_target.config.model import Config
from landing_target.mavlink.params import Expectations, check_params, param_names
from landing_target.service.doctor import Check, _disk_check
from landing_target.service.web.status import LiveStatus

# The least LANDING_TARGET latencies measured before the PLND_LAG advice is given.
MIN_LATENCY_SAMPLES = 30


@dataclass(frozen=True)
class ParamRow:
    name: str
    current: float | None
    wanted: float | None  # None: no advice (agrees, or nothing to compare with)
    reason: str


def measured_latency_s(status: LiveStatus) -> float | None:
    p50 = status.latency_ms[0]
    if status.latency_samples < MIN_LATENCY_SAMPLES or not math.isfinite(p50):
        return None
    return p50 / 1e3


def param_table(status: LiveStatus, config: Config) -> tuple[str | None, list[ParamRow]]:
    """(kind, one row per parameter the autopilot's precision landing reads), the advice checked
    against the latency measured now (median over the last LANDING_TARGET sent)."""
    kind = status.link.kind
    if kind is None:
        return None, []
    params = dict(status.link.params)
    expect = Expectations(
        config.camera.mount.offset_frd_m, measured_latency_s(status), config.mavlink.max_frame_age_ms / 1e3
    )
    advice = {a.param: a for a in check_params(kind, params, expect)} if status.link.params_done else {}
    rows = []
    for name in param_names(kind):
        a = advice.get(name)
        if a is not None:
            rows.append(ParamRow(name, a.current, a.wanted, a.reason))
        else:
            rows.append(ParamRow(name, params.get(name), None, "ok" if name in params else "not reported"))
    return kind, rows


def lag_advice(status: LiveStatus, config: Config) -> str:
    """One sentence: what PLND_LAG (ArduPilot) should be given the latency measured now."""
    latency = measured_latency_s(status)
    if latency is None:
        return f"not enough LANDING_TARGET sent yet to measure the latency (need {MIN_LATENCY_SAMPLES})"
    kind, rows = param_table(status, config)
    if kind != "ardupilot":
        return f"capture-to-send latency {latency * 1e3:.0f} ms (PLND_LAG is ArduPilot's; see PLD_BTOUT for PX4)"
    row = next(r for r in rows if r.name == "PLND_LAG")
    if row.current is None:
        return f"capture-to-send latency {latency * 1e3:.0f} ms; PLND_LAG not reported by the autopilot"
    if row.wanted is None:
        return f"PLND_LAG {row.current:g} s matches the measured latency {latency * 1e3:.0f} ms"
    return f"set PLND_LAG = {row.wanted:g} (now {row.current:g}): {row.reason}"


def live_checks(status: LiveStatus | None, config: Config) -> list[Check]:
    """The doctor's table for the running daemon."""
    if status is None:
        return [Check("daemon", "FAIL", "no status yet: the processing loop has not ticked"), _disk_check(config)]
    snap = status.loop
    checks: list[Check] = []
    if snap.camera == "streaming":
        want = status.camera_fps_expected
        rate = f"{snap.fps:.1f} fps"
        if want and snap.fps < 0.8 * want:
            checks.append(Check("camera rate", "WARN", f"{rate}, expected {want:g}"))
        else:
            checks.append(Check("camera rate", "PASS", rate + (f" (expected {want:g})" if want else "")))
    else:
        checks.append(Check("camera", "FAIL", f"{snap.camera}: {status.camera_detail}"))
    t = status.target
    cam = config.camera.model
    if t is not None:
        size_ok = (t.width_px, t.height_px) == (cam.width_px, cam.height_px) or config.camera.scale_intrinsics
        checks.append(
            Check(
                "calibration size",
                "PASS" if size_ok else "FAIL",
                f"frames {t.width_px}x{t.height_px}, calibration {cam.width_px}x{cam.height_px}",
            )
        )
        if t.found:
            checks.append(Check("board in view", "PASS", f"markers {list(t.marker_ids)} at {t.distance_m:.2f} m"))
        else:
            why = f" ({t.rejected})" if t.rejected else ""
            checks.append(Check("board in view", "WARN", f"not seen in the last frame{why}"))
    period_ms = 1e3 / snap.fps if snap.fps > 0 else None
    dp = status.detect_pose_p50_ms
    if math.isfinite(dp) and period_ms is not None:
        per = f"detect+pose median {dp:.1f} ms per {period_ms:.1f} ms frame"
        checks.append(Check("pipeline keeps up", "PASS" if dp < period_ms else "WARN", per))
    p50, p90, p99, _mx = status.latency_ms
    if status.latency_samples:
        limit = config.mavlink.max_frame_age_ms
        checks.append(
            Check(
                "latency",
                "PASS" if p99 < limit else "WARN",
                f"capture to send p50 {p50:.1f} / p90 {p90:.1f} / p99 {p99:.1f} ms (limit {limit:g} ms); "
                f"{snap.stale_dropped} stale, {snap.late_not_sent} late",
            )
        )
    link = status.link
    checks.append(Check("link", "PASS" if snap.link != "down" else "FAIL", status.link_detail or snap.link))
    if link.signing is not None:
        verdict, detail = link.signing
        checks.append(Check("signing", verdict, detail))
    if link.autopilot is None:
        checks.append(Check("autopilot", "FAIL", link.choice or "no autopilot heartbeat"))
    else:
        ver = "verified: it answers our parameter reads" if link.verified else "not verified: no parameter answered"
        checks.append(Check("autopilot", "PASS" if link.verified else "WARN", f"{link.autopilot}; {ver}"))
        if not link.params_done:
            checks.append(Check("autopilot parameters", "WARN", "not all parameters answered yet"))
        else:
            _kind, rows = param_table(status, config)
            bad = [r for r in rows if r.wanted is not None]
            if bad:
                checks.extend(
                    Check("autopilot parameters", "WARN", f"set {r.name} = {r.wanted:g} (now "
                          f"{'missing' if r.current is None else f'{r.current:g}'}): {r.reason}")
                    for r in bad
                )  # fmt: skip
            else:
                checks.append(Check("autopilot parameters", "PASS", "agree with the config and the latency"))
    checks.append(Check("mode", "PASS", f"{snap.mode or 'unknown'} ({'active' if snap.active else 'idle'})"))
    checks.append(_disk_check(config))
    return checks
