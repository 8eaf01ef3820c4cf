"""`uwbf bench bus`: round trip of a UWB measurement between two processes, and sustained throughput.

A private router, an echo process (decodes and validates each UwbMeasurement on uwbf/bench/uwb/measurement
and republishes it on uwbf/bench-echo/uwb/measurement) and this process, all through the real runtime Bus.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from schemas import UwbMeasurement
from services.runtime.bus import Bus
from services.runtime.ports import free_port
from services.runtime.procs import stop_process_groups
from services.runtime.config import CommonSettings
from services.runtime.session import open_session


def serve(endpoint: str) -> int:
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    session = open_session(CommonSettings(connect=[endpoint]))
    try:
        bus_in = Bus(session, "bench")
        bus_out = Bus(session, "bench-echo")
        pub = bus_out.publisher("uwb/measurement")
        bus_in.subscribe("uwb/measurement", lambda r: pub.put(r.msg))
        print("ready", flush=True)
        stop.wait()
        bus_in.close()
        bus_out.close()
    finally:
        session.close()
    return 0


def _wait_connected(session, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not list(session.info.routers_zid()) and time.monotonic() < deadline:
        time.sleep(0.02)


def run(n_rtt: int, n_burst: int) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    py = sys.executable
    router = subprocess.Popen([py, "-m", "services.cli", "router", "--listen", endpoint, "--log-level", "warning"], start_new_session=True)
    echo = subprocess.Popen([py, "-m", "services.tools.bench_bus", "--serve", endpoint], stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        echo.stdout.readline()
        session = open_session(CommonSettings(connect=[endpoint]))
        try:
            _wait_connected(session)
            out_bus = Bus(session, "bench")
            in_bus = Bus(session, "bench-echo")
            pub = out_bus.publisher("uwb/measurement")
            arrivals: dict[int, float] = {}
            cond = threading.Condition()

            def on_echo(r):
                t = time.perf_counter()
                with cond:
                    arrivals[r.msg.block] = t
                    cond.notify_all()

            in_bus.subscribe("uwb/measurement", on_echo)
            time.sleep(0.5)
            # warm-up
            for i in range(50):
                pub.put(UwbMeasurement(stamp=time.time(), block=10_000_000 + i, range_m=1.5, aoa_rad=0.1, fom=100))
                time.sleep(0.002)
            time.sleep(0.3)
            rtts = []
            for i in range(n_rtt):
                t0 = time.perf_counter()
                pub.put(UwbMeasurement(stamp=time.time(), block=i, range_m=1.5 + i * 1e-4, aoa_rad=0.1, pdoa_rad=0.2, fom=100, rssi_dbm=-78.5))
                with cond:
                    cond.wait_for(lambda: i in arrivals, timeout=1.0)
                if i in arrivals:
                    rtts.append(arrivals[i] - t0)
            # throughput: publish as fast as possible, count echoes
            arrivals.clear()
            base = 1_000_000
            t0 = time.perf_counter()
            for i in range(n_burst):
                pub.put(UwbMeasurement(stamp=time.time(), block=base + i, range_m=1.5, aoa_rad=0.1, fom=100))
            t_sent = time.perf_counter()
            deadline = time.monotonic() + 10
            last_count, last_change = -1, time.monotonic()
            while time.monotonic() < deadline:
                with cond:
                    c = len(arrivals)
                if c >= n_burst:
                    break
                if c != last_count:
                    last_count, last_change = c, time.monotonic()
                elif time.monotonic() - last_change > 1.0:
                    break
                time.sleep(0.01)
            with cond:
                received = len(arrivals)
                t_last = max(arrivals.values()) if arrivals else t_sent
            out_bus.close()
            in_bus.close()
        finally:
            session.close()
    finally:
        stop_process_groups((echo, router))
    rtt_us = np.array(rtts) * 1e6
    return {
        "round_trip_us": {"p50": round(float(np.percentile(rtt_us, 50)), 1), "p99": round(float(np.percentile(rtt_us, 99)), 1), "n": len(rtts), "lost": n_rtt - len(rtts)},
        "throughput": {
            "sent": n_burst,
            "echoed": received,
            "publish_rate_msg_s": round(n_burst / (t_sent - t0)),
            "round_trip_rate_msg_s": round(received / max(t_last - t0, 1e-9)),
        },
        "path": "process A -> router -> process B (decode+validate+encode) -> router -> process A, JSON",
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf bench bus", description=__doc__.splitlines()[0])
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument("--samples", type=int, default=2000, help="round trips to time")
    parser.add_argument("--burst", type=int, default=20000, help="messages for the throughput run")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    if ns.serve:
        return serve(ns.serve)
    result = run(ns.samples, ns.burst)
    if ns.json:
        print(json.dumps(result))
    else:
        r, t = result["round_trip_us"], result["throughput"]
        print(f"UWB measurement round trip over two processes and a router: p50 {r['p50']} us, p99 {r['p99']} us (n={r['n']}, lost {r['lost']})")
        print(f"throughput: published {t['publish_rate_msg_s']} msg/s; echoed {t['echoed']}/{t['sent']} at {t['round_trip_rate_msg_s']} msg/s sustained")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
