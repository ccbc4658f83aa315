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
* whether it can sign its messages (MAVLink 2 signing).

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
from functools import cache
from typing import Protocol

from landing_target.config.model import MavlinkConfig
from landing_target.mavlink.fields import LandingTargetFields, Skip
from landing_target.mavlink.params import Expectations, ParamAdvice
from landing_target.mavlink.vehicle_state import VehicleState
from landing_target.model.autopilots import DIALECT_MODULES
from landing_target.types import TargetObservation

# MAV_PARAM_TYPE values that hold integers, and their struct formats.
INT_PARAM_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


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

        ``time_usec`` is the capture time in our clock (strictly increasing, checked by the
        sender); ``t_capture_ns`` the same instant in ns for the vehicle's state."""

    @abstractmethod
    def check_params(self, params: Mapping[str, float], expect: Expectations) -> list[ParamAdvice]:
        """Advice for each parameter that contradicts what our side implies."""

    @abstractmethod
    def mode_name(self, mav_type: int, custom_mode: int) -> str:
        """The flight mode's name from HEARTBEAT.custom_mode, or "MODE_<n>" if unknown."""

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
