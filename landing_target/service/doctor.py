"""Field diagnostics: is everything the service needs there and right? One row per check.

Checks, in order: the camera opens and delivers frames at the expected rate; the exposure in
force and the smear it gives at a typical correction rate; the frames match the calibration;
the board is detected (if it is in view: not seeing it is a warning, not a failure); the
pipeline keeps up with the frame rate; the link sees an autopilot and its precision-landing
parameters agree with the config (the link's own check); the recording directory is writable
with room for the budget.
"""

from __future__ import annotations

import logging
import os
import shutil
import statistics
import threading
import time
from dataclasses import dataclass
from typing import Literal

from landing_target.camera.exposure import (
    TYPICAL_CORRECTION_RATE_DEG_S,
    ExposureReport,
    longest_exposure_us,
    smear_px,
)
from landing_target.camera.live import CameraLost, CorruptFrame, SourceEnded, check_source, open_live_source
from landing_target.clock import SystemClock
from landing_target.config.model import Config
from landing_target.errors import ConfigError, InputError
from landing_target.mavlink.component import MavlinkComponent
from landing_target.pipeline import Pipeline
from landing_target.service.recorder import default_directory
from landing_target.types import Frame

log = logging.getLogger(__name__)

Verdict = Literal["PASS", "WARN", "FAIL", "SKIP"]


@dataclass(frozen=True)
class Check:
    name: str
    verdict: Verdict
    detail: str


def _camera_checks(config: Config, seconds: float) -> tuple[list[Check], list[Frame]]:
    checks: list[Check] = []
    try:
        spec = check_source(config.camera, config.file)
    except ConfigError as exc:
        return [Check("camera", "FAIL", exc.detail)], []
    stop = threading.Event()
    try:
        source = open_live_source(config.camera, spec, SystemClock(), sleep=stop.wait)
    except CameraLost as exc:
        return [Check("camera opens", "FAIL", str(exc))], []
    frames: list[Frame] = []
    corrupt = 0
    error = ""
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            try:
                frames.append(source.read())
            except CorruptFrame:
                corrupt += 1
            except SourceEnded:
                break
            except CameraLost as exc:
                error = str(exc)
                break
        exposure = source.exposure()
    finally:
        source.close()
    checks.append(Check("camera opens", "PASS", f"{config.camera.source}"))
    if error or len(frames) < 2:
        checks.append(
            Check("camera delivers", "FAIL", error or f"only {len(frames)} frame(s) in {seconds:g} s")
        )
        return checks, frames
    span_s = (frames[-1].t_capture_ns - frames[0].t_capture_ns) / 1e9
    fps = (len(frames) - 1) / span_s if span_s > 0 else 0.0
    expected = config.camera.fps or source.fps
    if expected:
        verdict: Verdict = "PASS" if fps >= 0.9 * expected else "FAIL"
        detail = f"{fps:.1f} fps (expected {expected:g})"
    else:
        verdict, detail = "PASS", f"{fps:.1f} fps"
    if corrupt:
        detail += f", {corrupt} corrupt frame(s)"
        verdict = "WARN" if verdict == "PASS" else verdict
    checks.append(Check("camera frame rate", verdict, detail))
    checks.append(exposure_check(config, exposure, frames[-1]))
    f = frames[-1]
    cam = config.camera.model
    if cam.width_px == 0 or (cam.width_px, cam.height_px) == (f.width_px, f.height_px):
        checks.append(Check("calibration size", "PASS", f"{f.width_px}x{f.height_px}"))
    elif config.camera.scale_intrinsics:
        checks.append(
            Check("calibration size", "WARN", f"frames {f.width_px}x{f.height_px}, calibration "
                  f"{cam.width_px}x{cam.height_px}: scaled (recalibrating at this size is better)")
        )  # fmt: skip
    else:
        checks.append(
            Check("calibration size", "FAIL", f"frames {f.width_px}x{f.height_px} but "
                  f"{config.camera.calibration_file.name} is for {cam.width_px}x{cam.height_px}")
        )  # fmt: skip
    return checks, frames


def exposure_check(config: Config, report: ExposureReport, frame: Frame) -> Check:
    """The exposure in force, and a warning when it smears more than 1 px while the vehicle turns
    at a typical correction rate (30 deg/s), at the calibrated focal length (scaled to the frame)."""
    cam = config.camera.model
    scale = frame.width_px / cam.width_px if cam.width_px else 1.0
    focal_px = max(cam.fx, cam.fy) * scale
    rate = TYPICAL_CORRECTION_RATE_DEG_S
    longest = longest_exposure_us(focal_px, 1.0, rate)
    time_us = report.time_us
    bound = ""
    if time_us is None and report.max_time_us is not None:
        time_us, bound = report.max_time_us, "up to "
    if time_us is None:
        return Check("camera exposure", "WARN", f"{report.describe()}: the exposure is not known, so neither is the "
                     f"smear; at f = {focal_px:.0f} px keep it under {longest:.0f} us "
                     "([camera.exposure] mode = 'shutter' or max_time_us)")  # fmt: skip
    smear = smear_px(time_us, focal_px, rate)
    detail = f"{report.describe()}; smear at {rate:g} deg/s {bound}{smear:.2f} px (f = {focal_px:.0f} px)"
    if smear > 1.0:
        return Check("camera exposure", "WARN", f"{detail} > 1 px: keep the exposure under {longest:.0f} us")
    return Check("camera exposure", "PASS", detail)


def _pipeline_checks(config: Config, frames: list[Frame]) -> list[Check]:
    if not frames:
        return [Check("board in view", "SKIP", "no frames"), Check("pipeline speed", "SKIP", "no frames")]
    pipeline = Pipeline(config)
    times_ms = []
    found = 0
    distances = []
    try:
        for frame in frames[-30:]:
            t0 = time.perf_counter_ns()
            result = pipeline.process(frame)
            times_ms.append((time.perf_counter_ns() - t0) / 1e6)
            if result.target is not None:
                found += 1
                distances.append(result.target.distance_m)
    except InputError as exc:
        return [Check("board in view", "FAIL", str(exc)), Check("pipeline speed", "SKIP", "")]
    n = min(len(frames), 30)
    if found:
        board = Check(
            "board in view", "PASS", f"pose in {found}/{n} frames, {statistics.median(distances):.2f} m away"
        )
    else:
        board = Check(
            "board in view", "WARN", f"no pose in {n} frames (fine if the pad is not under the camera)"
        )
    median_ms = statistics.median(times_ms[1:] or times_ms)  # the first frame builds the detector
    period_ms = 1e3 / (config.camera.fps or 30.0)
    speed: Verdict = "PASS" if median_ms < period_ms else "WARN"
    return [
        board,
        Check("pipeline speed", speed, f"median {median_ms:.1f} ms per frame (period {period_ms:.1f} ms)"),
    ]


def _link_checks(config: Config, timeout_s: float) -> list[Check]:
    if not config.mavlink.url:
        return [Check("link", "FAIL", "[mavlink] url is not set")]
    from landing_target.service.link import MavlinkSink

    clock = SystemClock()
    sink = MavlinkSink(config, clock)
    comp = sink.sender.component
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not comp.params_done:
            sink.poll(clock.monotonic_ns())
            time.sleep(0.01)
        state = sink.poll(clock.monotonic_ns())
    finally:
        sink.close()
    checks = [Check("link opens", "PASS" if state.connected else "FAIL", state.detail), signing_check(comp)]
    ap = comp.autopilot
    if comp.undecided:
        checks.append(Check("autopilot", "FAIL", f"{comp.choice}; set [mavlink] system_id to the vehicle to land"))
        return checks
    if ap is None:
        checks.append(Check("autopilot", "FAIL", f"no autopilot heartbeat within {timeout_s:g} s"))
        return checks
    verified = "verified: it answers our parameter reads" if comp.verified else "not verified: no parameter answered"
    others = sum(comp.ignored.values())
    ignored = f"; {others} other heartbeats ignored ({', '.join(sorted(comp.ignored))})" if others else ""
    checks.append(
        Check(
            "autopilot",
            "PASS" if comp.verified else "WARN",
            f"{ap.describe()}, chosen because {comp.choice}; {verified}{ignored}",
        )
    )
    if not comp.params_done:
        checks.append(Check("autopilot parameters", "WARN", "not all parameters answered in time"))
    elif comp.advice:
        checks.extend(Check("autopilot parameters", "WARN", a.line()) for a in comp.advice)
    else:
        checks.append(Check("autopilot parameters", "PASS", "agree with the config"))
    return checks


def signing_check(comp: MavlinkComponent) -> Check:
    """Does the autopilot sign (its component-1 HEARTBEAT), does our key verify it, do we sign."""
    heard = comp.autopilot_signing
    sysid = comp.autopilot.system_id if comp.autopilot is not None else (next(iter(heard)) if len(heard) == 1 else None)
    ours = comp.signing_report()[-1]
    what = heard.get(sysid, "") if sysid is not None else ""
    if not what:
        return Check("signing", "SKIP", f"no autopilot HEARTBEAT to judge; {ours}")
    line = f"system {sysid} {what}; {ours}"
    keyed = comp.signing_clock is not None
    if "our key matches" in what or (not keyed and "does not sign" in what):
        return Check("signing", "PASS", line)
    cannot = "has no MAVLink signing" in what  # PX4: nothing to put our key on (docs/mavlink.md)
    if keyed and cannot and not comp.require_signed:
        return Check("signing", "WARN", line + " (our signing protects nothing on this autopilot)")
    if keyed and "does not sign" in what and not comp.require_signed:
        return Check("signing", "WARN", line + " (run `landing-target signing` to put our key on it)")
    if keyed and cannot:
        why = "we drop all its messages; set [mavlink] require_signed_incoming = false (or no signing_key_file)"
    elif not keyed:
        why = "an autopilot that signs drops our unsigned LANDING_TARGET; set [mavlink] signing_key_file to its key"
    elif "does not sign" in what:
        why = "we drop its unsigned messages; run `landing-target signing` (or require_signed_incoming = false)"
    else:
        why = "each side drops the other's messages; run `landing-target signing` to give it our key"
    return Check("signing", "FAIL", f"{line}: {why}")


def _disk_check(config: Config) -> Check:
    if config.recording.mode == "never":
        return Check("recording disk", "SKIP", "recording.mode = never")
    directory = default_directory(config)
    probe = directory
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        return Check("recording disk", "FAIL", f"{directory}: not writable by this user")
    free_mb = shutil.disk_usage(probe).free / 1e6
    budget = config.recording.budget_mb
    if free_mb >= budget:
        return Check("recording disk", "PASS", f"{directory}: {free_mb:.0f} MB free, budget {budget:.0f} MB")
    return Check(
        "recording disk",
        "WARN",
        f"{directory}: {free_mb:.0f} MB free is less than the {budget:.0f} MB budget",
    )


def run_checks(config: Config, camera_seconds: float = 2.0, link_timeout_s: float = 5.0) -> list[Check]:
    checks, frames = _camera_checks(config, camera_seconds)
    checks += _pipeline_checks(config, frames)
    checks += _link_checks(config, link_timeout_s)
    checks.append(_disk_check(config))
    return checks


def format_table(checks: list[Check]) -> str:
    width = max(len(c.name) for c in checks)
    lines = [f"{'check':<{width}}  result  detail", f"{'-' * width}  ------  ------"]
    lines += [f"{c.name:<{width}}  {c.verdict:<6}  {c.detail}" for c in checks]
    return "\n".join(lines)
