"""MAVLink: LANDING_TARGET for ArduPilot and PX4, and being a proper MAVLink component.

Split by job:

* :mod:`.fields` - the message's fields as a frozen dataclass, and the MAVLink constants.
* :mod:`.encode_ardupilot`, :mod:`.encode_px4` - pure: an observation (+ vehicle state) -> fields.
* :mod:`.vehicle_state` - pure: a time-indexed history of LOCAL_POSITION_NED + ATTITUDE_QUATERNION.
* :mod:`.timesync` - pure: the autopilot's clock offset from TIMESYNC round trips.
* :mod:`.url`, :mod:`.transport` - connection strings, serial/UDP/TCP byte links, reconnection.
* :mod:`.component` - HEARTBEAT, autopilot detection, TIMESYNC, stream requests, parameters.
* :mod:`.params` - the precision-landing parameters and the advice when they contradict the config.
* :mod:`.sender` - :class:`~.sender.TargetSender`, the object the daemon and replay use.
* :mod:`.sim_autopilot` - a simulated autopilot over a real pseudo-terminal or UDP, with faults.

pymavlink is imported lazily (only where bytes are packed or parsed), so the pure modules load
without it.
"""
