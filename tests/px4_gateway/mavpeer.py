"""Test helpers: a pymavlink peer on a free UDP port, and a real VehicleModel behind the emulator."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from sim.vehicle import VehicleModel, VehicleParams  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_vehicle(**overrides) -> VehicleModel:
    """The real simulated PX4 (optionally with VehicleParams fields / PX4 parameters overridden)."""
    px4 = {k: overrides.pop(k) for k in list(overrides) if k.isupper()}
    params = VehicleParams(**overrides)
    params.px4.update(px4)
    return VehicleModel(params)


class Peer:
    """A MAVLink peer (the role of a gateway or a GCS) listening on a free UDP port."""

    def __init__(self, sysid: int = 245, compid: int = 191, port: int | None = None) -> None:
        self.port = port or free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=sysid, source_component=compid)
        self.log: list = []

    @property
    def mav(self):
        return self.conn.mav

    def pump(self, seconds: float) -> list:
        """Everything received during ``seconds``."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type() != "BAD_DATA":
                out.append(m)
        self.log.extend(out)
        return out

    def wait(self, pred, timeout_s: float = 5.0, what: str = "message"):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            self.log.append(m)
            if pred(m):
                return m
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def gcs_heartbeat(self) -> None:
        self.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def command(self, command: int, *params: float, confirmation: int = 0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, command, confirmation, *p)

    def acks(self, command: int, timeout_s: float = 1.0, settle_s: float = 0.2) -> list[int]:
        """The results of every COMMAND_ACK for ``command`` until none came for ``settle_s``."""
        first = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, f"ack of {command}")
        out = [first.result]
        for m in self.pump(settle_s):
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                out.append(m.result)
        return out

    def close(self) -> None:
        self.conn.close()


class SetpointStream:
    """Sends vx, vy, z, yaw setpoints (mask 0x9E3) at 10 Hz from a thread until stopped."""

    def __init__(self, peer: Peer, z_m: float = -2.0) -> None:
        import threading

        self.peer = peer
        self.z_m = z_m
        self._stop = threading.Event()
        self.last_sent = 0.0
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peer.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x9E3, 0, 0, self.z_m, 0, 0, 0, 0, 0, 0, 0.0, 0)
            self.last_sent = time.monotonic()
            self._stop.wait(0.1)

    def stop(self) -> float:
        """Stops; returns the monotonic time of the last setpoint."""
        self._stop.set()
        self._t.join(1.0)
        return self.last_sent
