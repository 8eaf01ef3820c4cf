"""The serial link to the kit (pyserial, raw 8N1, no flow control): open, read chunks, send set-up commands.

Shared by the driver service and the calibration tools. Reads wait at most ``read_timeout_s`` so a caller
polling a stop event stops promptly; a vanished port raises ``LinkLost`` (SerialException or OSError).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import serial

from schemas.uwb import UwbMeasurement
from services.uwb_driver.device import SetupError, Step, check_reply
from services.uwb_driver.parser import Item, ReportParser
from services.uwb_driver.reports import DeviceEvent, Reply


class LinkLost(ConnectionError):
    """The port vanished or failed (USB unplugged, I/O error)."""


class SerialLink:
    """One open serial port."""

    def __init__(self, port: str, baud: int = 115200, read_timeout_s: float = 0.1) -> None:
        try:
            # serial_for_url: a device path, or a pyserial URL (socket://host:port, rfc2217://...);
            # a device path is locked (flock) so a second program cannot read the same port by mistake
            extra = {} if "://" in port else {"exclusive": True}
            self.ser = serial.serial_for_url(port, baud, bytesize=8, parity="N", stopbits=1, timeout=read_timeout_s, xonxoff=False, rtscts=False, dsrdtr=False, **extra)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkLost(f"cannot open {port}: {exc}") from None
        self.port = port

    def read_chunk(self) -> bytes:
        """Whatever arrived (waits up to the read timeout for the first byte); b'' on timeout."""
        try:
            data = self.ser.read(1)
            if data:
                waiting = self.ser.in_waiting
                if waiting:
                    data += self.ser.read(waiting)
            return data
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.port}: {exc}") from None

    def write_line(self, text: str) -> None:
        try:
            self.ser.write(text.encode("ascii") + b"\r\n")
            self.ser.flush()
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(f"{self.port}: {exc}") from None

    def close(self) -> None:
        try:
            self.ser.close()
        except Exception:
            pass


def run_setup(
    link: SerialLink,
    parser: ReportParser,
    steps: list[Step],
    clock: Callable[[], float],
    stop: threading.Event,
    timeout_s: float = 1.0,
    on_item: Callable[[Item], None] | None = None,
) -> list[Reply]:
    """Sends each step and checks its reply within ``timeout_s``; raises SetupError naming the command.

    Measurements and events arriving meanwhile go to ``on_item`` (or are dropped). Returns the replies.
    """
    replies: list[Reply] = []
    link.write_line("")  # ends any partial command left in the device's buffer
    for step in steps:
        if stop.is_set():
            raise SetupError("stopped during set-up")
        link.write_line(step.command)
        deadline = time.monotonic() + timeout_s
        reply: Reply | None = None
        while reply is None:
            if stop.is_set():
                raise SetupError("stopped during set-up")
            if time.monotonic() > deadline:
                raise SetupError(f"{step.command}: no reply within {timeout_s:g} s")
            for item in parser.feed(link.read_chunk(), clock()):
                if isinstance(item, Reply) and reply is None:
                    reply = item
                elif on_item is not None and isinstance(item, (UwbMeasurement, DeviceEvent)):
                    on_item(item)
        problem = check_reply(step, reply)
        if problem:
            raise SetupError(problem)
        replies.append(reply)
    return replies
