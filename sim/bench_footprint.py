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
import subprocess
import sys
import time
from pathlib import Path

from services.commands import module_available
from services.runtime.ports import free_port, free_udp_port, wait_port
from services.runtime.procs import ProcMeter, host_load, run_measured, start_child, stop_process_groups, uwbf_argv

DRONE_SET = ("router", "uwb-driver", "px4-gateway", "follower")
GOALS = {"drone_cpu_pct": 10.0, "drone_rss_mb": 300.0, "viewer_cpu_pct": 5.0}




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
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, argv: list[str]) -> None:
        procs[name] = start_child(argv, log_dir / f"{name}.log")

    try:
        start("router", uwbf_argv("router", "--listen", endpoint, "--log-level", "warning"))
        if not wait_port(int(endpoint.rsplit(":", 1)[1]), 20.0):
            raise RuntimeError("the router did not come up")
        duration_world = duration_s + follow_timeout_s + 30.0
        start("sim-world", uwbf_argv("sim-world", *common, "--scenario", scenario, "--duration-s", f"{duration_world:g}", "--wait-follower-s", "60",
                                     "--devices", "--uwb-link", uwb_link, "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--qtm-port", str(qtm_port)))
        start("uwb-driver", uwbf_argv("uwb-driver", *common, "--port", uwb_link, "--firmware", "1.0"))
        start("px4-gateway", uwbf_argv("px4-gateway", *common, "--mavlink", f"udpin:127.0.0.1:{mav_port}"))
        start("follower", uwbf_argv("follower", *common, "--auto-start", "--config", "paper-sim"))
        if viewer:
            start("viewer", uwbf_argv("viewer", *common, "--save", str(log_dir / "recording.rrd")))
        mode = _follower_mode(endpoint, follow_timeout_s)
        dead = [n for n, p in procs.items() if p.poll() is not None]
        if dead:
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
    if viewer and not module_available("rerun"):
        viewer = False
        print("uwbf bench footprint: no viewer extra installed (pip install -e '.[viewer]'); measuring without it", file=sys.stderr)
    return run_measured("uwbf bench footprint", lambda tmp: run(args.duration, viewer, args.scenario, args.follow_timeout, tmp),
                        print_table, busy=args.busy_core, as_json=args.json)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
