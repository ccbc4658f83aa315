"""The autopilot parameters precision landing depends on, and advice when they contradict us.

ArduPilot (libraries/AC_PrecLand/AC_PrecLand.cpp ``var_info``): PLND_ENABLED (1), PLND_TYPE
(1 = MAVLink), PLND_EST_TYPE (1 = Kalman filter), PLND_LAG (s, 0.02..0.25, reboot required: the
inertial history the measurement is matched against), PLND_YAW_ALIGN (cdeg, applied to our
vector: must be 0 because we rotate by the mount ourselves), PLND_ORIENT (25 = down: any other
value re-rotates our body-frame vector), PLND_CAM_POS_X/Y/Z (m, the lever arm ArduPilot applies:
must equal ``camera.mount.offset_frd_m`` because the ArduPilot encoder leaves it to them).

PX4 (src/modules/navigator/precland_params.c; the landing_target_estimator's LTEST_* are not on
the position-form path, see :mod:`.encode_px4`): PLD_BTOUT (s, the target counts as lost after
this long without a message), PLD_HACC_RAD, PLD_FAPPR_ALT, PLD_SRCH_ALT, PLD_SRCH_TOUT,
PLD_MAX_SRCH (read and reported); MPC_LAND_SPEED and MPC_LAND_CRWL (the last metre's speed).

Values arrive in PARAM_VALUE's float field: ArduPilot casts integers to float, PX4 copies their
bytes (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); :func:`decode_param_value` undoes both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

ARDUPILOT_PARAMS = (
    "PLND_ENABLED",
    "PLND_TYPE",
    "PLND_EST_TYPE",
    "PLND_LAG",
    "PLND_YAW_ALIGN",
    "PLND_ORIENT",
    "PLND_CAM_POS_X",
    "PLND_CAM_POS_Y",
    "PLND_CAM_POS_Z",
    "PLND_STRICT",
    "PLND_ALT_MIN",
)
PX4_PARAMS = ("PLD_BTOUT", "PLD_HACC_RAD", "PLD_FAPPR_ALT", "PLD_SRCH_ALT", "PLD_SRCH_TOUT", "PLD_MAX_SRCH",
              "MPC_LAND_SPEED", "MPC_LAND_CRWL")  # fmt: skip

_PLND_LAG_RANGE_S = (0.02, 0.25)


# By dialect name, for callers that hold one ("ardupilot", "px4"; anything else has no
# parameters): each asks the dialect (:mod:`.dialect`), which holds the table and the encoding.
def param_names(kind: str) -> tuple[str, ...]:
    from landing_target.mavlink.dialect import dialect_named

    d = dialect_named(kind)
    return d.params if d is not None else ()


def decode_param_value(kind: str, value: float, param_type: int) -> float:
    """The parameter's value from PARAM_VALUE.param_value as each autopilot encodes it."""
    from landing_target.mavlink.dialect import dialect_named

    d = dialect_named(kind)
    return d.decode_param_value(value, param_type) if d is not None else float(value)


def encode_param_value(kind: str, value: float, param_type: int) -> float:
    """The inverse of :func:`decode_param_value` (used by the simulated autopilot)."""
    from landing_target.mavlink.dialect import dialect_named

    d = dialect_named(kind)
    return d.encode_param_value(value, param_type) if d is not None else float(value)


@dataclass(frozen=True)
class Expectations:
    """What our side implies about the autopilot's settings."""

    camera_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    latency_s: float | None = None  # measured capture-to-send latency (median), if known
    max_frame_age_s: float = 0.25
    # The height above the pad under which the camera may stop seeing it (the pad filling or
    # leaving the view, a shadow, a dusty last metre): given, the advice includes what makes a
    # target lost that low still end in a normal landing.
    target_lost_below_m: float | None = None


@dataclass(frozen=True)
class ParamAdvice:
    param: str
    current: float | None  # None: the autopilot did not report it
    wanted: float
    reason: str

    def line(self) -> str:
        now = "missing" if self.current is None else f"{self.current:g}"
        return f"set {self.param} = {self.wanted:g} (now {now}): {self.reason}"


def _differs(a: float, b: float, tol: float) -> bool:
    return not math.isfinite(a) or abs(a - b) > tol


def check_ardupilot(params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
    out: list[ParamAdvice] = []

    def want(name: str, wanted: float, reason: str, tol: float = 1e-6) -> None:
        cur = params.get(name)
        if cur is None or _differs(cur, wanted, tol):
            out.append(ParamAdvice(name, cur, wanted, reason))

    want("PLND_ENABLED", 1, "precision landing is off")
    want("PLND_TYPE", 1, "1 = MAVLink (companion computer) is the backend that reads LANDING_TARGET")
    want("PLND_EST_TYPE", 1, "1 = Kalman filter smooths the 30 Hz measurements (0 uses each raw)")
    want("PLND_YAW_ALIGN", 0, "the camera mount's yaw is already applied in the vectors we send")
    want("PLND_ORIENT", 25, "25 = down; our vectors are body frame, another value rotates them again")
    for axis, off in zip("XYZ", expect.camera_offset_frd_m, strict=True):
        want(
            f"PLND_CAM_POS_{axis}",
            round(off, 3),
            "the lever arm is left to ArduPilot (camera.mount.offset_frd_m in the config)",
            tol=0.005,
        )
    if expect.latency_s is not None:
        lo, hi = _PLND_LAG_RANGE_S
        wanted = round(min(max(expect.latency_s, lo), hi), 3)
        cur = params.get("PLND_LAG")
        # Half the latency (or 20 ms) of slack: the filter matches the measurement against the
        # inertial history that far back; a coarse match costs little, a 2x error costs metres/s.
        tol = max(0.02, 0.5 * wanted)
        if cur is None or _differs(cur, wanted, tol):
            out.append(
                ParamAdvice(
                    "PLND_LAG",
                    cur,
                    wanted,
                    f"the measured capture-to-send latency is {expect.latency_s * 1e3:.0f} ms "
                    "(reboot the autopilot after changing it)",
                )
            )
    if expect.target_lost_below_m is not None:
        out += target_loss_ardupilot(params, expect.target_lost_below_m)
    return out


# A lost target's margin over the height it is expected lost at (the vehicle is still descending).
_LOSS_MARGIN_M = 0.3


def target_loss_ardupilot(params: Mapping[str, float], below_m: float) -> list[ParamAdvice]:
    """ArduCopter's AC_PrecLand when targets stop (AC_PrecLand.cpp check_target_status,
    AC_PrecLand_StateMachine.cpp): below PLND_ALT_MIN (by rangefinder) the target is "out of
    range" and the landing goes on vertically; above it a lost target makes PLND_STRICT 1 climb
    back to retry after PLND_TIMEOUT s (up to PLND_RET_MAX times) and PLND_STRICT 2 hover and
    never land. Without a healthy rangefinder every target counts as out of range and ArduCopter
    just descends; the advice is for the vehicle with one."""
    out: list[ParamAdvice] = []
    strict = params.get("PLND_STRICT")
    if strict is not None and round(strict) == 2:
        out.append(ParamAdvice("PLND_STRICT", strict, 1, "2 hovers when the target is lost and never lands"))
    want = round(below_m + _LOSS_MARGIN_M, 2)
    alt_min = params.get("PLND_ALT_MIN")
    if alt_min is None or not math.isfinite(alt_min) or alt_min < want:
        out.append(
            ParamAdvice(
                "PLND_ALT_MIN", alt_min, want,
                f"the target may be lost below {below_m:g} m; under PLND_ALT_MIN (rangefinder height) a lost "
                "target continues the landing vertically instead of a climb back to retry",
            )
        )
    return out


# How far above the advised PLD_FAPPR_ALT it may be before the frozen final approach costs accuracy.
_FAPPR_SLACK_M = 0.5


def target_loss_px4(params: Mapping[str, float], below_m: float) -> list[ParamAdvice]:
    """PX4 precland (navigator/precland.cpp) when targets stop while descending above the target:
    within PLD_FAPPR_ALT of the target it switches to final approach (lands vertically);
    higher it says "Lost landing target while landing", goes back to its start state and climbs
    to search (PLD_SRCH_ALT), up to PLD_MAX_SRCH times. So PLD_FAPPR_ALT must reach above the
    height the target may be lost at. (Within PLD_FAPPR_ALT a target older than 0.5 s already
    counts as lost: the approach is then vertical from there, a few centimetres at most.)

    It must not reach far above it either: ``run_state_final_approach`` does nothing, so from
    PLD_FAPPR_ALT down the setpoint is the last target taken, and targets still coming are
    ignored while PX4's own position estimate drifts from the truth (in SIH, by centimetres per
    second: the ``estimate_drift`` part of the bridge's touchdown breakdown)."""
    want = round(below_m + _LOSS_MARGIN_M, 2)
    cur = params.get("PLD_FAPPR_ALT")
    if cur is None or not math.isfinite(cur) or cur < want:
        return [
            ParamAdvice(
                "PLD_FAPPR_ALT", cur, want,
                f"the target may be lost below {below_m:g} m; lost lower than PLD_FAPPR_ALT it ends in a "
                "vertical final approach, higher in 'Lost landing target while landing' and a climb to search",
            )
        ]
    if cur > want + _FAPPR_SLACK_M:
        return [
            ParamAdvice(
                "PLD_FAPPR_ALT", cur, want,
                f"the final approach from {cur:g} m keeps the target taken there and ignores the ones still coming "
                f"down to {below_m:g} m, while PX4's position estimate drifts under it",
            )
        ]
    return []


# PX4's MPC_LAND_SPEED default (multicopter_takeoff_land_params.c), when the autopilot did not report it.
_PX4_LAND_SPEED_M_S = 0.7


def blind_crawl_px4(params: Mapping[str, float], below_m: float) -> list[ParamAdvice]:
    """PX4's landing speed in its last metre (FlightTaskAuto::_prepareLandSetpoints): below
    MPC_LAND_ALT3 (1 m) it descends at MPC_LAND_CRWL (0.3 m/s) instead of MPC_LAND_SPEED (0.7)
    whenever a distance sensor gives the height (SIH has one). Where the camera loses the pad in
    that metre, the crawl is flown blind on the last target while PX4's position estimate drifts
    from the truth, and the drift grows with the time it takes (SITL: the breakdown's
    ``estimate_drift``, README). So with a loss expected there, the crawl should be no slower
    than the landing speed."""
    speed = params.get("MPC_LAND_SPEED", _PX4_LAND_SPEED_M_S)
    if not math.isfinite(speed):
        speed = _PX4_LAND_SPEED_M_S
    crawl = params.get("MPC_LAND_CRWL")
    if crawl is not None and math.isfinite(crawl) and crawl >= speed - 1e-3:
        return []
    return [
        ParamAdvice(
            "MPC_LAND_CRWL", crawl, round(speed, 2),
            f"the target may be lost below {below_m:g} m, and with a distance sensor the last MPC_LAND_ALT3 m are "
            "crawled at MPC_LAND_CRWL: blind, on the last target, while PX4's position estimate drifts",
        )
    ]


def check_px4(params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
    out: list[ParamAdvice] = []
    if expect.target_lost_below_m is not None:
        out += target_loss_px4(params, expect.target_lost_below_m)
        out += blind_crawl_px4(params, expect.target_lost_below_m)
    btout = params.get("PLD_BTOUT")
    # The target must outlive a few dropped frames plus our staleness limit, or PX4's
    # precision land flips between "target visible" and "lost" on every hiccup.
    floor = max(1.0, 4.0 * expect.max_frame_age_s)
    if expect.latency_s is not None:
        floor = max(floor, 4.0 * expect.latency_s)
    if btout is None or not math.isfinite(btout) or btout < floor:
        out.append(
            ParamAdvice(
                "PLD_BTOUT",
                btout,
                round(floor, 1),
                "the target counts as lost after PLD_BTOUT s without LANDING_TARGET; "
                "it must outlast a few dropped frames",
            )
        )
    return out


def check_params(kind: str, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
    from landing_target.mavlink.dialect import dialect_named

    d = dialect_named(kind)
    return d.check_params(params, expect) if d is not None else []
