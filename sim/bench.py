"""`uwbf bench evaluate`: how many times faster than real time `uwbf evaluate` runs a scenario, and the
per-step cost of the vehicle model and of the UWB sensor model. A benchmark, not a test: it prints numbers.

    uwbf bench evaluate [--scenario paper-sim] [--repeat 3] [--steps 20000] [--json]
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
    p.add_argument("--repeat", type=int, default=7, help="evaluate runs (seeds 1..N); median and best are reported")
    p.add_argument("--steps", type=int, default=20000, help="model steps timed per model")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(list(argv or []))
    import numpy as np

    from sim.evaluate import resolve, run_scenario
    from sim.world import World, follower_config

    sc = resolve(args.scenario)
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
        "goal_speedup_x": 500,
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"evaluate {sc.name}: {sc.duration_s:.0f} s of sim in {wall:.3f} s wall (median of {args.repeat}) = {speedup:.0f}x real time (goal >= 500x); "
              f"CPU {cpu:.3f} s = {sc.duration_s / cpu:.0f}x (best run {sc.duration_s / best:.0f}x)")
        print(f"vehicle model step ({w.dt_s * 1000:.0f} ms, flying, 10 Hz setpoints): {veh_us:.1f} us; state_estimate: {est_us:.1f} us")
        print(f"UWB sensor ({sensor.model}) measure: {sens_us:.1f} us per block")
    return 0


if __name__ == "__main__":
    sys.exit(main())
