"""`uwbf bench gateway`: latency from a setpoint sample on Zenoh to its SET_POSITION_TARGET_LOCAL_NED leaving
the gateway, as received by a UDP peer that plays PX4 (sends HEARTBEATs so the gateway knows its address).

A private router and a real `uwbf px4-gateway` process; this process publishes VehicleSetpoints (the
sample number carried in yaw_rad) and receives the MAVLink messages, so both ends use one clock.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from schemas.vehicle import VehicleSetpoint  # noqa: E402
from services.runtime.bus import Bus  # noqa: E402
from services.runtime.config import CommonSettings  # noqa: E402
from services.px4_gateway.modes import custom_mode_of  # noqa: E402
from services.runtime.ports import free_port, wait_port  # noqa: E402
from services.runtime.procs import stop_process_groups  # noqa: E402
from services.runtime.session import open_session  # noqa: E402

YAW_STEP_RAD = 1e-4  # sample i is sent with yaw = (i % 10000) * YAW_STEP_RAD
# the peer's HEARTBEAT: armed in OFFBOARD, as PX4 SIH reports it (0x91)
ARMED_OFFBOARD_BASE_MODE = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def run(count: int, rate_hz: float) -> dict:
    from pymavlink import mavutil

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    udp = free_port(socket.SOCK_DGRAM)
    py = sys.executable
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    router = subprocess.Popen([py, "-m", "services.cli", "router", "--listen", endpoint, "--log-level", "warning"], **quiet)
    gw = subprocess.Popen([py, "-m", "services.cli", "px4-gateway", "--connect", endpoint, "--mavlink", f"udpin:127.0.0.1:{udp}",
                           "--no-check-params", "--no-request-rates", "--log-level", "warning"], **quiet)
    try:
        wait_port(int(endpoint.rsplit(":", 1)[1]), 15.0)
        px4 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp}", source_system=1, source_component=1)
        sent: dict[int, float] = {}
        got: dict[int, float] = {}
        stop = threading.Event()

        def peer() -> None:
            next_hb = 0.0
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_hb:
                    px4.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, ARMED_OFFBOARD_BASE_MODE,
                                           custom_mode_of("OFFBOARD"), mavlink.MAV_STATE_ACTIVE)
                    next_hb = now + 0.2
                m = px4.recv_match(type="SET_POSITION_TARGET_LOCAL_NED", blocking=True, timeout=0.01)
                if m is not None:
                    t = time.perf_counter()
                    got.setdefault(int(round(m.yaw / YAW_STEP_RAD)), t)

        th = threading.Thread(target=peer, daemon=True)
        th.start()
        session = open_session(CommonSettings(connect=[endpoint]))
        try:
            bus = Bus(session, "uav1")
            pub = bus.publisher("vehicle/setpoint")
            # warm-up: until setpoints come through (gateway started, link known)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not got:
                pub.put(VehicleSetpoint(stamp=time.time(), vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=9999 * YAW_STEP_RAD))
                time.sleep(0.1)
            if not got:
                raise RuntimeError("no setpoint reached the UDP peer within 30 s")
            got.clear()
            period = 1.0 / rate_hz
            t_next = time.perf_counter()
            for i in range(count):
                while True:
                    dt = t_next - time.perf_counter()
                    if dt <= 0:
                        break
                    time.sleep(dt)
                k = i % 9999
                sent[k] = time.perf_counter()
                pub.put(VehicleSetpoint(stamp=time.time(), vx_m_s=0.5, vy_m_s=0.0, z_m=-2.0, yaw_rad=k * YAW_STEP_RAD))
                t_next += period
            time.sleep(0.5)
            bus.close()
        finally:
            stop.set()
            th.join(1.0)
            session.close()
            px4.close()
    finally:
        stop_process_groups([gw])
        stop_process_groups([router])
    lat = np.array([got[k] - sent[k] for k in sent if k in got]) * 1e3
    if lat.size == 0:
        raise RuntimeError("no latency samples")
    return {
        "bench": "gateway",
        "samples": int(count),
        "received": int(lat.size),
        "rate_hz": rate_hz,
        "latency_ms_p50": round(float(np.percentile(lat, 50)), 3),
        "latency_ms_p90": round(float(np.percentile(lat, 90)), 3),
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 3),
        "latency_ms_max": round(float(lat.max()), 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench gateway", description=__doc__.strip().split("\n")[0])
    ap.add_argument("--count", type=int, default=1000, help="setpoints to send (default 1000)")
    ap.add_argument("--rate-hz", type=float, default=50.0, help="publish rate (default 50 Hz)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    a = ap.parse_args(argv)
    if not 0 < a.count <= 9999 or a.rate_hz <= 0:
        ap.error("--count must be 1..9999 and --rate-hz positive")  # exits with status 2
    res = run(a.count, a.rate_hz)
    print(json.dumps(res) if a.json else
          f"setpoint on Zenoh -> SET_POSITION_TARGET_LOCAL_NED at a UDP peer: {res['received']}/{res['samples']} received, "
          f"p50 {res['latency_ms_p50']:.2f} ms, p90 {res['latency_ms_p90']:.2f} ms, p99 {res['latency_ms_p99']:.2f} ms, "
          f"max {res['latency_ms_max']:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
