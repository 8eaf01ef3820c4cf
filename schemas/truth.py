"""truth/vehicle, truth/target: ground truth from the simulation or the motion-capture system."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.base import Float, Message, Quaternion


class TruthPose(Message, frozen=True, kw_only=True):
    """Ground-truth pose of a body in world NED (origin: the drone's take-off point)."""

    TYPE_NAME = "TruthPose"
    VERSION = 1

    x_m: Float
    y_m: Float
    z_m: Float
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)  # body FRD -> NED
    yaw_rad: Float = 0.0
    vx_m_s: Float | None = None
    vy_m_s: Float | None = None
    vz_m_s: Float | None = None
    body: Annotated[str, msgspec.Meta(max_length=64)] = ""  # mocap body name or sim object
