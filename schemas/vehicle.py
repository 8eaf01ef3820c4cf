"""vehicle/*: the flight controller's state, the setpoints and commands sent to it, and its answers."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.base import Float, Message, Quaternion, Vector3

LandedState = Literal["undefined", "on_ground", "in_air", "takeoff", "landing"]
CommandAction = Literal["arm", "disarm", "offboard", "land", "hold"]
CommandResult = Literal["accepted", "temporarily_rejected", "denied", "unsupported", "failed", "in_progress", "timeout", "cancelled"]
EventKind = Literal["command_result", "status_text", "mode_change", "setpoint_refused", "link", "failsafe", "parameter"]


class VehicleState(Message, frozen=True, kw_only=True):
    """The flight controller's estimate and status (30-50 Hz). Position and velocity in local NED."""

    TYPE_NAME = "VehicleState"
    VERSION = 1

    x_m: Float  # north of the local origin (take-off point), m
    y_m: Float  # east, m
    z_m: Float  # down, m (negative above the origin)
    vx_m_s: Float  # north velocity, m/s
    vy_m_s: Float  # east velocity, m/s
    vz_m_s: Float  # down velocity, m/s
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)  # attitude (w, x, y, z), body FRD -> NED
    roll_rad: Float = 0.0
    pitch_rad: Float = 0.0
    yaw_rad: Float = 0.0  # heading, 0 north, + clockwise, in (-pi, pi]
    armed: bool = False
    flight_mode: Annotated[str, msgspec.Meta(max_length=48, description="decoded PX4 mode, e.g. OFFBOARD, AUTO.LAND, POSCTL")] = "UNKNOWN"
    landed_state: LandedState = "undefined"
    battery_remaining_frac: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] | None = None  # 0..1; null: unknown
    battery_voltage_v: Annotated[float, msgspec.Meta(ge=0.0, le=100.0)] | None = None
    position_valid: bool = True  # the local position estimate is usable
    link_ok: bool = True  # the gateway hears the flight controller (false: values are the last known)


class VehicleSetpoint(Message, frozen=True, kw_only=True):
    """An offboard setpoint in local NED (10 Hz). A null field is not controlled (never NaN on the wire).

    x and y come as a pair (position or velocity); a position with a velocity is a position with feed-forward.
    """

    TYPE_NAME = "VehicleSetpoint"
    VERSION = 1

    x_m: Float | None = None
    y_m: Float | None = None
    z_m: Float | None = None
    vx_m_s: Float | None = None
    vy_m_s: Float | None = None
    vz_m_s: Float | None = None
    yaw_rad: Float | None = None  # heading setpoint, 0 north, + clockwise
    yaw_rate_rad_s: Float | None = None
    source: Annotated[str, msgspec.Meta(max_length=32)] = "follower"

    def validate(self) -> None:
        super().validate()
        if (self.x_m is None) != (self.y_m is None):
            raise ValueError("x_m and y_m must be set together")
        if (self.vx_m_s is None) != (self.vy_m_s is None):
            raise ValueError("vx_m_s and vy_m_s must be set together")
        if all(getattr(self, f) is None for f in ("x_m", "z_m", "vx_m_s", "vz_m_s", "yaw_rad", "yaw_rate_rad_s")):
            raise ValueError("a setpoint must control at least one axis")


class VehicleCommand(Message, frozen=True, kw_only=True):
    """A request to the flight controller (on event). The gateway retransmits and reports the result."""

    TYPE_NAME = "VehicleCommand"
    VERSION = 1

    id: Annotated[int, msgspec.Meta(ge=0, description="unique per source; echoed in the result event")]
    action: CommandAction
    source: Annotated[str, msgspec.Meta(max_length=32)] = "follower"


class VehicleEvent(Message, frozen=True, kw_only=True):
    """Something the flight controller said or did: a command's final result, a status text, a mode change."""

    TYPE_NAME = "VehicleEvent"
    VERSION = 1

    kind: EventKind
    command_id: int | None = None  # kind command_result: the VehicleCommand.id
    action: CommandAction | None = None  # kind command_result: the command's action
    result: CommandResult | None = None  # kind command_result
    severity: Annotated[int, msgspec.Meta(ge=0, le=7)] | None = None  # MAV_SEVERITY (0 emergency .. 7 debug)
    text: Annotated[str, msgspec.Meta(max_length=256)] = ""  # status text, reason, new mode ...


class VehicleVision(Message, frozen=True, kw_only=True):
    """External-vision pose for the flight controller's estimator (30-50 Hz): position NED, attitude FRD->NED."""

    TYPE_NAME = "VehicleVision"
    VERSION = 1

    x_m: Float
    y_m: Float
    z_m: Float
    q: Quaternion
    position_variance_m2: Vector3 = (1e-4, 1e-4, 1e-4)
    angle_variance_rad2: Vector3 = (1e-3, 1e-3, 1e-3)
    reset_counter: Annotated[int, msgspec.Meta(ge=0, le=255)] = 0
