"""The closed-loop simulator: a multicopter, its camera and an ArduPilot-style precision landing
that the daemon's own pipeline and MAVLink sender fly (see :mod:`.runner`)."""
