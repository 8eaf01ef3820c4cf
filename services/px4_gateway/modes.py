"""PX4 flight modes: decoding HEARTBEAT.custom_mode (main mode in bits 16-23, sub mode in bits 24-31) and back.

Names follow PX4/QGroundControl: POSCTL, OFFBOARD, AUTO.LOITER ... An unknown combination decodes as
``UNKNOWN(main,sub)``: never an exception.
"""

from __future__ import annotations

MAIN_MODES: dict[int, str] = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
AUTO_SUB_MODES: dict[int, str] = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    7: "RESERVED7",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
    **{10 + i: f"EXTERNAL{i}" for i in range(1, 9)},
}
POSCTL_SUB_MODES: dict[int, str] = {0: "POSCTL", 1: "POSCTL.ORBIT", 2: "POSCTL.SLOW"}

MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_OFFBOARD = 6


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    custom_mode = int(custom_mode)
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def make_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode for a (main, sub) pair."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def decode_mode(main: int, sub: int) -> str:
    """Name of a (main, sub) pair; ``UNKNOWN(main,sub)`` for anything PX4 does not define."""
    if main == MAIN_AUTO:
        name = AUTO_SUB_MODES.get(sub)
        return f"AUTO.{name}" if name else f"UNKNOWN({main},{sub})"
    if main == MAIN_POSCTL:
        return POSCTL_SUB_MODES.get(sub, f"UNKNOWN({main},{sub})")
    name = MAIN_MODES.get(main)
    if name is None or sub != 0:
        return f"UNKNOWN({main},{sub})"
    return name


def decode_custom_mode(custom_mode: int) -> str:
    """Name of a PX4 HEARTBEAT custom_mode, e.g. 0x00060000 -> OFFBOARD, 0x03040000 -> AUTO.LOITER."""
    try:
        main, sub = split_custom_mode(custom_mode)
    except (TypeError, ValueError):
        return "UNKNOWN(?,?)"
    return decode_mode(main, sub)


def _build_names() -> dict[str, tuple[int, int]]:
    names: dict[str, tuple[int, int]] = {}
    for main, n in MAIN_MODES.items():
        if main not in (MAIN_AUTO, MAIN_POSCTL):
            names[n] = (main, 0)
    for sub, n in AUTO_SUB_MODES.items():
        names[f"AUTO.{n}"] = (MAIN_AUTO, sub)
    for sub, n in POSCTL_SUB_MODES.items():
        names[n] = (MAIN_POSCTL, sub)
    return names


MODE_NAMES: dict[str, tuple[int, int]] = _build_names()


def encode_mode(name: str) -> tuple[int, int]:
    """(main, sub) for a mode name (as decode_mode spells it); raises KeyError for an unknown name."""
    return MODE_NAMES[name]


def custom_mode_of(name: str) -> int:
    """custom_mode for a mode name, e.g. ``OFFBOARD`` -> 0x00060000."""
    return make_custom_mode(*encode_mode(name))
