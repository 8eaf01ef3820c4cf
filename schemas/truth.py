"""truth/vehicle, truth/target: ground truth from the simulation or the motion-capture system."""

from __future__ import annotations

from schemas.base import F, Message, Quaternion, S


class TruthPose(Message, frozen=True, kw_only=True):
    """Ground-truth pose of a body in world NED (origin: the drone's take-off point)."""

    TYPE_NAME = "TruthPose"
    VERSION = 1

    x_m: F("position north, m, world NED")
    y_m: F("position east, m, world NED")
    z_m: F("position down, m, world NED")
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)
    yaw_rad: F("heading, rad, 0 north, + clockwise") = 0.0
    vx_m_s: F("velocity north, m/s; null: not measured") | None = None
    vy_m_s: F("velocity east, m/s; null: not measured") | None = None
    vz_m_s: F("velocity down, m/s; null: not measured") | None = None
    body: S("mocap body name or simulated object") = ""
