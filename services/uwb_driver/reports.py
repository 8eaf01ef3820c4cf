"""What the two firmware generations' lines parse into, before block tracking (pure data types).

Units here are the firmware's own (cm, degrees); ``services.uwb_driver.parser`` converts to SI.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

MAX_RANGE_CM = 100_000.0  # 1000 m: the schema's bound
MAX_AOA_DEG = 90.0  # the firmware clamps AoA to +-90 deg
MAX_PDOA_DEG = 180.0
MAX_BLOCK = 2**32 - 1

_ADDR = re.compile(r"^0[xX]([0-9a-fA-F]{1,4})$")


class ParseError(ValueError):
    """A line or block that is not a valid report; ``reason`` is a short counter name."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class TagResult:
    """One responder's result within a block, firmware units (cm, deg); None: not reported."""

    tag: str  # normalised "0x%04x"
    status: str  # "ok" or the firmware's error status, lower case
    range_cm: float | None = None
    aoa_deg: float | None = None  # None: no valid angle (missing or zero figure of merit)
    pdoa_deg: float | None = None
    elevation_deg: float | None = None
    fom: int | None = None
    rssi_dbm: float | None = None


@dataclass(frozen=True)
class BlockReport:
    """One ranging block (one 1.0 JSON line or one 1.1 SESSION_INFO_NTF)."""

    block: int
    results: tuple[TagResult, ...]
    generation: str  # "1.0" or "1.1"


@dataclass(frozen=True)
class Reply:
    """A command reply: ``ok``, ``error`` or ``JSxxxx{...}`` (body parsed into ``data``)."""

    kind: str  # "ok", "error", "js"
    data: dict = field(default_factory=dict)
    text: str = ""


@dataclass(frozen=True)
class DeviceEvent:
    """A line that is neither a measurement nor a reply: session stopped / session status."""

    kind: str  # "session_stopped", "session_status", "diagnostics", "echo" (a command echoed by the CLI)
    text: str


def norm_addr(value: object) -> str:
    if not isinstance(value, str):
        raise ParseError("bad_addr", repr(value)[:40])
    m = _ADDR.match(value.strip())
    if not m:
        raise ParseError("bad_addr", value[:40])
    return f"0x{int(m.group(1), 16):04x}"


def number(value: object, what: str, low: float, high: float) -> float:
    """A finite number inside [low, high]; strings are NOT numbers here. Raises ParseError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParseError("bad_value", f"{what}={value!r:.40}")
    v = float(value)
    if not math.isfinite(v):
        raise ParseError("non_finite", what)
    if v < low or v > high:
        raise ParseError("out_of_range", f"{what}={v}")
    return v


def integer(value: object, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParseError("bad_value", f"{what}={value!r:.40}")
    if value < low or value > high:
        raise ParseError("out_of_range", f"{what}={value}")
    return int(value)


def parse_reply(text: str) -> Reply | None:
    """``ok`` / ``error`` / ``JSxxxx{json}``, else None. A JS reply whose length or JSON is wrong raises."""
    t = text.strip()
    low = t.lower()
    if low == "ok":
        return Reply("ok", {}, t)
    if low == "error" or low.startswith("error"):
        return Reply("error", {}, t)
    if len(t) >= 6 and t[:2] == "JS":
        import msgspec

        hexlen = t[2:6]
        try:
            n = int(hexlen, 16)
        except ValueError:
            raise ParseError("bad_reply", t[:40]) from None
        body = t[6:]
        if len(body.encode()) != n:
            raise ParseError("bad_reply", f"JS length {n} but body has {len(body.encode())} bytes")
        try:
            data = msgspec.json.decode(body.encode())
        except msgspec.DecodeError:
            raise ParseError("bad_reply", t[:40]) from None
        if not isinstance(data, dict):
            raise ParseError("bad_reply", t[:40])
        return Reply("js", data, t)
    return None


def js_reply(data_json: str) -> str:
    """The firmware's ``JSxxxx{...}`` framing of a JSON body (for the emulator and tests)."""
    return f"JS{len(data_json.encode()):04X}{data_json}"
