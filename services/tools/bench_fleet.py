"""`uwbf bench fleet`: N vehicles' traffic on one Zenoh router (or two) while a real follower flies uav1.

`uwbf bench fleet --vehicles N [--routers 1|2]`: one Zenoh router (or a drone and a ground router) carrying N
vehicles' worth of traffic while one real `uwbf follower` flies uav1.

Traffic per vehicle: uwb/measurement 10 Hz, vehicle/state 50 Hz, vehicle/setpoint 10 Hz and follower/status
10 Hz, valid samples through the project's Bus and codec (JSON). Vehicles uav2..uavN come from synthetic
publishers in one or two helper processes; uav1's UWB and state come from this process (the ``FollowerProbe``
of services/follower/bench.py, which also answers the follower's commands), and uav1's setpoint and status are
the real follower's. Printed: the real follower's UWB-sample-to-setpoint latency across processes (this process
stamps and publishes the sample, the follower process computes, this process times the setpoint's arrival:
p50/p99/max), each router's CPU (% of one core, from /proc) and RSS, and drops: every sample published with a
stamp inside the measured window against what a sink process subscribed to ``uwbf/**`` received (it reads only
each sample's stamp, so that a slow consumer is not counted as the network's loss; ``--sink-decode``: it decodes
and validates every sample through the Bus, as the viewer would).

Topology. ``--routers 1``: every process a client of one router. ``--routers 2``: a drone router and a ground
router connected router to router (the ground one connects to the drone one); the follower and the synthetic
publishers on the drone router, this process (the probe) and the sink on the ground router, so every sample of
the fleet crosses the router-to-router link, and the latency path crosses it twice (sample out, setpoint back).

Loopback only, bounded in time (``--duration``, default 20 s, plus start-up), every started process stopped.
``--busy-core`` holds one core busy (a spinning Python process) during the run.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from services.runtime.ports import free_port, wait_port
from services.runtime.procs import ProcMeter, host_load, run_measured, start_child, stop_process_groups, uwbf_argv

STATE_HZ = 50.0
SLOW_HZ = 10.0  # uwb, setpoint and status
TOPICS = ("uwb/measurement", "vehicle/state", "vehicle/setpoint", "follower/status")
MAX_VEHICLES = 500


def _vehicle(i: int) -> str:
    return f"uav{i}"


# --- helper process: synthetic publishers ---------------------------------------------------------------------
def _synthetic(i: int, t: float, block: int):
    """The four samples of synthetic vehicle ``i`` at wall time ``t`` (a drone circling its target)."""
    from schemas import FollowerStatus, UwbMeasurement, VehicleSetpoint, VehicleState

    a = 0.2 * t + i
    x, y = 10.0 * i + 2.0 * math.cos(a), 2.0 * math.sin(a)
    yaw = math.atan2(math.sin(a + math.pi / 2), math.cos(a + math.pi / 2))
    state = VehicleState(stamp=t, x_m=x, y_m=y, z_m=-2.0, vx_m_s=-0.4 * math.sin(a), vy_m_s=0.4 * math.cos(a), vz_m_s=0.0,
                         yaw_rad=yaw, armed=True, flight_mode="OFFBOARD", landed_state="in_air", battery_remaining_frac=0.8,
                         battery_voltage_v=15.8)
    uwb = UwbMeasurement(stamp=t, block=block, range_m=2.5 + 0.1 * math.sin(t), aoa_rad=0.1 * math.sin(0.5 * t), pdoa_rad=0.2,
                         fom=100, rssi_dbm=-78.5)
    sp = VehicleSetpoint(stamp=t, vx_m_s=-0.4 * math.sin(a), vy_m_s=0.4 * math.cos(a), z_m=-2.0, yaw_rad=yaw)
    status = FollowerStatus(stamp=t, mode="follow", controller="paper", config="paper-sim", planar_range_m=1.6, range_error_m=0.1,
                            aoa_rad=0.05, theta_rad=yaw, target_x_m=10.0 * i, target_y_m=0.0, target_cov_m2=(0.01, 0.0, 0.01),
                            target_vx_m_s=0.0, target_vy_m_s=0.0, speed_cmd_m_s=0.4, vx_cmd_m_s=sp.vx_m_s, vy_cmd_m_s=sp.vy_m_s,
                            yaw_cmd_rad=yaw, z_cmd_m=-2.0, integral_speed_m_s=0.3, measurement_age_s=0.02, vehicle_age_s=0.01)
    return uwb, state, sp, status


def serve_load(endpoint: str, first: int, last: int) -> int:
    """Publishes vehicles uav<first>..uav<last> until SIGTERM; then one JSON line of what it published per second."""
    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    session = open_session(CommonSettings(connect=[endpoint]))
    published: collections.Counter = collections.Counter()
    ticks = late = 0
    try:
        buses = [Bus(session, _vehicle(i)) for i in range(first, last + 1)]
        pubs = [{tp: b.publisher(tp) for tp in TOPICS} for b in buses]
        blocks = [0] * len(buses)
        print("ready", flush=True)
        period = 1.0 / STATE_HZ
        every = int(round(STATE_HZ / SLOW_HZ))
        nxt = time.monotonic()
        j = 0
        while not stop.is_set():
            t = time.time()
            sec = int(t)
            for k, p in enumerate(pubs):
                i = first + k
                slow = (j % every) == (i % every)  # the 10 Hz samples of the vehicles spread over the 50 Hz ticks
                if slow:
                    blocks[k] += 1
                uwb, state, sp, status = _synthetic(i, t, blocks[k])
                p["vehicle/state"].put(state)
                published[("vehicle/state", sec)] += 1
                if slow:
                    for tp, m in (("uwb/measurement", uwb), ("vehicle/setpoint", sp), ("follower/status", status)):
                        p[tp].put(m)
                        published[(tp, sec)] += 1
            ticks += 1
            j += 1
            nxt += period
            delay = nxt - time.monotonic()
            if delay < 0:
                late += 1
                if delay < -period:
                    nxt = time.monotonic()  # behind by more than a tick: skip, do not bunch
            else:
                stop.wait(delay)
        for b in buses:
            b.close()
    finally:
        session.close()
    print(json.dumps({"published": _counts_json(published), "ticks": ticks, "late_ticks": late}), flush=True)
    return 0


# --- helper process: the sink -----------------------------------------------------------------------------------
def serve_sink(endpoint: str, full_decode: bool = False) -> int:
    """Receives uwbf/** until SIGTERM; then one JSON line of what came per second of the samples' stamps.

    By default each sample's stamp is read with a stamp-only msgspec decoder straight off the Zenoh subscriber
    (a few us), so the count measures the network, not a slow consumer; ``full_decode``: through the Bus
    (decoded and validated as every service does), a consumer like the viewer."""
    import msgspec

    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    session = open_session(CommonSettings(connect=[endpoint]))
    got: collections.Counter = collections.Counter()
    lock = threading.Lock()
    bad = [0]

    class _Stamped(msgspec.Struct):
        stamp: float

    stamp_of = msgspec.json.Decoder(_Stamped).decode

    def count(key: str, stamp: float) -> None:
        _, vehicle, topic = key.split("/", 2)
        with lock:
            got[("uav1" if vehicle == "uav1" else "fleet", topic, int(stamp))] += 1

    def on_raw(sample) -> None:
        try:
            stamp = stamp_of(sample.payload.to_bytes()).stamp
        except (msgspec.DecodeError, ValueError):
            bad[0] += 1
            return
        count(str(sample.key_expr), stamp)

    bus = Bus(session, "uav1")
    sub = None
    try:
        if full_decode:
            bus.subscribe("uwbf/**", lambda r: count(r.key, r.msg.stamp))
        else:
            sub = session.declare_subscriber("uwbf/**", on_raw)
        print("ready", flush=True)
        stop.wait()
        invalid = bad[0] + sum(bus.stats.invalid.values()) + sum(bus.stats.oversize.values())
        if sub is not None:
            sub.undeclare()
        bus.close()
    finally:
        session.close()
    with lock:
        out = {"fleet": _counts_json({(tp, s): n for (who, tp, s), n in got.items() if who == "fleet"}),
               "uav1": _counts_json({(tp, s): n for (who, tp, s), n in got.items() if who == "uav1"}), "invalid": invalid}
    print(json.dumps(out), flush=True)
    return 0


def _counts_json(c) -> dict:
    """{(topic, second): n} -> {topic: {"second": n}} (JSON keys are strings)."""
    out: dict = {}
    for (tp, s), n in c.items():
        out.setdefault(tp, {})[str(s)] = out.get(tp, {}).get(str(s), 0) + n
    return out


def _window_sum(counts: dict, topic: str, s0: int, s1: int) -> int:
    """Samples of ``topic`` stamped in whole seconds s0 <= s < s1."""
    return sum(n for s, n in counts.get(topic, {}).items() if s0 <= int(s) < s1)


# --- the benchmark ----------------------------------------------------------------------------------------------
class _Helper:
    """A started helper whose last stdout line (JSON) is read after SIGTERM."""

    def __init__(self, name: str, argv: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self._log, stdin=subprocess.DEVNULL, text=True,
                                     start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        result: list[str] = []
        t = threading.Thread(target=lambda: result.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout_s)
        if not result or result[0].strip() != "ready":
            raise RuntimeError(f"{self.name} did not start: {self.tail()}")

    def finish(self, timeout_s: float = 15.0) -> dict:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            stop_process_groups([self.proc], timeout_s=2.0)
            raise RuntimeError(f"{self.name} did not stop within {timeout_s:g} s") from None
        lines = [ln for ln in (out or "").splitlines() if ln.strip()]
        try:
            return json.loads(lines[-1])
        except (IndexError, ValueError):
            raise RuntimeError(f"{self.name} gave no result: {self.tail()}") from None

    def tail(self) -> str:
        self._log.flush()
        try:
            return " | ".join(self.log_path.read_text(errors="replace").strip().splitlines()[-3:]) or "(no output)"
        except OSError:
            return "(no log)"

    def close(self) -> None:
        self._log.close()


def _self(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.tools.bench_fleet", *args]


def run(vehicles: int, routers: int, duration_s: float, publishers: int, log_dir: Path, follow_timeout_s: float = 60.0,
        sink_decode: bool = False) -> dict:
    from services.follower.bench import FollowerProbe, percentiles_ms
    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    started: list[subprocess.Popen] = []
    helpers: list[_Helper] = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        p = start_child(argv, log_dir / f"{name}.log")
        started.append(p)
        return p

    def helper(name: str, argv: list[str]) -> _Helper:
        h = _Helper(name, argv, log_dir)
        helpers.append(h)
        started.append(h.proc)
        return h

    drone_ep = f"tcp/127.0.0.1:{free_port()}"
    ground_ep = f"tcp/127.0.0.1:{free_port()}" if routers == 2 else drone_ep
    router_pids: dict[str, int] = {}
    session = bus = probe = None
    try:
        rname = "router" if routers == 1 else "drone-router"
        router_pids[rname] = start(rname, uwbf_argv("router", "--listen", drone_ep, "--log-level", "warning")).pid
        if not wait_port(int(drone_ep.rsplit(":", 1)[1]), 20.0):
            raise RuntimeError("the router did not come up")
        if routers == 2:
            router_pids["ground-router"] = start("ground-router", uwbf_argv("router", "--listen", ground_ep, "--connect", drone_ep, "--log-level", "warning")).pid
            if not wait_port(int(ground_ep.rsplit(":", 1)[1]), 20.0):
                raise RuntimeError("the ground router did not come up")
        sink = helper("sink", _self("--serve-sink", ground_ep, *(["--sink-decode"] if sink_decode else [])))
        sink.wait_ready()
        follower = start("follower", uwbf_argv("follower", "--connect", drone_ep, "--auto-start", "--log-level", "warning"))
        synthetic = list(range(2, vehicles + 1))
        loads: list[_Helper] = []
        if synthetic:
            n = min(publishers, len(synthetic))
            size = math.ceil(len(synthetic) / n)
            for k in range(n):
                part = synthetic[k * size:(k + 1) * size]
                if part:
                    loads.append(helper(f"load{k + 1}", _self("--serve-load", drone_ep, "--first", str(part[0]), "--last", str(part[-1]))))
            for h in loads:
                h.wait_ready()
        session = open_session(CommonSettings(connect=[ground_ep]))
        bus = Bus(session, "uav1")
        probe = FollowerProbe(bus)
        if not probe.wait_follow(follow_timeout_s):
            mode = probe.last_status.mode if probe.last_status else "no status from it"
            raise RuntimeError(f"the follower did not reach follow within {follow_timeout_s:g} s (last mode: {mode}); log: "
                               + " | ".join((log_dir / "follower.log").read_text(errors="replace").strip().splitlines()[-3:]))
        for _ in range(5):  # settle
            probe.measure_once()
        pids = dict(router_pids, follower=follower.pid, **{h.name: h.proc.pid for h in helpers})
        load_before = host_load()
        t_start = time.time()
        meter = ProcMeter(pids).start()
        lat, lost = [], 0
        while time.time() < t_start + duration_s:
            x = probe.measure_once()
            if x is None:
                lost += 1
            else:
                lat.append(x)
        procs_table = meter.stop()
        t_end = time.time()
        load_after = host_load()
        collisions, stale = probe.tick_collisions, probe.stale_setpoints
        n_settle = len(probe.legs_in_s) - len(lat)
        li, lo = percentiles_ms(probe.legs_in_s[n_settle:]), percentiles_ms(probe.legs_out_s[n_settle:])
        legs = {"in_p50_ms": li.get("p50_ms"), "in_p99_ms": li.get("p99_ms"), "out_p50_ms": lo.get("p50_ms"), "out_p99_ms": lo.get("p99_ms")}
        probe.close()
        probe_pub = {tp: {str(s): n for (t2, s), n in probe.published.items() if t2 == tp} for tp in ("uwb/measurement", "vehicle/state")}
        time.sleep(0.3)
        load_results = [h.finish() for h in loads]
        time.sleep(0.5)  # the last samples reach the sink
        sink_result = sink.finish()
        dead = [h.name for h in helpers if h.proc.returncode not in (0, None)]
    finally:
        if probe is not None:
            probe.close()
        if bus is not None:
            bus.close()
        if session is not None:
            session.close()
        stop_process_groups(reversed(started))
        for h in helpers:
            h.close()
    wall = procs_table.pop("_wall_s")
    s0, s1 = math.ceil(t_start), math.floor(t_end)
    window_s = max(s1 - s0, 0)
    drops: dict[str, dict] = {}
    for tp in TOPICS:
        sent = sum(_window_sum(r["published"], tp, s0, s1) for r in load_results)
        got = _window_sum(sink_result["fleet"], tp, s0, s1)
        if tp in probe_pub:  # uav1's UWB and state, from the probe
            sent += _window_sum(probe_pub, tp, s0, s1)
            got += _window_sum(sink_result["uav1"], tp, s0, s1)
        drops[tp] = {"sent": sent, "received": got, "dropped": max(sent - got, 0)}
    per_s = []  # dropped samples per whole second of the window, all topics: bursts or a steady leak
    for sec in range(s0, s1):
        sent = sum(_window_sum(r["published"], tp, sec, sec + 1) for r in load_results for tp in TOPICS)
        sent += sum(_window_sum(probe_pub, tp, sec, sec + 1) for tp in probe_pub)
        got = sum(_window_sum(sink_result["fleet"], tp, sec, sec + 1) for tp in TOPICS)
        got += sum(_window_sum(sink_result["uav1"], tp, sec, sec + 1) for tp in probe_pub)
        per_s.append(max(sent - got, 0))
    sent_total = sum(d["sent"] for d in drops.values())
    dropped_total = sum(d["dropped"] for d in drops.values())
    follower_out = {tp: _window_sum(sink_result["uav1"], tp, s0, s1) for tp in ("vehicle/setpoint", "follower/status")}
    p = percentiles_ms(lat)
    router_names = list(router_pids)
    return {
        "vehicles": vehicles,
        "routers": routers,
        "topology": ("one router; every process its client" if routers == 1 else
                     "drone router (follower, synthetic publishers) <-> ground router (probe, sink): the fleet's samples and the latency path cross the link"),
        "measured_s": wall,
        "latency_ms": dict(p, lost=lost, tick_setpoints_skipped=collisions, stale_setpoints_skipped=stale),
        # from the wall-clock stamps: sample -> the follower's clock when it took it (in), -> arrival here (out)
        "latency_legs_ms": legs,
        "router": {n: procs_table[n] for n in router_names},
        "router_cpu_pct_total": round(sum(procs_table[n]["cpu_pct"] or 0.0 for n in router_names), 2),
        "processes": procs_table,
        "drops": drops,
        "drops_window_s": window_s,
        "offered_msg_s": round(sent_total / window_s, 1) if window_s else None,
        # counted samples per second at the nominal rates: 80 per synthetic vehicle, uav1's UWB and state (60)
        "nominal_msg_s": (vehicles - 1) * (STATE_HZ + 3 * SLOW_HZ) + STATE_HZ + SLOW_HZ,
        "dropped_total": dropped_total,
        "dropped_per_s": per_s,
        "dropped_frac": round(dropped_total / sent_total, 6) if sent_total else None,
        "invalid_at_sink": sink_result.get("invalid", 0),
        "follower_outputs_at_sink": follower_out,
        "publisher_late_ticks": sum(r["late_ticks"] for r in load_results),
        "publisher_ticks": sum(r["ticks"] for r in load_results),
        "helpers_failed": dead,
        "sink": "decoded and validated through the Bus" if sink_decode else "stamp read off each sample (msgspec, stamp only)",
        "host": f"{load_before} before, {load_after} after",
    }


def print_report(r: dict) -> None:
    lat = r["latency_ms"]
    print(f"fleet: {r['vehicles']} vehicles (uav1 a real follower, {r['vehicles'] - 1} synthetic), {r['routers']} router(s), "
          f"{r['measured_s']:.1f} s measured ({r['host']})")
    print(f"  topology: {r['topology']}")
    if lat["n"]:
        print(f"real follower UWB sample -> setpoint, across processes: p50 {lat['p50_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, "
              f"max {lat['max_ms']:.2f} ms (n={lat['n']}, lost {lat['lost']}"
              + (f"; {lat['stale_setpoints_skipped']} setpoints computed before their sample arrived late" if lat.get("stale_setpoints_skipped") else "") + ")")
        lg = r["latency_legs_ms"]
        if lg.get("in_p50_ms") is not None:
            print(f"  legs: sample -> follower takes it p50 {lg['in_p50_ms']:.2f} / p99 {lg['in_p99_ms']:.2f} ms; "
                  f"-> setpoint here p50 {lg['out_p50_ms']:.2f} / p99 {lg['out_p99_ms']:.2f} ms")
    else:
        print(f"real follower UWB sample -> setpoint: no sample timed (lost {lat['lost']})")
    for name, row in r["router"].items():
        print(f"{name}: CPU {row['cpu_pct']:.1f} % of one core, RSS {row['rss_max_mb']:.0f} MB (max)")
    fol = r["processes"].get("follower", {})
    if fol.get("cpu_pct") is not None:
        print(f"follower: CPU {fol['cpu_pct']:.1f} % of one core, RSS {fol['rss_max_mb']:.0f} MB")
    frac = r["dropped_frac"]
    print(f"drops: {r['dropped_total']} of {sum(d['sent'] for d in r['drops'].values())} samples stamped in {r['drops_window_s']} s "
          f"({'-' if frac is None else f'{100 * frac:.3f} %'}; offered {r['offered_msg_s']} msg/s of {r['nominal_msg_s']:g} nominal): "
          + ", ".join(f"{tp} {d['dropped']}/{d['sent']}" for tp, d in r["drops"].items()))
    if r["publisher_late_ticks"]:
        print(f"  synthetic publishers late on {r['publisher_late_ticks']} of {r['publisher_ticks']} 20-ms ticks (the host could not keep up; offered load is what was sent)")
    if r["invalid_at_sink"]:
        print(f"  the sink dropped {r['invalid_at_sink']} invalid samples")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench fleet", description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10, help=f"vehicles on the network, uav1 included (1..{MAX_VEHICLES}; default 10)")
    ap.add_argument("--routers", type=int, default=1, help="1: one router; 2: a drone and a ground router connected router to router")
    ap.add_argument("--duration", type=float, default=20.0, help="measured interval, s (default 20)")
    ap.add_argument("--publishers", type=int, default=None, help="helper processes for the synthetic vehicles (1 or 2; default 1 up to 25 vehicles, else 2)")
    ap.add_argument("--sink-decode", action="store_true", help="the sink decodes and validates every sample through the Bus (a consumer like the viewer) instead of reading only its stamp")
    ap.add_argument("--busy-core", action="store_true", help="hold one core busy during the run (a spinning Python process)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--serve-load", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--serve-sink", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--first", type=int, default=2, help=argparse.SUPPRESS)
    ap.add_argument("--last", type=int, default=2, help=argparse.SUPPRESS)
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.serve_load:
        return serve_load(args.serve_load, args.first, args.last)
    if args.serve_sink:
        return serve_sink(args.serve_sink, args.sink_decode)
    problems = []
    if not 1 <= args.vehicles <= MAX_VEHICLES:
        problems.append(f"--vehicles must be 1..{MAX_VEHICLES}, got {args.vehicles}")
    if args.routers not in (1, 2):
        problems.append(f"--routers must be 1 or 2, got {args.routers}")
    if not args.duration > 0 or args.duration > 600:
        problems.append(f"--duration must be > 0 and <= 600 s, got {args.duration:g}")
    if args.publishers is not None and args.publishers not in (1, 2):
        problems.append(f"--publishers must be 1 or 2, got {args.publishers}")
    if problems:
        print("uwbf bench fleet: " + "; ".join(problems), file=sys.stderr)
        return 2
    publishers = args.publishers or (1 if args.vehicles - 1 <= 25 else 2)
    return run_measured("uwbf bench fleet",
                        lambda tmp: run(args.vehicles, args.routers, args.duration, publishers, tmp, sink_decode=args.sink_decode),
                        print_report, busy=args.busy_core, as_json=args.json)

if __name__ == "__main__":
    raise SystemExit(main())
