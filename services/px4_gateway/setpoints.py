"""Offboard setpoints: the SET_POSITION_TARGET_LOCAL_NED type mask derived from which fields are set, the
message arguments, and the gateway's limits (a setpoint outside them is refused, never forwarded).

Frame: MAV_FRAME_LOCAL_NED (x north, y east, z down, m; yaw 0 north, clockwise, rad).
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from schemas.vehicle import VehicleSetpoint

# POSITION_TARGET_TYPEMASK: a set bit means "ignore this field"
IGNORE_X = mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
IGNORE_Y = mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
IGNORE_Z = mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
IGNORE_VX = mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
IGNORE_VY = mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
IGNORE_VZ = mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
IGNORE_ACCEL = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
IGNORE_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

_FIELD_BITS = (
    ("x_m", IGNORE_X),
    ("y_m", IGNORE_Y),
    ("z_m", IGNORE_Z),
    ("vx_m_s", IGNORE_VX),
    ("vy_m_s", IGNORE_VY),
    ("vz_m_s", IGNORE_VZ),
    ("yaw_rad", IGNORE_YAW),
    ("yaw_rate_rad_s", IGNORE_YAW_RATE),
)
_IGNORE_ALL = functools.reduce(operator.or_, (bit for _, bit in _FIELD_BITS), IGNORE_ACCEL)  # controls no axis


def type_mask(sp: VehicleSetpoint) -> int:
    """The type mask of a setpoint: every unset field and the accelerations ignored.

    vx, vy, z, yaw (the paper's controller) -> 2531 (0x9E3).
    """
    mask = IGNORE_ACCEL
    for name, bit in _FIELD_BITS:
        if getattr(sp, name) is None:
            mask |= bit
    return mask


def _or0(v: float | None) -> float:
    return 0.0 if v is None else float(v)


def position_target_args(sp: VehicleSetpoint) -> tuple:
    """(frame, type_mask, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate) for
    ``set_position_target_local_ned_send`` after time_boot_ms, target system and component. Ignored fields are 0."""
    return (
        mavlink.MAV_FRAME_LOCAL_NED,
        type_mask(sp),
        _or0(sp.x_m), _or0(sp.y_m), _or0(sp.z_m),
        _or0(sp.vx_m_s), _or0(sp.vy_m_s), _or0(sp.vz_m_s),
        0.0, 0.0, 0.0,
        _or0(sp.yaw_rad), _or0(sp.yaw_rate_rad_s),
    )


@dataclass(frozen=True)
class SetpointLimits:
    """What the gateway lets through. Altitude = -z (m above the local origin)."""

    max_horizontal_speed_m_s: float = 3.0
    max_vertical_speed_m_s: float = 1.5
    max_distance_m: float = 50.0  # horizontal distance of a position setpoint from the origin
    min_altitude_m: float = 0.0
    max_altitude_m: float = 10.0
    max_yaw_rate_rad_s: float = math.radians(200.0)


BOUNDARY_TOLERANCE = 1e-6  # relative: a value at the limit, up to float rounding, is within it


def _over(value: float, limit: float) -> bool:
    """``value`` above ``limit`` by more than the boundary tolerance (1e-6 relative, at least 1e-6 absolute),
    so that a setpoint clamped to exactly the limit (whose norm may come out 1 ulp above it) passes."""
    return value > limit + BOUNDARY_TOLERANCE * max(1.0, abs(limit))


def _under(value: float, limit: float) -> bool:
    return value < limit - BOUNDARY_TOLERANCE * max(1.0, abs(limit))


def check_setpoint(sp: VehicleSetpoint, limits: SetpointLimits) -> str | None:
    """None if the setpoint may be forwarded, else the reason it is refused (a short sentence with the numbers).

    Each limit is checked with BOUNDARY_TOLERANCE: a client configured with the same limits (the follower clamps
    its speed to max_speed_m_s by scaling, which lands up to 1 ulp above it) is never refused."""
    values = [getattr(sp, n) for n, _ in _FIELD_BITS]
    if any(v is not None and not math.isfinite(v) for v in values):
        return "non-finite field"
    if sp.vx_m_s is not None and sp.vy_m_s is not None:
        speed = math.hypot(sp.vx_m_s, sp.vy_m_s)
        if _over(speed, limits.max_horizontal_speed_m_s):
            return f"horizontal speed {speed:.2f} m/s > max {limits.max_horizontal_speed_m_s:.2f} m/s"
    if sp.vz_m_s is not None and _over(abs(sp.vz_m_s), limits.max_vertical_speed_m_s):
        return f"vertical speed {abs(sp.vz_m_s):.2f} m/s > max {limits.max_vertical_speed_m_s:.2f} m/s"
    if sp.x_m is not None and sp.y_m is not None:
        dist = math.hypot(sp.x_m, sp.y_m)
        if _over(dist, limits.max_distance_m):
            return f"position {dist:.1f} m from the origin > max {limits.max_distance_m:.1f} m"
    if sp.z_m is not None:
        alt = -sp.z_m
        if _under(alt, limits.min_altitude_m):
            return f"altitude {alt:.2f} m < min {limits.min_altitude_m:.2f} m"
        if _over(alt, limits.max_altitude_m):
            return f"altitude {alt:.2f} m > max {limits.max_altitude_m:.2f} m"
    if sp.yaw_rate_rad_s is not None and _over(abs(sp.yaw_rate_rad_s), limits.max_yaw_rate_rad_s):
        return f"yaw rate {abs(sp.yaw_rate_rad_s):.2f} rad/s > max {limits.max_yaw_rate_rad_s:.2f} rad/s"
    if type_mask(sp) == _IGNORE_ALL:
        return "the setpoint controls no axis"
    return None

