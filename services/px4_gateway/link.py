"""MAVLink link URLs (``serial:/dev/ttyAMA0:921600``, ``udpin:0.0.0.0:14540``, ``udpout:HOST:PORT``,
``tcp:HOST:PORT``, ``tcpin:HOST:PORT``) and opening them with pymavlink."""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MAVLINK20", "1")

KINDS = ("serial", "udpin", "udpout", "udp", "tcp", "tcpin")


@dataclass(frozen=True)
class LinkUrl:
    kind: str  # one of KINDS
    address: str  # device path, or host:port
    baud: int = 57600

    @property
    def is_serial(self) -> bool:
        return self.kind == "serial"

    def mavutil_device(self) -> str:
        return self.address if self.is_serial else f"{self.kind}:{self.address}"


def parse_link_url(url: str) -> LinkUrl:
    """Parses a link URL; raises ValueError with the reason."""
    kind, sep, rest = str(url).partition(":")
    if not sep or kind not in KINDS:
        raise ValueError(f"{url!r}: use serial:DEVICE:BAUD, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT")
    if kind == "serial":
        dev, sep2, baud = rest.rpartition(":")
        if not sep2 or not dev:
            dev, baud = rest, "57600"
        try:
            b = int(baud)
        except ValueError:
            raise ValueError(f"{url!r}: baud rate {baud!r} is not an integer") from None
        if b <= 0 or not dev:
            raise ValueError(f"{url!r}: needs a device and a positive baud rate")
        return LinkUrl("serial", dev, b)
    host, sep2, port = rest.rpartition(":")
    if not sep2 or not host:
        raise ValueError(f"{url!r}: needs HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{url!r}: port {port!r} is not an integer") from None
    if not 0 < p < 65536:
        raise ValueError(f"{url!r}: port {p} out of range")
    return LinkUrl(kind, f"{host}:{p}")


def open_link(url: LinkUrl, source_system: int, source_component: int):
    """A pymavlink connection (mavfile) for the URL; raises OSError (or serial's error) when it cannot open."""
    from pymavlink import mavutil

    if url.is_serial:
        return mavutil.mavlink_connection(url.address, baud=url.baud, source_system=source_system,
                                          source_component=source_component, autoreconnect=False)
    return mavutil.mavlink_connection(url.mavutil_device(), source_system=source_system, source_component=source_component)
