"""The Qorvo report parser: bytes in, validated UwbMeasurement out (pure: the time is an argument).

Both firmware generations are accepted, detected from what arrives (SDK 1.0 JSON lines, SDK 1.1
SESSION_INFO_NTF blocks). Per tag the block index is tracked: a repeat is stale (counted, not output), a
jump counts the lost blocks (carried in ``UwbMeasurement.lost_blocks``), a step back is a session restart.
Conversion: cm -> m, deg -> rad; a missing or zero-FoM angle is None. Every sample is stamped with the
``now`` given for the chunk that ended the report's last line. Bad input is counted by reason and queued in
``errors`` (bounded) for the caller to warn about; nothing here raises to the caller.
"""

from __future__ import annotations

import collections
import math
import re
from dataclasses import dataclass, field

from schemas.uwb import UwbMeasurement
from services.uwb_driver import parse_sdk10, parse_sdk11
from services.uwb_driver.framing import LineFramer
from services.uwb_driver.reports import BlockReport, DeviceEvent, ParseError, Reply, parse_reply

Item = UwbMeasurement | Reply | DeviceEvent
_DEG = math.pi / 180.0
_CONTROL = re.compile(r"[\x00-\x08\x0a-\x1f\x7f]")
# the CLI's prompt and the echo of a command typed at it (not an error, not a reply)
_ECHO = re.compile(r"^(>\s*)?(STOP|PAVRG|PDOAOFF|ANTENNA|SAVE|INITF|RESPF|LISTENER|CALKEY|LISTCAL|DIAG|STAT|VERSION|HELP|\?|UART|RESTORE|TXPOWER|XTALTRIM|UWBCFG|THREAD|SETAPP)(\s.*)?$", re.IGNORECASE)


@dataclass
class ParserStats:
    """Counters for health reports."""

    lines: int = 0  # complete lines seen
    reports: int = 0  # valid blocks (1.0 lines or 1.1 notifications)
    measurements: int = 0  # samples output
    bad_lines: int = 0  # lines/blocks rejected (see bad_reasons)
    bad_reasons: collections.Counter = field(default_factory=collections.Counter)
    overlong: int = 0  # lines dropped by the framer for length (also in bad_lines)
    stale: int = 0  # repeated block index for a tag (not output)
    lost_blocks: int = 0  # blocks missed (sum of jumps)
    block_resets: int = 0  # block index went back (session restarted)
    replies: int = 0
    events: int = 0
    generation: str | None = None  # "1.0" / "1.1": the format of the last valid report

    def as_dict(self) -> dict:
        return {
            "lines": self.lines,
            "reports": self.reports,
            "measurements": self.measurements,
            "bad_lines": self.bad_lines,
            "bad_reasons": dict(self.bad_reasons),
            "overlong": self.overlong,
            "stale": self.stale,
            "lost_blocks": self.lost_blocks,
            "block_resets": self.block_resets,
            "replies": self.replies,
            "events": self.events,
            "generation": self.generation,
        }


class ReportParser:
    """Frames, parses and tracks blocks; ``feed(data, now)`` returns measurements, replies and events."""

    def __init__(self, max_line_bytes: int = 4096, max_errors: int = 100) -> None:
        self.framer = LineFramer(max_line_bytes)
        self.sdk11 = parse_sdk11.Sdk11Assembler()
        self.stats = ParserStats()
        self.errors: collections.deque[tuple[str, str]] = collections.deque(maxlen=max_errors)
        self._last_block: dict[str, int] = {}

    # --- input ------------------------------------------------------------------------------------------
    def feed(self, data: bytes, now: float) -> list[Item]:
        """All items completed by ``data``; ``now`` (s) is when ``data`` was read (the lines' end)."""
        out: list[Item] = []
        try:
            before = self.framer.overlong
            lines = self.framer.feed(bytes(data))
            dropped = self.framer.overlong - before
            if dropped:
                self.stats.overlong += dropped
                self._bad("overlong", f"{dropped} line(s) beyond {self.framer.max_line_bytes} bytes", dropped)
        except Exception as exc:  # pragma: no cover - defensive: the framer is simple
            self.framer.reset()
            self._bad("internal", repr(exc)[:80])
            return out
        for line in lines:
            out.extend(self.feed_line(line, now))
        return out

    def feed_line(self, line: bytes, now: float) -> list[Item]:
        """One complete line (without its end)."""
        self.stats.lines += 1
        try:
            return self._line(line, now)
        except ParseError as exc:
            self._bad(exc.reason, str(exc))
        except Exception as exc:  # never let a parser bug reach the caller
            self._bad("internal", repr(exc)[:80])
        return []

    def reset(self) -> None:
        """Forgets partial input and block history (after a reconnect or a new session)."""
        self.framer.reset()
        self.sdk11.abandon()
        self._last_block.clear()

    def drain_errors(self) -> list[tuple[str, str]]:
        items = list(self.errors)
        self.errors.clear()
        return items

    # --- internals --------------------------------------------------------------------------------------
    def _bad(self, reason: str, detail: str, n: int = 1) -> None:
        self.stats.bad_lines += n
        self.stats.bad_reasons[reason] += n
        self.errors.append((reason, detail))

    def _line(self, raw: bytes, now: float) -> list[Item]:
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            self._abandon_open()
            raise ParseError("garbage", "not UTF-8") from None
        if _CONTROL.search(text):
            self._abandon_open()
            raise ParseError("garbage", "control characters")
        s = text.strip()
        if not s:
            return []
        if self.sdk11.open and not s.startswith(parse_sdk11.HEADER):
            if parse_sdk11.Sdk11Assembler.continues(s):
                block = self.sdk11.feed(s)
                return [] if block is None else self._block(block, now)
            self._abandon_open()
        if s.startswith(parse_sdk11.HEADER):
            block = self.sdk11.feed(s)
            return [] if block is None else self._block(block, now)
        if s[0] == "{":
            parsed = parse_sdk10.parse_line(s.encode())
            if isinstance(parsed, DeviceEvent):
                self.stats.events += 1
                return [parsed]
            return self._block(parsed, now)
        event = parse_sdk11.parse_other(s)
        if event is not None:
            self.stats.events += 1
            return [event]
        reply = parse_reply(s)
        if reply is not None:
            self.stats.replies += 1
            return [reply]
        if s == ">" or _ECHO.match(s):
            self.stats.events += 1
            return [DeviceEvent("echo", s[:80])]
        raise ParseError("unrecognised", s[:40])

    def _abandon_open(self) -> None:
        if self.sdk11.abandon():
            self._bad("truncated", "a notification was cut off by a foreign line")

    def _block(self, block: BlockReport, now: float) -> list[Item]:
        if not (isinstance(now, (int, float)) and math.isfinite(now) and now >= 0):
            raise ParseError("bad_stamp", repr(now)[:40])
        self.stats.reports += 1
        self.stats.generation = block.generation
        out: list[Item] = []
        for r in block.results:
            last = self._last_block.get(r.tag)
            lost = 0
            if last is not None:
                if block.block == last:
                    self.stats.stale += 1
                    continue
                if block.block > last:
                    lost = block.block - last - 1
                else:
                    self.stats.block_resets += 1
            self._last_block[r.tag] = block.block
            self.stats.lost_blocks += lost
            m = UwbMeasurement(
                stamp=float(now),
                block=block.block,
                tag=r.tag,
                status=r.status,
                range_m=None if r.range_cm is None else r.range_cm / 100.0,
                aoa_rad=None if r.aoa_deg is None else r.aoa_deg * _DEG,
                pdoa_rad=None if r.pdoa_deg is None else r.pdoa_deg * _DEG,
                elevation_rad=None if r.elevation_deg is None else r.elevation_deg * _DEG,
                fom=r.fom,
                rssi_dbm=r.rssi_dbm,
                lost_blocks=lost,
            )
            self.stats.measurements += 1
            out.append(m)
        return out
