"""Geometry and statistics of the SITL bridge's measurements: positions from the simulator's
latitude/longitude, attitude from its quaternion, true ranges and where a target's line of
sight meets the ground, and the hold figures. Pure functions; frames: local NED around home."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from landing_target.sim.vehicle import VehicleState
from landing_target.types import FloatArray

EARTH_RADIUS_M = 6378137.0


def level_target_error_m(f: Any, state: VehicleState, pad_ned_m: FloatArray) -> float:
    """How far from the pad a LOCAL_FRD target's line of sight meets the ground, from the
    simulator's true position and heading (angle_x = atan2(right, down), angle_y =
    -atan2(forward, down): :func:`landing_target.vision.geometry.los_angles`)."""
    h = float(-state.position_ned_m[2])
    fwd, right = -math.tan(f.angle_y_rad) * h, math.tan(f.angle_x_rad) * h
    yaw = float(state.attitude_rad[2])
    n = float(state.position_ned_m[0]) + fwd * math.cos(yaw) - right * math.sin(yaw)
    e = float(state.position_ned_m[1]) + fwd * math.sin(yaw) + right * math.cos(yaw)
    return math.hypot(n - float(pad_ned_m[0]), e - float(pad_ned_m[1]))


def true_range_m(position_ned_m: FloatArray, attitude_rad: FloatArray) -> float:
    """From the simulator's truth: the range along the body's down axis to the ground plane
    (the pad lies on it, at the home height)."""
    roll, pitch = float(attitude_rad[0]), float(attitude_rad[1])
    return float(-position_ned_m[2]) / (math.cos(roll) * math.cos(pitch))


def ne_from_latlon(lat_deg: float, lon_deg: float, home: tuple[float, float, float]) -> FloatArray:
    """North/east metres of a point from home (equirectangular: exact enough over 100 m)."""
    dn = math.radians(lat_deg - home[0]) * EARTH_RADIUS_M
    de = math.radians(lon_deg - home[1]) * EARTH_RADIUS_M * math.cos(math.radians(home[0]))
    return np.array([dn, de])


def euler_from_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def hold_error(
    estimate: list[tuple[float, float, float]], setpoint: list[tuple[float, float, float]], from_s: float
) -> tuple[float, tuple[float, float]] | None:
    """(horizontal RMS, (north, east) standard deviations) of the estimate (t_s, north_m, east_m)
    minus the setpoint at the same time (the newest setpoint at or before each estimate), over
    the estimates from ``from_s`` on; None without both."""
    sp = sorted(setpoint)
    if not sp:
        return None
    t_sp = np.array([t for t, _, _ in sp])
    xy_sp = np.array([(n, e) for _, n, e in sp])
    rows = [(t, n, e) for t, n, e in estimate if t >= from_s and t >= t_sp[0]]
    if len(rows) < 2:
        return None
    est = np.array(rows)
    idx = np.searchsorted(t_sp, est[:, 0], side="right") - 1
    d = est[:, 1:3] - xy_sp[idx]
    sd = d.std(axis=0)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), (float(sd[0]), float(sd[1]))


def hold_spread(estimate: list[tuple[float, float, float]], from_s: float) -> tuple[float, tuple[float, float]] | None:
    """(horizontal RMS about the mean, (north, east) SDs) of the estimates from ``from_s`` on."""
    rows = np.array([(n, e) for t, n, e in estimate if t >= from_s])
    if len(rows) < 2:
        return None
    d = rows - rows.mean(axis=0)
    sd = d.std(axis=0)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))), (float(sd[0]), float(sd[1]))
