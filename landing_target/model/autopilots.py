"""The autopilot dialects we speak: the one registry of their names (issue 14).

Each entry names a dialect and the module that implements it (one module per dialect, each
defining ``DIALECT``, an instance of :class:`landing_target.mavlink.dialect.Dialect`). The
names are what ``[mavlink] autopilot`` and ``--autopilot`` accept (besides "auto"); the
modules are imported by :mod:`landing_target.mavlink.dialect` only when used. This table sits
below config/ so that the config can check a name without importing the protocol code.

Adding a dialect: a module beside the two below, and one line here.
"""

from __future__ import annotations

DIALECT_MODULES: dict[str, str] = {
    "ardupilot": "landing_target.mavlink.dialect_ardupilot",
    "px4": "landing_target.mavlink.dialect_px4",
}

AUTO = "auto"  # the encoder chosen from the autopilot's HEARTBEAT
AUTOPILOT_NAMES: tuple[str, ...] = tuple(DIALECT_MODULES)
AUTOPILOT_CHOICES: tuple[str, ...] = (AUTO, *AUTOPILOT_NAMES)
