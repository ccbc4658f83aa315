"""One interface per autopilot dialect (issue 14): what differs between ArduPilot and PX4.

A :class:`Dialect` says

* which HEARTBEAT it answers to (``mav_autopilot``, the HEARTBEAT's ``autopilot`` field);
* how an observation becomes the LANDING_TARGET that autopilot acts on, or why none is sent
  (:meth:`Dialect.encode`: fields or a :class:`~.fields.Skip`);
* the parameters precision landing depends on, how their values travel in PARAM_VALUE, and
  the advice when they contradict our config;
* its flight-mode names (for ``activation = "modes"``);
* the streams to ask for (MAV_CMD_SET_MESSAGE_INTERVAL) and whether encoding needs the
  vehicle's state at the capture instant;
* whether it can sign its messages (MAVLink 2 signing);
* how it is turned to a heading during a precision landing, if at all
  (:meth:`Dialect.heading_turn`, for ``[landing] align_yaw``), and what ``[landing]``'s and the
  gimbal's link features need of its firmware (:meth:`Dialect.feature_notes`, printed by
  ``check-autopilot``).

Each implementation is one module (:mod:`.dialect_ardupilot`, :mod:`.dialect_px4`), listed by
name in the one registry, :mod:`landing_target.model.autopilots`; this module resolves the
names. The component, the sender, the replay link, the mode check and the CLIs ask the dialect;
none of them names an autopilot.
"""

from __future__ import annotations

import importlib
import struct
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Protocol

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.fields import (
    MSG_ID_ATTITUDE_QUATERNION,
    MSG_ID_LOCAL_POSITION_NED,
    LandingTargetFields,
    Skip,
)
from landing_target.mavlink.params import Expectations, ParamAdvice
from landing_target.mavlink.vehicle_state import VehicleState
from landing_target.model.autopilots import DIALECT_MODULES
from landing_target.types import TargetObservation

# MAV_PARAM_TYPE values that hold integers, and their struct formats.
INT_PARAM_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


@dataclass(frozen=True)
class CommandLong:
    """A COMMAND_LONG to the autopilot: the MAV_CMD and its seven params."""

    command: int
    params: tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class LinkFeatures:
    """What the config asks of the autopilot beyond LANDING_TARGET (for :meth:`Dialect.feature_notes`).

    ``align_modes``: ``[landing] align_yaw``'s flight modes (None: alignment off);
    ``distance_max_m``: the readable range's top when ``[landing] distance_sensor`` is on (None:
    off); ``stabilised``: ``[camera.mount] stabilised``."""

    align_modes: tuple[str, ...] | None = None
    distance_max_m: float | None = None
    stabilised: bool = False

    @property
    def any(self) -> bool:
        return self.align_modes is not None or self.distance_max_m is not None or self.stabilised


@dataclass(frozen=True)
class FeatureNote:
    """One line of ``check-autopilot``; ``contradicts``: the firmware cannot do what the config
    asks (printed as a WARNING, and the check fails)."""

    line: str
    contradicts: bool = False


def version_text(flight_sw_version: int) -> str:
    """AUTOPILOT_VERSION.flight_sw_version as "major.minor.patch" (bytes 3, 2, 1)."""
    v = flight_sw_version
    return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"


class VehicleView(Protocol):
    """The vehicle as the component knows it (the link's time sync and state history)."""

    def state_at_capture(self, t_capture_ns: int) -> VehicleState | Skip:
        """The vehicle's state at a capture time on our clock, or why it is unknown
        (``no_time_sync``, ``no_vehicle_state``)."""
        ...


class Dialect(ABC):
    """An autopilot dialect. Subclasses set the class attributes and implement the methods."""

    name: str  # the registry's name: "ardupilot", "px4"
    mav_autopilot: int  # the HEARTBEAT.autopilot value (MAV_AUTOPILOT) this dialect answers to
    params: tuple[str, ...]  # parameters read by name once per connection
    streams: tuple[int, ...] = ()  # message ids asked for with SET_MESSAGE_INTERVAL (none: not asked)
    needs_vehicle_state: bool = False  # encode() needs the state at the capture instant
    signs: bool = True  # can sign its messages (MAVLink 2 signing); PX4 cannot (docs/mavlink.md)
    # The parameter holding the lag by which the autopilot looks back from a message's arrival
    # for the attitude it pairs the line of sight with (ArduPilot: PLND_LAG); None when the
    # autopilot uses the message's own time_usec instead. With it, ``[mavlink]
    # attitude_compensation`` re-expresses the line of sight for that instant (attitude_comp).
    arrival_lag_param: str | None = None

    @abstractmethod
    def encode(
        self,
        obs: TargetObservation,
        *,
        time_usec: int,
        t_capture_ns: int,
        vehicle: VehicleView,
        config: MavlinkConfig,
    ) -> LandingTargetFields | Skip:
        """The LANDING_TARGET this autopilot acts on, or the reason to send none.

        ``time_usec`` is the board's exposure instant in our clock (strictly increasing, checked
        by the sender; :func:`~landing_target.frame_time.exposure_instant_ns`); ``t_capture_ns``
        the same instant in ns for the vehicle's state."""

    def streams_for(self, config: MavlinkConfig) -> tuple[int, ...]:
        """The streams to ask for under this config: the dialect's own, or, when attitude
        compensation needs the attitude history, the vehicle-state pair."""
        if self.streams or not (config.attitude_compensation and self.arrival_lag_param):
            return self.streams
        return (MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE_QUATERNION)

    @abstractmethod
    def check_params(self, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
        """Advice for each parameter that contradicts what our side implies."""

    @abstractmethod
    def mode_name(self, mav_type: int, custom_mode: int) -> str:
        """The flight mode's name from HEARTBEAT.custom_mode, or "MODE_<n>" if unknown."""

    # Why the firmware takes no heading command during a precision landing (heading_turn None).
    no_heading_command = "no heading command during precision landing is known for this autopilot"

    def heading_turn(self, relative_deg: float, rate_deg_s: float) -> CommandLong | None:
        """The command that turns the vehicle by ``relative_deg`` (clockwise seen from above;
        negative: anticlockwise) at ``rate_deg_s`` while its precision landing goes on, or None
        where the firmware offers no way (:attr:`no_heading_command` says why)."""
        return None

    def wants_version(self, features: LinkFeatures) -> bool:
        """Whether :meth:`feature_notes` needs the firmware's version (AUTOPILOT_VERSION)."""
        return False

    def feature_notes(self, features: LinkFeatures, flight_sw_version: int | None = None) -> list[FeatureNote]:
        """What ``features`` need of this autopilot's firmware, one note each (default: nothing
        is known, so each feature asked for is a contradiction)."""
        notes = []
        if features.align_modes is not None:
            notes.append(FeatureNote(f"[landing] align_yaw: {self.no_heading_command}", True))
        if features.distance_max_m is not None:
            notes.append(FeatureNote("[landing] distance_sensor: DISTANCE_SENSOR (down) is sent; what this "
                                     "autopilot does with it is not known"))  # fmt: skip
        if features.stabilised:
            notes.append(FeatureNote(f"[camera.mount] stabilised: not known to be supported by {self.name}", True))
        return notes

    def decode_param_value(self, value: float, param_type: int) -> float:
        """A parameter's value from PARAM_VALUE.param_value (default: integers cast to float,
        as ArduPilot sends them)."""
        return float(value)

    def encode_param_value(self, value: float, param_type: int) -> float:
        """The inverse of :meth:`decode_param_value` (what a simulated autopilot sends)."""
        return float(value)

    def __repr__(self) -> str:
        return f"<dialect {self.name}>"


class BytewiseParams:
    """PARAM_VALUE with integers copied bytewise into the float field
    (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as PX4 does); mixed into a :class:`Dialect`."""

    def decode_param_value(self, value: float, param_type: int) -> float:
        fmt = INT_PARAM_TYPES.get(param_type)
        if fmt is None:
            return float(value)
        raw = struct.pack("<f", value)
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])

    def encode_param_value(self, value: float, param_type: int) -> float:
        fmt = INT_PARAM_TYPES.get(param_type)
        if fmt is None:
            return float(value)
        raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
        return float(struct.unpack("<f", raw)[0])


@cache
def get_dialect(name: str) -> Dialect:
    """The dialect registered as ``name``; KeyError for a name not in the registry."""
    module = importlib.import_module(DIALECT_MODULES[name])
    dialect = getattr(module, "DIALECT", None)
    if not isinstance(dialect, Dialect) or dialect.name != name:
        raise TypeError(f"{DIALECT_MODULES[name]}.DIALECT is not the Dialect named {name!r}")
    return dialect


def all_dialects() -> tuple[Dialect, ...]:
    return tuple(get_dialect(name) for name in DIALECT_MODULES)


def dialect_for_heartbeat(mav_autopilot: int) -> Dialect | None:
    """The dialect whose autopilots send HEARTBEAT.autopilot = ``mav_autopilot``, if any."""
    for dialect in all_dialects():
        if dialect.mav_autopilot == mav_autopilot:
            return dialect
    return None


def dialect_named(name: str) -> Dialect | None:
    """The dialect for a name ("auto", "other" or unknown: None)."""
    return get_dialect(name) if name in DIALECT_MODULES else None
