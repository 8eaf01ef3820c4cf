"""SDK 1.0.x reports: one JSON object per line (pure).

``{"Block":1234, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":152,"LPDoA_deg":-12.40,
"LAoA_deg":-6.95,"LFoM":100,"RAoA_deg":0.00,"CFO_100ppm":-381}]}`` -> BlockReport (cm, deg).
A missing angle or LFoM 0 is "no angle"; a legitimate 0.00 is a value. Unknown keys, NaN, wrong types and
values out of range make the whole line invalid (ParseError with a counter name).
"""

from __future__ import annotations

import re

import msgspec

from services.uwb_driver.reports import (MAX_AOA_DEG, MAX_BLOCK, MAX_PDOA_DEG, MAX_RANGE_CM, BlockReport, DeviceEvent, ParseError,
                                         TagResult, integer, norm_addr, number)

_TOP_KEYS = {"Block", "results", "RSSI_dBm", "NLOS_%"}
# CFO_ppm (a float) replaces CFO_100ppm in some SDK builds
_RESULT_KEYS = {"Addr", "Status", "D_cm", "LPDoA_deg", "LAoA_deg", "LFoM", "RAoA_deg", "CFO_100ppm", "CFO_ppm", "RSSI_dBm", "NLOS_%"}
# a status other than Ok: "Err" on the paper's kit, "Rx timeout" and the like on other builds
_ERROR_STATUS = re.compile(r"^[A-Za-z][A-Za-z _-]{0,23}$")
_STOP_REASONS = {"Stop request", "Inband Stop", "Max attempts", "Unknown"}
MAX_RESULTS = 64

_decoder = msgspec.json.Decoder()


def _rssi(value: object) -> float | None:
    """RSSI as the firmware prints it: a string "-78.5", "Invalid", or a number."""
    if value is None:
        return None
    if isinstance(value, str):
        if value.strip().lower() == "invalid":
            return None
        try:
            value = float(value)
        except ValueError:
            raise ParseError("bad_value", f"RSSI_dBm={value[:20]!r}") from None
    return number(value, "RSSI_dBm", -200.0, 50.0)


def _result(obj: object, rssi_top: float | None) -> TagResult:
    if not isinstance(obj, dict):
        raise ParseError("bad_structure", "result is not an object")
    unknown = set(obj) - _RESULT_KEYS
    if unknown:
        raise ParseError("unknown_key", ",".join(sorted(str(k) for k in unknown))[:60])
    tag = norm_addr(obj.get("Addr"))
    status = obj.get("Status")
    if not isinstance(status, str) or not _ERROR_STATUS.match(status):
        raise ParseError("bad_status", repr(status)[:40])
    rssi = _rssi(obj["RSSI_dBm"]) if "RSSI_dBm" in obj else rssi_top
    if "NLOS_%" in obj:
        number(obj["NLOS_%"], "NLOS_%", 0.0, 100.0)
    if status.lower() != "ok":
        return TagResult(tag, status.strip().lower().replace(" ", "_").replace("-", "_"), rssi_dbm=rssi)
    if "D_cm" not in obj:
        raise ParseError("missing_range", tag)
    range_cm = number(obj["D_cm"], "D_cm", 0.0, MAX_RANGE_CM)
    pdoa = number(obj["LPDoA_deg"], "LPDoA_deg", -MAX_PDOA_DEG, MAX_PDOA_DEG) if "LPDoA_deg" in obj else None
    fom = integer(obj["LFoM"], "LFoM", 0, 255) if "LFoM" in obj else None
    aoa = number(obj["LAoA_deg"], "LAoA_deg", -MAX_AOA_DEG, MAX_AOA_DEG) if "LAoA_deg" in obj else None
    if "RAoA_deg" in obj:
        number(obj["RAoA_deg"], "RAoA_deg", -180.0, 180.0)
    if "CFO_100ppm" in obj:
        number(obj["CFO_100ppm"], "CFO_100ppm", -100_000.0, 100_000.0)
    if "CFO_ppm" in obj:
        number(obj["CFO_ppm"], "CFO_ppm", -1_000.0, 1_000.0)
    if fom == 0:
        aoa = None  # the firmware says the angle is not valid
    return TagResult(tag, "ok", range_cm=range_cm, aoa_deg=aoa, pdoa_deg=pdoa, fom=fom, rssi_dbm=rssi)


def parse_line(line: bytes) -> BlockReport | DeviceEvent:
    """Parses one JSON line (without its end). Raises ParseError for anything that is not a valid report."""
    try:
        obj = _decoder.decode(line)
    except msgspec.DecodeError:
        raise ParseError("bad_json", line[:40].decode("utf-8", "replace")) from None
    if not isinstance(obj, dict):
        raise ParseError("bad_structure", "not a JSON object")
    if "Session Stopped" in obj:
        reason = obj.get("Session Stopped")
        if len(obj) != 1 or not isinstance(reason, str):
            raise ParseError("bad_structure", "session stopped line")
        return DeviceEvent("session_stopped", reason if reason in _STOP_REASONS else f"{reason[:40]} (unlisted)")
    unknown = set(obj) - _TOP_KEYS
    if unknown:
        raise ParseError("unknown_key", ",".join(sorted(str(k) for k in unknown))[:60])
    if "Block" not in obj or "results" not in obj:
        raise ParseError("bad_structure", "Block or results missing")
    block = integer(obj["Block"], "Block", 0, MAX_BLOCK)
    results = obj["results"]
    if not isinstance(results, list) or len(results) > MAX_RESULTS:
        raise ParseError("bad_structure", "results is not a (short) list")
    rssi_top = _rssi(obj["RSSI_dBm"]) if "RSSI_dBm" in obj else None
    if "NLOS_%" in obj:
        number(obj["NLOS_%"], "NLOS_%", 0.0, 100.0)
    parsed = tuple(_result(r, rssi_top) for r in results)
    if len({r.tag for r in parsed}) != len(parsed):
        raise ParseError("bad_structure", "the same tag twice in one block")
    return BlockReport(block, parsed, "1.0")
