"""follower/*: the follower's status and the operator's requests to it."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.base import Float, Message

ControlAction = Literal["start", "hold", "land"]


class FollowerStatus(Message, frozen=True, kw_only=True):
    """Every intermediate quantity of the follower's last step (10 Hz). Null: not available now."""

    TYPE_NAME = "FollowerStatus"
    VERSION = 1

    mode: Annotated[str, msgspec.Meta(max_length=32)]  # idle, arming, takeoff, follow, hover, landing, done, pilot, ...
    controller: Annotated[str, msgspec.Meta(max_length=32)] = "paper"
    config: Annotated[str, msgspec.Meta(max_length=64)] = ""
    planar_range_m: Float | None = None  # rho*, projected (eq. 3)
    range_error_m: Float | None = None  # d = rho* - rho_wanted
    aoa_rad: Float | None = None  # mounted AoA used by the law, + clockwise
    theta_rad: Float | None = None  # bearing to the target in NED, theta = yaw + AoA (eq. 8)
    target_x_m: Float | None = None  # target estimate, world NED
    target_y_m: Float | None = None
    target_cov_m2: tuple[float, float, float] | None = None  # tracker covariance (xx, xy, yy), m^2
    target_vx_m_s: Float | None = None
    target_vy_m_s: Float | None = None
    speed_cmd_m_s: Float | None = None  # V_s (eq. 6)
    vx_cmd_m_s: Float | None = None  # commanded velocity, NED
    vy_cmd_m_s: Float | None = None
    yaw_cmd_rad: Float | None = None
    z_cmd_m: Float | None = None
    integral_m_s: Float | None = None  # the integral state I_k (sum of errors), m
    measurement_age_s: Float | None = None  # now - stamp of the latest valid UWB sample
    vehicle_age_s: Float | None = None
    reason: Annotated[str, msgspec.Meta(max_length=256)] = ""  # why the last transition happened
    rejected_inputs: Annotated[int, msgspec.Meta(ge=0)] = 0


class FollowerControl(Message, frozen=True, kw_only=True):
    """An operator's request: start (arm, take off, follow), hold (stop following, hover), land."""

    TYPE_NAME = "FollowerControl"
    VERSION = 1

    action: ControlAction
    source: Annotated[str, msgspec.Meta(max_length=32)] = "operator"
