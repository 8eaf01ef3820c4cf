"""The gateway as a process over real UDP against the MAVLink vehicle emulator, with the test's bus: the rig
tests/px4_gateway/conftest.py's ``rig_factory`` builds, and the follower's side of it."""

from __future__ import annotations

import json
import os
import threading
import time

from schemas.vehicle import VehicleSetpoint
from sim.devices.mavlink_vehicle import run_emulator_thread
from tests.conftest import wait_for
from tests.px4_gateway.mavpeer import free_udp_port, make_vehicle


class Rig:
    """Gateway process + emulator thread + the test's bus (states and events collected)."""

    def __init__(self, procs, router, bus, tmp_path, *gw_args, vehicle=None, emulator=True):
        self.procs, self.router, self.bus, self.tmp = procs, router, bus, tmp_path
        self.port = free_udp_port()
        self.states = bus.queue("vehicle/state", maxlen=100_000)
        self.events_q = bus.queue("vehicle/event")
        self.events: list = []
        self.state_log: list = []
        self.log_path = tmp_path / "gateway.log"
        self.gw = procs.uwbf("px4-gateway", "--connect", router, "--mavlink", f"udpin:127.0.0.1:{self.port}",
                             "--link-timeout-s", "1.0", *gw_args, stdout=open(os.devnull, "w"), stderr=open(self.log_path, "w"))
        self.emu = None
        if emulator:
            self.start_emulator(vehicle or make_vehicle())

    def start_emulator(self, vehicle):
        self.vehicle = vehicle
        self.emu = run_emulator_thread(vehicle, f"udpout:127.0.0.1:{self.port}")
        return self.emu

    def stop_emulator(self):
        self.emu.stop()

    def pump(self):
        self.events.extend(r.msg for r in self.events_q.drain())
        self.state_log.extend(r.msg for r in self.states.drain())

    def state(self):
        self.pump()
        return self.state_log[-1] if self.state_log else None

    def wait_state(self, pred, timeout_s=10.0, what="state"):
        def check():
            self.pump()
            return next((s for s in reversed(self.state_log[-50:]) if pred(s)), None)
        return wait_for(check, timeout_s, what=what)

    def wait_event(self, pred, timeout_s=10.0, what="event", since=0):
        def check():
            self.pump()
            return next((e for e in self.events[since:] if pred(e)), None)
        return wait_for(check, timeout_s, what=what)

    def gateway_log(self) -> str:
        return self.log_path.read_text()


class SetpointPublisher:
    """The follower's 10 Hz setpoint stream (vx, vy, z, yaw) on Zenoh; ``stop()`` is the follower dying."""

    def __init__(self, bus, z_m=-2.0):
        self.pub = bus.publisher("vehicle/setpoint")
        self.z_m = z_m
        self._stop = threading.Event()
        self.last = 0.0
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.is_set():
            self.pub.put(VehicleSetpoint(stamp=time.time(), vx_m_s=0.0, vy_m_s=0.0, z_m=self.z_m, yaw_rad=0.0))
            self.last = time.monotonic()
            self._stop.wait(0.1)

    def stop(self):
        self._stop.set()
        self._t.join(1.0)
        return self.last


def result_of(rig, cid, timeout_s=6.0):
    return rig.wait_event(lambda e: e.kind == "command_result" and e.command_id == cid, timeout_s, what=f"result of command {cid}")


def health(zsession):
    """The gateway's health reply as a dict, None when it did not answer."""
    replies = list(zsession.get("uwbf/uav1/health/px4-gateway", timeout=2.0))
    return json.loads(replies[0].ok.payload.to_bytes()) if replies and replies[0].ok is not None else None
