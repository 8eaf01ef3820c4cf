"""truth/vehicle, truth/target: ground truth from the simulation or the motion-capture system."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.base import Message, Quaternion


class TruthPose(Message, frozen=True, kw_only=True):
    """Ground-truth pose of a body in world NED (origin: the drone's take-off point). On vehicle/sim_truth
    (simulation only: `px4-gateway --sim-truth`) it is a simulator's ground truth (PX4 SITL's SIH) in the frame
    of the vehicle's own estimate (vehicle/state): PX4's local NED about its estimator's origin, body "px4-groundtruth"."""

    TYPE_NAME = "TruthPose"
    VERSION = 1

    x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position north, m, world NED")]
    y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position east, m, world NED")]
    z_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position down, m, world NED")]
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)
    yaw_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="heading, rad, 0 north, + clockwise")] = 0.0
    vx_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity north, m/s; null: not measured")] | None = None
    vy_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity east, m/s; null: not measured")] | None = None
    vz_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity down, m/s; null: not measured")] | None = None
    body: Annotated[str, msgspec.Meta(max_length=64, description="mocap body name or simulated object")] = ""
