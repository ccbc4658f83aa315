"""MAVLink: LANDING_TARGET for ArduPilot and PX4, and being a proper MAVLink component.

Split by job:

* :mod:`.fields` - the message's fields as a frozen dataclass, and the MAVLink constants.
* :mod:`.dialect` - the interface that differs per autopilot; :mod:`.dialect_ardupilot`,
  :mod:`.dialect_px4` its two implementations, named in :mod:`landing_target.model.autopilots`.
* :mod:`.encode_ardupilot`, :mod:`.encode_px4` - pure: an observation (+ vehicle state) -> fields.
* :mod:`.vehicle_state` - pure: a time-indexed history of LOCAL_POSITION_NED + ATTITUDE_QUATERNION.
* :mod:`.timesync` - pure: the autopilot's clock offset from TIMESYNC round trips.
* :mod:`.transport` - serial/UDP/TCP byte links, reconnection (the connection strings are
  :mod:`landing_target.model.link_url`).
* :mod:`.component` - HEARTBEAT, TIMESYNC, stream requests, parameters, reboots; with
  :mod:`.autopilot_choice` (which autopilot is ours) and :mod:`.inbound_signing` (checks on
  what arrives) mixed in.
* :mod:`.params` - the precision-landing parameters and the advice when they contradict the config.
* :mod:`.sender` - :class:`~.sender.TargetSender`, the object the daemon and replay use.
* :mod:`.signing`, :mod:`.signing_clock` - MAVLink 2 signing and its timestamp (the key file
  is read by :mod:`landing_target.config.signing_key`).

The simulated autopilot on a real pty or UDP link is :mod:`landing_target.sim.mavlink_autopilot`.

pymavlink is imported lazily (only where bytes are packed or parsed), so the pure modules load
without it.
"""
