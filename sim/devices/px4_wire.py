"""What the simulated PX4 puts on the wire and reads from it, written from the spec, not from the gateway.

PX4's custom_mode (px4_custom_mode.h; shared/reference/px4-mavlink.md): main mode in bits 16-23, sub mode in
bits 24-31. Integer parameters travel byte-packed in PARAM_VALUE's float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
SET_POSITION_TARGET_LOCAL_NED's type_mask: a set POSITION_TARGET_TYPEMASK bit means "ignore this field".
The gateway (services/px4_gateway) has its own code for the same facts; tests/px4_gateway/test_wire_agreement.py
checks that the two sides agree, so a bug in one is not hidden by the same bug in the other. Pure.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as ML

from schemas.vehicle import VehicleSetpoint

MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_OFFBOARD = 6
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_LAND = 6

_AUTO_SUBS = ("READY", "TAKEOFF", "LOITER", "MISSION", "RTL", "LAND", "RESERVED7", "FOLLOW_TARGET", "PRECLAND",
              "VTOL_TAKEOFF", *(f"EXTERNAL{i}" for i in range(1, 9)))
# (main, sub) -> the mode's name, for every mode PX4 defines
PX4_MODES: dict[tuple[int, int], str] = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (MAIN_POSCTL, 0): "POSCTL", (MAIN_POSCTL, 1): "POSCTL.ORBIT",
    (MAIN_POSCTL, 2): "POSCTL.SLOW", (5, 0): "ACRO", (MAIN_OFFBOARD, 0): "OFFBOARD", (7, 0): "STABILIZED",
    (8, 0): "RATTITUDE", (9, 0): "SIMPLE", (10, 0): "TERMINATION",
    **{(MAIN_AUTO, sub): f"AUTO.{name}" for sub, name in enumerate(_AUTO_SUBS, start=1)},
}


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT custom_mode of PX4's (main, sub) mode."""
    return (main << 16) | (sub << 24)


def mode_name(main: int, sub: int) -> str | None:
    """PX4's name of a (main, sub) mode, None when PX4 defines no such mode."""
    return PX4_MODES.get((main, sub))


# PX4's map projection (src/lib/geo/geo.cpp MapProjection, azimuthal equidistant) and its earth radius (geo.h)
PX4_EARTH_RADIUS_M = 6_371_000.0


def reproject(origin: tuple[float, float, float], x: float, y: float, z: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of local NED (x, y, z) m about ``origin`` (lat deg, lon deg, alt m), as
    PX4's MapProjection::reproject and alt = ref_alt - z: how PX4's local and global positions relate."""
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    xr, yr = x / PX4_EARTH_RADIUS_M, y / PX4_EARTH_RADIUS_M
    c = math.sqrt(xr * xr + yr * yr)
    if c > 0:
        sc, cc = math.sin(c), math.cos(c)
        lat = math.asin(cc * math.sin(lat0) + xr * sc * math.cos(lat0) / c)
        lon = lon0 + math.atan2(yr * sc, c * math.cos(lat0) * cc - xr * math.sin(lat0) * sc)
    else:
        lat, lon = lat0, lon0
    return math.degrees(lat), math.degrees(lon), origin[2] - z


# the integer MAV_PARAM_TYPEs (their values byte-packed in the float)
INT_PARAM_TYPES = frozenset((ML.MAV_PARAM_TYPE_UINT8, ML.MAV_PARAM_TYPE_INT8, ML.MAV_PARAM_TYPE_UINT16,
                             ML.MAV_PARAM_TYPE_INT16, ML.MAV_PARAM_TYPE_UINT32, ML.MAV_PARAM_TYPE_INT32,
                             ML.MAV_PARAM_TYPE_UINT64, ML.MAV_PARAM_TYPE_INT64))


def param_to_wire(value: int | float) -> tuple[float, int]:
    """(PARAM_VALUE param_value, param_type) of a parameter: an int (or bool) as INT32, its 4 bytes in the float;
    anything else as REAL32."""
    if isinstance(value, int):
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], ML.MAV_PARAM_TYPE_INT32
    return float(value), ML.MAV_PARAM_TYPE_REAL32


def int_from_wire(param_value: float) -> int:
    """The int32 whose 4 bytes a byte-packed param_value carries."""
    return struct.unpack("<i", struct.pack("<f", float(param_value)))[0]


def param_name(param_id: str | bytes) -> str:
    """A param_id (16 characters, NUL padded) as the parameter's name."""
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\x00", 1)[0].strip()


# the setpoint's fields and the type_mask bit that says "ignore it"
_TARGET_FIELDS = (
    ("x_m", ML.POSITION_TARGET_TYPEMASK_X_IGNORE),
    ("y_m", ML.POSITION_TARGET_TYPEMASK_Y_IGNORE),
    ("z_m", ML.POSITION_TARGET_TYPEMASK_Z_IGNORE),
    ("vx_m_s", ML.POSITION_TARGET_TYPEMASK_VX_IGNORE),
    ("vy_m_s", ML.POSITION_TARGET_TYPEMASK_VY_IGNORE),
    ("vz_m_s", ML.POSITION_TARGET_TYPEMASK_VZ_IGNORE),
    ("yaw_rad", ML.POSITION_TARGET_TYPEMASK_YAW_IGNORE),
    ("yaw_rate_rad_s", ML.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE),
)


def setpoint_from_target(type_mask: int, x: float, y: float, z: float, vx: float, vy: float, vz: float,
                         yaw: float, yaw_rate: float, stamp: float, source: str = "mavlink") -> VehicleSetpoint | None:
    """A SET_POSITION_TARGET_LOCAL_NED as PX4 reads it: a VehicleSetpoint with the fields the mask does not ignore.

    None for a message PX4 rejects (x without y, vx without vy, nothing controlled, NaN in a used field).
    """
    values = (x, y, z, vx, vy, vz, yaw, yaw_rate)
    fields: dict[str, float | None] = {}
    for (name, ignore_bit), value in zip(_TARGET_FIELDS, values):
        if type_mask & ignore_bit:
            fields[name] = None
        elif value is None or not math.isfinite(value):
            return None
        else:
            fields[name] = float(value)
    try:
        sp = VehicleSetpoint(stamp=max(0.0, stamp), source=source, **fields)
        sp.validate()
    except (ValueError, TypeError):
        return None
    return sp
