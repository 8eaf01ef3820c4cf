"""`uwbf uwb-driver --port /dev/ttyACM0 [--baud 115200]`: the Qorvo serial port -> uwb/measurement.

Opens the port (pyserial, raw), sets the device up for its firmware generation (``--firmware 1.0|1.1``),
then frames and parses every report (both generations accepted) and publishes one UwbMeasurement per
block for the followed tag (``--tag 0x0001``, or ``all``), stamped when the report's last line was read.
The port vanishing and coming back (USB unplugged) means: close, back off (doubling up to
``reconnect_max_s``), reopen, set up again. A device that ends its session by itself, or stays silent
for ``silence_s``, is set up again. Health (``uwbf status``, ``uwbf/<vehicle>/health/uwb-driver``):
port, firmware, connected, state (disconnected / setting_up / running), reconnects, open_attempts,
setups, lines, bad_lines, bad_reasons {reason: n}, stale_blocks, lost_blocks, block_resets,
measurements_parsed, published_measurements, other_tags, generation_seen, last_error, last_event.

Note: flag values that start with '-' need the ``=`` form: ``--initf=-CHAN=9 -BLOCK=200``.
"""

from __future__ import annotations

import re
import time
from typing import Annotated, Literal

import msgspec

from schemas.uwb import UwbMeasurement
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service
from services.uwb_driver.device import ANTENNAS, SetupError, setup_steps
from services.uwb_driver.link import LinkLost, SerialLink, run_setup
from services.uwb_driver.parser import ReportParser
from services.uwb_driver.reports import DeviceEvent

NAME = "uwb-driver"
_TAG = re.compile(r"^(all|0[xX][0-9a-fA-F]{1,4})$")


class Settings(CommonSettings, kw_only=True):
    """Qorvo UWB serial driver."""

    port: Annotated[str, msgspec.Meta(min_length=1, description="serial port of the kit (e.g. /dev/ttyACM0)")] = "/dev/ttyACM0"
    baud: Annotated[int, msgspec.Meta(ge=1200, le=4_000_000, description="baud rate")] = 115200
    # a str, not Literal["1.0", "1.1"]: the runtime would parse the flag value 1.1 as a number
    firmware: Annotated[str, msgspec.Meta(description="firmware generation to set up: 1.0 or 1.1 (reports of both are parsed)")] = "1.0"
    tag: Annotated[str, msgspec.Meta(description="tag address to publish (0x0001), or 'all'")] = "0x0001"
    channel: Annotated[Literal[5, 9], msgspec.Meta(description="UWB channel (antenna table on 1.0, INITF/CALKEY on 1.1)")] = 5
    pavrg: Annotated[int, msgspec.Meta(ge=1, le=255, description="PDoA moving-average length, samples (1.0; 1: raw angles)")] = 10
    pdoaoff_deg: Annotated[int, msgspec.Meta(ge=-180, le=180, description="PDoA offset, deg (1.0 PDOAOFF; 1.1 CALKEY); unset: device keeps its own")] | None = None
    antenna: Annotated[str | None, msgspec.Meta(description="ANTENNA table on 1.0 (default JOLIE<channel>)")] = None
    diag: Annotated[bool | None, msgspec.Meta(description="1.0: DIAG 1 adds RSSI to the reports, DIAG 0 removes it; unset: not sent")] = None
    save: Annotated[bool, msgspec.Meta(description="send SAVE after the configuration (stores it in flash)")] = False
    initf: Annotated[str | None, msgspec.Meta(description="INITF arguments (1.0 default '4 2400 100'; 1.1 default '-CHAN=<channel> -BLOCK=100')")] = None
    setup: Annotated[bool, msgspec.Meta(description="set the device up on connect (off: only listen)")] = True
    reply_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=30, description="time to wait for each command's reply, s")] = 1.0
    max_line_bytes: Annotated[int, msgspec.Meta(ge=64, le=1_000_000, description="longest line kept, bytes (longer: dropped, counted)")] = 4096
    reconnect_min_s: Annotated[float, msgspec.Meta(gt=0, le=60, description="first reconnect back-off, s")] = 0.2
    reconnect_max_s: Annotated[float, msgspec.Meta(gt=0, le=600, description="longest reconnect back-off, s")] = 1.0
    silence_s: Annotated[float, msgspec.Meta(ge=0, le=600, description="no report for this long after set-up: set up again (0: never)")] = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.firmware not in ("1.0", "1.1"):
            raise ValueError(f"firmware must be 1.0 or 1.1, got {self.firmware!r} - at `$.firmware`")
        if not _TAG.match(self.tag):
            raise ValueError(f"tag must be 'all' or a hex address like 0x0001, got {self.tag!r} - at `$.tag`")
        if self.antenna is not None and self.antenna.upper() not in ANTENNAS:
            raise ValueError(f"antenna must be one of {', '.join(ANTENNAS)}, got {self.antenna!r} - at `$.antenna`")
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError("reconnect_max_s must be >= reconnect_min_s - at `$.reconnect_max_s`")
        if self.initf is not None:
            words = self.initf.split()
            bad = [w for w in words if not re.match(r"^-?[A-Za-z0-9_=:,.\[\]-]+$", w)]
            if bad:
                raise ValueError(f"initf holds characters the device would not accept: {bad} - at `$.initf`")

    @property
    def tag_filter(self) -> str | None:
        """The normalised followed tag, or None for all."""
        return None if self.tag == "all" else f"0x{int(self.tag, 16):04x}"

    def steps(self):
        antenna = self.antenna.upper() if self.antenna else f"JOLIE{self.channel}"
        return setup_steps(self.firmware, self.pavrg, self.pdoaoff_deg, antenna, self.save, self.initf, self.channel, self.diag)


class Driver:
    """The connection loop around a pure parser; publishes through ``publish(m)``."""

    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx
        self.s: Settings = ctx.settings
        self.parser = ReportParser(self.s.max_line_bytes)
        self.warn = RateLimitedLog(ctx.log)
        self.pub = ctx.bus.publisher("uwb/measurement")
        self.tag = self.s.tag_filter
        self.reconnects = 0  # successful re-opens after the port was lost
        self.open_attempts = 0
        self.setups = 0
        self.state = "disconnected"  # "disconnected", "setting_up", "running"
        self.published = 0
        self.other_tags = 0
        self.invalid_out = 0
        self.connected = False
        self.last_error = ""
        self.last_event = ""
        self._need_setup = False
        self._last_report = time.monotonic()
        self._update_health()

    # --- health -----------------------------------------------------------------------------------------
    def _update_health(self) -> None:
        st = self.parser.stats
        self.ctx.health.update(
            {
                "port": self.s.port,
                "firmware": self.s.firmware,
                "connected": self.connected,
                "state": self.state,
                "reconnects": self.reconnects,
                "open_attempts": self.open_attempts,
                "setups": self.setups,
                "lines": st.lines,
                "bad_lines": st.bad_lines,
                "bad_reasons": dict(st.bad_reasons),
                "stale_blocks": st.stale,
                "lost_blocks": st.lost_blocks,
                "block_resets": st.block_resets,
                "measurements_parsed": st.measurements,
                "published_measurements": self.published,
                "other_tags": self.other_tags,
                "generation_seen": st.generation,
                "last_error": self.last_error,
                "last_event": self.last_event,
            }
        )

    def _error(self, text: str) -> None:
        self.last_error = text
        self.warn.warn(f"err:{text[:30]}", "%s", text)

    def _report_bad_input(self) -> None:
        for reason, detail in self.parser.drain_errors():
            self.warn.warn(f"bad:{reason}", "bad input from %s (%s): %s; %d bad lines so far", self.s.port, reason, detail, self.parser.stats.bad_lines)

    # --- items ------------------------------------------------------------------------------------------
    def handle(self, item) -> None:
        if isinstance(item, UwbMeasurement):
            self._last_report = time.monotonic()
            if self.tag is not None and item.tag != self.tag:
                self.other_tags += 1
                return
            try:
                self.pub.put(item)
                self.published += 1
            except ValueError as exc:  # the parser guarantees valid samples; never crash if it does not
                self.invalid_out += 1
                self._error(f"refused to publish an invalid sample: {exc}")
        elif isinstance(item, DeviceEvent):
            self.last_event = f"{item.kind}: {item.text}"
            stopped = item.kind == "session_stopped" or (item.kind == "session_status" and "DEINIT" in item.text.upper())
            if stopped and self.s.setup:
                self.ctx.log.warning("the device stopped its session (%s): setting it up again", item.text)
                self._need_setup = True

    # --- the loop ---------------------------------------------------------------------------------------
    def run(self) -> None:
        backoff = self.s.reconnect_min_s
        opened_before = False
        while not self.ctx.stop.is_set():
            link = None
            self.open_attempts += 1
            try:
                link = SerialLink(self.s.port, self.s.baud)
                if opened_before:
                    self.reconnects += 1
                opened_before = True
                self.connected = True
                self.ctx.log.info("opened %s at %d baud", self.s.port, self.s.baud)
                self.parser.reset()
                self._set_up(link)
                backoff = self.s.reconnect_min_s
                self._read(link)
            except LinkLost as exc:
                self._error(str(exc))
            except SetupError as exc:
                if self.ctx.stop.is_set():
                    break
                self._error(f"set-up failed: {exc}")
            finally:
                if link is not None:
                    link.close()
                self.connected = False
                self.state = "disconnected"
                self._update_health()
            if self.ctx.stop.wait(backoff):
                break
            backoff = min(backoff * 2.0, self.s.reconnect_max_s)

    def _set_up(self, link: SerialLink) -> None:
        self._need_setup = False
        self.state = "setting_up"
        self._update_health()
        if self.s.setup:
            steps = self.s.steps()
            run_setup(link, self.parser, steps, self.ctx.now, self.ctx.stop, self.s.reply_timeout_s)
            self.setups += 1
            self.parser.reset()  # blocks before the new session are history
            self.ctx.log.info("device set up (%s)", "; ".join(s.command for s in steps))
        self._last_report = time.monotonic()
        self.last_error = ""
        self.state = "running"
        self._update_health()

    def _read(self, link: SerialLink) -> None:
        last_health = 0.0
        while not self.ctx.stop.is_set():
            data = link.read_chunk()
            mono = time.monotonic()
            if data:
                for item in self.parser.feed(data, self.ctx.now()):
                    self.handle(item)
                if self.parser.errors:
                    self._report_bad_input()
                self._update_health()
                last_health = mono
            if self.s.setup and self.s.silence_s > 0 and mono - self._last_report > self.s.silence_s:
                self._error(f"no report for {self.s.silence_s:g} s: setting the device up again")
                self._need_setup = True
            if self._need_setup:
                self._set_up(link)
            if mono - last_health > 0.2:
                self._update_health()
                last_health = mono


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(Settings, NAME, argv)
    return run_service(NAME, settings, lambda ctx: Driver(ctx).run())


if __name__ == "__main__":
    raise SystemExit(main())
