"""PX4 SITL with its built-in SIH quadcopter for the bridge: its start, links, parameters, modes.

PX4's custom_mode packs the main mode in bits 16-23 and the AUTO sub-mode in bits 24-31. A
DO_SET_MODE to AUTO precision land sent while the takeoff is still ending was accepted and then
undone by the commander (the vehicle hovered in loiter at 14.5 m): so the bridge sends it only
once the HEARTBEAT says AUTO_LOITER, i.e. after the navigator ended the takeoff.
"""

from __future__ import annotations

import math
from pathlib import Path

from landing_target.sim.sitl_autopilot import Kind, SitlAutopilot, clean_env

MSG_HIL_STATE_QUATERNION = 115
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 9: "PRECLAND"}
PX4_MAIN_AUTO = 4
PX4_AUTO_TAKEOFF = 2
PX4_AUTO_LOITER = 3
PX4_AUTO_PRECLAND = 9
MAV_CMD_DO_REPOSITION = 192


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


# What an integrator sets on PX4 for this vehicle, given to the SITL as PX4_PARAM_<name> (its rcS
# "param set"s them at boot, in a work folder that is fresh for every flight).
#
# The EKF's IMU noise to match the airframe's: SIH's armed quadcopter adds white noise of 0.14,
# 0.07, 0.03 rad/s (gyro) and 0.5, 1.7, 1.4 m/s^2 (accel) per 250 Hz sample
# (simulator_sih/sih.cpp), i.e. 10 ms delta angles and velocities as noisy as 0.09 rad/s and
# 1.1 m/s^2 at EKF2's prediction rate, where EKF2 assumes 0.015 and 0.35. With the defaults the
# EKF's roll was 0.6-1.5 degrees off the simulator's for tens of seconds (25-40 cm at 15 m in
# the target it places, and a position loop chasing a tilt it does not know), and the vehicle
# stayed 0.2-0.3 m off the target it saw to 3 cm through the last 3 m of the descent. The
# precland parameters (PLD_*) stay at their defaults: the target is seen down to the ground.
#
# The position loop at the stiff end of PX4's ranges (MPC_XY_P max 2, MPC_XY_VEL_P_ACC max 5):
# what is left after the EKF tuning is the vehicle's own estimate wandering off its own setpoint,
# as the EKF's attitude is 0.6-1 degree off and the thrust goes where it does not know. Measured
# in 70 s loiters at 15 m, no vision involved (what `--sitl-hold` prints; horizontal RMS,
# north/east SD): the defaults (0.95, 1.8, I 0.4, D 0.2) 16.1 and 18.3 cm (8/15 cm); MPC_XY_P
# 1.8, VEL_P 3.6, D 0.4: 10.9 and 10.9 cm; with VEL_I 1.5: 9.5 cm; these values: 8.6 cm (3/8 cm),
# and 7.2-9.7 cm in eight `--sitl-hold 40` landings. East is worse than north: SIH's roll gyro
# noise is twice its pitch noise.
#
# On top of these the bridge sets what check-autopilot advises (sitl_bridge._advised): the last
# metre's crawl no slower than the landing speed (MPC_LAND_CRWL; SIH's distance sensor turns the
# crawl on, and the camera loses the pad in it), and PLD_FAPPR_ALT for a blanked camera.
#
# Left at their defaults on purpose, as measured (the README's "PX4 SITL figures"):
# - LTEST_*: our LANDING_TARGET (MAV_FRAME_LOCAL_NED, position_valid) is published by
#   mavlink_receiver straight as landing_target_pose (x_abs/y_abs); the landing_target_estimator
#   is not started on this path, and precland takes each message's x_abs/y_abs as its setpoint.
# - EKF2_GPS_P_NOISE / EKF2_GPS_V_NOISE: EKF2 uses the larger of them and the receiver's own
#   accuracy (SIH reports 0.9 m and 0.4 m/s), so lowering them changes nothing.
PX4_PARAMS: dict[str, float] = {
    "EKF2_GYR_NOISE": 0.08,  # its maximum is 0.1
    "EKF2_ACC_NOISE": 1.0,  # its maximum
    "MPC_XY_P": 2.0,
    "MPC_XY_VEL_P_ACC": 5.0,
    "MPC_XY_VEL_I_ACC": 1.0,
    "MPC_XY_VEL_D_ACC": 0.5,
}


class Px4Sitl(SitlAutopilot):
    kind: Kind = "px4"
    gcs_url = "udpin:127.0.0.1:14550"
    companion_url = "udpin:127.0.0.1:14540"
    truth_messages = ((MSG_HIL_STATE_QUATERNION, 50.0),)  # SIH's ground truth
    guided_mode = None  # PX4 arms in its own mode and takes off in AUTO_TAKEOFF
    landing_mode = px4_mode(PX4_MAIN_AUTO, PX4_AUTO_PRECLAND)

    def __init__(self, extra: dict[str, float] | None = None) -> None:
        self._params = {**PX4_PARAMS, **(extra or {})}

    def parameters(self) -> dict[str, float]:
        return dict(self._params)

    def start(self, binary: Path, work: Path, home: tuple[float, float, float]) -> tuple[list[str], dict[str, str]]:
        # As PX4's sitl_run.sh starts it from a build tree: bin/px4 -d <build>/etc, in a work folder.
        etc = binary.parent.parent / "etc"
        env = clean_env(
            work,
            PX4_SYS_AUTOSTART="10040",
            PX4_SIM_MODEL="sihsim_quadx",
            **{f"PX4_PARAM_{name}": f"{value:g}" for name, value in self._params.items()},
        )  # SIH has its own origin (SIH_LOC_*); the bridge takes home from its first truth message
        return [str(binary), "-d", str(etc)], env

    def mode_params(self, custom_mode: int) -> tuple[float, ...]:
        return (1.0, float((custom_mode >> 16) & 0xFF), float((custom_mode >> 24) & 0xFF))

    def mode_name(self, custom_mode: int | None) -> str:
        if custom_mode is None:
            return "no mode yet"
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_MODES.get(main, f"main mode {main}")
        if main == PX4_MAIN_AUTO:
            name += "_" + PX4_AUTO_MODES.get(sub, f"sub mode {sub}")
        return name

    def takeoff_params(self, altitude_m: float, home_alt_m: float) -> tuple[float, ...]:
        return (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, home_alt_m + altitude_m)  # AMSL

    def heading_command(self, yaw_rad: float) -> tuple[int, tuple[float, ...]] | None:
        # MAV_CMD_DO_REPOSITION with the position left NaN: navigator keeps the current setpoint's
        # position and takes param4 as the yaw, in radians as it stands (navigator_main.cpp, no
        # conversion on the way); flag 1 (CHANGE_MODE) keeps it in AUTO_LOITER. NAV_TAKEOFF's yaw
        # is dropped by navigator ("Don't set a yaw setpoint for takeoff").
        return MAV_CMD_DO_REPOSITION, (-1.0, 1.0, 0.0, yaw_rad, math.nan, math.nan, math.nan)

    def takeoff_ended(self, custom_mode: int | None, height_m: float, altitude_m: float) -> bool:
        return custom_mode == px4_mode(PX4_MAIN_AUTO, PX4_AUTO_LOITER) and height_m > altitude_m - 1.0
