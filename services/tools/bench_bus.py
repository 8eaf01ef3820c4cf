"""`uwbf bench bus`: round trip of a UWB measurement between two processes through the runtime Bus, against plain
zenoh-python on the same router and payload, and sustained throughput.

A private router, an echo process and this process. The echo process does both: through the Bus it decodes and
validates each UwbMeasurement on uwbf/bench/uwb/measurement and republishes it (encoded and validated again) on
uwbf/bench-echo/uwb/measurement; with plain Zenoh it republishes the payload of uwbf/plain/... on
uwbf/plain-echo/... as it is. Both paths use the same session settings and publisher options (encoding string,
congestion control DROP, express), so the ratio of their median round trips is the cost of the Bus layer.
The two are timed alternately, one round trip each, so that a change of the host's load falls on both. The
Bus's own work per round trip (two encodes and two decodes, each validating) is timed in-process as well, and
the echo process reports the CPU time each echoed sample cost it on each path.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
import timeit
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from schemas import UwbMeasurement
from schemas.codec import decode, encode, encoding_for
from services.runtime.bus import Bus
from services.runtime.config import CommonSettings
from services.runtime.ports import free_port
from services.runtime.procs import busy_core, host_load, start_child, stop_process_groups, uwbf_argv
from services.runtime.session import open_session

TOPIC = "uwb/measurement"
PLAIN_OUT, PLAIN_BACK = "uwbf/plain/uwb/measurement", "uwbf/plain-echo/uwb/measurement"
GOAL_RATIO = 1.3
WARM_UP = 50  # samples on each path before the timed round trips


def _sample(i: int) -> UwbMeasurement:
    return UwbMeasurement(stamp=time.time(), block=i, range_m=1.5 + (i % 1000) * 1e-4, aoa_rad=0.1, pdoa_rad=0.2, fom=100, rssi_dbm=-78.5)


def _plain_publisher(session: zenoh.Session, key: str):
    """The options the Bus gives a UWB publisher, without the Bus."""
    return session.declare_publisher(key, encoding=zenoh.Encoding(encoding_for(UwbMeasurement)),
                                     congestion_control=zenoh.CongestionControl.DROP, express=True)


def _cpu_timed(callback, into: list):
    """``callback`` with the CPU time of its thread in each call appended to ``into`` (s)."""
    def timed(sample) -> None:
        c0 = time.thread_time()
        callback(sample)
        into.append(time.thread_time() - c0)

    return timed


class _CpuTimedSession:
    """A session as the Bus uses it, whose subscriber callbacks (decode, validate, the handler) are CPU-timed."""

    def __init__(self, session: zenoh.Session, into: list) -> None:
        self._session = session
        self._into = into

    def declare_publisher(self, *args, **kwargs):
        return self._session.declare_publisher(*args, **kwargs)

    def declare_subscriber(self, key, callback):
        return self._session.declare_subscriber(key, _cpu_timed(callback, self._into))


def serve(endpoint: str, timed: int) -> int:
    """The echo process. At the end, one JSON line: the median CPU time per echoed sample of each path over the
    ``timed`` round trips after the warm-up samples (the CPU a sample costs here, whatever the scheduling)."""
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    session = open_session(CommonSettings(connect=[endpoint]))
    cpu: dict[str, list[float]] = {"bus": [], "plain": []}
    try:
        bus_in = Bus(_CpuTimedSession(session, cpu["bus"]), "bench")
        bus_out = Bus(session, "bench-echo")
        pub = bus_out.publisher(TOPIC)
        bus_in.subscribe(TOPIC, lambda r: pub.put(r.msg))
        plain_pub = _plain_publisher(session, PLAIN_BACK)
        plain_sub = session.declare_subscriber(PLAIN_OUT, _cpu_timed(lambda sample: plain_pub.put(sample.payload), cpu["plain"]))
        print("ready", flush=True)
        stop.wait()
        plain_sub.undeclare()
        plain_pub.undeclare()
        bus_in.close()
        bus_out.close()
    finally:
        session.close()
    window = {k: v[WARM_UP:WARM_UP + timed] for k, v in cpu.items()}
    print(json.dumps({k: round(float(np.median(v)) * 1e6, 1) if v else None for k, v in window.items()}), flush=True)
    return 0


def _wait_connected(session, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not list(session.info.routers_zid()) and time.monotonic() < deadline:
        time.sleep(0.02)


class _Arrivals:
    """Arrival times by id, with a condition to wait on."""

    def __init__(self) -> None:
        self.t: dict = {}
        self.cond = threading.Condition()

    def mark(self, ident) -> None:
        t = time.perf_counter()
        with self.cond:
            self.t[ident] = t
            self.cond.notify_all()

    def wait(self, ident, timeout_s: float = 1.0) -> float | None:
        with self.cond:
            self.cond.wait_for(lambda: ident in self.t, timeout=timeout_s)
            return self.t.get(ident)


def _round_trip(send, arrivals: _Arrivals, ident) -> list[float]:
    """[the round trip, s] of one sample, or [] when it did not come back within 1 s."""
    t0 = time.perf_counter()
    send(ident)
    t1 = arrivals.wait(ident)
    return [] if t1 is None else [t1 - t0]


def layer_costs_us(n: int = 20000) -> dict:
    """The Bus's per-sample work, timed in-process (best of 5, us): what a round trip adds to plain Zenoh."""
    msg = _sample(1)
    enc = encoding_for(UwbMeasurement)
    payload = encode(msg)
    json_encoder, json_decoder = msgspec.json.Encoder(), msgspec.json.Decoder(UwbMeasurement)

    def best(f) -> float:
        return round(min(timeit.repeat(f, number=n, repeat=5)) / n * 1e6, 2)

    out = {
        "validate": best(msg.validate),
        "JSON encode (msgspec)": best(lambda: json_encoder.encode(msg)),
        "JSON decode (msgspec)": best(lambda: json_decoder.decode(payload)),
        "encode (validate + JSON)": best(lambda: encode(msg)),
        "decode (encoding string, JSON, validate)": best(lambda: decode(payload, enc, expected=UwbMeasurement)),
        "copies (payload to bytes, bytes to Zenoh)": best(lambda: zenoh.ZBytes(zenoh.ZBytes(payload).to_bytes())),
        "make the message": best(lambda: _sample(1)),
    }
    out["per round trip (2 encodes, 2 decodes, 2 copies, 1 message)"] = round(
        2 * out["encode (validate + JSON)"] + 2 * out["decode (encoding string, JSON, validate)"]
        + 2 * out["copies (payload to bytes, bytes to Zenoh)"] + out["make the message"], 1)
    return out


def _p(values_s: list[float], q: float) -> float:
    return round(float(np.percentile(np.array(values_s) * 1e6, q)), 1)


def run(n_rtt: int, n_burst: int) -> dict:
    load_before = host_load()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start_child(uwbf_argv("router", "--listen", endpoint, "--log-level", "warning"), Path(os.devnull))
    echo = subprocess.Popen([sys.executable, "-m", "services.tools.bench_bus", "--serve", endpoint, "--samples", str(n_rtt)],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        echo.stdout.readline()
        session = open_session(CommonSettings(connect=[endpoint]))
        try:
            _wait_connected(session)
            out_bus = Bus(session, "bench")
            in_bus = Bus(session, "bench-echo")
            pub = out_bus.publisher(TOPIC)
            bus_arrivals = _Arrivals()
            in_bus.subscribe(TOPIC, lambda r: bus_arrivals.mark(r.msg.block))
            plain_pub = _plain_publisher(session, PLAIN_OUT)
            plain_arrivals = _Arrivals()
            plain_sub = session.declare_subscriber(PLAIN_BACK, lambda sample: plain_arrivals.mark(sample.payload.to_bytes()))
            time.sleep(0.5)
            # the same payload bytes for plain Zenoh (made before timing: plain Zenoh has no encoding to do)
            plain_payloads = [encode(_sample(i)) for i in range(n_rtt)]
            for i in range(WARM_UP):
                pub.put(_sample(10_000_000 + i))
                plain_pub.put(encode(_sample(10_000_000 + i)))
                time.sleep(0.002)
            time.sleep(0.3)
            bus_rtt: list[float] = []
            plain_rtt: list[float] = []
            for i in range(n_rtt):  # alternating, so that the host's load falls on both alike
                plain_rtt += _round_trip(plain_pub.put, plain_arrivals, plain_payloads[i])
                bus_rtt += _round_trip(lambda i: pub.put(_sample(i)), bus_arrivals, i)
            throughput = _throughput(pub, bus_arrivals, n_burst)
            plain_sub.undeclare()
            plain_pub.undeclare()
            out_bus.close()
            in_bus.close()
        finally:
            session.close()
    finally:
        stop_process_groups((echo, router))
    try:
        echo_cpu = json.loads(echo.stdout.read().strip().splitlines()[-1])
    except (ValueError, IndexError):
        echo_cpu = {"bus": None, "plain": None}
    ratio = round(_p(bus_rtt, 50) / _p(plain_rtt, 50), 2) if bus_rtt and plain_rtt else None
    costs = layer_costs_us()
    gap = round(_p(bus_rtt, 50) - _p(plain_rtt, 50), 1) if bus_rtt and plain_rtt else None
    return {
        "round_trip_us": {"p50": _p(bus_rtt, 50), "p99": _p(bus_rtt, 99), "n": len(bus_rtt), "lost": n_rtt - len(bus_rtt)},
        "plain_zenoh_round_trip_us": {"p50": _p(plain_rtt, 50), "p99": _p(plain_rtt, 99), "n": len(plain_rtt), "lost": n_rtt - len(plain_rtt)},
        "ratio_p50": ratio,
        "goal_ratio": GOAL_RATIO,
        "layer_costs_us": costs,
        # the medians' difference less the Bus's own work timed hot: the same work on a cold cache, threads, scheduling
        "gap_us": gap,
        "gap_not_in_layer_costs_us": None if gap is None else round(gap - costs["per round trip (2 encodes, 2 decodes, 2 copies, 1 message)"], 1),
        # CPU per echoed sample in the echo process (thread time, median): Bus decode+validate+encode+send vs send
        "echo_cpu_us_per_sample": echo_cpu,
        "throughput": throughput,
        "payload_bytes": len(plain_payloads[0]),
        "host": f"{load_before} before, {host_load()} after",
        "path": "process A -> router -> process B (Bus: decode+validate+encode; plain: the payload as is) -> router -> process A, JSON",
    }


def _throughput(pub, arrivals: _Arrivals, n_burst: int) -> dict:
    """Publish as fast as possible, count the echoes."""
    base = 1_000_000
    with arrivals.cond:
        arrivals.t.clear()
    t0 = time.perf_counter()
    for i in range(n_burst):
        pub.put(UwbMeasurement(stamp=time.time(), block=base + i, range_m=1.5, aoa_rad=0.1, fom=100))
    t_sent = time.perf_counter()
    deadline = time.monotonic() + 10
    last_count, last_change = -1, time.monotonic()
    while time.monotonic() < deadline:
        with arrivals.cond:
            c = len(arrivals.t)
        if c >= n_burst:
            break
        if c != last_count:
            last_count, last_change = c, time.monotonic()
        elif time.monotonic() - last_change > 1.0:
            break
        time.sleep(0.01)
    with arrivals.cond:
        received = len(arrivals.t)
        t_last = max(arrivals.t.values()) if arrivals.t else t_sent
    return {
        "sent": n_burst,
        "echoed": received,
        "publish_rate_msg_s": round(n_burst / (t_sent - t0)),
        "round_trip_rate_msg_s": round(received / max(t_last - t0, 1e-9)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf bench bus", description=__doc__.splitlines()[0])
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument("--samples", type=int, default=2000, help="round trips to time on each path (default 2000)")
    parser.add_argument("--burst", type=int, default=20000, help="messages for the throughput run (default 20000)")
    parser.add_argument("--busy-core", action="store_true", help="hold one core busy during the run (a spinning Python process)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ns = parser.parse_args(argv)
    if ns.serve:
        return serve(ns.serve, ns.samples)
    if not 10 <= ns.samples <= 1_000_000 or not 1 <= ns.burst <= 10_000_000:
        print("uwbf bench bus: --samples between 10 and 1000000, --burst between 1 and 10000000", file=sys.stderr)
        return 2
    with busy_core(ns.busy_core):
        result = run(ns.samples, ns.burst)
    result["busy_core"] = ns.busy_core
    if ns.json:
        print(json.dumps(result))
    else:
        r, z, t = result["round_trip_us"], result["plain_zenoh_round_trip_us"], result["throughput"]
        print(f"UWB measurement round trip over two processes and a router ({result['payload_bytes']}-byte JSON payload; "
              f"{result['host']}{', one core held busy' if ns.busy_core else ''}):")
        print(f"  Bus:         p50 {r['p50']} us, p99 {r['p99']} us (n={r['n']}, lost {r['lost']})")
        print(f"  plain Zenoh: p50 {z['p50']} us, p99 {z['p99']} us (n={z['n']}, lost {z['lost']})")
        ok = result["ratio_p50"] is not None and result["ratio_p50"] <= GOAL_RATIO
        print(f"  ratio of the medians: {result['ratio_p50']}x (goal <= {GOAL_RATIO}x: {'ok' if ok else 'OVER'})")
        print(f"  the medians differ by {result['gap_us']} us; the Bus's own work per round trip, timed in-process (us):")
        for k, v in result["layer_costs_us"].items():
            print(f"    {k:<62} {v:7.2f}")
        print(f"    {'the rest (the same work on a cold cache, threads, scheduling)':<62} {result['gap_not_in_layer_costs_us']:7.1f}")
        e = result["echo_cpu_us_per_sample"]
        print(f"  CPU per echoed sample in the echo process (median thread time, us): Bus {e['bus']}, plain Zenoh {e['plain']}"
              " (the work above as it runs between round trips, caches cold: twice the difference is about the gap)")
        print(f"throughput: published {t['publish_rate_msg_s']} msg/s; echoed {t['echoed']}/{t['sent']} at {t['round_trip_rate_msg_s']} msg/s sustained")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
