"""SDK 1.1.x reports: SESSION_INFO_NTF notifications spanning several lines (pure).

::

    SESSION_INFO_NTF: {session_handle=1, sequence_number=39, block_index=39, n_measurements=1
     [mac_address=0x0001, status="SUCCESS", distance[cm]=152, loc_az_pdoa=-12.40, loc_az=-6.95, RSSI[dBm]=-78.5]}

``Sdk11Assembler.feed(line)`` collects the lines of one notification and returns the BlockReport (cm, deg)
when its closing ``}`` arrives. Only status SUCCESS carries a distance; ``loc_az`` is present only with a
valid figure of merit (no field: no angle). A notification that is cut short (a new header or a foreign line
arrives first, or it grows beyond its bound), malformed, or carrying unknown keys raises ParseError.
"""

from __future__ import annotations

import re

from services.uwb_driver.reports import (MAX_AOA_DEG, MAX_BLOCK, MAX_PDOA_DEG, MAX_RANGE_CM, BlockReport, DeviceEvent, ParseError,
                                         TagResult, norm_addr)

HEADER = "SESSION_INFO_NTF:"
STATUSES = {
    "SUCCESS",
    "TX_FAILED",
    "RX_TIMEOUT",
    "RX_PHY_DEC_FAILED",
    "RX_PHY_TOA_FAILED",
    "RX_PHY_STS_FAILED",
    "RX_MAC_DEC_FAILED",
    "RX_MAC_IE_DEC_FAILED",
    "RX_MAC_IE_MISSING",
    "Unknown",
}
_HEADER_KEYS = {"session_handle", "sequence_number", "block_index", "n_measurements"}
# key -> (low, high) in the firmware's units (cm, deg, dBm)
_MEAS_NUMBERS = {
    "distance[cm]": (0.0, MAX_RANGE_CM),
    "loc_az_pdoa": (-MAX_PDOA_DEG, MAX_PDOA_DEG),
    "loc_az": (-MAX_AOA_DEG, MAX_AOA_DEG),
    "loc_el_pdoa": (-MAX_PDOA_DEG, MAX_PDOA_DEG),
    "loc_el": (-MAX_AOA_DEG, MAX_AOA_DEG),
    "rmt_az": (-180.0, 180.0),
    "rmt_el": (-180.0, 180.0),
    "RSSI[dBm]": (-200.0, 50.0),
}
MAX_MEASUREMENTS = 64
_NUM = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)$")
_PAIR = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\[[A-Za-z%]+\])?)=(.*)$")


def _num(text: str, what: str, low: float, high: float) -> float:
    t = text.strip()
    if not _NUM.match(t):  # refuses nan, inf, hex, empty
        raise ParseError("bad_value", f"{what}={t[:20]!r}")
    v = float(t)
    if v < low or v > high:
        raise ParseError("out_of_range", f"{what}={v}")
    return v


def _pairs(text: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for part in text.split(","):
        part = part.strip()
        if not part:
            raise ParseError("bad_structure", "empty field")
        m = _PAIR.match(part)
        if not m:
            raise ParseError("bad_structure", part[:40])
        if m.group(1) in out:
            raise ParseError("bad_structure", f"{m.group(1)} twice")
        out[m.group(1)] = m.group(2).strip()
    return out


def _measurement(body: str) -> TagResult:
    kv = _pairs(body)
    allowed = {"mac_address", "status"} | set(_MEAS_NUMBERS)
    unknown = set(kv) - allowed
    if unknown:
        raise ParseError("unknown_key", ",".join(sorted(unknown))[:60])
    if "mac_address" not in kv or "status" not in kv:
        raise ParseError("bad_structure", "mac_address or status missing")
    tag = norm_addr(kv["mac_address"])
    st = kv["status"]
    if len(st) < 2 or st[0] != '"' or st[-1] != '"' or st[1:-1] not in STATUSES:
        raise ParseError("bad_status", st[:40])
    st = st[1:-1]
    vals = {k: _num(v, k, *_MEAS_NUMBERS[k]) for k, v in kv.items() if k in _MEAS_NUMBERS}
    rssi = vals.get("RSSI[dBm]")
    if st != "SUCCESS":
        return TagResult(tag, st.lower(), rssi_dbm=rssi)
    if "distance[cm]" not in vals:
        raise ParseError("missing_range", tag)
    return TagResult(
        tag,
        "ok",
        range_cm=vals["distance[cm]"],
        aoa_deg=vals.get("loc_az"),
        pdoa_deg=vals.get("loc_az_pdoa"),
        elevation_deg=vals.get("loc_el"),
        fom=None,
        rssi_dbm=rssi,
    )


def parse_block(text: str) -> BlockReport:
    """Parses one whole notification (its lines joined). Raises ParseError."""
    t = text.strip()
    if not t.startswith(HEADER):
        raise ParseError("bad_structure", "no SESSION_INFO_NTF header")
    t = t[len(HEADER) :].strip()
    if not (t.startswith("{") and t.endswith("}")):
        raise ParseError("bad_structure", "notification not enclosed in {}")
    inner = t[1:-1]
    first = inner.find("[")
    head = inner if first < 0 else inner[:first]
    hk = _pairs(head.rstrip().rstrip(","))
    if set(hk) != _HEADER_KEYS:
        raise ParseError("unknown_key" if set(hk) - _HEADER_KEYS else "bad_structure", ",".join(sorted(set(hk) ^ _HEADER_KEYS))[:60])
    block = int(_num(hk["block_index"], "block_index", 0, MAX_BLOCK)) if hk["block_index"].isdigit() else None
    if block is None:
        raise ParseError("bad_value", f"block_index={hk['block_index'][:20]}")
    n = hk["n_measurements"]
    if not n.isdigit() or int(n) > MAX_MEASUREMENTS:
        raise ParseError("bad_value", f"n_measurements={n[:20]}")
    for k in ("session_handle", "sequence_number"):
        if not hk[k].isdigit():
            raise ParseError("bad_value", f"{k}={hk[k][:20]}")
    results: list[TagResult] = []
    rest = "" if first < 0 else inner[first:]
    while rest.strip():
        rest = rest.strip()
        if not rest.startswith("["):
            raise ParseError("bad_structure", rest[:40])
        end = rest.find("]", 1)
        # a bracket inside a key name (distance[cm]) is not the end: the end is followed by ';' or nothing
        while end >= 0 and rest[end + 1 :].strip()[:1] not in ("", ";"):
            end = rest.find("]", end + 1)
        if end < 0:
            raise ParseError("bad_structure", "measurement not closed by ]")
        results.append(_measurement(rest[1:end]))
        rest = rest[end + 1 :].strip()
        if rest.startswith(";"):
            rest = rest[1:]
            if not rest.strip():
                raise ParseError("bad_structure", "dangling ;")
    if len(results) != int(n):
        raise ParseError("count_mismatch", f"n_measurements={n} but {len(results)} measurements")
    if len({r.tag for r in results}) != len(results):
        raise ParseError("bad_structure", "the same tag twice in one block")
    return BlockReport(block, tuple(results), "1.1")


class Sdk11Assembler:
    """Collects the lines of one SESSION_INFO_NTF; bounded in lines and bytes."""

    def __init__(self, max_lines: int = MAX_MEASUREMENTS + 2, max_bytes: int = 16384) -> None:
        self.max_lines = max_lines
        self.max_bytes = max_bytes
        self._lines: list[str] = []
        self._bytes = 0

    @property
    def open(self) -> bool:
        return bool(self._lines)

    def abandon(self) -> bool:
        """Drops an open notification; True if there was one (the caller counts it as truncated)."""
        had = bool(self._lines)
        self._lines = []
        self._bytes = 0
        return had

    def feed(self, text: str) -> BlockReport | None:
        """A header starts a notification, continuation lines extend it; returns the block when complete.

        Raises ParseError("truncated") when an open notification is cut off by a new header, and ParseError
        for a malformed notification. Call ``accepts(text)`` first for lines that may not belong to it.
        """
        stripped = text.strip()
        if stripped.startswith(HEADER):
            truncated = self.abandon()
            self._lines = [stripped]
            self._bytes = len(stripped)
            if truncated:
                raise ParseError("truncated", "a new notification began before the previous one closed")
        else:
            if not self._lines:
                raise ParseError("bad_structure", "continuation line without a header")
            self._lines.append(stripped)
            self._bytes += len(stripped)
            if len(self._lines) > self.max_lines or self._bytes > self.max_bytes:
                self.abandon()
                raise ParseError("truncated", "notification too long")
        if self._complete():
            joined = " ".join(self._lines)
            self.abandon()
            return parse_block(joined)
        return None

    def _complete(self) -> bool:
        last = self._lines[-1]
        if not last.endswith("}"):
            return False
        # header alone "{...}" with n_measurements=0, or a measurement line ending with "]}"
        if last.endswith("]}"):
            return True  # also a whole notification on one line
        if len(self._lines) == 1:
            return "n_measurements=0" in last.replace(" ", "")
        return last == "}"

    @staticmethod
    def continues(text: str) -> bool:
        """True for a line that can continue a notification (a measurement line, or the closing brace)."""
        s = text.strip()
        return s.startswith("[") or s.startswith(";") or s == "}"


def parse_other(text: str) -> DeviceEvent | None:
    """SESSION_STATUS_NTF / RANGE_DIAGNOSTICS_NTF lines, else None."""
    s = text.strip()
    if s.startswith("SESSION_STATUS_NTF:"):
        return DeviceEvent("session_status", s[len("SESSION_STATUS_NTF:") :].strip()[:120])
    if s.startswith("RANGE_DIAGNOSTICS_NTF:"):
        return DeviceEvent("diagnostics", s[:120])
    return None
