"""`uwbf bench follower`: the follower core's step cost, and UWB-sample-to-setpoint latency across processes.

The cost of one control step of the core (wall and CPU time), and UWB-sample-to-setpoint latency through a real
`uwbf follower` process and a router on a free loopback port, measured across processes (this process stamps and
publishes the UWB sample and times the arrival of the setpoint it causes; the follower is another process).
Prints a summary (``--json``: one object).

Attribution of a setpoint to the UWB sample (``FollowerProbe``): the follower also streams setpoints on its
own 10 Hz tick, so the probe publishes each sample ``TICK_OFFSET_S`` after a tick (its follower/status), far
from the next one, and the planar range alternates around the following distance, so the caused setpoint's
velocity differs from the streamed one's; a setpoint equal to the previous one is a tick's and is skipped, and one
stamped before the sample (the follower's clock and this one are the same wall clock) was computed before the
sample existed: delivered late, skipped and counted.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import statistics
import subprocess
import sys
import threading
import time

from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleEvent, VehicleState
from services.follower.config import load_preset
from services.follower.core import FollowerCore
from services.runtime.ports import free_port, wait_port
from services.runtime.procs import stop_process_groups

TICK_OFFSET_S = 0.03  # UWB sample this long after a follower tick (ticks are 0.1 s apart)
# no setpoint caused within this after the sample: lost. Longer than a tick period is safe: a tick's setpoint before
# the sample's step repeats the previous velocity (skipped), one after it comes after the caused one (same session,
# in order), and one computed before the sample existed is stamped before it (skipped)
WAIT_SETPOINT_S = 0.5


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
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        one(k + i)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    # CPU time as well: on a shared host the wall time counts other processes' turns too
    return {"core_step_us": dt / steps * 1e6, "core_step_cpu_us": dc / steps * 1e6, "core_steps": steps, "core_mode": core.mode}


def _require_port(port: int, timeout_s: float = 10.0) -> None:
    if not wait_port(port, timeout_s):
        raise TimeoutError(f"no router on port {port}")


def percentiles_ms(lat_s: list[float]) -> dict:
    """p50 / p95 / p99 / max of latencies given in s, in ms (nearest rank)."""
    if not lat_s:
        return {"n": 0}
    xs = sorted(x * 1e3 for x in lat_s)

    def rank(p: float) -> float:
        return xs[min(len(xs) - 1, max(0, math.ceil(p / 100.0 * len(xs)) - 1))]

    return {"n": len(xs), "p50_ms": statistics.median(xs), "p95_ms": rank(95), "p99_ms": rank(99), "max_ms": xs[-1]}


class FollowerProbe:
    """Stands in for the drone of a real follower process: vehicle state at ``state_hz`` (climbing once armed),
    an accepted result for every command, and UWB samples on the follower's tick phase, each timed to the
    setpoint it causes (``measure_once``). Wall-clock stamps (the follower's default clock).

    ``published`` counts what the probe put on the bus per (topic, whole second of the stamp), for drop counts.
    """

    def __init__(self, bus, state_hz: float = 50.0, flight_height_m: float = 2.0, following_distance_m: float = 1.5) -> None:
        self.bus = bus
        self.state_hz = state_hz
        self.flight_height_m = flight_height_m
        self.following_distance_m = following_distance_m
        self.published: collections.Counter = collections.Counter()
        self.tick_collisions = 0  # setpoints after a sample that were a tick's (skipped)
        self.stale_setpoints = 0  # setpoints after a sample stamped before it (delayed in the network; skipped)
        # per timed sample, from the wall-clock stamps (one host, one clock): sample stamp -> the follower's "now"
        # when it handled it (the setpoint's stamp) = transport in + the follower's inbox; that "now" -> arrival
        # here = core step, encode, transport out, decode here
        self.legs_in_s: list[float] = []
        self.legs_out_s: list[float] = []
        self._lock = threading.Lock()
        self._z, self._armed, self._mode = 0.0, False, "POSCTL"
        self._block = 0
        self._stop = threading.Event()
        self._pu = bus.publisher("uwb/measurement")
        self._ps = bus.publisher("vehicle/state")
        self._pe = bus.publisher("vehicle/event")
        self._sp = bus.queue("vehicle/setpoint")
        self._st = bus.queue("follower/status")
        self.last_status = None
        bus.subscribe("vehicle/command", self._on_command)
        self._thread = threading.Thread(target=self._state_loop, name="probe-state", daemon=True)
        self._thread.start()

    def _count(self, topic: str, stamp: float) -> None:
        with self._lock:
            self.published[(topic, int(stamp))] += 1

    def _on_command(self, rec) -> None:
        c = rec.msg
        with self._lock:
            if c.action == "offboard":
                self._mode = "OFFBOARD"
            elif c.action == "arm":
                self._armed = True
        t = time.time()
        self._pe.put(VehicleEvent(stamp=t, kind="command_result", command_id=c.id, action=c.action, result="accepted"))

    def _state_loop(self) -> None:
        period = 1.0 / self.state_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                if self._armed:
                    self._z = max(-self.flight_height_m, self._z - 2.0 * period)  # climbs at 2 m/s
                z, armed, mode = self._z, self._armed, self._mode
            t = time.time()
            self._ps.put(_state(t, z, armed, mode))
            self._count("vehicle/state", t)
            nxt += period
            delay = nxt - time.monotonic()
            if delay < -period:
                nxt = time.monotonic()  # fell behind: skip, do not bunch
            elif delay > 0:
                self._stop.wait(delay)

    def _publish_uwb(self) -> tuple[float, float]:
        """One sample; the planar range alternates around the following distance. Returns (time.monotonic() before
        the put, the sample's stamp)."""
        with self._lock:
            z = self._z
        self._block += 1
        planar = self.following_distance_m + (0.2 if self._block % 2 else -0.2)
        t = time.time()
        msg = UwbMeasurement(stamp=t, block=self._block, range_m=math.hypot(planar, z), aoa_rad=0.1, fom=100)
        t0 = time.monotonic()
        self._pu.put(msg)
        self._count("uwb/measurement", t)
        return t0, t

    def wait_follow(self, timeout_s: float) -> bool:
        """Feeds UWB at 10 Hz until the follower's status says follow; False after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            rec = self._st.get(timeout=0.1)
            if rec is not None:
                self.last_status = rec.msg
                if rec.msg.mode == "follow":
                    return True
                self._publish_uwb()
        return False

    def measure_once(self, timeout_s: float = 1.0) -> float | None:
        """Publishes one UWB sample TICK_OFFSET_S after a follower tick; the time (s) to the setpoint it caused,
        as received (decoded) here; None if none came within WAIT_SETPOINT_S or no tick within ``timeout_s``."""
        self._st.drain()
        rec = self._st.get(timeout=timeout_s)
        if rec is None:
            return None
        self.last_status = rec.msg
        time.sleep(max(0.0, rec.received_monotonic + TICK_OFFSET_S - time.monotonic()))
        prev = self._sp.drain()
        prev_vx = prev[-1].msg.vx_m_s if prev else None
        t0, stamp = self._publish_uwb()
        deadline = t0 + WAIT_SETPOINT_S
        while True:
            left = deadline - time.monotonic()
            sp = self._sp.get(timeout=max(left, 0.0)) if left > 0 else None
            if sp is None:
                return None
            if sp.msg.stamp < stamp:  # computed before the sample existed: an old setpoint delivered late
                self.stale_setpoints += 1
                continue
            if sp.msg.vx_m_s is not None and sp.msg.vx_m_s != prev_vx:
                arrival_wall = time.time() - (time.monotonic() - sp.received_monotonic)
                self.legs_in_s.append(sp.msg.stamp - stamp)
                self.legs_out_s.append(arrival_wall - sp.msg.stamp)
                return sp.received_monotonic - t0
            self.tick_collisions += 1
            prev_vx = sp.msg.vx_m_s

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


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
        probe = None
        try:
            probe = FollowerProbe(bus)
            if not probe.wait_follow(30.0):
                mode = probe.last_status.mode if probe.last_status else "no status"
                raise TimeoutError(f"the follower did not reach follow within 30 s (last mode: {mode})")
            for _ in range(10):  # settle
                probe.measure_once()
            lat, lost = [], 0
            while len(lat) < samples and lost < samples:
                x = probe.measure_once()
                if x is None:
                    lost += 1
                else:
                    lat.append(x)
            collisions = probe.tick_collisions
            stale = probe.stale_setpoints
            n_settle = len(probe.legs_in_s) - len(lat)
            legs_in, legs_out = probe.legs_in_s[n_settle:], probe.legs_out_s[n_settle:]
        finally:
            if probe is not None:
                probe.close()
            bus.close()
            session.close()
    finally:
        stop_process_groups(reversed(procs))
    p = percentiles_ms(lat)
    out = {"latency_samples": p["n"], "latency_lost": lost, "latency_tick_setpoints_skipped": collisions, "latency_stale_setpoints_skipped": stale}
    if p["n"]:
        out.update({"latency_median_ms": p["p50_ms"], "latency_p95_ms": p["p95_ms"], "latency_p99_ms": p["p99_ms"], "latency_max_ms": p["max_ms"],
                    "latency_goal_p99_ms": 2.0})
        li, lo = percentiles_ms(legs_in), percentiles_ms(legs_out)
        out.update({"leg_in_p50_ms": li["p50_ms"], "leg_in_p99_ms": li["p99_ms"], "leg_out_p50_ms": lo["p50_ms"], "leg_out_p99_ms": lo["p99_ms"]})
    out["latency_path"] = "this process -> router -> uwbf follower (decode, core step, encode) -> router -> this process (decoded), JSON"
    out["legs"] = "in: sample stamp -> the follower's clock when it takes the sample (transport, decode, inbox); out: -> arrival here (core step, encode, transport, decode)"
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench follower", description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=5000, help="core steps to time (default 5000)")
    ap.add_argument("--samples", type=int, default=300, help="UWB samples for the latency (default 300; 0: skip)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.samples < 0:
        print("uwbf bench follower: --steps must be >= 1 and --samples >= 0", file=sys.stderr)
        return 2
    result = bench_core(args.steps)
    if args.samples:
        try:
            result.update(bench_latency(args.samples))
        except TimeoutError as exc:
            print(f"uwbf bench follower: {exc}", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:30s} {v:.3f}" if isinstance(v, float) else f"{k:30s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
