"""`uwbf bench follower`: the cost of one control step of the core, and UWB-sample-to-setpoint latency through
a real `uwbf follower` process and a router on a free loopback port. Prints a summary (``--json``: one object)."""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time

from schemas.uwb import UwbMeasurement
from services.runtime.ports import free_port, wait_port
from services.runtime.procs import stop_process_groups
from schemas.vehicle import VehicleEvent, VehicleState
from services.follower.config import load_preset
from services.follower.core import FollowerCore


def _state(t: float, z: float, armed: bool, mode: str) -> VehicleState:
    return VehicleState(stamp=t, x_m=0.0, y_m=0.0, z_m=z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, armed=armed, flight_mode=mode,
                        landed_state="in_air" if z < -0.05 else "on_ground")


def bench_core(steps: int) -> dict:
    """µs per 0.1 s step (tick + vehicle state + UWB sample) of the paper law while following."""
    core = FollowerCore(load_preset("paper-sim"), "paper", auto_start=True)
    t, z, armed, mode, block = 0.0, 0.0, False, "POSCTL", 0

    def one(k: int) -> None:
        nonlocal t, z, armed, mode, block
        t += 0.1
        outs = [core.tick(t), core.on_vehicle_state(_state(t, z, armed, mode), t)]
        for out in list(outs):
            for cmd in out.commands:
                mode = "OFFBOARD" if cmd.action == "offboard" else mode
                armed = armed or cmd.action == "arm"
                core.on_vehicle_event(VehicleEvent(stamp=t, kind="command_result", command_id=cmd.id, result="accepted"), t)
        if armed:
            z = max(-2.0, z - 0.5)
        block += 1
        core.on_uwb(UwbMeasurement(stamp=t, block=block, range_m=math.hypot(2.0 + 0.5 * math.sin(0.01 * k), z), aoa_rad=0.1), t)

    k = 0
    while core.mode != "follow" and k < 1000:
        one(k)
        k += 1
    t0 = time.perf_counter()
    for i in range(steps):
        one(k + i)
    dt = time.perf_counter() - t0
    return {"core_step_us": dt / steps * 1e6, "core_steps": steps, "core_mode": core.mode}


def _require_port(port: int, timeout_s: float = 10.0) -> None:
    if not wait_port(port, timeout_s):
        raise TimeoutError(f"no router on port {port}")


def bench_latency(samples: int) -> dict:
    """UWB sample published -> the setpoint it caused received, through router + `uwbf follower` (wall clock)."""
    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cli = [sys.executable, "-m", "services.cli"]
    procs = [subprocess.Popen(cli + ["router", "--listen", ep], stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        _require_port(port)
        procs.append(subprocess.Popen(cli + ["follower", "--connect", ep, "--auto-start", "--log-level", "warning"],
                                      stderr=subprocess.DEVNULL, start_new_session=True))
        session = open_session(CommonSettings(connect=[ep]))
        bus = Bus(session, "uav1")
        try:
            sp, cmds, st = bus.queue("vehicle/setpoint"), bus.queue("vehicle/command"), bus.queue("follower/status")
            pu, ps, pe = bus.publisher("uwb/measurement"), bus.publisher("vehicle/state"), bus.publisher("vehicle/event")
            deadline = time.monotonic() + 20
            while st.get(timeout=0.5) is None:
                if time.monotonic() > deadline:
                    raise TimeoutError("the follower did not start")
            z, armed, mode, block, lat = 0.0, False, "POSCTL", 0, []
            k = 0
            while len(lat) < samples and k < samples * 3 + 200:
                k += 1
                for rec in cmds.drain():
                    c = rec.msg
                    mode = "OFFBOARD" if c.action == "offboard" else mode
                    armed = armed or c.action == "arm"
                    pe.put(VehicleEvent(stamp=time.time(), kind="command_result", command_id=c.id, action=c.action, result="accepted"))
                if armed:
                    z = max(-2.0, z - 0.3)
                ps.put(_state(time.time(), z, armed, mode))
                time.sleep(0.02)
                sp.drain()
                block += 1
                t0 = time.perf_counter()
                pu.put(UwbMeasurement(stamp=time.time(), block=block, range_m=3.0 + 0.1 * math.sin(k / 10), aoa_rad=0.1))
                while time.perf_counter() - t0 < 0.08:
                    rec = sp.get(timeout=0.08)
                    if rec is None:
                        break
                    if rec.msg.vx_m_s not in (0.0, None):  # a follow step (not a hover / take-off one)
                        if k > 40:
                            lat.append((time.perf_counter() - t0) * 1e3)
                        break
                time.sleep(max(0.0, 0.08 - (time.perf_counter() - t0)))
        finally:
            bus.close()
            session.close()
    finally:
        stop_process_groups(reversed(procs))
    lat.sort()
    if not lat:
        return {"latency_samples": 0}
    return {
        "latency_samples": len(lat),
        "latency_median_ms": statistics.median(lat),
        "latency_p95_ms": lat[int(0.95 * (len(lat) - 1))],
        "latency_max_ms": lat[-1],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench follower", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000, help="core steps to time (default 5000)")
    ap.add_argument("--samples", type=int, default=200, help="UWB samples for the latency (default 200; 0: skip)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.samples < 0:
        print("uwbf bench follower: --steps must be >= 1 and --samples >= 0", file=sys.stderr)
        return 2
    result = bench_core(args.steps)
    if args.samples:
        result.update(bench_latency(args.samples))
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:22s} {v:.3f}" if isinstance(v, float) else f"{k:22s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
