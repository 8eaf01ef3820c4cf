"""vehicle/*: the flight controller's state, the setpoints and commands sent to it, and its answers."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.base import Message, Quaternion, Vector3

LandedState = Literal["undefined", "on_ground", "in_air", "takeoff", "landing"]
CommandAction = Literal["arm", "disarm", "offboard", "land", "hold"]
CommandResult = Literal["accepted", "temporarily_rejected", "denied", "unsupported", "failed", "in_progress", "timeout", "cancelled"]
EventKind = Literal["command_result", "status_text", "mode_change", "setpoint_refused", "link", "failsafe", "parameter"]


class VehicleState(Message, frozen=True, kw_only=True):
    """The flight controller's estimate and status (30-50 Hz). Position and velocity in local NED."""

    TYPE_NAME = "VehicleState"
    VERSION = 1

    x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position north of the local origin (take-off point), m, NED")]
    y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position east of the local origin, m, NED")]
    z_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position down from the local origin, m, NED (negative above it)")]
    vx_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity north, m/s, NED")]
    vy_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity east, m/s, NED")]
    vz_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity down, m/s, NED")]
    q: Quaternion = (1.0, 0.0, 0.0, 0.0)
    roll_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="roll, rad, FRD body relative to NED")] = 0.0
    pitch_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="pitch, rad, + nose up")] = 0.0
    yaw_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="heading, rad, 0 north, + clockwise, in (-pi, pi]")] = 0.0
    armed: Annotated[bool, msgspec.Meta(description="motors armed")] = False
    flight_mode: Annotated[str, msgspec.Meta(max_length=48, description="decoded PX4 mode, e.g. OFFBOARD, AUTO.LAND, AUTO.LOITER, POSCTL")] = "UNKNOWN"
    landed_state: Annotated[LandedState, msgspec.Meta(description="PX4's landed state")] = "undefined"
    battery_remaining_frac: Annotated[float, msgspec.Meta(ge=0.0, le=1.0, description="battery remaining, 0..1; null: unknown")] | None = None
    battery_voltage_v: Annotated[float, msgspec.Meta(ge=0.0, le=100.0, description="battery voltage, V; null: unknown")] | None = None
    position_valid: Annotated[bool, msgspec.Meta(description="the local position estimate is usable")] = True
    link_ok: Annotated[bool, msgspec.Meta(description="the gateway hears the flight controller (false: last known values)")] = True
    home_x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="home position (PX4 HOME_POSITION, else the first armed position) north, m, local NED; null: unknown")] | None = None
    home_y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="home position east, m, local NED; null: unknown")] | None = None
    home_z_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="home position down, m, local NED; null: unknown")] | None = None


class VehicleSetpoint(Message, frozen=True, kw_only=True):
    """An offboard setpoint in local NED (10 Hz). A null field is not controlled (never NaN on the wire).

    x and y come as a pair (position or velocity); a position with a velocity is a position with feed-forward.
    """

    TYPE_NAME = "VehicleSetpoint"
    VERSION = 1

    x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position setpoint north, m, NED; null: not controlled")] | None = None
    y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position setpoint east, m, NED; null: not controlled")] | None = None
    z_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position setpoint down, m, NED (height h is z = -h); null: not controlled")] | None = None
    vx_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity setpoint north, m/s, NED; null: not controlled")] | None = None
    vy_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity setpoint east, m/s, NED; null: not controlled")] | None = None
    vz_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="velocity setpoint down, m/s, NED; null: not controlled")] | None = None
    yaw_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="heading setpoint, rad, 0 north, + clockwise; null: not controlled")] | None = None
    yaw_rate_rad_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="yaw rate setpoint, rad/s, + clockwise; null: not controlled")] | None = None
    source: Annotated[str, msgspec.Meta(max_length=32, description="the publishing service")] = "follower"

    def validate(self) -> None:
        super().validate()
        if (self.x_m is None) != (self.y_m is None):
            raise ValueError("x_m and y_m must be set together")
        if (self.vx_m_s is None) != (self.vy_m_s is None):
            raise ValueError("vx_m_s and vy_m_s must be set together")
        if all(getattr(self, f) is None for f in ("x_m", "z_m", "vx_m_s", "vz_m_s", "yaw_rad", "yaw_rate_rad_s")):
            raise ValueError("a setpoint must control at least one axis")


class VehicleCommand(Message, frozen=True, kw_only=True):
    """A request to the flight controller (on event). The gateway retransmits and reports the final result."""

    TYPE_NAME = "VehicleCommand"
    VERSION = 1

    id: Annotated[int, msgspec.Meta(ge=0, description="unique per source; echoed in the result event")]
    action: Annotated[CommandAction, msgspec.Meta(description="what to do")]
    source: Annotated[str, msgspec.Meta(max_length=32, description="the requesting service")] = "follower"


class VehicleEvent(Message, frozen=True, kw_only=True):
    """Something the flight controller said or did: a command's final result, a status text, a mode change."""

    TYPE_NAME = "VehicleEvent"
    VERSION = 1

    kind: Annotated[EventKind, msgspec.Meta(description="what happened")]
    command_id: Annotated[int, msgspec.Meta(ge=0, description="kind command_result: the VehicleCommand.id")] | None = None
    action: Annotated[CommandAction, msgspec.Meta(description="kind command_result: the command's action")] | None = None
    result: Annotated[CommandResult, msgspec.Meta(description="kind command_result: the final result")] | None = None
    severity: Annotated[int, msgspec.Meta(ge=0, le=7, description="MAV_SEVERITY, 0 emergency .. 7 debug")] | None = None
    text: Annotated[str, msgspec.Meta(max_length=256, description="status text, denial reason, new mode ...")] = ""


class VehicleVision(Message, frozen=True, kw_only=True):
    """External-vision pose for the flight controller's estimator (30-50 Hz): position NED, attitude FRD -> NED."""

    TYPE_NAME = "VehicleVision"
    VERSION = 1

    x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position north, m, NED")]
    y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position east, m, NED")]
    z_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="position down, m, NED")]
    q: Quaternion
    position_variance_m2: Annotated[Vector3, msgspec.Meta(description="variance of x, y, z, m^2")] = (1e-4, 1e-4, 1e-4)
    angle_variance_rad2: Annotated[Vector3, msgspec.Meta(description="variance of roll, pitch, yaw, rad^2")] = (1e-3, 1e-3, 1e-3)
    reset_counter: Annotated[int, msgspec.Meta(ge=0, le=255, description="incremented when the pose jumps (re-origin)")] = 0
