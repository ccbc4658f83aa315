"""What one SITL flight measured (:class:`BridgeResult`) and the JSON summary the bridge prints
for it, a failed flight included. Filled in by :mod:`.sitl_bridge`; frames as there (local NED
around home)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from landing_target.sim.sitl_camera import FrameStats

# A landing with a gap longer than this (s) between LANDING_TARGETs is marked as such.
TARGET_GAP_S = 1.0

@dataclass
class BridgeResult:
    autopilot: str
    landed: bool = False
    failure: str | None = None  # None when landed: else the phase and the autopilot's last words
    touchdown_error_m: float | None = None
    touchdown_rest_error_m: float | None = None  # PX4: where SIH let it come to rest (sitl_breakdown)
    touchdown_estimate_error_m: float | None = None  # from the autopilot's own position estimate
    time_to_land_s: float | None = None
    frames: int = 0
    frames_with_target: int = 0
    messages_sent: int = 0
    # The pad's centre first in the picture while the autopilot looks for a target: ArduPilot's
    # AC_PrecLand runs in every mode once armed ("Target Found" may come during the climb), PX4's
    # precland only once its mode is on (after a --sitl-hold, say).
    pad_in_view_s: float | None = None
    target_found_s: float | None = None
    # Before the landing, with --sitl-hold: the spread of the autopilot's own position estimate
    # about its own mean (horizontal RMS, north/east SD): the floor under any precision landing.
    hold_rms_m: float | None = None
    hold_axis_sd_m: tuple[float, float] | None = None
    # The same against the setpoint the autopilot reports, where it reports one it uses (PX4;
    # ArduCopter reports (0, 0, 0) through a GUIDED takeoff's hold).
    hold_setpoint_rms_m: float | None = None
    status: list[tuple[float, str]] = field(default_factory=list)
    sitl_restarts: list[str] = field(default_factory=list)  # why each failed start was abandoned
    landing: FrameStats = field(default_factory=FrameStats)
    camera_fps: float = 0.0
    seed: int = 0
    pad_ne_m: tuple[float, float] = (0.0, 0.0)
    blank_below_m: float = 0.0
    dropped: dict[str, int] = field(default_factory=dict)
    commands: list[str] = field(default_factory=list)
    # ArduCopter: where the camera's and the touchdown's position came from (SIM_STATE moves in
    # 1 cm steps; the SITL's dataflash log has the exact one, :mod:`.sitl_truth`), and the
    # stepping error removed at touchdown.
    truth_source: str = ""
    signing: str | None = None  # None: no signing; else what was set up and whether we signed
    truth_correction_ne_m: tuple[float, float] | None = None
    touchdown_yaw_deg: float | None = None  # the simulator's own heading at touchdown
    landing_start_yaw_deg: float | None = None  # ... and as the landing mode was entered
    # ... and as the landing first came down through each of HEADING_MARKS_M (metres: degrees)
    heading_by_height_deg: dict[str, float] = field(default_factory=dict)
    yaw_turns: list[str] = field(default_factory=list)  # [landing] align_yaw: turns asked, acks
    # [landing] distance_sensor: (sent - true) range along the body's down axis to the pad's plane,
    # per DISTANCE_SENSOR sent; and the autopilot's own RANGEFINDER reading against the same truth.
    distance_errors_m: list[tuple[float, float]] = field(default_factory=list)  # (true range, error)
    autopilot_range_errors_m: list[tuple[float, float]] = field(default_factory=list)
    # PX4: its EKF's height above the ground (ALTITUDE.bottom_clearance, vehicle_local_position's
    # dist_bottom, sent only while dist_bottom_valid) against the true height: (true, error).
    autopilot_hagl_errors_m: list[tuple[float, float]] = field(default_factory=list)
    pad_yaw_deg: float = 0.0  # the pad's board +y heading (scenario [pad] yaw_deg)
    # Several pads (scenario [pads]): the touchdown's distance from each other pad placed, and
    # how many of their markers the pipeline saw and ignored.
    other_pads_m: dict[str, float] = field(default_factory=dict)
    other_pad_ids_seen: int = 0
    # [camera.mount] stabilised: the gimbal reports the daemon read and what it did with each
    # target; with [gimbal] sitl_mount also the pitch the SITL's mount commanded (its servo output)
    # and the pitch in the last report the daemon read.
    gimbal: dict[str, Any] | None = None
    # Targets sent in MAV_FRAME_LOCAL_FRD (a stabilised camera) during the landing: where each
    # puts the pad on the ground (the line of sight from the simulator's true position and
    # heading), against the pad: (true height, horizontal distance).
    level_target_errors_m: list[tuple[float, float]] = field(default_factory=list)
    # PX4: the touchdown error split into its parts (:mod:`.sitl_breakdown`).
    touchdown_breakdown: dict[str, Any] | None = None

    def summary(self) -> dict[str, Any]:
        found = (
            self.target_found_s - self.pad_in_view_s
            if self.target_found_s is not None and self.pad_in_view_s is not None
            else None
        )
        gap, gaps_over = self.landing.target_gaps(TARGET_GAP_S)
        landing_s = sum(self.landing.seconds)
        return {
            "autopilot": self.autopilot,
            "landed": self.landed,
            "failure": self.failure,
            "touchdown_error_m": self.touchdown_error_m,
            "touchdown_rest_error_m": self.touchdown_rest_error_m,
            "touchdown_estimate_error_m": self.touchdown_estimate_error_m,
            "time_to_land_s": self.time_to_land_s,
            "frames": self.frames,
            "frames_with_target": self.frames_with_target,
            "messages_sent": self.messages_sent,
            "target_found_after_in_view_s": found,
            "last_target_height_m": self.landing.last_target_height_m,
            "hold_rms_m": self.hold_rms_m,
            "hold_axis_sd_m": list(self.hold_axis_sd_m) if self.hold_axis_sd_m is not None else None,
            "hold_setpoint_rms_m": self.hold_setpoint_rms_m,
            "sitl_restarts": len(self.sitl_restarts),
            "sitl_restart_reasons": list(self.sitl_restarts),
            "camera_fps_configured": self.camera_fps,
            "landing_fps": round(sum(self.landing.frames) / landing_s, 2) if landing_s > 0 else None,
            "landing_fps_by_height_m": self.landing.fps_by_height(),
            "max_target_gap_s": gap,
            "target_gaps_over_1s": gaps_over,
            "landed_with_target_gap": self.landed and gaps_over > 0,
            "sender_dropped": dict(self.dropped),
            "seed": self.seed,
            "pad_ne_m": list(self.pad_ne_m),
            "blank_below_m": self.blank_below_m,
            "truth_source": self.truth_source,
            "signing": self.signing,
            "target_found": any("Target Found" in t or "switching to horizontal approach" in t for _, t in self.status),
            "truth_correction_ne_m": list(self.truth_correction_ne_m) if self.truth_correction_ne_m else None,
            "landing_start_yaw_deg": self.landing_start_yaw_deg,
            "touchdown_yaw_deg": self.touchdown_yaw_deg,
            "heading_by_height_deg": dict(self.heading_by_height_deg),
            "pad_yaw_deg": self.pad_yaw_deg,
            # The heading at touchdown against the pad's (its board +y), wrapped to +-180.
            "touchdown_heading_error_deg": (
                None if self.touchdown_yaw_deg is None
                else (self.touchdown_yaw_deg - self.pad_yaw_deg + 180.0) % 360.0 - 180.0
            ),
            "yaw_turns": list(self.yaw_turns),
            "distance_sensor": range_errors(self.distance_errors_m),
            "autopilot_rangefinder": range_errors(self.autopilot_range_errors_m),
            "autopilot_hagl": range_errors(self.autopilot_hagl_errors_m),
            "other_pads_m": dict(self.other_pads_m),
            "other_pad_ids_seen": self.other_pad_ids_seen,
            "gimbal": dict(self.gimbal) if self.gimbal is not None else None,
            "level_target_error": range_errors(self.level_target_errors_m),
            "touchdown_breakdown": self.touchdown_breakdown,
        }


def range_errors(pairs: list[tuple[float, float]]) -> dict[str, Any] | None:
    """Error figures of (true range, error) pairs, overall and by true range band."""
    if not pairs:
        return None
    err = np.abs(np.array([e for _, e in pairs]))
    rng = np.array([r for r, _ in pairs])
    out: dict[str, Any] = {"n": len(pairs), "abs_median_m": round(float(np.median(err)), 4),
                           "abs_p95_m": round(float(np.percentile(err, 95)), 4),
                           "bias_m": round(float(np.mean([e for _, e in pairs])), 4)}  # fmt: skip
    bands = {}
    for lo, hi in ((0.0, 1.0), (1.0, 3.0), (3.0, 8.0), (8.0, 1e9)):
        sel = err[(rng >= lo) & (rng < hi)]
        if sel.size:
            bands[f"{lo:g}-{hi:g}" if hi < 1e9 else f">{lo:g}"] = round(float(np.median(sel)), 4)
    out["abs_median_by_range_m"] = bands
    return out


def gimbal_summary(g: Any, mount_pitches_deg: list[float]) -> dict[str, Any]:
    """What the daemon did with the gimbal's reports (:class:`~landing_target.mavlink.gimbal.GimbalAttitudes`)."""
    out: dict[str, Any] = {"reports": g.reports, "unusable": g.unusable, "corrected": g.corrected,
                           "nominal": g.nominal, "last_report_flags": g.last_flags,
                           "awaiting_mount_type": g.awaiting_type,
                           "mount_types": {f"MNT{k}_TYPE": v for k, v in g.mount_types.items()}}  # fmt: skip
    if g.last_r_level_gimbal is not None:
        # The gimbal's lens axis (its x) in the level frame: its pitch below the horizon.
        x = g.last_r_level_gimbal[:, 0]
        out["last_report_pitch_deg"] = round(-math.degrees(math.asin(max(-1.0, min(1.0, float(x[2]))))), 3)
    if mount_pitches_deg:
        out["sitl_mount_pitch_deg"] = {"min": round(min(mount_pitches_deg), 3), "max": round(max(mount_pitches_deg), 3),
                                       "n": len(mount_pitches_deg)}  # fmt: skip
    return out
