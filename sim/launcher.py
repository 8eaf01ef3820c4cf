"""`uwbf sim --scenario paper-sim [--speed K] [--out DIR] [--viewer none|record|web] [--devices]`: the main job.

Starts, as separate processes on a private free loopback endpoint: `uwbf router`, `uwbf sim-world` (bus
level: it publishes the drivers' keys itself) and `uwbf follower --auto-start --clock sim` (and `uwbf viewer`,
recording into the run folder, when it exists and --viewer is not none). The launcher subscribes to the bus
itself and records what the metrics need, shows live progress on stderr (sim time, follower mode, range
error), ends with the scenario (SimClock running = false), stops every process (SIGINT, then SIGTERM, then
SIGKILL; Ctrl-C too) and writes the same run folder as `uwbf evaluate` (metrics.json, report.md, PNGs), from
the recorded bus samples, so the metrics code is shared. Child logs go to <run folder>/logs/.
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
from pathlib import Path

from services.runtime.ports import free_port, free_udp_port, wait_port
from sim.scenarios import Scenario, ScenarioError, add_run_arguments

RECORDED = ("follower/status", "truth/vehicle", "truth/target", "vehicle/state", "uwb/measurement", "vehicle/event", "vehicle/setpoint")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def scenario_toml(sc: Scenario) -> str:
    """The scenario as a TOML file (scalars and lists only, as the loader reads them)."""
    d = sc.to_dict()
    lines = []
    for k in ("name", "description", "duration_s", "seed"):
        lines.append(f"{k} = {_toml_value(d[k])}")
    for table in ("follower", "target", "sensor", "vehicle", "evaluate"):
        if d[table]:
            lines += ["", f"[{table}]"] + [f"{k} = {_toml_value(v)}" for k, v in d[table].items()]
    return "\n".join(lines) + "\n"


class Child:
    """One started process, its own process group, its output in a log file."""

    def __init__(self, name: str, argv: list[str], log_dir: Path, env: dict | None = None) -> None:
        self.name = name
        self.argv = argv
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w")
        e = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        self.proc = subprocess.Popen(argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=e, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit status."""
        for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        rc = self.proc.poll()
        self._log.close()
        return rc


def uwbf_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def viewer_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("services.viewer.service") is not None
    except ImportError:
        return False


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uwbf sim", description="Run a scenario through real processes (router, sim-world, follower, viewer).")
    add_run_arguments(p)
    p.add_argument("--speed", type=float, default=1.0, help="times faster than real time (bus level; default 1)")
    p.add_argument("--viewer", choices=("none", "record", "web"), default="record", help="Rerun viewer: none, record into the run folder (default), or serve it live")
    p.add_argument("--devices", action="store_true", help="device level: emulated Qorvo pty, MAVLink vehicle and QTM server with the real drivers (1x wall clock)")
    p.add_argument("--quiet", action="store_true", help="no live progress line")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from sim.evaluate import metric_spec, resolve, summarize
    from sim.evaluate.run_folder import _clean, default_run_dir, write_run_folder
    from sim.world import follower_config

    try:
        sc = resolve(args.scenario, controller=args.controller, config=args.config, sensor=args.sensor)
        if args.seed is not None:
            sc = sc.with_overrides(seed=args.seed)
        if args.duration is not None:
            sc = sc.with_overrides(duration_s=args.duration)
        fcfg = follower_config(sc)
    except (ScenarioError, ValueError) as exc:
        print(f"uwbf sim: {exc}", file=sys.stderr)
        return 2
    if not args.speed > 0:
        print("uwbf sim: setting `speed` (--speed) must be > 0", file=sys.stderr)
        return 2
    speed = 1.0 if args.devices else args.speed
    if args.devices and args.speed != 1.0:
        print("uwbf sim: --devices runs at 1x on the wall clock (real drivers read real ports); ignoring --speed", file=sys.stderr)
    out = Path(args.out) if args.out else default_run_dir(sc.name)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.toml"
    scen_path.write_text(scenario_toml(sc))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", endpoint]
    children: list[Child] = []
    stop = threading.Event()
    interrupted = {"sig": None}

    def on_signal(signum, _frame):
        interrupted["sig"] = signum
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    rec = None
    t_start = time.monotonic()
    try:
        children.append(Child("router", uwbf_argv("router", "--listen", endpoint), log_dir))
        if not wait_port(int(endpoint.rsplit(":", 1)[1])):
            print(f"uwbf sim: the router did not come up (see {children[0].log_path})", file=sys.stderr)
            return 1
        from schemas import SimClock
        from schemas.keys import SIM_CLOCK
        from services.runtime import Bus, CommonSettings, open_session
        from sim.evaluate.traces import TraceRecorder

        session = open_session(CommonSettings(connect=[endpoint]))
        bus = Bus(session, "uav1")
        rec = TraceRecorder()
        clock = {"t": 0.0, "running": True, "seen": False}
        offsets: list[float] = []  # device level: wall time of arrival - sim time of each clock sample
        ended = threading.Event()

        def on_clock(r):
            clock["t"] = r.msg.stamp
            clock["seen"] = True
            if args.devices and r.msg.stamp > 0:
                offsets.append(time.time() - r.msg.stamp)
            if not r.msg.running:
                clock["running"] = False
                ended.set()

        bus.subscribe(SIM_CLOCK, on_clock, SimClock)
        for topic in RECORDED:
            bus.subscribe(topic, (lambda tp: (lambda r: rec.add(tp, r.msg)))(topic))
        if args.viewer != "none" and viewer_available():
            v_args = ["viewer", *common] + ([] if args.devices else ["--clock", "sim"])
            if args.viewer == "record":
                v_args += ["--save", str(out / "recording.rrd")]
            else:
                web_port, grpc_port = free_port(), free_port()
                v_args += ["--serve-web", str(web_port), "--grpc-port", str(grpc_port)]
                print(f"uwbf sim: live view on http://127.0.0.1:{web_port}", file=sys.stderr)
            children.append(Child("viewer", uwbf_argv(*v_args), log_dir))
            time.sleep(0.5)  # let it subscribe before the world starts
        fol_args = ["follower", *common, "--clock", "sim", "--auto-start", "--config", sc.config, "--controller", sc.controller]
        for k, v in sc.follower_overrides.items():
            fol_args += ["--set", f"{k}={v}"]
        world_args = ["sim-world", *common, "--scenario", str(scen_path), "--speed", str(speed), "--wait-follower-s", "60"]
        if args.devices:
            # device level: the world feeds emulators; the real drivers read them and publish; all on the wall clock
            fol_args.remove("--clock")
            fol_args.remove("sim")
            uwb_link = str(out / "ttyUWB")
            mav_port, qtm_port = free_udp_port(), free_port()
            world_args += ["--devices", "--uwb-link", uwb_link, "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--qtm-port", str(qtm_port)]
            children.append(Child("sim-world", uwbf_argv(*world_args), log_dir))
            children.append(Child("uwb-driver", uwbf_argv("uwb-driver", *common, "--port", uwb_link, "--firmware", "1.0", "--channel", str(int(sc.sensor.get("channel", 5)))), log_dir))
            children.append(Child("px4-gateway", uwbf_argv("px4-gateway", *common, "--mavlink", f"udpin:127.0.0.1:{mav_port}"), log_dir))
            children.append(Child("mocap-bridge", uwbf_argv("mocap-bridge", *common, "--qtm-host", "127.0.0.1", "--qtm-port", str(qtm_port), "--publish-vision", "--origin", "fixed"), log_dir))
            children.append(Child("follower", uwbf_argv(*fol_args), log_dir))
        else:
            children.append(Child("follower", uwbf_argv(*fol_args), log_dir))
            children.append(Child("sim-world", uwbf_argv(*world_args), log_dir))
        wall_limit = 90.0 + 3.0 * sc.duration_s / speed
        last_print = 0.0
        while not stop.is_set() and not ended.is_set():
            if time.monotonic() - t_start > wall_limit:
                print(f"\nuwbf sim: no end of scenario after {wall_limit:.0f} s of wall time; stopping", file=sys.stderr)
                break
            dead = [c for c in children if not c.alive()]
            if dead:
                if ended.wait(0.5):
                    break
                names = ", ".join(f"{c.name} (exit {c.proc.returncode}, log {c.log_path})" for c in dead)
                print(f"\nuwbf sim: {names} ended early; stopping", file=sys.stderr)
                break
            if not args.quiet and time.monotonic() - last_print > 0.5:
                last_print = time.monotonic()
                st = rec.status[-1] if rec.status else None
                mode = st.mode if st else "-"
                rerr = f"{st.range_error_m:+.2f} m" if st is not None and st.range_error_m is not None else "-"
                sys.stderr.write(f"\r[uwbf sim] t {clock['t']:6.1f} / {sc.duration_s:.0f} s  mode {mode:<8} range err {rerr:<9}")
                sys.stderr.flush()
            stop.wait(0.1)
        if not args.quiet:
            sys.stderr.write("\n")
    finally:
        # stop the follower and the viewer first (the world ends by itself), the router last
        for c in reversed(children[1:]):
            c.stop()
        if session is not None:
            try:
                bus.close()
            except Exception:
                pass
            session.close()
        if children:
            children[0].stop()
        for s, h in old.items():
            signal.signal(s, h)
    if rec is None:
        return 1
    traces = rec.traces()
    if args.devices and offsets:
        # the drivers stamp with the wall clock: put the samples on the scenario's timeline (the world's clock
        # samples arrive within a millisecond or so; the smallest offset is the least delayed one)
        traces = traces.shifted(min(offsets))
    spec = metric_spec(sc, fcfg)
    from sim.evaluate.metrics import compute_metrics

    m = compute_metrics(traces, spec)
    m["seed"] = sc.seed
    summary = summarize([m])
    summary["scenario"] = sc.name
    summary["controller"] = sc.controller
    summary["speed"] = speed
    summary["wall_s"] = round(time.monotonic() - t_start, 2)
    summary["sim_end_s"] = round(clock["t"], 3)
    summary["completed"] = bool(ended.is_set())
    summary["run_dir"] = str(out)
    write_run_folder(out, sc.to_dict(), summary, [m], traces, spec, source=f"uwbf sim ({'device' if args.devices else 'bus'} level, speed {speed:g}, real processes)",
                     figures=not args.no_figures, extra={"children": {c.name: {"pid": c.proc.pid, "exit": c.proc.returncode} for c in children}})
    print(f"run folder: {out}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(_clean(summary)) + "\n")
    if interrupted["sig"] is not None:
        return 130
    return 0 if ended.is_set() else 1
