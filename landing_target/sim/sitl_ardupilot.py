"""ArduCopter SITL for the bridge: its start, links, parameters and modes.

Streams on the companion's link (SERIAL1, the second MAVLink channel, so ``MAV2_*``: current
ArduPilot names its stream rates MAVn_*, the old SRn_* are no parameters of it) are turned off:
the daemon's link only needs heartbeats and its own LANDING_TARGETs.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from landing_target.sim.sitl_autopilot import Kind, SitlAutopilot, clean_env

log = logging.getLogger(__name__)

MSG_SIMSTATE = 164
MSG_SIM_STATE = 108
COPTER_MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND",
                16: "POSHOLD", 17: "BRAKE"}  # fmt: skip
COPTER_MODE_GUIDED = 4
COPTER_MODE_LAND = 9


def precland_params(lag_s: float) -> dict[str, float]:
    """What the bridge sets on ArduCopter (written to a defaults file, read back after boot)."""
    return {
        "PLND_ENABLED": 1,
        "PLND_TYPE": 1,  # MAVLink
        "PLND_EST_TYPE": 1,  # Kalman filter
        "PLND_LAG": round(lag_s, 3),
        "PLND_ORIENT": 25,  # camera down
        "PLND_YAW_ALIGN": 0,
        "PLND_XY_DIST_MAX": 2.5,
        "PLND_STRICT": 1,
        "LAND_SPEED": 50,
        "SERIAL1_PROTOCOL": 2,
        "SERIAL1_BAUD": 921,
        "MAV2_EXTRA1": 0,
        "MAV2_POSITION": 0,
        # The SITL's gyro drift off: its default adds a bias ramping at 0.05 deg/s per minute
        # (AP_InertialSensor_SITL::gyro_drift) that the EKF tracks late, so its velocity is
        # 1.5-2.7 cm/s off while the GPS says 0 (XKF1 against SIM2, on the ground before arming),
        # and the position controller (PSC_POSXY_P 1/s) holds that much short of the target it
        # is given: the ~2 cm touchdown residual, measured with the SITL's own truth. A real
        # gyro's bias does not ramp like that; `--sitl-param SIM_DRIFT_SPEED=0.05` puts it back.
        "SIM_DRIFT_SPEED": 0,
    }


# What a fresh ArduCopter SITL ("--model quad", a + frame) needs to arm when the tree's
# copter.parm is not at hand: the frame, and calibrations matching the simulated sensors
# (SIM_MAG*_OFS default to 5, 13, -18 mGauss; the accelerometers only need to look calibrated).
ARDUPILOT_SITL_VEHICLE = "".join(
    ["FRAME_CLASS 1\nFRAME_TYPE 0\n"]
    + [f"COMPASS_OFS{i}_{a} {v}\n" for i in ("", "2", "3") for a, v in zip("XYZ", (5, 13, -18), strict=True)]
    + [f"INS_ACC{i}OFFS_{a} 0.001\nINS_ACC{i}SCAL_{a} 1.001\n" for i in ("", "2") for a in "XYZ"]
)


def sitl_defaults(binary: Path, work: Path) -> list[Path]:
    """The vehicle defaults ArduPilot's own SITL flights load first (sim_vehicle.py passes
    Tools/autotest/default_params/copter.parm): without them a fresh SITL refuses to arm
    ("Motors: Check frame class and type": FRAME_CLASS is 0; then the uncalibrated compass and
    accelerometers). Found from a binary in its build tree (<tree>/build/sitl/bin/arducopter);
    else the few values arming needs are written."""
    parents = binary.resolve().parents
    if len(parents) > 3:
        tree_parm = parents[3] / "Tools" / "autotest" / "default_params" / "copter.parm"
        if tree_parm.is_file():
            return [tree_parm]
    fallback = work / "sitl_vehicle.parm"
    fallback.write_text(ARDUPILOT_SITL_VEHICLE, encoding="utf-8")
    log.warning("no ArduPilot tree around %s: using the bridge's minimal SITL vehicle defaults", binary)
    return [fallback]


class ArduPilotSitl(SitlAutopilot):
    kind: Kind = "ardupilot"
    gcs_url = "tcp:127.0.0.1:5760"
    companion_url = "tcp:127.0.0.1:5762"
    # SIM_STATE: the simulator's own position (lat/lon and altitude) and attitude; SIMSTATE
    # carries no altitude, and GLOBAL_POSITION_INT is the EKF's estimate, not the truth.
    truth_messages = ((MSG_SIM_STATE, 50.0),)
    guided_mode = COPTER_MODE_GUIDED
    landing_mode = COPTER_MODE_LAND

    def __init__(self, lag_s: float, extra: dict[str, float] | None = None) -> None:
        self._params = {**precland_params(lag_s), **(extra or {})}

    def parameters(self) -> dict[str, float]:
        return dict(self._params)

    def start(self, binary: Path, work: Path, home: tuple[float, float, float]) -> tuple[list[str], dict[str, str]]:
        parm = work / "precland.parm"
        lines = ["# Precision landing over MAVLink for the landing-target SITL bridge (written by the bridge)."]
        lines += [f"{k} {v:.10g}" for k, v in self._params.items()]  # :g would round 1015806 to 1.01581e+06
        parm.write_text("\n".join(lines) + "\n", encoding="utf-8")
        defaults = ",".join(str(p) for p in (*sitl_defaults(binary, work), parm))
        cmd = [str(binary), "--model", "quad", "--speedup", "1", "-I0",
               "--home", ",".join(str(v) for v in (*home, 0)), "--defaults", defaults]  # fmt: skip
        return cmd, clean_env(work)

    def mode_params(self, custom_mode: int) -> tuple[float, ...]:
        return (1.0, float(custom_mode))  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, the copter mode

    def mode_name(self, custom_mode: int | None) -> str:
        if custom_mode is None:
            return "no mode yet"
        return COPTER_MODES.get(custom_mode, f"mode {custom_mode}")

    def takeoff_params(self, altitude_m: float, home_alt_m: float) -> tuple[float, ...]:
        return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, altitude_m)  # relative to home

    def takeoff_ended(self, custom_mode: int | None, height_m: float, altitude_m: float) -> bool:
        return height_m > altitude_m - 0.5
