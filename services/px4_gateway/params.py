"""PX4 parameters: byte-packed integers in PARAM_VALUE's float, and the safety checks done at connect.

PX4 sends INT32 (and smaller integer) parameters with their bytes copied into the float field
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): ``struct.unpack('<i', struct.pack('<f', value))``.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

# the integer MAV_PARAM_TYPEs (UINT8 ... INT64): byte-packed on the wire
INT_TYPES = frozenset(code for code, e in mavlink.enums["MAV_PARAM_TYPE"].items() if "INT" in e.name)

SAFETY_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "EKF2_EV_CTRL", "EKF2_HGT_REF")

COM_OBL_RC_ACT_NAMES = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm"}
# what real PX4 SITL (SIH, main of 2025) did with COM_OBL_RC_ACT 4 after the follower was killed in flight
LAND_MEASURED = "1.94 s after the loss, disarmed at 10.9 s"
EKF2_HGT_REF_NAMES = {0: "baro", 1: "GPS", 2: "range", 3: "vision"}


def pack_int(value: int) -> float:
    """An int32 as the float PX4 puts on the wire (its 4 bytes reinterpreted)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def unpack_int(value: float) -> int:
    """The int32 carried byte-wise in a PARAM_VALUE float."""
    return struct.unpack("<i", struct.pack("<f", float(value)))[0]


def decode_param_value(value: float, param_type: int) -> int | float:
    """A PARAM_VALUE's value as int (integer types, byte-packed) or float (REAL32)."""
    if int(param_type) in INT_TYPES:
        n = unpack_int(value)
        if param_type == mavlink.MAV_PARAM_TYPE_UINT32 and n < 0:
            n += 1 << 32
        return n
    return float(value)


def encode_param_value(value: int | float) -> tuple[float, int]:
    """(wire float, MAV_PARAM_TYPE) of a Python int (INT32, byte-packed) or float (REAL32)."""
    if isinstance(value, bool) or isinstance(value, int):
        return pack_int(int(value)), mavlink.MAV_PARAM_TYPE_INT32
    return float(value), mavlink.MAV_PARAM_TYPE_REAL32


def param_id_str(raw: str | bytes) -> str:
    """A PARAM_VALUE param_id (16 chars, NUL padded) as a clean string."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


def check_params(values: dict[str, int | float | None], environment: str, expect_vision: bool,
                 max_loss_timeout_s: float = 2.0) -> list[tuple[str, str]]:
    """Warnings (parameter, text) about unsafe values for the deployment.

    environment ``indoor`` (no GPS, usually no RC) or ``outdoor``; ``expect_vision``: external vision
    (mocap) is the position source. A parameter that could not be read (None) is a warning too.
    """
    out: list[tuple[str, str]] = []
    for name in SAFETY_PARAMS:
        if values.get(name) is None:
            out.append((name, f"{name} could not be read: its value is unknown"))
    t = values.get("COM_OF_LOSS_T")
    if t is not None and (not math.isfinite(t) or t <= 0 or t > max_loss_timeout_s):
        out.append(("COM_OF_LOSS_T", f"COM_OF_LOSS_T = {t:g} s: the offboard-loss failsafe should act within {max_loss_timeout_s:g} s"))
    act = values.get("COM_OBL_RC_ACT")
    if act is not None:
        act = int(act)
        name = COM_OBL_RC_ACT_NAMES.get(act, f"unknown {act}")
        if environment == "indoor":
            if act != 4:
                why = {
                    0: "with no RC, real PX4 went to POSCTL, descended at up to 0.8 m/s and disarmed 6.4 s after the loss",
                    1: "Altitude mode without RC sticks holds no horizontal position",
                    2: "Stabilized mode without RC sticks holds neither position nor height",
                    3: "Return needs a global position",
                    5: "Hold needs a global position",
                    6: "Terminate drops the vehicle",
                    7: "Disarm drops the vehicle",
                }.get(act, "unknown action")
                out.append(("COM_OBL_RC_ACT", f"COM_OBL_RC_ACT = {act} ({name}) is unsafe indoors: {why}; set 4 (Land: "
                                              f"AUTO.LAND {LAND_MEASURED})"))
        elif act in (1, 2, 6, 7) or act not in COM_OBL_RC_ACT_NAMES:
            out.append(("COM_OBL_RC_ACT", f"COM_OBL_RC_ACT = {act} ({name}) is unsafe on offboard loss; use 0 (Position), 3 (Return), 4 (Land) or 5 (Hold)"))
    ev = values.get("EKF2_EV_CTRL")
    if ev is not None and expect_vision and (int(ev) & 3) != 3:
        out.append(("EKF2_EV_CTRL", f"EKF2_EV_CTRL = {int(ev)} lacks the position bits (1 horizontal, 2 vertical) but vision is the position source; set 15"))
    hgt = values.get("EKF2_HGT_REF")
    if hgt is not None and expect_vision and int(hgt) != 3:
        out.append(("EKF2_HGT_REF", f"EKF2_HGT_REF = {int(hgt)} ({EKF2_HGT_REF_NAMES.get(int(hgt), 'unknown')}) while vision is the position source; set 3 (vision, needs a reboot)"))
    return out
