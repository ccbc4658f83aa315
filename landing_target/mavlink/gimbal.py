"""The gimbal's reported attitude for a gimbal-stabilised camera (``[camera.mount] stabilised``).

A stabilised camera is assumed to look straight down in the level, heading-aligned frame (the
configured nadir pointing). When the vehicle's gimbal reports its attitude in
GIMBAL_DEVICE_ATTITUDE_STATUS (MAVLink gimbal protocol v2; ArduPilot sends it for its mounts,
gimbal devices send it themselves), the observation is turned through that attitude instead:
what the gimbal did not take out of the tilt (its lag, a deliberate pitch) no longer moves the
target.

The message's quaternion is the gimbal's frame (x along the lens, z down when it looks forward
and level) in a frame whose roll and pitch are the horizon's and whose yaw is the vehicle's
(flag YAW_IN_VEHICLE_FRAME, or neither frame flag and no YAW_LOCK) or north's (YAW_IN_EARTH_FRAME,
or neither and YAW_LOCK). An earth-frame report is taken into the vehicle's frame by its
``delta_yaw`` (q_earth = q_delta_yaw * q_vehicle); without a finite ``delta_yaw`` (or with the
old flags alone) the vehicle's heading would be needed, so such a report is not used. A report
with the RETRACT flag is not used either.

ArduPilot's own mount (a report from the autopilot's component): its quaternion is in the frame
the flags say for every mount type but one. MNTn_TYPE 1 (Servo) with its stabilisation reports
its servo angles, which are the target minus the vehicle's roll and pitch, i.e. body-frame, under
the same earth-frame flags (AP_Mount_Servo::get_attitude_quaternion, ArduPilot 2598e9d4b2). So
the first report of each mount asks for its MNTn_TYPE (PARAM_REQUEST_READ, once a second, five
times at most); its reports are used only once the answer is known and is not 1, and none of a
Servo mount's, or of a mount whose type never comes (one warning each).

Timing: each report is kept with the time it arrived (our clock); a frame uses the report that
arrived nearest its capture instant, and none when the nearest is more than ``max_gap_ms``
away (then the configured nadir pointing, counted in ``nominal``).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np

from landing_target.model.mount import MountConfig
from landing_target.model.rotation import quaternion_to_rotation, rot_z
from landing_target.types import FloatArray, TargetObservation
from landing_target.vision.geometry import r_level_cam_from_gimbal, reobserve

log = logging.getLogger(__name__)

GIMBAL_DEVICE_FLAGS_RETRACT = 1
GIMBAL_DEVICE_FLAGS_YAW_LOCK = 16
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = 64
ARDUPILOT_MOUNT_SERVO = 1  # MNTn_TYPE whose reports are body-frame (see the module)
_TYPE_ASKS = 5
_TYPE_ASK_PERIOD_NS = 1_000_000_000


def gimbal_in_vehicle_frame(q_wxyz: Any, flags: int, delta_yaw_rad: float) -> FloatArray | None:
    """The gimbal's rotation (gimbal frame -> level, heading-aligned FRD) from a report's
    quaternion, flags and delta_yaw; None when the report cannot say it (see the module)."""
    q = np.asarray(q_wxyz, dtype=np.float64).reshape(4)
    norm = float(np.linalg.norm(q))
    if not np.all(np.isfinite(q)) or abs(norm - 1.0) > 0.05 or flags & GIMBAL_DEVICE_FLAGS_RETRACT:
        return None
    r = quaternion_to_rotation(q / norm)
    frame_flags = flags & (GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME | GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
    if frame_flags == GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
        return r
    if frame_flags == GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
        if not math.isfinite(delta_yaw_rad):
            return None
        return np.asarray(rot_z(-delta_yaw_rad) @ r, dtype=np.float64)
    if frame_flags:  # both: "not allowed"
        return None
    return None if flags & GIMBAL_DEVICE_FLAGS_YAW_LOCK else r


class GimbalAttitudes:
    """Reads the gimbal's reports among the component's messages and turns observations through
    them. Only reports from the autopilot's system count (any of its components: the autopilot
    for its mount, or a gimbal device)."""

    def __init__(self, component: Any, mount: MountConfig, max_gap_ms: float = 150.0) -> None:
        self._component = component
        self.mount = mount
        self.max_gap_ns = round(max_gap_ms * 1e6)
        self._reports: deque[tuple[int, FloatArray]] = deque(maxlen=64)
        self.reports = 0
        self.unusable = 0
        self.corrected = 0  # observations turned through a report
        self.nominal = 0  # observations left at the configured nadir pointing
        self.last_flags: int | None = None  # of the newest report read, usable or not
        self.last_r_level_gimbal: FloatArray | None = None  # the newest usable report's rotation
        self._said_unusable = False
        # ArduPilot's mounts, by gimbal_device_id (1, 2: MNT1, MNT2): their MNTn_TYPE once
        # answered, and the asks sent (count, next due).
        self.mount_types: dict[int, int] = {}
        self._asks: dict[int, tuple[int, int]] = {}
        self.awaiting_type = 0  # reports not used while their mount's type was not yet known
        self._said_type: set[int] = set()

    def on_messages(self, msgs: list[Any], now_ns: int) -> None:
        ap = self._component.autopilot
        for m in msgs:
            if ap is None or m.get_srcSystem() != ap.system_id:
                continue
            if m.get_type() == "PARAM_VALUE":
                self._on_param(m)
                continue
            if m.get_type() != "GIMBAL_DEVICE_ATTITUDE_STATUS":
                continue
            r = gimbal_in_vehicle_frame(m.q, int(m.flags), float(getattr(m, "delta_yaw", math.nan)))
            self.last_flags = int(m.flags)
            ardupilot_mount = self._component.encoder_kind == "ardupilot" and m.get_srcComponent() == ap.component_id
            if r is not None and ardupilot_mount:
                device = max(1, int(getattr(m, "gimbal_device_id", 1) or 1))
                mount_type = self.mount_types.get(device)
                if mount_type is None:
                    self._ask_type(device, now_ns)
                    self.awaiting_type += 1
                    continue
                if mount_type == ARDUPILOT_MOUNT_SERVO:
                    self.unusable += 1
                    continue
            if r is None:
                self.unusable += 1
                if not self._said_unusable:
                    self._said_unusable = True
                    log.warning("GIMBAL_DEVICE_ATTITUDE_STATUS from component %d (flags %d) does not say the "
                                "gimbal's attitude relative to the vehicle's heading: the configured nadir "
                                "pointing is used", m.get_srcComponent(), int(m.flags))  # fmt: skip
                continue
            self.reports += 1
            self.last_r_level_gimbal = r
            self._reports.append((now_ns, r_level_cam_from_gimbal(r, self.mount)))

    def _ask_type(self, device: int, now_ns: int) -> None:
        asked, due = self._asks.get(device, (0, now_ns))
        if now_ns < due:
            return
        if asked >= _TYPE_ASKS:
            if device not in self._said_type:
                self._said_type.add(device)
                log.warning("MNT%d_TYPE: no answer to %d requests: its GIMBAL_DEVICE_ATTITUDE_STATUS is not used "
                            "(a Servo mount's is body-frame); the configured nadir pointing is used",
                            device, asked)  # fmt: skip
            return
        from pymavlink.dialects.v20 import common as mavlink2

        ap = self._component.autopilot
        name = f"MNT{device}_TYPE".encode()
        msg = mavlink2.MAVLink_param_request_read_message(ap.system_id, ap.component_id, name, -1)
        self._component.send(msg, now_ns)
        self._asks[device] = (asked + 1, now_ns + _TYPE_ASK_PERIOD_NS)

    def _on_param(self, m: Any) -> None:
        pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode(errors="replace")
        name = pid.rstrip("\0")
        if not (name.startswith("MNT") and name.endswith("_TYPE") and name[3:-5].isdigit()):
            return
        device, value = int(name[3:-5]), float(m.param_value)
        if not math.isfinite(value):
            return
        self.mount_types[device] = int(value)
        if int(value) == ARDUPILOT_MOUNT_SERVO and device not in self._said_type:
            self._said_type.add(device)
            log.warning("%s = 1 (Servo): ArduPilot reports this mount's servo angles (body-frame) as if they were "
                        "earth-frame; its GIMBAL_DEVICE_ATTITUDE_STATUS is not used, the configured nadir pointing "
                        "is (stop streaming it to the companion: MAVn_EXTRA3 = 0 on its port)", name)  # fmt: skip

    def correct(self, obs: TargetObservation, t_capture_ns: int) -> TargetObservation:
        """``obs`` turned through the report nearest its capture, or as it is (nadir assumed)."""
        best = min(self._reports, key=lambda rep: abs(rep[0] - t_capture_ns), default=None)
        if best is None or abs(best[0] - t_capture_ns) > self.max_gap_ns:
            self.nominal += 1
            return obs
        self.corrected += 1
        return reobserve(obs, best[1], self.mount)
