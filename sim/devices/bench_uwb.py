"""`uwbf bench parser`: how many lines per second the UWB parser sustains, and the latency from a line's end
(written to the Qorvo emulator's pty) to the sample arriving on Zenoh, through a real router and driver process.

``uwbf bench parser [--lines 50000] [--samples 300] [--rate-hz 50] [--json]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from schemas.uwb import UwbMeasurement
from services.runtime.ports import free_port, wait_port
from services.runtime.procs import stop_process_groups
from services.uwb_driver.parser import ReportParser
from sim.devices.qorvo import QorvoEmulator


def _lines(generation: str, n: int) -> bytes:
    emu = QorvoEmulator("/nonexistent/unused", generation)  # formatting only, never started
    rng = np.random.default_rng(1)
    parts = []
    for i in range(n):
        m = UwbMeasurement(stamp=0, block=i, range_m=float(rng.uniform(0.5, 5)), aoa_rad=float(rng.uniform(-1, 1)), fom=100)
        parts.append((emu.format_sdk10 if generation == "1.0" else emu.format_sdk11)(i, [m]).encode())
    return b"".join(parts)


def parser_throughput(generation: str, n: int, chunk: int = 4096) -> dict:
    data = _lines(generation, n)
    p = ReportParser()
    t0 = time.perf_counter()
    out = 0
    for i in range(0, len(data), chunk):
        out += len(p.feed(data[i : i + chunk], 1.0))
    dt = time.perf_counter() - t0
    assert out == n, (out, n, p.stats.as_dict())
    return {"generation": generation, "reports": n, "lines": p.stats.lines, "seconds": dt, "lines_per_s": p.stats.lines / dt, "reports_per_s": n / dt}


def _require_port(port: int, timeout_s: float = 10) -> None:
    if not wait_port(port, timeout_s):
        raise TimeoutError(f"router on {port} did not come up")


def latency(samples: int, rate_hz: float, generation: str = "1.0") -> dict:
    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cli = [sys.executable, "-m", "services.cli"]
    procs: list[subprocess.Popen] = []
    tmp = tempfile.mkdtemp(prefix="uwbf-bench-")
    link = os.path.join(tmp, "ttyUWB")
    emu = QorvoEmulator(link, generation).start()
    session = None
    try:
        procs.append(subprocess.Popen([*cli, "router", "--listen", endpoint], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        _require_port(port)
        procs.append(
            subprocess.Popen([*cli, "uwb-driver", "--port", link, "--connect", endpoint, "--firmware", generation, "--log-level", "warning"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        )
        session = open_session(CommonSettings(connect=[endpoint]))
        bus = Bus(session, "uav1")
        arrived: dict[int, tuple[float, float]] = {}
        lock = threading.Lock()

        def on_sample(r) -> None:
            now = time.time()
            with lock:
                arrived.setdefault(r.msg.block, (now, r.msg.stamp))

        bus.subscribe("uwb/measurement", on_sample)
        deadline = time.monotonic() + 20
        while not emu.running:
            if time.monotonic() > deadline:
                raise TimeoutError("the driver did not set the emulator up")
            time.sleep(0.05)
        # warm up until samples flow
        block = 0
        while not arrived and time.monotonic() < deadline:
            emu.feed(UwbMeasurement(stamp=0, block=block, range_m=1.0))
            block += 1
            time.sleep(0.05)
        start_block = block + 10
        written: dict[int, float] = {}
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        for i in range(samples):
            b = start_block + i
            text = (emu.format_sdk10 if generation == "1.0" else emu.format_sdk11)(b, [UwbMeasurement(stamp=0, block=b, range_m=1.5, aoa_rad=0.1, fom=100)])
            emu.write_raw(text.encode())
            written[b] = time.time()  # the line's end is in the pty now
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        time.sleep(0.5)
        with lock:
            lat = [arrived[b][0] - t for b, t in written.items() if b in arrived]
            stamp_lag = [arrived[b][1] - t for b, t in written.items() if b in arrived]
        lat_ms = np.array(lat) * 1000.0
        stamp_ms = np.array(stamp_lag) * 1000.0
        return {
            "generation": generation,
            "sent": samples,
            "received": len(lat),
            "rate_hz": rate_hz,
            "latency_ms_p50": float(np.percentile(lat_ms, 50)) if len(lat_ms) else math.nan,
            "latency_ms_p99": float(np.percentile(lat_ms, 99)) if len(lat_ms) else math.nan,
            "latency_ms_max": float(lat_ms.max()) if len(lat_ms) else math.nan,
            "stamp_minus_write_ms_p50": float(np.percentile(stamp_ms, 50)) if len(stamp_ms) else math.nan,
        }
    finally:
        if session is not None:
            session.close()
        stop_process_groups(reversed(procs))
        emu.close()
        try:
            os.rmdir(tmp)
        except OSError:
            pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench parser", description=__doc__.split("\n")[0])
    ap.add_argument("--lines", type=int, default=50_000, help="reports for the throughput test")
    ap.add_argument("--samples", type=int, default=300, help="samples for the latency test")
    ap.add_argument("--rate-hz", type=float, default=50.0)
    ap.add_argument("--skip-latency", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    results = {"throughput": [parser_throughput("1.0", args.lines), parser_throughput("1.1", args.lines)]}
    if not args.skip_latency:
        results["latency"] = [latency(args.samples, args.rate_hz, "1.0"), latency(args.samples, args.rate_hz, "1.1")]
    if args.json:
        print(json.dumps(results))
        return 0
    for t in results["throughput"]:
        print(f"parser SDK {t['generation']}: {t['lines_per_s']:,.0f} lines/s, {t['reports_per_s']:,.0f} reports/s ({t['reports']} reports in {t['seconds']:.2f} s)")
    for lt in results.get("latency", []):
        print(
            f"line end -> Zenoh sample, SDK {lt['generation']}: p50 {lt['latency_ms_p50']:.2f} ms, p99 {lt['latency_ms_p99']:.2f} ms, max {lt['latency_ms_max']:.2f} ms "
            f"({lt['received']}/{lt['sent']} at {lt['rate_hz']:g} Hz); driver stamp - line end p50 {lt['stamp_minus_write_ms_p50']:.2f} ms"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
