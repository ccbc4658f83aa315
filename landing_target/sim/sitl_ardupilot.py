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


# [gimbal] sitl_mount: the camera on ArduPilot's own mount driver, MNT1_TYPE 7 (BrushlessPWM: a
# gimbal that stabilises itself and takes its earth-frame pitch as a PWM; AP_Mount.cpp makes it an
# AP_Mount_Servo without stabilisation). Its pitch goes out on SERVO9 (function 7, mount tilt),
# mapped linearly from MNT1_PITCH_MIN..MAX onto SERVO9_MIN..MAX (SRV_Channels::move_servo), and
# the bridge's gimbal model holds the pitch it reads back from SERVO_OUTPUT_RAW. ArduPilot has no
# feedback from such a gimbal: its GIMBAL_DEVICE_ATTITUDE_STATUS is the demanded attitude
# (AP_Mount_Servo::get_attitude_quaternion), roll/pitch earth-frame, yaw in the vehicle's frame
# (AP_Mount_Backend::get_gimbal_device_flags), sent in the EXTRA3 stream group, so MAV2_EXTRA3
# turns it on for the companion's port. The mount starts in MNT1_DEFLT_MODE 1 (neutral), at
# MNT1_NEUTRAL_Y. Not MNT1_TYPE 1 (Servo): with its stabilisation on it reports the servo
# angles, which are body-frame, under the same earth-frame flags (docs/landing.md).
MOUNT_SERVO = 9
MOUNT_PWM = (1000.0, 2000.0)
MOUNT_PITCH_RANGE_DEG = (-90.0, 0.0)
MOUNT_REPORT_HZ = 20


def mount_params(pitch_deg: float) -> dict[str, float]:
    return {
        "MNT1_TYPE": 7,
        "MNT1_DEFLT_MODE": 1,  # MAV_MOUNT_MODE_NEUTRAL
        "MNT1_NEUTRAL_Y": pitch_deg,
        "MNT1_PITCH_MIN": MOUNT_PITCH_RANGE_DEG[0],
        "MNT1_PITCH_MAX": MOUNT_PITCH_RANGE_DEG[1],
        f"SERVO{MOUNT_SERVO}_FUNCTION": 7,  # mount tilt
        f"SERVO{MOUNT_SERVO}_MIN": MOUNT_PWM[0],
        f"SERVO{MOUNT_SERVO}_MAX": MOUNT_PWM[1],
        f"SERVO{MOUNT_SERVO}_TRIM": sum(MOUNT_PWM) / 2,
        "MAV2_EXTRA3": MOUNT_REPORT_HZ,
    }


def mount_pitch_deg_from_pwm(pwm_us: float) -> float:
    """The pitch a SERVO9 pulse commands (the inverse of SRV_Channels::move_servo, to its 1 us step)."""
    lo, hi = MOUNT_PITCH_RANGE_DEG
    v = (pwm_us - MOUNT_PWM[0]) / (MOUNT_PWM[1] - MOUNT_PWM[0])
    return lo + min(1.0, max(0.0, v)) * (hi - lo)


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
