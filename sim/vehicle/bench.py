"""A tiny benchmark of the vehicle model (called by ``uwbf bench``; not a test)."""

from __future__ import annotations

import time


def bench_steps_per_s(duration_s: float = 60.0, dt_s: float = 0.01, estimate: str = "mocap", repeats: int = 3) -> float:
    """Model steps per wall-clock second while flying: take-off, then 10 Hz velocity setpoints (vx, vy, z, yaw).

    ``duration_s`` is simulated time; the figure counts step() calls plus the 10 Hz setpoints and the 50 Hz
    state estimates a world would ask for. The best of ``repeats`` runs (the machine is shared).
    """
    return max(_one_run(duration_s, dt_s, estimate) for _ in range(max(1, repeats)))


def _one_run(duration_s: float, dt_s: float, estimate: str) -> float:
    import numpy as np

    from schemas import VehicleSetpoint
    from sim.vehicle.model import VehicleModel
    from sim.vehicle.params import VehicleParams

    veh = VehicleModel(VehicleParams(estimate=estimate), np.random.default_rng(1))
    n = int(round(duration_s / dt_s))
    sp_every = max(1, round(0.1 / dt_s))
    st_every = max(1, round(0.02 / dt_s))
    sps = [VehicleSetpoint(stamp=0.0, vx_m_s=0.5 * (k % 2), vy_m_s=0.0, z_m=-2.0, yaw_rad=0.3 * (k % 3)) for k in range(8)]
    veh.apply_setpoint(0.0, sps[0])
    t0 = time.perf_counter()
    for i in range(n):
        t = i * dt_s
        if i % sp_every == 0:
            veh.apply_setpoint(t, sps[(i // 300) % len(sps)])
            if i == 20:
                veh.command(t, "offboard")
                veh.command(t, "arm")
        if i % st_every == 0:
            veh.state_estimate(t)
        veh.step(t, dt_s)
    wall = time.perf_counter() - t0
    return n / wall if wall > 0 else float("inf")


def bench_summary(duration_s: float = 60.0) -> dict[str, float]:
    """Steps per second and microseconds per step for both estimate grades (for ``uwbf bench``)."""
    out: dict[str, float] = {}
    for grade in ("mocap", "gps"):
        sps = bench_steps_per_s(duration_s=duration_s, estimate=grade)
        out[f"vehicle_{grade}_steps_per_s"] = round(sps)
        out[f"vehicle_{grade}_us_per_step"] = round(1e6 / sps, 2)
    return out
