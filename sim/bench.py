"""`uwbf bench evaluate`: how many times faster than real time `uwbf evaluate` runs a scenario on one core and
with its seeds spread over ``--jobs`` processes (default auto: one per CPU), where the time of a world step
goes (us per 10 ms step, by part), and the per-step cost of the vehicle model and of the UWB sensor model.
A benchmark, not a test: it prints numbers.

    uwbf bench evaluate [--scenario paper-sim] [--controller C] [--config P] [--repeat 7] [--jobs auto] [--steps 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uwbf bench evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper-sim")
    p.add_argument("--controller", default=None, help="controller (overrides the scenario)")
    p.add_argument("--config", default=None, help="follower preset (overrides the scenario)")
    p.add_argument("--jobs", default="auto", metavar="N|auto", help="processes for the spread run (default auto: os.cpu_count())")
    p.add_argument("--busy-core", action="store_true", help="hold one core busy (a spinning process) while measuring")
    p.add_argument("--repeat", type=int, default=7, help="evaluate runs (seeds 1..N); median and best are reported")
    p.add_argument("--steps", type=int, default=20000, help="model steps timed per model")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(list(argv or []))
    from sim.evaluate import resolve
    from sim.evaluate.parallel import parse_jobs
    from sim.scenarios import ScenarioError
    from sim.world import follower_config

    try:
        jobs = parse_jobs(args.jobs)
        if args.repeat < 1:
            raise ValueError(f"setting `repeat` (--repeat) must be >= 1, got {args.repeat}")
        sc = resolve(args.scenario, controller=args.controller, config=args.config)
        follower_config(sc)
    except (ScenarioError, ValueError) as exc:
        print(f"uwbf bench evaluate: {exc}", file=sys.stderr)
        return 2
    from services.runtime.procs import busy_core, host_load

    load_before = host_load()
    with busy_core(args.busy_core):
        result = _measure(sc, args, jobs)
    result["host"] = f"{load_before} before, {host_load()} after"
    result["busy_core"] = args.busy_core
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"host: {result['host']}{', one core held busy' if args.busy_core else ''}")
    print(f"evaluate {sc.name} ({sc.controller}, {sc.config}), one core: {sc.duration_s:.0f} s of sim in {result['evaluate_wall_s']:.3f} s wall "
          f"(median of {args.repeat}) = {result['evaluate_speedup_x']:.0f}x real time (goal >= {GOAL_X}x per core); "
          f"CPU {result['evaluate_cpu_s']:.3f} s = {result['evaluate_cpu_speedup_x']:.0f}x (best run {result['best_cpu_speedup_x']:.0f}x)")
    print(f"--jobs {jobs}: {result['spread_seeds']} seeds in {result['spread_wall_s']:.3f} s wall = {result['spread_speedup_x']:.0f}x real time "
          f"(pool start-up included; {result['spread_speedup_per_job_x']:.0f}x per job; CPU per seed {result['spread_cpu_speedup_x']:.0f}x)")
    print("per 10 ms world step (us, fastest of 3 runs of seed 1; nested parts indented, counted in the part above):")
    for k, v in result["step_us"].items():
        print(f"  {k:<46} {v:7.2f}")
    print(f"vehicle model step (10 ms, flying, 10 Hz setpoints): {result['vehicle_step_us']:.1f} us; state_estimate: {result['vehicle_state_estimate_us']:.1f} us")
    print(f"UWB sensor ({result['sensor_model']}) measure: {result['sensor_measure_us']:.1f} us per block")
    return 0


def _measure(sc, args, jobs: int) -> dict:
    """The figures of main (see there), measured on the host as it is."""
    import numpy as np

    from sim.evaluate import run_scenario
    from sim.evaluate.parallel import run_seeds
    from sim.world import World, follower_config

    runs, cpus = [], []
    run_scenario(sc, 1, duration_s=5.0)  # warm-up: imports, caches
    for seed in range(1, args.repeat + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        run_scenario(sc, seed)
        runs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    wall = statistics.median(runs)
    speedup = sc.duration_s / wall
    cpu = statistics.median(cpus)  # CPU time: what the run costs, whatever else the host is doing
    best = min(cpus)  # the least disturbed run: the code's own cost on a shared host
    parts = step_breakdown(sc, 1)

    # the same seeds spread over `jobs` processes (the pool's start-up included: what `uwbf evaluate --jobs` costs)
    n_spread = max(args.repeat, 4 * jobs)  # enough seeds per worker that the start-up does not dominate
    t0 = time.perf_counter()
    spread_cpus = [cpu_s for _r, _wall_s, cpu_s in run_seeds(sc, list(range(1, n_spread + 1)), None, jobs)]
    spread_wall = time.perf_counter() - t0
    spread_x = n_spread * sc.duration_s / spread_wall

    # per-step costs, on the scenario's own models: the vehicle flying in offboard (take-off, then a velocity
    # setpoint stream at 10 Hz, as the follower sends), the sensor on a moving geometry
    from schemas import VehicleCommand, VehicleSetpoint

    w = World(sc, 1, follower_cfg=follower_config(sc))
    veh, sensor, tgt = w.vehicle, w.sensor, w.target
    hover = VehicleSetpoint(stamp=0.0, z_m=-2.0, yaw_rad=0.0)
    for k in range(800):
        if k % 10 == 0:
            w.apply_setpoint(hover)
        if k == 150:
            w.command(VehicleCommand(stamp=w.t, id=1, action="offboard"))
            w.command(VehicleCommand(stamp=w.t, id=2, action="arm"))
        w.step()
    if not veh.armed:
        print("warning: the benchmark vehicle did not arm; its step cost is the idle one", file=sys.stderr)
    n = args.steps
    sps = [VehicleSetpoint(stamp=0.0, vx_m_s=float(np.cos(k * 0.05)), vy_m_s=float(np.sin(k * 0.05)), z_m=-2.0, yaw_rad=float(k * 0.05 % 3)) for k in range(n // 10 + 1)]
    t = w.t
    t0 = time.perf_counter()
    for k in range(n):
        if k % 10 == 0:
            veh.apply_setpoint(t, sps[k // 10])
        veh.step(t, w.dt_s)
        t += w.dt_s
    veh_us = (time.perf_counter() - t0) / n * 1e6
    ant = np.array([0.0, 0.0, -2.0])
    q = (1.0, 0.0, 0.0, 0.0)
    t0 = time.perf_counter()
    for k in range(n):
        pos, _v, yaw = tgt.pose(k * 0.1)
        sensor.measure(k * 0.1, k + 1, ant, q, np.array([1.5, 0.1 * np.sin(k * 0.01), 0.0]), yaw)
    sens_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for k in range(n):
        veh.state_estimate(k * 0.01)
    est_us = (time.perf_counter() - t0) / n * 1e6
    result = {
        "scenario": sc.name,
        "sim_s": sc.duration_s,
        "evaluate_wall_s": round(wall, 4),
        "evaluate_speedup_x": round(speedup, 1),
        "evaluate_cpu_s": round(cpu, 4),
        "evaluate_cpu_speedup_x": round(sc.duration_s / cpu, 1),
        "vehicle_step_us": round(veh_us, 2),  # in the air, with a 10 Hz setpoint stream (apply_setpoint included)
        "vehicle_state_estimate_us": round(est_us, 2),
        "sensor_measure_us": round(sens_us, 2),
        "sensor_model": sensor.model,
        "best_cpu_speedup_x": round(sc.duration_s / best, 1),
        "jobs": jobs,
        "spread_seeds": n_spread,
        "spread_wall_s": round(spread_wall, 3),
        "spread_speedup_x": round(spread_x, 1),
        "spread_speedup_per_job_x": round(spread_x / jobs, 1),
        "spread_cpu_speedup_x": round(sc.duration_s / statistics.median(spread_cpus), 1),  # a worker's CPU time per seed
        "step_us": {k: round(v, 2) for k, v in parts.items()},
        "goal_speedup_x": GOAL_X,
    }
    return result


GOAL_X = 1000

# (label, "module:Class.method"): the parts of a lockstep step timed by step_breakdown; a label's leading
# spaces nest it in the part above (its time is included there)
_PARTS = [
    ("world step", "sim.world:World.step"),
    ("  vehicle dynamics (100 Hz)", "sim.vehicle.model:VehicleModel.step"),
    ("  vehicle state estimate (50 Hz)", "sim.vehicle.model:VehicleModel.state_estimate"),
    ("  vehicle truth (50 Hz)", "sim.vehicle.model:VehicleModel.truth"),
    ("  target truth (50 Hz)", "sim.world:World.target_truth"),
    ("  UWB sensor (10 Hz)", "sim.world:World.measure"),
    ("follower on_uwb (10 Hz)", "services.follower.core:FollowerCore.on_uwb"),
    ("  tracker update", "services.follower.tracker:TargetTracker.update"),
    ("follower on_vehicle_state (50 Hz)", "services.follower.core:FollowerCore.on_vehicle_state"),
    ("follower on_vehicle_event", "services.follower.core:FollowerCore.on_vehicle_event"),
    ("follower tick (10 Hz)", "services.follower.core:FollowerCore.tick"),
    ("setpoint to the vehicle", "sim.world:World.apply_setpoint"),
    ("metrics (once per run)", "sim.evaluate:compute_metrics"),
]


def step_breakdown(sc, seed: int, runs: int = 3) -> dict[str, float]:
    """us per world step of each part of ``run_scenario`` (the fastest of ``runs`` runs: the least disturbed on a
    shared host), timed by wrapping each part's method for the run (a wrapper costs ~0.2 us a call, counted in
    the part); "total" is the whole run, "rest" what the top-level parts leave (the loop, the trace recorder)."""
    import importlib

    import sim.evaluate as ev

    spent: dict[str, float] = {}
    saved = []
    for label, ref in _PARTS:
        mod_name, _, qual = ref.partition(":")
        owner = importlib.import_module(mod_name)
        cls_name, _, meth = qual.rpartition(".")
        if cls_name:
            owner = getattr(owner, cls_name)
        else:
            owner, meth = ev, qual  # a function run_scenario calls by its name in sim.evaluate
        fn = getattr(owner, meth)
        saved.append((owner, meth, fn))
        setattr(owner, meth, _timed(fn, label, spent))
    best: dict[str, float] | None = None
    try:
        for _ in range(runs):
            spent.clear()
            c0 = time.perf_counter()
            ev.run_scenario(sc, seed)
            total = time.perf_counter() - c0
            if best is None or total < best["total"]:
                best = dict(spent, total=total)
    finally:
        for owner, meth, fn in saved:
            setattr(owner, meth, fn)
    steps = round(sc.duration_s / 0.01)
    out = {label: best.get(label, 0.0) / steps * 1e6 for label, _ in _PARTS}
    out["total"] = best["total"] / steps * 1e6
    out["rest"] = out["total"] - sum(out[label] for label, _ in _PARTS if not label.startswith(" "))
    return out


def _timed(fn, label: str, spent: dict[str, float]):
    clock = time.perf_counter

    def timed(*a, **kw):
        c0 = clock()
        try:
            return fn(*a, **kw)
        finally:
            spent[label] = spent.get(label, 0.0) + (clock() - c0)

    return timed


if __name__ == "__main__":
    sys.exit(main())
