"""`uwbf sim --scenario paper-sim [--speed K] [--out DIR] [--viewer none|record|web] [--devices] [--vehicles N]`: the main job.

Every input (scenario, target kind, sensor, datasets, controller, preset, speed, vehicles, ports, run folder) is
checked before any process starts: a bad one is a one-line error and exit status 2.

Starts, as separate processes on a private free loopback endpoint: `uwbf router`, `uwbf sim-world` (bus
level: it publishes the drivers' keys itself) and `uwbf follower --auto-start --clock sim` (and `uwbf viewer`,
recording into the run folder, when it exists and --viewer is not none). The launcher subscribes to the bus
itself and records what the metrics need, shows progress on stderr (percent, ETA, follower mode, range and
localization error, process health: one updated line on a terminal, a plain line every 10 s otherwise), ends
with the scenario (SimClock running = false), stops every process (SIGTERM to each process group, SIGKILL
after 5 s; Ctrl-C too) and writes the same run folder as `uwbf evaluate` (metrics.json, report.md, PNGs), from
the recorded bus samples, so the metrics code is shared, and prints the paper's checks as a table. Child logs go
to <run folder>/logs/; the last lines of a child that failed are echoed. `--viewer web` serves the live view on
fixed ports (web 9090, stream 9876) and prints its link, ``?url=`` included, on stdout; it records too.

``--vehicles N`` (bus level, sim/fleet.py): one sim-world with uav1..uavN on one clock, one follower per vehicle
(``follower-uavK``, with the drone-to-drone guard ``--peers``), each vehicle judged on its own (run folder
``uavK/``), then ``fleet.json`` and a fleet report.md (a row per vehicle, the drone-to-drone minimum from truth),
the same table on stderr, and exit status 1 if a vehicle did not follow. One vehicle is exactly the run above.
"""

from __future__ import annotations

import argparse
import json
import math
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
from services.runtime.procs import start_child, stop_process_groups, uwbf_argv
from services.viewer.links import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT
from sim.evaluate.cli import OutDirError, check_out_dir
from sim.evaluate.terminal import progress_line, summary_table, tail
from sim.fleet import DEFAULT_SPACING_M, MAX_VEHICLES, TruthTrack, check_fleet_size, drone_separation, fleet_report_md, fleet_rows, fleet_table, vehicle_names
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
    """One started process, its own process group, its output in ``<log_dir>/<name>.log``."""

    def __init__(self, name: str, argv: list[str], log_dir: Path) -> None:
        self.name = name
        self.argv = argv
        self.log_path = log_dir / f"{name}.log"
        self.proc = start_child(argv, self.log_path)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM to its process group, then SIGKILL after ``timeout_s``; returns the exit status."""
        stop_process_groups([self.proc], timeout_s)
        return self.proc.poll()


def viewer_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("rerun") is not None
    except ImportError:
        return False


class _Parser(argparse.ArgumentParser):
    """argparse with a bad flag reported on one line (``uwbf sim: ...``, exit 2), as every other input error."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (uwbf sim --help lists the flags)\n")


def _vehicle_count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of vehicles (1 to {MAX_VEHICLES})") from None
    try:
        check_fleet_size(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{n} is not a number of vehicles from 1 to {MAX_VEHICLES}") from None
    return n


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uwbf sim", description="Run a scenario through real processes (router, sim-world, follower(s), viewer).")
    add_run_arguments(p)
    p.add_argument("--vehicles", type=_vehicle_count, default=1, metavar="N",
                   help=f"simulate N vehicles uav1..uavN (1-{MAX_VEHICLES}; bus level), each its own follower and target, on one clock (default 1)")
    p.add_argument("--vehicle-spacing-m", type=float, default=DEFAULT_SPACING_M, metavar="M",
                   help=f"with --vehicles N: each vehicle and its target start M metres east of the previous one (default {DEFAULT_SPACING_M:g})")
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


def peer_args() -> list[str]:
    """The follower's drone-to-drone separation guard (services/follower/peers.py: every other vehicle's
    vehicle/state, all in the fleet's one world NED frame), on for every follower of a fleet."""
    return ["--peers"]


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
    if args.vehicles > 1 and (args.devices or args.px4 is not None):
        raise UsageError("--vehicles N runs at bus level only (not with --devices or --px4)")
    if not (math.isfinite(args.vehicle_spacing_m) and 0.0 < args.vehicle_spacing_m <= 1000.0):
        raise UsageError(f"setting `vehicle_spacing_m` (--vehicle-spacing-m): {args.vehicle_spacing_m:g} is not a distance in (0, 1000] m")
    return sc, fcfg


class SimRun:
    """One `uwbf sim` run: its inputs, the processes it started, what it recorded, and how it ended."""

    def __init__(self, args: argparse.Namespace, sc: Scenario, fcfg, out: Path) -> None:
        self.args, self.sc, self.fcfg, self.out = args, sc, fcfg, out
        self.wall = bool(args.devices or args.px4 is not None)  # device level and an external PX4 run at 1x on the wall clock
        self.speed = 1.0 if self.wall else args.speed
        self.names = vehicle_names(args.vehicles) if args.vehicles > 1 else ["uav1"]
        self.log_dir = out / "logs"
        self.endpoint = args.attach or f"tcp/127.0.0.1:{free_port()}"
        self.common = ["--connect", self.endpoint]
        self.children: list[Child] = []
        self.failed: list[Child] = []
        self.stop = threading.Event()
        self.ended = threading.Event()
        self.interrupted: int | None = None
        self.session = None
        self.buses: list = []
        self.recs: dict[str, object] = {}  # vehicle -> TraceRecorder
        self.clock = {"t": 0.0, "running": True, "seen": False}
        self.offsets: list[float] = []  # device level: wall time of arrival - sim time of each clock sample
        self.frozen: dict | None = None  # --px4: the traces at the scenario's end
        self.px4_end: str | None = None
        self.token = None  # --attach: held while recording
        self.t_start = time.monotonic()
        self.t_start_wall = time.time()

    @property
    def fleet(self) -> bool:
        return len(self.names) > 1

    def start(self, name: str, argv: list[str]) -> Child:
        c = Child(name, uwbf_argv(*argv), self.log_dir)
        self.children.append(c)
        return c


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from sim.evaluate.run_folder import default_run_dir

    try:
        sc, fcfg = validate(args)
        if args.print_args:
            # what this launcher gives a service (docker compose runs the same follow from these)
            print(shlex.join(print_args(args, sc)))
            return 0
        out = Path(args.out) if args.out else default_run_dir(sc.name)
        check_out_dir(out)
    except (UsageError, OutDirError) as exc:
        print(f"uwbf sim: {exc}", file=sys.stderr)
        return 2
    if args.px4 is not None and args.speed != 1.0:
        print("uwbf sim: --px4 runs at 1x on the wall clock (PX4 runs in real time); ignoring --speed", file=sys.stderr)
    if args.devices and args.speed != 1.0:
        print("uwbf sim: --devices runs at 1x on the wall clock (real drivers read real ports); ignoring --speed", file=sys.stderr)
    run = SimRun(args, sc, fcfg, out)
    run.log_dir.mkdir(parents=True, exist_ok=True)
    scen_path = out / "scenario.toml"
    scen_path.write_text(scenario_toml(sc))

    def on_signal(signum, _frame):
        run.interrupted = signum
        run.stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not args.attach and not start_router(run):
            return 1
        record(run)
        if args.viewer != "none" and viewer_available() and not args.attach:
            start_viewer(run)
        start_services(run, scen_path)
        supervise(run)
    finally:
        stop_all(run)
        for s, h in old.items():
            signal.signal(s, h)
    if not run.recs:
        return 1
    return judge(run)


def print_args(args: argparse.Namespace, sc: Scenario) -> list[str]:
    """The arguments this launcher gives the follower or sim-world (after --connect) for this scenario."""
    if args.print_args == "follower":
        return follower_args(sc) + (peer_args() if args.vehicles > 1 else [])
    return world_service_args(args.scenario, args.speed, sc.duration_s) + fleet_world_args(args)


def fleet_world_args(args: argparse.Namespace) -> list[str]:
    """sim-world's fleet arguments (none for one vehicle: its command line is today's)."""
    if args.vehicles == 1:
        return []
    return ["--vehicles", str(args.vehicles), "--vehicle-spacing-m", f"{args.vehicle_spacing_m:g}"]


def start_router(run: SimRun) -> bool:
    router = run.start("router", ["router", "--listen", run.endpoint])
    if wait_port(int(run.endpoint.rsplit(":", 1)[1])):
        return True
    print(f"uwbf sim: the router did not come up (see {router.log_path})", file=sys.stderr)
    run.failed.append(router)
    return False


def record(run: SimRun) -> None:
    """Opens the launcher's own session: the sim clock (progress, the end) and every vehicle's samples."""
    from schemas import SimClock
    from schemas.keys import SIM_CLOCK
    from services.runtime import Bus, CommonSettings, open_session
    from sim.evaluate.traces import TraceRecorder

    run.session = open_session(CommonSettings(connect=[run.endpoint]))
    clock = run.clock

    def on_clock(r):
        clock["t"] = r.msg.stamp
        if r.msg.stamp > 0 and "t0_wall" not in clock:
            clock["t0_wall"] = time.monotonic() - r.msg.stamp / run.speed  # the pace (ETA) from the scenario's start
        clock["seen"] = True
        if run.wall and r.msg.stamp > 0:
            run.offsets.append(time.time() - r.msg.stamp)
        if not r.msg.running:
            clock["running"] = False
            run.ended.set()

    for i, name in enumerate(run.names):
        bus = Bus(run.session, name)
        run.buses.append(bus)
        if i == 0:
            bus.subscribe(SIM_CLOCK, on_clock, SimClock)
        rec = run.recs[name] = TraceRecorder()
        for topic in RECORDED:
            bus.subscribe(topic, (lambda rc, tp: (lambda r: rc.add(tp, r.msg)))(rec, topic))
    if run.args.attach:
        # held while recording: docker compose starts the world only once this is up (no lost take-off)
        from schemas.keys import alive_key

        run.token = run.session.liveliness().declare_token(alive_key("uav1", "launcher"))
        print(f"uwbf sim: attached to {run.endpoint}, recording; waiting for the scenario", file=sys.stderr, flush=True)


def start_viewer(run: SimRun) -> None:
    """`uwbf viewer` (every vehicle), recording into the run folder; with --viewer web, serving it live."""
    args = run.args
    # no --clock sim: the viewer reads each sample's own stamp, never the clock (the sim clock would only add
    # a 100 Hz subscription)
    v_args = ["viewer", *run.common] + ([] if run.wall else ["--max-speed", str(max(run.speed * 2.0, 20.0))])
    v_args += ["--save", str(run.out / "recording.rrd")]
    if args.viewer == "web":
        v_args += ["--serve-web", str(args.web_port), "--grpc-port", str(args.grpc_port)]
    run.start("viewer", v_args)
    if args.viewer == "web":
        from services.viewer.links import grpc_url, live_view_url

        if not wait_port(args.web_port, 30.0):
            print(f"uwbf sim: the web viewer did not come up on port {args.web_port}", file=sys.stderr)
        link = live_view_url("127.0.0.1", args.web_port, grpc_url("127.0.0.1", args.grpc_port))
        # stdout, where a user (or a script) finds it; with --json stdout carries only the summary
        print(f"live view: {link}", file=sys.stderr if args.json else sys.stdout, flush=True)
    else:
        time.sleep(0.5)  # let it subscribe before the world starts


def start_services(run: SimRun, scen_path: Path) -> None:
    """The follow's processes for the run's level: bus (follower(s) and sim-world), device level (emulators and
    the real drivers) or an external PX4; none when attached (docker compose runs them)."""
    args, sc, common = run.args, run.sc, run.common
    fol_args = ["follower", *common, *follower_args(sc)]
    world_args = ["sim-world", *common, *world_service_args(str(scen_path), run.speed)]
    if args.attach:
        return  # the services run elsewhere (docker compose): only record and judge
    if args.px4 is not None:
        # an external PX4 behind our gateway; the world simulates the target and the UWB from its state
        from sim.external import px4_children_args

        for name, a in px4_children_args(args, common, fol_args, world_args).items():
            run.start(name, a)
    elif args.devices:
        # device level: the world feeds emulators; the real drivers read them and publish; all on the wall clock
        fol_args.remove("--clock")
        fol_args.remove("sim")
        uwb_link = str(run.out / "ttyUWB")
        mav_port, qtm_port = free_udp_port(), free_port()
        world_args += ["--devices", "--uwb-link", uwb_link, "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--qtm-port", str(qtm_port)]
        run.start("sim-world", world_args)
        run.start("uwb-driver", ["uwb-driver", *common, "--port", uwb_link, "--firmware", "1.0", "--channel", str(int(sc.sensor.get("channel", 5)))])
        run.start("px4-gateway", ["px4-gateway", *common, "--mavlink", f"udpin:127.0.0.1:{mav_port}"])
        run.start("mocap-bridge", ["mocap-bridge", *common, "--qtm-host", "127.0.0.1", "--qtm-port", str(qtm_port), "--publish-vision", "--origin", "fixed"])
        run.start("follower", fol_args)
    elif run.fleet:
        for name in run.names:
            run.start(f"follower-{name}", ["follower", *common, "--vehicle", name, *follower_args(sc), *peer_args()])
        run.start("sim-world", world_args + fleet_world_args(args))
    else:
        run.start("follower", fol_args)
        run.start("sim-world", world_args)


def supervise(run: SimRun) -> None:
    """Until the scenario ends (or Ctrl-C, a child that died, the wall-time limit): progress on stderr."""
    args, sc = run.args, run.sc
    tty = sys.stderr.isatty()
    # attached: the other containers may still be starting, and the world waits for the follower(s)
    wall_limit = (300.0 if args.attach else 90.0) + 3.0 * sc.duration_s / run.speed * max(1, len(run.names) // 2)
    last_print = 0.0
    period = 0.5 if tty else 10.0  # a terminal gets one updated line; a log file a line every 10 s
    while not run.stop.is_set() and not run.ended.is_set():
        if time.monotonic() - run.t_start > wall_limit:
            print(f"\nuwbf sim: no end of scenario after {wall_limit:.0f} s of wall time; stopping", file=sys.stderr)
            break
        dead = [c for c in run.children if not c.alive()]
        if dead:
            if run.ended.wait(0.5):
                break
            run.failed.extend(dead)
            names = ", ".join(f"{c.name} (exit {c.proc.returncode}, log {c.log_path})" for c in dead)
            print(f"\nuwbf sim: {names} ended early; stopping", file=sys.stderr)
            break
        if not args.quiet and time.monotonic() - last_print >= period:
            last_print = time.monotonic()
            line = "[uwbf sim] " + progress_line(run.clock["t"], sc.duration_s, last_print - run.clock.get("t0_wall", last_print),
                                                 *_live_fleet(run.recs), {c.name: c.alive() for c in run.children})
            sys.stderr.write(("\r" + line + "\x1b[K") if tty else (line + "\n"))
            sys.stderr.flush()
        run.stop.wait(0.1)
    if not args.quiet and tty:
        sys.stderr.write("\n")
    if args.px4 is not None and run.ended.is_set():
        rec = run.recs[run.names[0]]
        run.frozen = {run.names[0]: rec.traces()}  # the scenario's samples; the landing that follows is not judged
        if not args.px4_no_land:
            from sim.external import land_external

            run.px4_end = land_external(run.buses[0], rec, run.stop, log=lambda m: print(m, file=sys.stderr))


VIEWER_STOP_S = 20.0  # the viewer logs what it still has queued (up to its stop_log_s, 5 s) and flushes its recording
WORLD_END_S = 3.0  # a world that published the scenario's end exits by itself within this wall time


def stop_all(run: SimRun) -> None:
    """Lets a world that ended exit by itself, stops the other children (all at once; the viewer is given
    VIEWER_STOP_S to finish its recording), the router last; echoes the last lines of every child that failed."""
    own_router = bool(run.children) and not run.args.attach
    rest = run.children[1:] if own_router else run.children
    if run.ended.is_set():
        for c in rest:
            if c.name == "sim-world":
                try:
                    c.proc.wait(WORLD_END_S)
                except subprocess.TimeoutExpired:
                    pass
    stop_process_groups([c.proc for c in rest if c.name != "viewer"])
    for c in rest:
        if c.name == "viewer":
            c.stop(VIEWER_STOP_S)
    if run.session is not None:
        for bus in run.buses:
            try:
                bus.close()
            except Exception:
                pass
        run.session.close()
    if own_router:
        run.children[0].stop()
    for c in run.failed:
        lines = tail(c.log_path, 8)
        if lines:
            print(f"uwbf sim: last lines of {c.name} ({c.log_path}):", file=sys.stderr)
            for ln in lines:
                print(f"  | {ln}", file=sys.stderr)


def judge(run: SimRun) -> int:
    """The metrics of every vehicle from its recorded samples, the run folder, the table; the exit status."""
    from sim.evaluate import metric_spec, summarize
    from sim.evaluate.metrics import compute_metrics
    from sim.evaluate.run_folder import json_safe, write_run_folder

    args, sc, out = run.args, run.sc, run.out
    spec = metric_spec(sc, run.fcfg)
    level = "external PX4 " + args.px4 if args.px4 else "device" if args.devices else "bus"
    source = f"uwbf sim ({level} level, speed {run.speed:g}, real processes" + (f", {len(run.names)} vehicles)" if run.fleet else ")")
    children = {"children": {c.name: {"pid": c.proc.pid, "exit": c.proc.returncode} for c in run.children}}
    summaries: dict[str, dict] = {}
    metrics: dict[str, dict] = {}
    tracks = {}
    for name in run.names:
        traces = run.frozen[name] if run.frozen is not None else run.recs[name].traces()
        if run.wall and run.offsets:
            # the drivers stamp with the wall clock: put the samples on the scenario's timeline (the world's clock
            # samples arrive within a millisecond or so; the smallest offset is the least delayed one)
            traces = traces.shifted(min(run.offsets))
        m = compute_metrics(traces, spec)
        m["seed"] = sc.seed
        extra_px4 = {}
        if args.px4 is not None:
            from sim.external import px4_truth_metrics

            extra_px4 = px4_truth_metrics(args, traces, spec, run.t_start_wall, run.px4_end, run.log_dir / "sim-world.log")
        summary = summarize([m])
        summary["scenario"] = sc.name
        summary["controller"] = sc.controller
        summary["speed"] = run.speed
        summary["wall_s"] = round(time.monotonic() - run.t_start, 2)
        summary["sim_end_s"] = round(run.clock["t"], 3)
        summary["completed"] = bool(run.ended.is_set())
        summary["run_dir"] = str(out / name if run.fleet else out)
        if run.fleet:
            summary["vehicle"] = name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # matplotlib on a run with too little data: the report says so
            write_run_folder(out / name if run.fleet else out, sc.to_dict(), summary, [m], traces, spec, source=source,
                             figures=not args.no_figures, extra={**children, **extra_px4})
        summaries[name], metrics[name] = summary, m
        tracks[name] = TruthTrack(traces.tv_t, traces.tv_pos)
    first = summaries[run.names[0]]
    fleet_doc = None
    if run.fleet:
        fleet_doc = write_fleet(run, metrics, tracks, source, children)
    if not args.quiet:
        state = "completed" if run.ended.is_set() else "NOT completed"
        print(f"\n{sc.name}, controller {sc.controller}, seed {sc.seed}: {state} at t {run.clock['t']:.1f} of {sc.duration_s:g} s "
              f"in {first['wall_s']:.0f} s wall time" + (f"; {len(run.names)} vehicles" if run.fleet else
                                                          f"; mode sequence {' -> '.join(first.get('mode_sequence') or []) or '-'}"), file=sys.stderr)
        if run.fleet:
            print(fleet_table(fleet_doc["rows"], fleet_doc["separation"]), file=sys.stderr)
        else:
            print(summary_table(sc.name, first), file=sys.stderr)
    print(f"run folder: {out}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(json_safe(fleet_doc if run.fleet else first)) + "\n")
    if run.interrupted is not None:
        return 130
    if not run.ended.is_set():
        return 1
    return 0 if fleet_doc is None or all(r["followed"] for r in fleet_doc["rows"]) else 1


def write_fleet(run: SimRun, metrics: dict[str, dict], tracks: dict, source: str, children: dict) -> dict:
    """fleet.json and report.md of a fleet's run folder (each vehicle has its own folder beside them)."""
    from sim.evaluate.run_folder import json_safe

    rows = fleet_rows(metrics)
    sep = drone_separation(tracks)
    doc = {"source": source, "scenario": run.sc.name, "controller": run.sc.controller, "seed": run.sc.seed,
           "vehicles": run.names, "vehicle_spacing_m": run.args.vehicle_spacing_m, "speed": run.speed,
           "completed": bool(run.ended.is_set()), "sim_end_s": round(run.clock["t"], 3),
           "wall_s": round(time.monotonic() - run.t_start, 2), "run_dir": str(run.out),
           "followed": sum(r["followed"] for r in rows), "rows": rows, "separation": sep, **children}
    (run.out / "fleet.json").write_text(json.dumps(json_safe(doc), indent=2) + "\n")
    (run.out / "report.md").write_text(fleet_report_md(run.sc.name, rows, sep, source))
    return doc


def _live_fleet(recs: dict) -> tuple:
    """(mode, range error m, localization error m) for the progress line: one vehicle's, or over a fleet the
    modes that differ joined by "/" and the worst errors."""
    lives = [_live(r) for r in recs.values()]
    if len(lives) == 1:
        return lives[0]
    modes = sorted({m for m, _r, _l in lives if m is not None})
    ranges = [r for _m, r, _l in lives if r is not None]
    locs = [lc for _m, _r, lc in lives if lc is not None]
    return ("/".join(modes) or None, max(ranges, key=abs) if ranges else None, max(locs) if locs else None)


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
