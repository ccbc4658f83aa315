"""What differs between the autopilots a SITL bridge flies, behind one small interface.

One subclass per autopilot (:mod:`.sitl_ardupilot`, :mod:`.sitl_px4`), chosen in
:func:`autopilot_for`. The bridge (:mod:`.sitl_bridge`) owns the flight; an autopilot says how
its SITL is started, which links it speaks on, which parameters the bridge sets on it (each read
back), how its modes are numbered, and what its own messages say about start faults.
"""

from __future__ import annotations

import os
import re
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Literal

Kind = Literal["ardupilot", "px4"]

# Start faults of the *simulator* (never of the product): the simulated sensors stopped.
_SENSOR_LOSS = re.compile(r"No valid data from|sensor.*(?:lost|timeout)|Baro.*(?:timeout|stale)", re.IGNORECASE)
# A failsafe declared by the autopilot, in a STATUSTEXT or on its console.
_FAILSAFE = re.compile(r"failsafe", re.IGNORECASE)


def sensor_loss(text: str) -> bool:
    return _SENSOR_LOSS.search(text) is not None


_CLEARED = re.compile(r"clear|deactivat|resolved|\bPreArm\b", re.IGNORECASE)


def failsafe(text: str) -> bool:
    return _FAILSAFE.search(text) is not None and _CLEARED.search(text) is None


def clean_env(work: Path, **extra: str) -> dict[str, str]:
    """The SITL's whole environment: what it needs to run (PATH, a HOME in its work folder, a
    C locale) and what the bridge sets, nothing else of the caller's (a stray PX4_PARAM_* or
    PX4_SIM_* would change the flight without a word)."""
    env = {"PATH": os.environ.get("PATH", os.defpath), "HOME": str(work), "LANG": "C.UTF-8", "LC_ALL": "C.UTF-8"}
    env.update(extra)
    return env


class SitlAutopilot(ABC):
    kind: Kind
    gcs_url: str  # pymavlink syntax; the bridge's ground-station link
    companion_url: str  # where the daemon's TargetSender talks to the autopilot
    truth_messages: tuple[tuple[int, float], ...]  # (message id, Hz) of the simulator's truth
    guided_mode: int | None  # the mode to arm and take off in (None: the autopilot's own)
    landing_mode: int  # HEARTBEAT custom_mode of the landing mode

    @abstractmethod
    def start(self, binary: Path, work: Path, home: tuple[float, float, float]) -> tuple[list[str], dict[str, str]]:
        """The command line and the whole environment that start the SITL in ``work``."""

    @abstractmethod
    def parameters(self) -> dict[str, float]:
        """Every parameter the bridge sets on this autopilot (each is read back)."""

    @abstractmethod
    def mode_params(self, custom_mode: int) -> tuple[float, ...]:
        """MAV_CMD_DO_SET_MODE's parameters for this custom mode."""

    @abstractmethod
    def mode_name(self, custom_mode: int | None) -> str: ...

    @abstractmethod
    def takeoff_params(self, altitude_m: float, home_alt_m: float) -> tuple[float, ...]:
        """MAV_CMD_NAV_TAKEOFF's parameters to climb ``altitude_m`` above home."""

    def heading_command(self, yaw_rad: float) -> tuple[int, tuple[float, ...]] | None:
        """The command (id, parameters) that turns the hovering vehicle to ``yaw_rad`` (true
        heading) where it is, before the landing ([start] yaw_deg); None: the bridge has none."""
        return None

    @abstractmethod
    def takeoff_ended(self, custom_mode: int | None, height_m: float, altitude_m: float) -> bool:
        """True once the takeoff is over and the autopilot takes the landing-mode command."""


def autopilot_for(kind: Kind, lag_s: float, extra_params: dict[str, float] | None = None) -> SitlAutopilot:
    """``extra_params`` are set on top of the bridge's own (and read back like them)."""
    if kind == "ardupilot":
        from landing_target.sim.sitl_ardupilot import ArduPilotSitl

        return ArduPilotSitl(lag_s, extra_params)
    from landing_target.sim.sitl_px4 import Px4Sitl

    return Px4Sitl(extra_params)
