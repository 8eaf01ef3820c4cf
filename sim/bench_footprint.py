"""`uwbf bench footprint`: CPU (% of one core) and memory (RSS) of the drone's set of processes at 1x, and of the viewer.

Starts, on a private loopback endpoint and the way `uwbf sim --devices` does: `uwbf router`, `uwbf sim-world
--devices` (the simulated physics feeding an emulated Qorvo UART on a pty and an emulated PX4 over MAVLink/UDP;
not part of the drone's set), `uwbf uwb-driver` on that pty, `uwbf px4-gateway` on that MAVLink link,
`uwbf follower --auto-start` (so it takes off and follows: the set under its real load) and `uwbf viewer`
recording into a temporary .rrd. After the follower follows (or a warm-up), each process's CPU time and RSS are
read from /proc over ``--duration`` s; the table and the sums are printed against the goals: the drone's set
(router, uwb-driver, px4-gateway, follower) <= 10 % of one core and <= 300 MB RSS together, viewer <= 5 %.

``--busy-core`` holds one core busy (a spinning `python -c 'while 1: pass'`) during the run, killed after.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from services.runtime.ports import free_port, free_udp_port, wait_port
from services.runtime.procs import stop_process_groups

DRONE_SET = ("router", "uwb-driver", "px4-gateway", "follower")
GOALS = {"drone_cpu_pct": 10.0, "drone_rss_mb": 300.0, "viewer_cpu_pct": 5.0}
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process (all its threads), s; None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) ": state is fields[0]
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def proc_rss_mb(pid: int) -> float | None:
    """Resident set size, MB (10^6 bytes); None when the process is gone."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * _PAGE / 1e6
    except (OSError, IndexError, ValueError):
        return None


def proc_pss_mb(pid: int) -> float | None:
    """Proportional set size (shared pages split among their users), MB; None when unknown. Summing PSS over
    processes does not count the shared libraries (Python, zenoh, numpy) once per process as summing RSS does."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024 / 1e6
    except (OSError, IndexError, ValueError):
        return None
    return None


class ProcMeter:
    """CPU % of one core and RSS of named processes between ``start()`` and ``stop()``, sampled from /proc."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.5) -> None:
        self.pids = dict(pids)
        self.period_s = period_s
        self._cpu0: dict[str, float | None] = {}
        self._t0 = 0.0
        self.rss_max: dict[str, float] = {}
        self.rss_last: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _sample_rss(self) -> None:
        for name, pid in self.pids.items():
            r = proc_rss_mb(pid)
            if r is not None:
                self.rss_last[name] = r
                self.rss_max[name] = max(r, self.rss_max.get(name, 0.0))

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample_rss()

    def start(self) -> "ProcMeter":
        self._t0 = time.monotonic()
        self._cpu0 = {n: proc_cpu_s(p) for n, p in self.pids.items()}
        self._sample_rss()
        self._thread = threading.Thread(target=self._loop, name="proc-meter", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> dict[str, dict]:
        """{name: {cpu_pct, rss_mb (last), rss_max_mb, alive}} over the measured interval."""
        cpu1 = {n: proc_cpu_s(p) for n, p in self.pids.items()}
        wall = max(time.monotonic() - self._t0, 1e-9)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sample_rss()
        pss = {n: proc_pss_mb(p) for n, p in self.pids.items()}
        out = {}
        for n in self.pids:
            c0, c1 = self._cpu0.get(n), cpu1.get(n)
            out[n] = {
                "cpu_pct": None if c0 is None or c1 is None else round(100.0 * (c1 - c0) / wall, 2),
                "rss_mb": None if n not in self.rss_last else round(self.rss_last[n], 1),
                "rss_max_mb": None if n not in self.rss_max else round(self.rss_max[n], 1),
                "pss_mb": None if pss[n] is None else round(pss[n], 1),
                "alive": c1 is not None,
            }
        out["_wall_s"] = round(wall, 2)  # type: ignore[assignment]
        return out


@contextlib.contextmanager
def busy_core(enabled: bool = True):
    """One core held busy by a spinning Python process for the duration of the block (killed after)."""
    if not enabled:
        yield None
        return
    p = subprocess.Popen([sys.executable, "-c", "while 1: pass"], start_new_session=True)
    try:
        yield p
    finally:
        stop_process_groups([p], timeout_s=2.0)


def host_load() -> str:
    """The 1-minute load average and core count, for the report (the host is shared)."""
    try:
        la = os.getloadavg()[0]
    except OSError:
        return f"{os.cpu_count()} cores"
    return f"load average {la:.2f} on {os.cpu_count()} cores"


def _uwbf(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def _follower_mode(endpoint: str, timeout_s: float) -> str | None:
    """Waits until uav1's follower/status says follow (or timeout); returns the last mode seen."""
    from services.runtime.bus import Bus
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    session = open_session(CommonSettings(connect=[endpoint]))
    bus = Bus(session, "uav1")
    try:
        st = bus.latest("follower/status")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = st.msg
            if m is not None and m.mode == "follow":
                return "follow"
            time.sleep(0.1)
        m = st.msg
        return None if m is None else m.mode
    finally:
        bus.close()
        session.close()


def run(duration_s: float, viewer: bool, scenario: str, follow_timeout_s: float, log_dir: Path) -> dict:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", endpoint, "--log-level", "warning"]
    uwb_link = str(log_dir / "ttyUWB")
    mav_port, qtm_port = free_udp_port(), free_port()
    logs: list = []
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, argv: list[str]) -> None:
        f = open(log_dir / f"{name}.log", "w")
        logs.append(f)
        procs[name] = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                       env=dict(os.environ, PYTHONUNBUFFERED="1"))

    try:
        start("router", _uwbf("router", "--listen", endpoint, "--log-level", "warning"))
        if not wait_port(int(endpoint.rsplit(":", 1)[1]), 20.0):
            raise RuntimeError("the router did not come up")
        duration_world = duration_s + follow_timeout_s + 30.0
        start("sim-world", _uwbf("sim-world", *common, "--scenario", scenario, "--duration-s", f"{duration_world:g}", "--wait-follower-s", "60",
                                 "--devices", "--uwb-link", uwb_link, "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--qtm-port", str(qtm_port)))
        start("uwb-driver", _uwbf("uwb-driver", *common, "--port", uwb_link, "--firmware", "1.0"))
        start("px4-gateway", _uwbf("px4-gateway", *common, "--mavlink", f"udpin:127.0.0.1:{mav_port}"))
        start("follower", _uwbf("follower", *common, "--auto-start", "--config", "paper-sim"))
        if viewer:
            start("viewer", _uwbf("viewer", *common, "--save", str(log_dir / "recording.rrd")))
        mode = _follower_mode(endpoint, follow_timeout_s)
        dead = [n for n, p in procs.items() if p.poll() is not None]
        if dead:
            for f in logs:
                f.flush()
            tails = "; ".join(f"{n}: " + " | ".join((log_dir / f"{n}.log").read_text(errors="replace").strip().splitlines()[-3:]) for n in dead)
            raise RuntimeError(f"{', '.join(dead)} ended early ({tails})")
        load_before = host_load()
        meter = ProcMeter({n: p.pid for n, p in procs.items()}).start()
        time.sleep(duration_s)
        table = meter.stop()
        load_after = host_load()
        dead = [n for n, p in procs.items() if p.poll() is not None]
    finally:
        stop_process_groups(reversed(list(procs.values())))
        for f in logs:
            f.close()
    wall = table.pop("_wall_s")
    drone_cpu = sum(table[n]["cpu_pct"] or 0.0 for n in DRONE_SET)
    drone_rss = sum(table[n]["rss_max_mb"] or 0.0 for n in DRONE_SET)
    drone_pss = sum(table[n]["pss_mb"] or 0.0 for n in DRONE_SET)
    out = {
        "processes": table,
        "drone_set": list(DRONE_SET),
        "drone_cpu_pct": round(drone_cpu, 2),
        "drone_rss_mb": round(drone_rss, 1),  # the sum of the RSS maxima: shared libraries counted once per process
        "drone_pss_mb": round(drone_pss, 1),  # at the end, shared pages split among their users
        "viewer_cpu_pct": table["viewer"]["cpu_pct"] if "viewer" in table else None,
        "viewer_rss_mb": table["viewer"]["rss_max_mb"] if "viewer" in table else None,
        "goals": GOALS,
        "follower_mode": mode,
        "measured_s": wall,
        "ended_early": dead,
        "host": f"{load_before} before, {load_after} after",
    }
    out["drone_cpu_ok"] = drone_cpu <= GOALS["drone_cpu_pct"]
    out["drone_rss_ok"] = drone_rss <= GOALS["drone_rss_mb"]
    if out["viewer_cpu_pct"] is not None:
        out["viewer_cpu_ok"] = out["viewer_cpu_pct"] <= GOALS["viewer_cpu_pct"]
    return out


def _ok(flag: bool | None) -> str:
    return "-" if flag is None else ("ok" if flag else "OVER")


def print_table(r: dict) -> None:
    print(f"footprint at 1x over {r['measured_s']:.1f} s (follower {r['follower_mode'] or 'no status'}; {r['host']})")
    print(f"  {'process':<12} {'CPU % core':>10} {'RSS MB':>8} {'RSS max':>8} {'PSS MB':>7}  set")
    for name, row in r["processes"].items():
        cpu = "-" if row["cpu_pct"] is None else f"{row['cpu_pct']:.1f}"
        rss = "-" if row["rss_mb"] is None else f"{row['rss_mb']:.0f}"
        rmax = "-" if row["rss_max_mb"] is None else f"{row['rss_max_mb']:.0f}"
        pss = "-" if row.get("pss_mb") is None else f"{row['pss_mb']:.0f}"
        role = "drone" if name in DRONE_SET else ("viewer" if name == "viewer" else "simulation (not counted)")
        print(f"  {name:<12} {cpu:>10} {rss:>8} {rmax:>8} {pss:>7}  {role}")
    g = r["goals"]
    print(f"drone set ({', '.join(r['drone_set'])}): CPU {r['drone_cpu_pct']:.1f} % of one core (goal <= {g['drone_cpu_pct']:g}: {_ok(r['drone_cpu_ok'])}), "
          f"RSS {r['drone_rss_mb']:.0f} MB (goal <= {g['drone_rss_mb']:g}: {_ok(r['drone_rss_ok'])}; PSS {r['drone_pss_mb']:.0f} MB)")
    if r["viewer_cpu_pct"] is not None:
        print(f"viewer: CPU {r['viewer_cpu_pct']:.1f} % of one core (goal <= {g['viewer_cpu_pct']:g}: {_ok(r.get('viewer_cpu_ok'))}), RSS {r['viewer_rss_mb']:.0f} MB")
    if r["ended_early"]:
        print(f"warning: {', '.join(r['ended_early'])} ended during the measurement")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf bench footprint", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="measured interval, s (default 20)")
    ap.add_argument("--scenario", default="paper-sim", help="the scenario the simulated world plays (default paper-sim)")
    ap.add_argument("--no-viewer", action="store_true", help="do not start the viewer")
    ap.add_argument("--follow-timeout", type=float, default=60.0, help="wait this long for the follower to follow before measuring, s")
    ap.add_argument("--busy-core", action="store_true", help="hold one core busy during the run (a spinning Python process)")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args(list(argv or []))
    if not args.duration > 0 or not args.follow_timeout > 0:
        print("uwbf bench footprint: --duration and --follow-timeout must be > 0 s", file=sys.stderr)
        return 2
    from sim.scenarios import ScenarioError
    from sim.evaluate import resolve

    try:
        resolve(args.scenario)
    except (ScenarioError, ValueError, OSError) as exc:
        print(f"uwbf bench footprint: setting `scenario` (--scenario): {exc}", file=sys.stderr)
        return 2
    viewer = not args.no_viewer
    if viewer:
        from sim.launcher import viewer_available

        viewer = viewer_available()
        if not viewer:
            print("uwbf bench footprint: no viewer extra installed (pip install -e '.[viewer]'); measuring without it", file=sys.stderr)
    def on_term(_signum, _frame):
        raise KeyboardInterrupt  # SIGTERM too: the finally blocks stop every process this started

    signal.signal(signal.SIGTERM, on_term)
    try:
        with tempfile.TemporaryDirectory(prefix="uwbf-footprint-") as tmp, busy_core(args.busy_core):
            try:
                r = run(args.duration, viewer, args.scenario, args.follow_timeout, Path(tmp))
            except RuntimeError as exc:
                print(f"uwbf bench footprint: {exc}", file=sys.stderr)
                return 1
    except KeyboardInterrupt:
        print("uwbf bench footprint: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    r["busy_core"] = bool(args.busy_core)
    if args.json:
        print(json.dumps(r))
    else:
        print_table(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
