"""`uwbf deploy flood`: every service's memory and loop rate while an attacker floods the bus (loopback only).

Runs the device-level set (router, sim-world with the emulated Qorvo UART / MAVLink vehicle / QTM server, the
real uwb-driver, px4-gateway and mocap-bridge, the follower, the recorder and, when Rerun is installed, the
viewer) on a private loopback router started from the shipped drone router's settings (size filter, message
size bound, ingress rate caps; without the access rules, which know no sim-world role). Then, from a plain
Zenoh session without any of those bounds (an attacker's), on ``uwbf/uav1/uwb/measurement``:

1. ``--big-count`` samples of ``--big-mb`` MB (default 30 x 10 MB) spread over ``--flood-s`` seconds;
2. ``--rate`` valid but stale UWB samples per second (default 20,000/s) for ``--flood-s`` seconds.

Figures per service: resident memory (VmRSS, the highest seen) idle and during each flood, and its loop
rate from its own health counters (samples it published per second; the viewer: samples it took in per
second of the keys nobody floods). The goal (issue 15): RSS within 20 MB of idle, loop rate within 10 %.
Bounded in count and time; every process started here is stopped at the end.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from services.runtime.procs import proc_rss_mb, start_child, stop_process_groups, uwbf_argv

RSS_GOAL_MB = 20.0
RATE_GOAL = 0.10
FLOOD_KEY = "uwbf/uav1/uwb/measurement"
# the counter each service's loop rate is read from: (health field, key)
RATE_OF = {
    "sim-world": ("published", "uwbf/@sim/clock"),
    "uwb-driver": ("published", "uwbf/uav1/uwb/measurement"),
    "px4-gateway": ("published", "uwbf/uav1/vehicle/state"),
    "mocap-bridge": ("published", "uwbf/uav1/vehicle/vision"),
    "follower": ("published", "uwbf/uav1/follower/status"),
    "viewer": ("received", "uwbf/uav1/vehicle/state"),
}


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log: Path
    rss: dict[str, float] = field(default_factory=dict)  # phase -> highest RSS (MB)
    rate: dict[str, float] = field(default_factory=dict)  # phase -> loop rate (Hz)


def router_config(port: int) -> dict:
    """The shipped drone router's bounds (services/tools/deploy.py) on a private loopback port."""
    from services.tools.deploy import Plan, drone_router_config

    cfg = drone_router_config(Plan(["uav1"], {"uav1": "127.0.0.1"}), "uav1")
    cfg.pop("access_control")
    cfg["transport"].pop("auth")
    cfg["transport"]["link"].pop("tls")
    cfg["listen"] = {"endpoints": [f"tcp/127.0.0.1:{port}"]}
    return cfg


class Sampler(threading.Thread):
    """Highest RSS of each child in the current phase, every 0.1 s."""

    def __init__(self, children: list[Child]) -> None:
        super().__init__(daemon=True)
        self.children = children
        self.phase = "warm-up"
        self.stop_ev = threading.Event()

    def run(self) -> None:
        while not self.stop_ev.wait(0.1):
            for c in self.children:
                v = proc_rss_mb(c.proc.pid)
                if v is not None:
                    c.rss[self.phase] = max(c.rss.get(self.phase, 0.0), v)


def health_counts(session, timeout_s: float = 2.0) -> dict[str, dict]:
    from schemas.keys import ALL_HEALTH

    out = {}
    for reply in session.get(ALL_HEALTH, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            rep = json.loads(reply.ok.payload.to_string())
        except ValueError:
            continue
        out[rep.get("service", "?")] = rep
    return out


def _counter(report: dict | None, name: str) -> float | None:
    if report is None or name not in RATE_OF:
        return None
    fld, key = RATE_OF[name]
    return float(report.get(fld, {}).get(key, 0))


def measure_rates(session, children: list[Child], phase: str, seconds: float, stop: threading.Event) -> None:
    t0, h0 = time.monotonic(), health_counts(session)
    stop.wait(seconds)
    t1, h1 = time.monotonic(), health_counts(session)
    for c in children:
        a, b = _counter(h0.get(c.name), c.name), _counter(h1.get(c.name), c.name)
        if a is not None and b is not None:
            c.rate[phase] = (b - a) / (t1 - t0)


def big_flood(session, mb: float, count: int, seconds: float) -> int:
    import zenoh

    payload = bytes(int(mb * 1_000_000))
    pub = session.declare_publisher(FLOOD_KEY, congestion_control=zenoh.CongestionControl.BLOCK)
    sent = 0
    t0 = time.monotonic()
    for i in range(count):
        pub.put(payload)
        sent += 1
        wait = t0 + (i + 1) * seconds / count - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    pub.undeclare()
    return sent


def rate_flood(session, rate_hz: float, seconds: float) -> int:
    import zenoh

    from schemas import UwbMeasurement
    from schemas.codec import encode, encoding_for

    # valid samples, stale (stamp 1.0, a block index that never moves): the kind that passes every decoder
    payload = encode(UwbMeasurement(stamp=1.0, block=7, range_m=3.0, aoa_rad=0.1, fom=100))
    pub = session.declare_publisher(FLOOD_KEY, encoding=zenoh.Encoding(encoding_for(UwbMeasurement)),
                                    congestion_control=zenoh.CongestionControl.BLOCK)
    sent = 0
    t0 = time.monotonic()
    end = t0 + seconds
    while time.monotonic() < end:
        due = int((time.monotonic() - t0) * rate_hz)
        while sent < due:
            pub.put(payload)
            sent += 1
        time.sleep(0.002)
    pub.undeclare()
    return sent


def run(args) -> dict:
    import zenoh

    from services.runtime.config import CommonSettings
    from services.commands import module_available
    from services.runtime.ports import free_port, free_udp_port, wait_port
    from services.runtime.session import open_session

    work = Path(tempfile.mkdtemp(prefix="uwbf-flood-"))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg_path = work / "router.json5"
    cfg_path.write_text(json.dumps(router_config(port), indent=2))
    children: list[Child] = []
    stop = threading.Event()

    def start(name: str, *argv: str) -> Child:
        log = work / f"{name}.log"
        c = Child(name, start_child(uwbf_argv(*argv), log), log)
        children.append(c)
        return c

    sampler = Sampler(children)
    monitor = attacker = None
    result: dict = {"router": args.router, "phases": {}, "services": {}, "work": str(work)}
    try:
        if args.router == "drone":
            start("router", "router", "--zenoh-config", str(cfg_path))
        elif args.router == "default":  # the runtime's embedded default (what `uwbf sim` runs): size bounds, no rate caps
            start("router", "router", "--listen", endpoint)
        else:  # Zenoh's own defaults, for comparison (1 GiB messages, shared memory, no filter)
            plain = work / "plain-router.json5"
            plain.write_text(json.dumps({"mode": "router", "listen": {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}}}))
            start("router", "router", "--zenoh-config", str(plain))
        if not wait_port(port, 30):
            raise RuntimeError(f"the router did not come up (log {work}/router.log)")
        common = ["--connect", endpoint]
        mav, qtm = free_udp_port(), free_port()
        link = str(work / "ttyUWB")
        if args.viewer and module_available("rerun"):
            start("viewer", "viewer", *common, "--save", str(work / "flood.rrd"))
        start("recorder", "record", *common, str(work / "flood.mcap"))
        start("sim-world", "sim-world", *common, "--scenario", args.scenario, "--devices", "--uwb-link", link,
              "--mavlink", f"udpout:127.0.0.1:{mav}", "--qtm-port", str(qtm), "--wait-follower-s", "60",
              "--duration-s", str(args.warmup_s + args.idle_s + 3 * args.flood_s + 60))
        start("uwb-driver", "uwb-driver", *common, "--port", link, "--firmware", "1.0")
        start("px4-gateway", "px4-gateway", *common, "--mavlink", f"udpin:127.0.0.1:{mav}")
        start("mocap-bridge", "mocap-bridge", *common, "--qtm-host", "127.0.0.1", "--qtm-port", str(qtm), "--publish-vision", "--origin", "fixed")
        start("follower", "follower", *common, "--auto-start")
        sampler.start()
        monitor = open_session(CommonSettings(connect=[endpoint]))
        raw = zenoh.Config()  # the attacker: no size filter, no message bound of its own
        raw.insert_json5("mode", '"client"')
        raw.insert_json5("scouting/multicast/enabled", "false")
        raw.insert_json5("connect/endpoints", json.dumps([endpoint]))
        attacker = zenoh.open(raw)
        stop.wait(args.warmup_s)
        dead = [c.name for c in children if c.proc.poll() is not None]
        if dead:
            raise RuntimeError(f"ended during warm-up: {', '.join(dead)} (logs in {work})")
        phases = [("idle", None), ("big", lambda: big_flood(attacker, args.big_mb, args.big_count, args.flood_s)),
                  ("rate", lambda: rate_flood(attacker, args.rate, args.flood_s))]
        for phase, flood in phases:
            sampler.phase = phase
            sent = {"n": 0}
            t0 = time.monotonic()
            if flood is not None:
                th = threading.Thread(target=lambda: sent.__setitem__("n", flood()), daemon=True)
                th.start()
                measure_rates(monitor, children, phase, args.flood_s, stop)
                th.join(args.flood_s * 4 + 30)
            else:
                measure_rates(monitor, children, phase, args.idle_s, stop)
            result["phases"][phase] = {"seconds": round(time.monotonic() - t0, 2), "sent": sent["n"],
                                       "sent_per_s": round(sent["n"] / max(args.flood_s, 1e-9), 1) if flood else 0}
            if phase != "idle":
                sampler.phase = f"after-{phase}"
                stop.wait(1.0)
        health = health_counts(monitor)
        for c in children:
            rep = health.get(c.name, {})
            result["services"][c.name] = {
                "rss_mb": {k: round(v, 1) for k, v in c.rss.items()},
                "rate_hz": {k: round(v, 2) for k, v in c.rate.items()},
                "oversize": sum(rep.get("oversize", {}).values()) if rep else None,
                "alive": c.proc.poll() is None,
            }
    finally:
        sampler.stop_ev.set()
        for s in (attacker, monitor):
            if s is not None:
                s.close()
        stop_process_groups([c.proc for c in reversed(children)], timeout_s=10.0)
    judge(result)
    if result["ok"] and not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
        result["work"] = None
    return result


def judge(result: dict) -> None:
    verdicts = []
    for name, s in result["services"].items():
        idle = s["rss_mb"].get("idle")
        for phase in ("big", "rate"):
            peak = max(s["rss_mb"].get(phase, 0.0), s["rss_mb"].get(f"after-{phase}", 0.0))
            if idle is not None:
                s.setdefault("rss_growth_mb", {})[phase] = round(peak - idle, 1)
                if peak - idle > RSS_GOAL_MB:
                    verdicts.append(f"{name}: RSS +{peak - idle:.1f} MB under the {phase} flood")
            r0, r1 = s["rate_hz"].get("idle"), s["rate_hz"].get(phase)
            if r0 and r1 is not None:
                s.setdefault("rate_change", {})[phase] = round(r1 / r0 - 1.0, 3)
                if abs(r1 / r0 - 1.0) > RATE_GOAL:
                    verdicts.append(f"{name}: loop rate {r0:.1f} -> {r1:.1f} Hz under the {phase} flood")
        if not s["alive"]:
            verdicts.append(f"{name}: died")
    result["failures"] = verdicts
    result["ok"] = not verdicts


def table(result: dict) -> str:
    ph = result["phases"]
    lines = [f"router: {result.get('router')}; flood on {FLOOD_KEY}: big {ph['big']['sent']} samples in {ph['big']['seconds']} s; "
             f"rate {ph['rate']['sent']} samples ({ph['rate']['sent_per_s']:.0f}/s)",
             f"{'service':<13} {'RSS idle':>9} {'+big':>7} {'+rate':>7} {'Hz idle':>8} {'big':>7} {'rate':>7}  {'dropped>16KiB':>13}"]
    for name, s in result["services"].items():
        g = s.get("rss_growth_mb", {})
        r = s["rate_hz"]
        fmt = (lambda v: f"{v:.1f}" if v is not None else "-")
        lines.append(f"{name:<13} {fmt(s['rss_mb'].get('idle')):>9} {fmt(g.get('big')):>7} {fmt(g.get('rate')):>7} "
                     f"{fmt(r.get('idle')):>8} {fmt(r.get('big')):>7} {fmt(r.get('rate')):>7}  {str(s.get('oversize') if s.get('oversize') is not None else '-'):>13}")
    lines.append("goals: RSS within 20 MB of idle, loop rate within 10 %: " + ("met" if result["ok"] else "NOT met: " + "; ".join(result["failures"])))
    if result.get("work"):
        lines.append(f"logs: {result['work']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uwbf deploy flood", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper-sim")
    p.add_argument("--warmup-s", type=float, default=12.0)
    p.add_argument("--idle-s", type=float, default=6.0)
    p.add_argument("--flood-s", type=float, default=6.0)
    p.add_argument("--big-mb", type=float, default=10.0)
    p.add_argument("--big-count", type=int, default=30)
    p.add_argument("--rate", type=float, default=20000.0)
    p.add_argument("--router", choices=["drone", "default", "plain"], default="drone",
                   help="drone: the shipped drone router's bounds (default); default: the runtime's embedded router "
                        "config; plain: Zenoh's own defaults (for comparison)")
    p.add_argument("--no-viewer", dest="viewer", action="store_false")
    p.add_argument("--json", action="store_true")
    p.add_argument("--keep", action="store_true", help="keep the logs and recordings (kept anyway when a goal is missed)")
    args = p.parse_args(argv)
    for name, v, lo, hi in (("--warmup-s", args.warmup_s, 1, 120), ("--idle-s", args.idle_s, 1, 60), ("--flood-s", args.flood_s, 1, 60),
                            ("--big-mb", args.big_mb, 0.1, 64), ("--big-count", args.big_count, 1, 200), ("--rate", args.rate, 1, 100000)):
        if not lo <= v <= hi:
            print(f"uwbf deploy flood: {name} between {lo} and {hi} (floods stay bounded)", file=sys.stderr)
            return 2
    try:
        result = run(args)
    except RuntimeError as exc:
        print(f"uwbf deploy flood: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(result) if args.json else table(result))
    return 0 if result["ok"] else 1
