"""`uwbf sim --scenario paper-sim [--speed K] [--out DIR] [--viewer none|record|web] [--devices]`: the main job.

Every input (scenario, target kind, sensor, datasets, controller, preset, speed, ports, run folder) is checked
before any process starts: a bad one is a one-line error and exit status 2.

Starts, as separate processes on a private free loopback endpoint: `uwbf router`, `uwbf sim-world` (bus
level: it publishes the drivers' keys itself) and `uwbf follower --auto-start --clock sim` (and `uwbf viewer`,
recording into the run folder, when it exists and --viewer is not none). The launcher subscribes to the bus
itself and records what the metrics need, shows progress on stderr (percent, ETA, follower mode, range and
localization error, process health: one updated line on a terminal, a plain line every 10 s otherwise), ends with the scenario (SimClock running = false), stops every process (SIGINT, then SIGTERM, then
SIGKILL; Ctrl-C too) and writes the same run folder as `uwbf evaluate` (metrics.json, report.md, PNGs), from
the recorded bus samples, so the metrics code is shared, and prints the paper's checks as a table. Child logs go
to <run folder>/logs/; the last lines of a child that failed are echoed. `--viewer web` serves the live view on
fixed ports (web 9090, stream 9876) and prints its link, ``?url=`` included, on stdout; it records too.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

from services.runtime.ports import free_port, free_udp_port, wait_port
from services.runtime.procs import stop_process_groups
from services.viewer.links import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT
from sim.evaluate.cli import OutDirError, check_out_dir
from sim.evaluate.terminal import progress_line, summary_table, tail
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
        """SIGTERM to its process group, then SIGKILL after ``timeout_s``; returns the exit status."""
        stop_process_groups([self.proc], timeout_s)
        self._log.close()
        return self.proc.poll()


def uwbf_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def viewer_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("rerun") is not None
    except ImportError:
        return False


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uwbf sim", description="Run a scenario through real processes (router, sim-world, follower, viewer).")
    add_run_arguments(p)
    p.add_argument("--speed", type=float, default=1.0, help="times faster than real time (bus level; default 1)")
    p.add_argument("--viewer", choices=("none", "record", "web"), default="record",
                   help="Rerun viewer: none, record into the run folder (default), or web: serve it live (and record)")
    p.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, help=f"--viewer web: the web viewer's port (default {DEFAULT_WEB_PORT})")
    p.add_argument("--grpc-port", type=int, default=DEFAULT_GRPC_PORT, help=f"--viewer web: the port of the stream the web viewer reads (default {DEFAULT_GRPC_PORT})")
    p.add_argument("--devices", action="store_true", help="device level: emulated Qorvo pty, MAVLink vehicle and QTM server with the real drivers (1x wall clock)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--attach", metavar="ENDPOINT", default=None,
                   help="start no process: record the follow that services behind this router run (docker compose), write the run folder when the scenario ends")
    p.add_argument("--print-args", choices=("follower", "sim-world"), default=None,
                   help="print the arguments this scenario gives that service (after --connect) and exit")
    from sim.external import add_px4_arguments

    add_px4_arguments(p)  # --px4 URL: an external PX4 instead of the simulated vehicle (sim/external.py)
    return p


def follower_args(sc: Scenario) -> list[str]:
    """The follower's arguments for scenario ``sc`` (preset, controller and the scenario's [follower] settings)."""
    out = ["--clock", "sim", "--auto-start", "--config", sc.config, "--controller", sc.controller]
    for k, v in sc.follower_overrides.items():
        out += ["--set", f"{k}={v}"]
    return out


def world_service_args(scenario: str, speed: float, duration_s: float | None = None) -> list[str]:
    """sim-world's arguments: the scenario (a name or the resolved file), speed, and the wait for the follower."""
    out = ["--scenario", scenario, "--speed", f"{speed:g}", "--wait-follower-s", "60" if duration_s is None else "120"]
    if duration_s is not None:
        out += ["--duration-s", f"{duration_s:g}"]
    return out


_ENDPOINT_FORM = re.compile(r"^[A-Za-z][A-Za-z0-9+_-]*/\S+$")


class UsageError(Exception):
    """A bad input of `uwbf sim`, found before any process starts (exit 2)."""


def _port_in_use(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return True
    return False


def validate(args: argparse.Namespace):
    """Every input checked before a process starts: the scenario, its target and sensor (datasets included),
    the controller and preset, speed, ports and the run folder. Returns (scenario, follower config)."""
    from services.follower.core import FollowerCore
    from sim.evaluate import resolve
    from sim.world import World, follower_config

    try:
        sc = resolve(args.scenario, controller=args.controller, config=args.config, sensor=args.sensor)
        if args.seed is not None:
            sc = sc.with_overrides(seed=args.seed)
        if args.duration is not None:
            if not args.duration > 0:
                raise UsageError("setting `duration` (--duration) must be > 0 s")
            sc = sc.with_overrides(duration_s=args.duration)
        fcfg = follower_config(sc)
        FollowerCore(fcfg, controller=sc.controller, auto_start=True)  # an unknown controller, a bad calibration
        World(sc, sc.seed, follower_cfg=fcfg)  # the target kind, the sensor model, the datasets they read
    except (ScenarioError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot read {exc.filename or 'a file'} the scenario needs: {exc.strerror or exc}") from None
    if not args.speed > 0:
        raise UsageError("setting `speed` (--speed) must be > 0")
    if args.viewer == "web":
        if not viewer_available():
            raise UsageError("--viewer web needs the viewer extra: pip install -e '.[viewer]'")
        for flag, port in (("--web-port", args.web_port), ("--grpc-port", args.grpc_port)):
            if not 1 <= port <= 65535:
                raise UsageError(f"setting `{flag[2:].replace('-', '_')}` ({flag}): {port} is not a port (1-65535)")
            if _port_in_use(port):
                raise UsageError(f"setting `{flag[2:].replace('-', '_')}` ({flag}): port {port} is in use (another viewer?); pick a free one")
        if args.web_port == args.grpc_port:
            raise UsageError("--web-port and --grpc-port cannot be the same port")
    from sim.external import check_px4_args

    if (why := check_px4_args(args)) is not None:
        raise UsageError(why)
    return sc, fcfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from sim.evaluate import metric_spec, summarize
    from sim.evaluate.run_folder import _clean, default_run_dir, write_run_folder

    try:
        sc, fcfg = validate(args)
        if args.print_args:
            # what this launcher gives a service (docker compose runs the same follow from these)
            extra = follower_args(sc) if args.print_args == "follower" else world_service_args(args.scenario, args.speed, sc.duration_s)
            print(shlex.join(extra))
            return 0
        if args.attach and not _ENDPOINT_FORM.match(args.attach):
            raise UsageError(f"setting `attach` (--attach): {args.attach!r} is not a Zenoh endpoint (e.g. tcp/router:7447)")
        out = Path(args.out) if args.out else default_run_dir(sc.name)
        check_out_dir(out)
    except (UsageError, OutDirError) as exc:
        print(f"uwbf sim: {exc}", file=sys.stderr)
        return 2
    wall = args.devices or args.px4 is not None  # device level and an external PX4 run at 1x on the wall clock
    speed = 1.0 if wall else args.speed
    if args.px4 is not None and args.speed != 1.0:
        print("uwbf sim: --px4 runs at 1x on the wall clock (PX4 runs in real time); ignoring --speed", file=sys.stderr)
    if args.devices and args.speed != 1.0:
        print("uwbf sim: --devices runs at 1x on the wall clock (real drivers read real ports); ignoring --speed", file=sys.stderr)
    log_dir = out / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.toml"
    scen_path.write_text(scenario_toml(sc))
    endpoint = args.attach or f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", endpoint]
    children: list[Child] = []
    stop = threading.Event()
    interrupted = {"sig": None}
    failed: list[Child] = []
    tty = sys.stderr.isatty()

    def on_signal(signum, _frame):
        interrupted["sig"] = signum
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = None
    rec = None
    frozen = None  # --px4: the traces at the scenario's end
    px4_end = None
    t_start = time.monotonic()
    t_start_wall = time.time()
    try:
        if not args.attach:
            children.append(Child("router", uwbf_argv("router", "--listen", endpoint), log_dir))
        if not args.attach and not wait_port(int(endpoint.rsplit(":", 1)[1])):
            print(f"uwbf sim: the router did not come up (see {children[0].log_path})", file=sys.stderr)
            failed.append(children[0])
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
            if r.msg.stamp > 0 and "t0_wall" not in clock:
                clock["t0_wall"] = time.monotonic() - r.msg.stamp / speed  # the pace (ETA) from the scenario's start
            clock["seen"] = True
            if wall and r.msg.stamp > 0:
                offsets.append(time.time() - r.msg.stamp)
            if not r.msg.running:
                clock["running"] = False
                ended.set()

        bus.subscribe(SIM_CLOCK, on_clock, SimClock)
        for topic in RECORDED:
            bus.subscribe(topic, (lambda tp: (lambda r: rec.add(tp, r.msg)))(topic))
        if args.attach:
            # held while recording: docker compose starts the world only once this is up (no lost take-off)
            from schemas.keys import alive_key

            token = session.liveliness().declare_token(alive_key("uav1", "launcher"))  # noqa: F841 (kept: dropping it undeclares)
            print(f"uwbf sim: attached to {endpoint}, recording; waiting for the scenario", file=sys.stderr, flush=True)
        if args.viewer != "none" and viewer_available() and not args.attach:
            v_args = ["viewer", *common] + ([] if wall else ["--clock", "sim", "--max-speed", str(max(speed * 2.0, 20.0))])
            v_args += ["--save", str(out / "recording.rrd")]
            if args.viewer == "web":
                v_args += ["--serve-web", str(args.web_port), "--grpc-port", str(args.grpc_port)]
            viewer = Child("viewer", uwbf_argv(*v_args), log_dir)
            children.append(viewer)
            if args.viewer == "web":
                from services.viewer.links import grpc_url, live_view_url

                if not wait_port(args.web_port, 30.0):
                    print(f"uwbf sim: the web viewer did not come up on port {args.web_port}", file=sys.stderr)
                link = live_view_url("127.0.0.1", args.web_port, grpc_url("127.0.0.1", args.grpc_port))
                # stdout, where a user (or a script) finds it; with --json stdout carries only the summary
                print(f"live view: {link}", file=sys.stderr if args.json else sys.stdout, flush=True)
            else:
                time.sleep(0.5)  # let it subscribe before the world starts
        fol_args = ["follower", *common, *follower_args(sc)]
        world_args = ["sim-world", *common, *world_service_args(str(scen_path), speed)]
        if args.attach:
            pass  # the services run elsewhere (docker compose): only record and judge
        elif args.px4 is not None:
            # an external PX4 behind our gateway; the world simulates the target and the UWB from its state
            from sim.external import px4_children_args

            for name, a in px4_children_args(args, common, fol_args, world_args).items():
                children.append(Child(name, uwbf_argv(*a), log_dir))
        elif args.devices:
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
        # attached: the other containers may still be starting, and the world waits for the follower
        wall_limit = (300.0 if args.attach else 90.0) + 3.0 * sc.duration_s / speed
        last_print = 0.0
        period = 0.5 if tty else 10.0  # a terminal gets one updated line; a log file a line every 10 s
        while not stop.is_set() and not ended.is_set():
            if time.monotonic() - t_start > wall_limit:
                print(f"\nuwbf sim: no end of scenario after {wall_limit:.0f} s of wall time; stopping", file=sys.stderr)
                break
            dead = [c for c in children if not c.alive()]
            if dead:
                if ended.wait(0.5):
                    break
                failed.extend(dead)
                names = ", ".join(f"{c.name} (exit {c.proc.returncode}, log {c.log_path})" for c in dead)
                print(f"\nuwbf sim: {names} ended early; stopping", file=sys.stderr)
                break
            if not args.quiet and time.monotonic() - last_print >= period:
                last_print = time.monotonic()
                line = "[uwbf sim] " + progress_line(clock["t"], sc.duration_s, last_print - clock.get("t0_wall", last_print), *_live(rec), {c.name: c.alive() for c in children})
                sys.stderr.write(("\r" + line + "\x1b[K") if tty else (line + "\n"))
                sys.stderr.flush()
            stop.wait(0.1)
        if not args.quiet and tty:
            sys.stderr.write("\n")
        if args.px4 is not None and ended.is_set():
            frozen = rec.traces()  # the scenario's samples; the landing that follows is not judged
            if not args.px4_no_land:
                from sim.external import land_external

                px4_end = land_external(bus, rec, stop, log=lambda m: print(m, file=sys.stderr))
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
        if children and not args.attach:
            children[0].stop()
        for s, h in old.items():
            signal.signal(s, h)
        for c in failed:
            lines = tail(c.log_path, 8)
            if lines:
                print(f"uwbf sim: last lines of {c.name} ({c.log_path}):", file=sys.stderr)
                for ln in lines:
                    print(f"  | {ln}", file=sys.stderr)
    if rec is None:
        return 1
    traces = frozen if frozen is not None else rec.traces()
    if wall and offsets:
        # the drivers stamp with the wall clock: put the samples on the scenario's timeline (the world's clock
        # samples arrive within a millisecond or so; the smallest offset is the least delayed one)
        traces = traces.shifted(min(offsets))
    spec = metric_spec(sc, fcfg)
    from sim.evaluate.metrics import compute_metrics

    m = compute_metrics(traces, spec)
    m["seed"] = sc.seed
    extra_px4 = {}
    if args.px4 is not None:
        from sim.external import px4_truth_metrics

        extra_px4 = px4_truth_metrics(args, traces, spec, t_start_wall, px4_end)
    summary = summarize([m])
    summary["scenario"] = sc.name
    summary["controller"] = sc.controller
    summary["speed"] = speed
    summary["wall_s"] = round(time.monotonic() - t_start, 2)
    summary["sim_end_s"] = round(clock["t"], 3)
    summary["completed"] = bool(ended.is_set())
    summary["run_dir"] = str(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # matplotlib on a run with too little data: the report says so
        write_run_folder(out, sc.to_dict(), summary, [m], traces, spec, source=f"uwbf sim ({'external PX4 ' + args.px4 if args.px4 else 'device' if args.devices else 'bus'} level, speed {speed:g}, real processes)",
                         figures=not args.no_figures, extra={"children": {c.name: {"pid": c.proc.pid, "exit": c.proc.returncode} for c in children}, **extra_px4})
    if not args.quiet:
        state = "completed" if ended.is_set() else "NOT completed"
        print(f"\n{sc.name}, controller {sc.controller}, seed {sc.seed}: {state} at t {clock['t']:.1f} of {sc.duration_s:g} s "
              f"in {summary['wall_s']:.0f} s wall time; mode sequence {' -> '.join(summary.get('mode_sequence') or []) or '-'}", file=sys.stderr)
        print(summary_table(sc.name, summary), file=sys.stderr)
    print(f"run folder: {out}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(_clean(summary)) + "\n")
    if interrupted["sig"] is not None:
        return 130
    return 0 if ended.is_set() else 1


def _live(rec) -> tuple:
    """(mode, range error m, localization error m) from the latest recorded samples."""
    st = rec.status[-1] if rec.status else None
    if st is None:
        return None, None, None
    loc = None
    tt = rec.truth_target[-1] if rec.truth_target else None
    if tt is not None and st.target_x_m is not None and st.target_y_m is not None:
        loc = math.hypot(st.target_x_m - tt.x_m, st.target_y_m - tt.y_m)
    return st.mode, st.range_error_m, loc
