"""The PX4 dialect: LANDING_TARGET as an absolute position in local NED, PLD_* parameters.

* HEARTBEAT.autopilot = MAV_AUTOPILOT_PX4 (12).
* Encoding: :func:`~.encode_px4.encode_px4` (what PX4's mavlink receiver does with the message
  is written there) needs the vehicle's position and attitude at the capture instant, mapped
  through the TIMESYNC offset; so LOCAL_POSITION_NED and ATTITUDE_QUATERNION are asked for
  (a rebooted PX4 forgets them, so they are asked for again after a reboot).
* Parameters: :data:`~.params.PX4_PARAMS`; integers travel bytewise in PARAM_VALUE's float
  (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); checked by :func:`~.params.check_px4`.
* Modes: custom_mode is ``px4_custom_mode`` (src/modules/commander/px4_custom_mode.h): main
  mode in bits 16-23, sub mode in bits 24-31; AUTO modes are named by their sub mode ("LAND",
  "RTL", "PRECLAND", "MISSION", ...), the others by their main mode.
* Heading during a precision landing: none. PX4's precision landing (navigator/precland.cpp,
  v1.16) sets no yaw in its setpoints, no module handles MAV_CMD_CONDITION_YAW, and
  DO_REPOSITION would leave precision landing; so ``[landing] align_yaw`` sends PX4 nothing.
* A gimbal-stabilised camera needs nothing of the firmware: the level-frame vector is turned
  into NED by the heading alone before it is sent (:func:`~.encode_px4.encode_px4`).
* Signing: none. PX4 accepts our signed frames without checking them and sends unsigned ones,
  so with a key ``require_signed_incoming`` must be false (the component says so once).
"""

from __future__ import annotations

from collections.abc import Mapping

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.dialect import BytewiseParams, Dialect, FeatureNote, LinkFeatures, VehicleView
from landing_target.mavlink.encode_px4 import encode_px4
from landing_target.mavlink.fields import (
    MAV_AUTOPILOT_PX4,
    MSG_ID_ATTITUDE_QUATERNION,
    MSG_ID_LOCAL_POSITION_NED,
    LandingTargetFields,
    Skip,
)
from landing_target.mavlink.params import PX4_PARAMS, Expectations, ParamAdvice, check_px4
from landing_target.types import TargetObservation

PX4_MAIN_MODES = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
    8: "RATTITUDE",
}  # fmt: skip
PX4_AUTO_SUB_MODES = {
    1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
    9: "PRECLAND", 10: "VTOL_TAKEOFF",
}  # fmt: skip
PX4_MAIN_AUTO = 4


class PX4Dialect(BytewiseParams, Dialect):
    name = "px4"
    mav_autopilot = MAV_AUTOPILOT_PX4
    params = PX4_PARAMS
    streams = (MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE_QUATERNION)
    needs_vehicle_state = True
    # PX4 (v1.16, and main after it) never signs and never checks a signature: no SETUP_SIGNING
    # handler, and its mavlink channels have no signing state (docs/mavlink.md, "PX4 and signing").
    signs = False
    no_heading_command = (
        "PX4 honours no heading command during precision landing (navigator/precland.cpp sets no yaw; "
        "nothing handles MAV_CMD_CONDITION_YAW)"
    )

    def encode(
        self,
        obs: TargetObservation,
        *,
        time_usec: int,
        t_capture_ns: int,
        vehicle: VehicleView,
        config: MavlinkConfig,
    ) -> LandingTargetFields | Skip:
        state = vehicle.state_at_capture(t_capture_ns)
        if isinstance(state, Skip):
            return state
        return encode_px4(obs, state, time_usec)

    def check_params(self, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
        return check_px4(params, expect)

    def mode_name(self, mav_type: int, custom_mode: int) -> str:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main == PX4_MAIN_AUTO:
            return PX4_AUTO_SUB_MODES.get(sub, f"AUTO_{sub}")
        return PX4_MAIN_MODES.get(main, f"MODE_{custom_mode}")

    def feature_notes(self, features: LinkFeatures, flight_sw_version: int | None = None) -> list[FeatureNote]:
        notes = []
        if features.align_modes is not None:
            # Flown on PX4 SIH (2eac6cca38, sitl/bridge_heading_px4.toml): the nose 60 deg off,
            # nothing sent; the target, in LOCAL_NED, still landed it on the pad (docs/landing.md).
            notes.append(FeatureNote(f"WARNING: [landing] align_yaw: {self.no_heading_command}: the vehicle lands "
                                     "at the heading PX4 gives it (flown: kept, or changed by up to 24 deg of "
                                     "its own); the target is not affected; set align_yaw = false", True))  # fmt: skip
        if features.distance_max_m is not None:
            # Flown on PX4 SIH (2eac6cca38, sitl/bridge_distance.toml with SIH's own rangefinder
            # off): PX4 took it as its distance_sensor and EKF2's dist_bottom followed it, with the
            # defaults (EKF2_RNG_CTRL 1); mavlink_receiver makes variance = covariance / 1e4;
            # EKF2::UpdateRangeSample keeps one sensor until it has been silent for 1 s.
            notes.append(FeatureNote("distance_sensor: DISTANCE_SENSOR (down) is sent; PX4's EKF2 fuses it as its "
                                     "range finder with the defaults (EKF2_RNG_CTRL 1: terrain always, height "
                                     "aid only below EKF2_RNG_A_HMAX; 2: always). EKF2 uses one downward sensor "
                                     "at a time (the first fresh one, another only after 1 s of silence): a "
                                     "vehicle's own rangefinder mostly wins"))  # fmt: skip
        if features.stabilised:
            notes.append(FeatureNote("stabilised: the target is sent in LOCAL_NED, turned by the heading alone "
                                     "(no firmware support needed)"))  # fmt: skip
        return notes


DIALECT = PX4Dialect()
