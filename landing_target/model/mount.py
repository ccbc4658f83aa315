"""How the camera sits on the vehicle (``[camera.mount]``): below config/ because the vision
geometry that turns a pose into the vehicle's frame needs it too."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MountConfig:
    """How the camera sits on the vehicle.

    The default camera looks straight down with the top of the image toward the nose.
    ``yaw_deg`` turns the camera about its optical axis, clockwise seen from above (the image
    top then points yaw_deg to the right of the nose). ``offset_frd_m`` is the camera's optical
    centre relative to the vehicle centre, body FRD.
    """

    yaw_deg: float = 0.0
    offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
