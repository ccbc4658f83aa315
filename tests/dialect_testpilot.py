"""A third dialect, for tests only: what adding an autopilot takes (this module and one
registry line, planted by tests/test_mavlink_dialect.py)."""

from __future__ import annotations

from collections.abc import Mapping

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.dialect import BytewiseParams, Dialect, VehicleView
from landing_target.mavlink.fields import (
    LANDING_TARGET_TYPE_VISION_FIDUCIAL,
    MAV_FRAME_BODY_FRD,
    MSG_ID_ATTITUDE_QUATERNION,
    LandingTargetFields,
    Skip,
)
from landing_target.mavlink.params import Expectations, ParamAdvice
from landing_target.types import TargetObservation

MAV_AUTOPILOT_GENERIC = 0


class ThirdDialect(BytewiseParams, Dialect):
    name = "testpilot"
    mav_autopilot = MAV_AUTOPILOT_GENERIC
    params = ("TP_GAIN",)
    streams = (MSG_ID_ATTITUDE_QUATERNION,)

    def encode(
        self,
        obs: TargetObservation,
        *,
        time_usec: int,
        t_capture_ns: int,
        vehicle: VehicleView,
        config: MavlinkConfig,
    ) -> LandingTargetFields | Skip:
        if obs.distance_m > 10.0:
            return Skip("bad_range")
        return LandingTargetFields(
            time_usec=time_usec, frame=MAV_FRAME_BODY_FRD, angle_x_rad=obs.angle_x_rad,
            angle_y_rad=obs.angle_y_rad, distance_m=obs.distance_m, size_x_rad=0.0, size_y_rad=0.0,
            x_m=0.0, y_m=0.0, z_m=0.0, q_wxyz=(1.0, 0.0, 0.0, 0.0),
            type=LANDING_TARGET_TYPE_VISION_FIDUCIAL, position_valid=False,
        )  # fmt: skip

    def check_params(self, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
        gain = params.get("TP_GAIN")
        return [] if gain == 1 else [ParamAdvice("TP_GAIN", gain, 1, "the test wants 1")]

    def mode_name(self, mav_type: int, custom_mode: int) -> str:
        return f"TP_{custom_mode}"


DIALECT = ThirdDialect()
