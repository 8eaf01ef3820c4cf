"""What a control law sees and returns: MountedMeasurement in, ControlCommand out (the Controller protocol).

Frames: world = local NED, body FRD; angles rad, yaw 0 north + clockwise, AoA 0 ahead + clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from schemas.vehicle import VehicleState


@dataclass(frozen=True)
class MountedMeasurement:
    """One valid UWB sample after the mounting was applied.

    stamp: s (deployment time base); block: ranging block index; range_m: SLANT range, m; aoa_rad: bearing of
    the tag in the body frame FRD (after AoA sign and antenna yaw offset), rad, + clockwise, None when the
    angle is not valid; tag: the tag's address.
    """

    stamp: float
    block: int
    range_m: float
    aoa_rad: float | None
    tag: str = "0x0001"


@dataclass
class ControlCommand:
    """A control law's output, world NED. A None field is not controlled by the law (the core fills z).

    vx_m_s, vy_m_s: horizontal velocity, m/s; x_m, y_m: horizontal position, m (with a velocity: feed-forward);
    z_m: position down, m; yaw_rad: heading setpoint, rad. ``status`` holds the FollowerStatus fields the
    law knows (planar_range_m, range_error_m, aoa_rad, theta_rad, target_x_m, target_y_m, target_cov_m2,
    speed_cmd_m_s, integral_m_s ...).
    """

    vx_m_s: float | None = None
    vy_m_s: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    yaw_rad: float | None = None
    status: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """A control law. Pure: no I/O, no clock (``now`` is an argument)."""

    name: str

    def reset(self) -> None:
        """Forgets the law's memory (integral, previous error, filters): called on hover, hold, pilot, start."""

    def on_measurement(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> ControlCommand | None:
        """One control step on a NEW valid measurement; None: no new command."""

    def on_tick(self, vehicle: VehicleState, now: float) -> ControlCommand | None:
        """Between samples (10 Hz tick); None: keep the last command."""

    def observe(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> None:
        """A NEW valid measurement while not following (take-off): update the estimators, command nothing,
        so the first follow command rests on a settled estimate."""
