"""PX4 flight modes as the simulated vehicle reports them: names, HEARTBEAT custom_mode / base_mode values.

Values as read from PX4 (px4_custom_mode.h) and seen on a real SIH session (shared/reference/px4-mavlink.md):
custom_mode = (main << 16) | (sub << 24); base_mode = MAV_MODE_FLAG bits (128 armed, 64 manual input,
16 stabilize, 8 guided, 4 auto, 1 custom mode enabled).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

OFFBOARD = "OFFBOARD"
POSCTL = "POSCTL"
ALTCTL = "ALTCTL"
STABILIZED = "STABILIZED"
AUTO_LOITER = "AUTO.LOITER"
AUTO_LAND = "AUTO.LAND"
AUTO_TAKEOFF = "AUTO.TAKEOFF"
AUTO_RTL = "AUTO.RTL"

CUSTOM_MODE: dict[str, int] = {
    "MANUAL": 0x00010000,
    ALTCTL: 0x00020000,
    POSCTL: 0x00030000,
    OFFBOARD: 0x00060000,
    STABILIZED: 0x00070000,
    AUTO_TAKEOFF: 0x02040000,
    AUTO_LOITER: 0x03040000,
    AUTO_RTL: 0x05040000,
    AUTO_LAND: 0x06040000,
}

FLAG_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128
FLAG_MANUAL_INPUT = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED  # 64
FLAG_STABILIZE = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED  # 16
FLAG_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED  # 8
FLAG_AUTO = mavlink.MAV_MODE_FLAG_AUTO_ENABLED  # 4
FLAG_CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # 1

# base_mode without the armed flag (SIH: OFFBOARD 0x11, POSCTL 0x51, AUTO.* 0x1d)
_BASE: dict[str, int] = {
    "MANUAL": FLAG_CUSTOM | FLAG_MANUAL_INPUT,
    ALTCTL: FLAG_CUSTOM | FLAG_STABILIZE | FLAG_MANUAL_INPUT,
    POSCTL: FLAG_CUSTOM | FLAG_STABILIZE | FLAG_MANUAL_INPUT,
    STABILIZED: FLAG_CUSTOM | FLAG_STABILIZE | FLAG_MANUAL_INPUT,
    OFFBOARD: FLAG_CUSTOM | FLAG_STABILIZE,
}
_AUTO_BASE = FLAG_CUSTOM | FLAG_STABILIZE | FLAG_GUIDED | FLAG_AUTO

# landed_state as EXTENDED_SYS_STATE numbers it
LANDED_STATE_CODE: dict[str, int] = {
    name: getattr(mavlink, "MAV_LANDED_STATE_" + name.upper()) for name in ("undefined", "on_ground", "in_air", "takeoff", "landing")
}

# MAV_STATE (HEARTBEAT system_status)
MAV_STATE_UNINIT = mavlink.MAV_STATE_UNINIT
MAV_STATE_STANDBY = mavlink.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
MAV_STATE_CRITICAL = mavlink.MAV_STATE_CRITICAL

# COM_OBL_RC_ACT -> the mode PX4 falls back to on offboard loss
OFFBOARD_LOSS_ACTION: dict[int, str] = {
    0: POSCTL,
    1: ALTCTL,
    2: STABILIZED,
    3: AUTO_RTL,
    4: AUTO_LAND,
    5: AUTO_LOITER,
    6: "TERMINATION",
    7: "DISARM",
}


def custom_mode_of(mode: str) -> int:
    """HEARTBEAT custom_mode of a PX4 mode string (0 for one this model does not know)."""
    return CUSTOM_MODE.get(mode, 0)


def base_mode_of(mode: str, armed: bool, offboard_bare: bool = False) -> int:
    """HEARTBEAT base_mode. ``offboard_bare``: OFFBOARD chosen while disarmed before any setpoint (SIH: 0x01)."""
    if mode == OFFBOARD and offboard_bare and not armed:
        base = FLAG_CUSTOM
    elif mode.startswith("AUTO."):
        base = _AUTO_BASE
    else:
        base = _BASE.get(mode, FLAG_CUSTOM)
    return base | (FLAG_ARMED if armed else 0)
