"""The ArduPilot dialect: LANDING_TARGET in the body frame, PLND_* parameters, Copter/Plane modes.

* HEARTBEAT.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA (3).
* Encoding: :func:`~.encode_ardupilot.encode_ardupilot` (what AC_PrecLand does with the
  message is written there); no vehicle state needed. It pairs the line of sight with its
  attitude PLND_LAG before the message arrived (``arrival_lag_param``), so with ``[mavlink]
  attitude_compensation`` the attitude streams are asked for and the sender re-expresses the
  line of sight for that instant.
* Parameters: :data:`~.params.ARDUPILOT_PARAMS`, integers cast to float in PARAM_VALUE, checked
  by :func:`~.params.check_ardupilot`.
* Modes: custom_mode is the vehicle's mode number; the tables differ per vehicle: Copter, and
  Plane for QuadPlanes' QLAND/QRTL (ArduCopter/mode.h, ArduPlane/mode.h).
* Heading during a precision landing (``[landing] align_yaw``): MAV_CMD_CONDITION_YAW, handled
  in every Copter mode (GCS_MAVLINK_Copter::handle_MAV_CMD_CONDITION_YAW ->
  ``auto_yaw.set_fixed_yaw_rad``); LAND's horizontal control flies ``auto_yaw.get_heading()``
  (Mode::land_run_horizontal_control), so the heading is taken while precision landing goes on,
  and pilot yaw input takes it back (AutoYaw::get_heading -> PILOT_RATE). Sent in the relative
  form (param4 = 1): a turn from the heading the autopilot holds now, so we need no heading.
* A gimbal-stabilised camera: LANDING_TARGET in MAV_FRAME_LOCAL_FRD, taken from 4.7 on
  (AC_PrecLand_MAVLink: "support LOCAL_FRD frame"; older firmware drops it with "Plnd: Frame not
  supported"); builds without the fix of ArduPilot issue #31651 turn it by minus the heading.
"""

from __future__ import annotations

from collections.abc import Mapping

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.dialect import CommandLong, Dialect, FeatureNote, LinkFeatures, VehicleView, version_text
from landing_target.mavlink.encode_ardupilot import encode_ardupilot
from landing_target.mavlink.fields import MAV_AUTOPILOT_ARDUPILOTMEGA, LandingTargetFields, Skip
from landing_target.mavlink.params import ARDUPILOT_PARAMS, Expectations, ParamAdvice, check_ardupilot
from landing_target.types import TargetObservation

# ArduCopter Mode::Number
ARDUCOPTER_MODES = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
}  # fmt: skip

# ArduPlane Mode::Number (QuadPlanes land precisely in QLAND, QRTL and AUTO's VTOL landing)
ARDUPLANE_MODES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF",
    14: "AVOID_ADSB", 15: "GUIDED", 17: "QSTABILIZE", 18: "QHOVER", 19: "QLOITER", 20: "QLAND",
    21: "QRTL", 22: "QAUTOTUNE", 23: "QACRO", 24: "THERMAL", 25: "LOITER_ALT_QLAND",
}  # fmt: skip

# MAV_TYPE values flown with ArduPlane's mode table (fixed wing and the VTOL types).
PLANE_TYPES = frozenset({1, 19, 20, 21, 22, 23, 24, 25})

MAV_CMD_CONDITION_YAW = 115
LOCAL_FRD_SINCE = (4, 7)  # the first release whose AC_PrecLand takes MAV_FRAME_LOCAL_FRD


class ArduPilotDialect(Dialect):
    name = "ardupilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    params = ARDUPILOT_PARAMS
    # AC_PrecLand pairs each LANDING_TARGET with its attitude PLND_LAG before the arrival and
    # never reads time_usec (attitude_comp).
    arrival_lag_param = "PLND_LAG"

    def encode(
        self,
        obs: TargetObservation,
        *,
        time_usec: int,
        t_capture_ns: int,
        vehicle: VehicleView,
        config: MavlinkConfig,
    ) -> LandingTargetFields | Skip:
        return encode_ardupilot(obs, time_usec, config.position_valid)

    def check_params(self, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
        return check_ardupilot(params, expect)

    def mode_name(self, mav_type: int, custom_mode: int) -> str:
        table = ARDUPLANE_MODES if mav_type in PLANE_TYPES else ARDUCOPTER_MODES
        return table.get(custom_mode, f"MODE_{custom_mode}")

    def heading_turn(self, relative_deg: float, rate_deg_s: float) -> CommandLong | None:
        # angle, rate, direction (+1 clockwise / -1 anticlockwise), relative (1)
        direction = 1.0 if relative_deg >= 0 else -1.0
        return CommandLong(MAV_CMD_CONDITION_YAW, (abs(relative_deg), rate_deg_s, direction, 1.0, 0.0, 0.0, 0.0))

    def wants_version(self, features: LinkFeatures) -> bool:
        return features.stabilised

    def feature_notes(self, features: LinkFeatures, flight_sw_version: int | None = None) -> list[FeatureNote]:
        notes = []
        if features.align_modes is not None:
            notes.append(FeatureNote(
                "align_yaw: turns are asked with MAV_CMD_CONDITION_YAW during " + ", ".join(features.align_modes)
                + " (ArduCopter takes it in every mode; pilot yaw input takes the heading back)"
            ))  # fmt: skip
        if features.distance_max_m is not None:
            notes.append(FeatureNote(
                f"distance_sensor: set RNGFND1_TYPE = 10 (MAVLink), RNGFND1_ORIENT = 25 (down), RNGFND1_MAX = "
                f"{features.distance_max_m:.0f} m or less (the pad's readable range); on the ground there is no "
                "pose, so ArduPilot's rangefinder pre-arm check fails: clear bit 15 of ARMING_CHECK"
            ))  # fmt: skip
        if features.stabilised:
            notes.append(self._local_frd_note(flight_sw_version))
        return notes

    @staticmethod
    def _local_frd_note(flight_sw_version: int | None) -> FeatureNote:
        head = "[camera.mount] stabilised sends MAV_FRAME_LOCAL_FRD, which ArduPilot takes from 4.7 on"
        if flight_sw_version is None:
            return FeatureNote(f"WARNING: {head}; the autopilot did not say its version (AUTOPILOT_VERSION): "
                               "check it", True)  # fmt: skip
        v = flight_sw_version
        text = version_text(v)
        if ((v >> 24) & 0xFF, (v >> 16) & 0xFF) < LOCAL_FRD_SINCE:
            return FeatureNote(f"WARNING: {head}; this one is {text} and drops it (\"Plnd: Frame not supported\"): "
                               "update the firmware or set stabilised = false", True)  # fmt: skip
        return FeatureNote(
            f"stabilised: ArduPilot {text} takes MAV_FRAME_LOCAL_FRD (4.7 and later); but builds without the fix "
            "of ArduPilot issue #31651 turn it by minus the heading (AC_PrecLand.cpp rotate_xy(-yaw)): landings "
            "diverge whenever the nose is not north (a SITL landing here at heading 60 ended 15 m off). Check "
            "that your build has the fix"
        )  # fmt: skip


DIALECT = ArduPilotDialect()
