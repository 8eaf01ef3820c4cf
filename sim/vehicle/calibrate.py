"""Calibration of the vehicle model against the SIH tables: the comparison table, and the fit that set the defaults.

``python -m sim.vehicle.calibrate`` prints every figure of shared/reference/px4-sih-response.md beside the
model's (the session replayed through it, see sim/vehicle/sih.py). ``python -m sim.vehicle.calibrate --fit xy``
re-fits one group of parameters (xy, z, yaw, takeoff) by Nelder-Mead on the squared relative errors and prints
the result (about 100-300 replays of 0.1 s each); copy the values into VehicleParams' defaults.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace

from sim.vehicle.params import VehicleParams
from sim.vehicle.sih import Session, Trace, load_session, replay_session, step_metrics, takeoff_metrics, yaw_metrics

# (row, mark, signal, target, {figure: SIH value}) as in the reference tables (measured on PX4's estimate)
VELOCITY = [
    ("vx 0 -> 1 m/s", "vx_0_to_1", "vx", 1.0, {"dead_s": 0.28, "t63_s": 0.88, "peak_rate": 1.3, "overshoot_frac": 0.0, "after_6s": 0.86}),
    ("vx 1 -> 0", "vx_1_to_0", "vx", 0.0, {"dead_s": 0.26, "t63_s": 0.72, "peak_rate": 1.4, "overshoot_frac": 0.0, "after_6s": 0.10}),
    ("vx 0 -> 2 m/s", "vx_0_to_2", "vx", 2.0, {"dead_s": 0.28, "t63_s": 0.94, "peak_rate": 2.4, "overshoot_frac": 0.0, "after_6s": 1.70}),
    ("vy 0 -> 1 m/s", "vy_0_to_1", "vy", 1.0, {"dead_s": 0.25, "t63_s": 0.86, "peak_rate": 1.7, "overshoot_frac": 0.0, "after_6s": 0.84}),
    ("vx 0 -> 1 + yaw 90", "vx_0_to_1_yaw_0_to_90", "vx", 1.0,
     {"dead_s": 0.25, "t63_s": 0.74, "peak_rate": 1.5, "overshoot_frac": 0.15, "after_6s": 0.99}),
]
HEIGHT = [
    ("z -2 -> -3", "z_-2_to_-3", -3.0, {"dead_s": 0.34, "t63_s": 1.33, "t90_s": 2.57, "overshoot_frac": 0.05, "peak_rate": 0.89}),
    ("z -3 -> -2", "z_-3_to_-2", -2.0, {"dead_s": 0.34, "t63_s": 1.13, "overshoot_frac": 0.0, "peak_rate": 0.85}),
]
YAW = [
    ("yaw 0 -> 90", "yaw_0_to_90", 90.0,
     {"delay_s": 0.18, "t63_s": 0.72, "peak_rate_deg_s": 140.0, "overshoot_deg": 15.0, "settle_2deg_s": 3.0}),
    ("yaw 90 -> -90", "yaw_90_to_-90", -90.0,
     {"delay_s": 0.19, "t63_s": 1.06, "peak_rate_deg_s": 170.0, "overshoot_deg": 20.0, "settle_2deg_s": 3.4}),
]
TAKEOFF = {"detected_s": 1.9, "liftoff_s": 3.1, "peak_climb_m_s": 0.62, "peak_climb_at_s": 3.5, "within_0p1_s": 7.6, "overshoot_m": 0.10}

GROUPS = {
    "xy": ("xy_delay_s", "pitch_tau_s", "roll_tau_s", "drag_per_s", "yaw_coupling_s", "accel_gain"),
    "z": ("z_p_per_s", "z_setpoint_delay_s", "z_delay_s", "z_tau_up_s", "z_tau_down_s", "z_tau_end_climb_s"),
    "yaw": ("yaw_delay_s", "yaw_p_per_s", "yaw_rate_tau_s"),
    "takeoff": ("liftoff_after_arm_s", "takeoff_climb_m_s", "takeoff_climb_decay_m_s2", "takeoff_climb_end_m_s",
                "takeoff_z_p_per_s", "takeoff_overshoot_m"),
}


def comparison(trace: Trace, session: Session) -> list[tuple[str, str, float, float]]:
    """(row, figure, SIH value, model value) for every figure of every table."""
    rows: list[tuple[str, str, float, float]] = []
    for label, mark, sig, target, want in VELOCITY:
        m = step_metrics(trace.t, getattr(trace, sig), session.mark(mark), target)
        rows += [(label, k, v, m[k]) for k, v in want.items()]
    for label, mark, target, want in HEIGHT:
        m = step_metrics(trace.t, trace.z, session.mark(mark), target, rate=trace.vz)
        rows += [(label, k, v, m[k]) for k, v in want.items()]
    for label, mark, target, want in YAW:
        m = yaw_metrics(trace.t, trace.yaw, session.mark(mark), math.radians(target), 6.0)
        rows += [(label, k, v, m[k]) for k, v in want.items()]
    m = takeoff_metrics(trace, session.mark("arm_cmd"))
    rows += [("take-off", k, v, m[k]) for k, v in TAKEOFF.items()]
    return rows


def cost(rows: list[tuple[str, str, float, float]], group: str) -> float:
    """Sum of squared relative errors of the group's rows (absolute floor 0.05 for small figures)."""
    keep = {"xy": [r[0] for r in VELOCITY], "z": [r[0] for r in HEIGHT], "yaw": [r[0] for r in YAW], "takeoff": ["take-off"]}[group]
    e = 0.0
    for row, _k, want, got in rows:
        if row not in keep:
            continue
        if not math.isfinite(got):
            e += 4.0
            continue
        e += ((got - want) / max(abs(want), 0.05)) ** 2
    return e


def fit(group: str, params: VehicleParams | None = None, session: Session | None = None, max_evals: int = 200) -> dict[str, float]:
    """Nelder-Mead on one group's parameters, from the current values; returns {name: value}."""
    from scipy.optimize import minimize

    s = session or load_session()
    base = params or VehicleParams()
    names = GROUPS[group]
    x0 = [float(getattr(base, n)) for n in names]

    def f(x):
        if any(v <= 0 for v in x):
            return 1e9
        p = replace(base, **dict(zip(names, (float(v) for v in x))), px4=dict(base.px4))
        return cost(comparison(replay_session(p, s), s), group)

    r = minimize(f, x0, method="Nelder-Mead", options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-4})
    return {n: round(float(v), 4) for n, v in zip(names, r.x)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.vehicle.calibrate", description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", help="the px4-sih folder (default: shared/datasets/px4-sih)")
    ap.add_argument("--fit", choices=sorted(GROUPS), help="re-fit this parameter group")
    ap.add_argument("--max-evals", type=int, default=200)
    a = ap.parse_args(argv)
    try:
        s = load_session(a.dataset)
    except OSError as exc:
        print(f"cannot read the SIH session: {exc}", file=sys.stderr)
        return 2
    if a.fit:
        print(fit(a.fit, session=s, max_evals=a.max_evals))
        return 0
    print("| row | figure | SIH | model | diff |")
    print("| --- | --- | --- | --- | --- |")
    for row, k, want, got in comparison(replay_session(VehicleParams(), s), s):
        diff = f"{(got - want) / want:+.0%}" if want else f"{got - want:+.3f}"
        print(f"| {row} | {k} | {want:g} | {got:.3f} | {diff} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
