"""The ArduPilot dialect: LANDING_TARGET in the body frame, PLND_* parameters, Copter/Plane modes.

* HEARTBEAT.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA (3).
* Encoding: :func:`~.encode_ardupilot.encode_ardupilot` (what AC_PrecLand does with the
  message is written there); no vehicle state needed, no streams asked for.
* Parameters: :data:`~.params.ARDUPILOT_PARAMS`, integers cast to float in PARAM_VALUE, checked
  by :func:`~.params.check_ardupilot`.
* Modes: custom_mode is the vehicle's mode number; the tables differ per vehicle: Copter, and
  Plane for QuadPlanes' QLAND/QRTL (ArduCopter/mode.h, ArduPlane/mode.h).
"""

from __future__ import annotations

from collections.abc import Mapping

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.dialect import Dialect, VehicleView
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


class ArduPilotDialect(Dialect):
    name = "ardupilot"
    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    params = ARDUPILOT_PARAMS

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


DIALECT = ArduPilotDialect()
