"""The px4-sitl heading-estimate terms (sim/vehicle/estimate.py, params gps_yaw_*): the heading walk's own
correlation time and the per-session in-flight offset (drawn per seed, approached from lift-off), both off in
the "gps" grade; and their fit (sim/vehicle/px4_sitl.py --fit-heading), which recovers known values and
reproduces PX4_SITL_VEHICLE from data/px4-sitl run-1..15."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from schemas import VehicleSetpoint
from services.geometry import wrap_pi
from sim.vehicle import VehicleModel, VehicleParams
from sim.vehicle.px4_sitl import (
    PX4_SITL_VEHICLE,
    fit_heading,
    fit_offset_tau,
    heading_trace,
    main,
    simulate_heading,
    stall_count,
    structure_function,
)

DT = 0.01
DATA = Path(__file__).resolve().parents[2] / "data" / "px4-sitl"


def _fly(params: VehicleParams, seed: int, air_s: float, ground_s: float = 2.0):
    """Arm in OFFBOARD and hold 2 m; returns (times s, heading error rad, lift-off time s) every 0.1 s."""
    veh = VehicleModel(params, np.random.default_rng(seed))
    sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0)
    t, out, t_up = 0.0, [], None
    n_total = int(round((ground_s + air_s) / DT))
    for n in range(n_total):
        t = n * DT
        if n % 10 == 0:
            veh.apply_setpoint(t, sp)
            e, tr = veh.state_estimate(t), veh.truth(t)
            out.append((t, wrap_pi(e.yaw_rad - tr.yaw_rad)))
            if t_up is None and tr.z_m < -0.1:
                t_up = t
        if n == int(round(ground_s / DT)):
            assert veh.command(t, "offboard").result == "accepted"
            assert veh.command(t, "arm").result == "accepted"
        veh.step(t, DT)
    a = np.array(out)
    return a[:, 0], a[:, 1], t_up


def _px4(**kw) -> VehicleParams:
    return VehicleParams.from_cfg({"estimate": "px4-sitl", "takeoff_stall_prob": 0.0, **kw})


def test_the_in_flight_heading_offset_is_drawn_per_seed_and_approached_from_lift_off():
    # no walk: the heading error is the offset alone, 0 on the ground, target * (1 - exp(-t / tau)) in the air
    p = _px4(gps_yaw_sigma_rad=0.0, gps_yaw_offset_mean_rad=0.05, gps_yaw_offset_sigma_rad=0.1, gps_yaw_offset_tau_s=4.0)
    finals = []
    for seed in range(12):
        t, err, t_up = _fly(p, seed, air_s=20.0)
        assert t_up is not None
        before = err[t < t_up - 0.5]  # (the phase is "air" a little before the truth is 0.1 m up)
        assert np.all(np.abs(before) < 0.01)  # on the ground: no offset yet (jitter 0.002 rad)
        target = float(np.mean(err[t > t_up + 16.0]))  # 4 tau in: 98 %
        k = np.searchsorted(t, t_up + 4.0)  # one tau: 63 %
        assert err[k] == pytest.approx(target * (1.0 - math.exp(-1.0)), abs=0.15 * abs(target) + 0.01)
        finals.append(target)
    finals = np.array(finals)
    assert np.std(finals) > 0.05  # one per seed, not one for all
    assert abs(np.mean(finals) - 0.05) < 3 * 0.1 / math.sqrt(12)
    # the same seed draws the same offset
    assert _fly(p, 3, air_s=20.0)[1][-1] == pytest.approx(_fly(p, 3, air_s=20.0)[1][-1], abs=1e-12)


def test_the_gps_grade_has_no_heading_offset_and_the_shared_walk_time():
    p = VehicleParams(estimate="gps")
    assert p.gps_yaw_offset_sigma_rad == 0.0 and p.gps_yaw_offset_mean_rad == 0.0 and p.gps_yaw_walk_tau_s == 0.0
    veh = VehicleModel(p, np.random.default_rng(1))
    assert veh._yaw_off_target is None
    # an explicit yaw walk time equal to the shared one flies the same estimate, sample for sample
    q = VehicleParams(estimate="gps", gps_yaw_walk_tau_s=p.gps_walk_tau_s)
    a, b = _fly(p, 5, air_s=8.0)[1], _fly(q, 5, air_s=8.0)[1]
    assert np.array_equal(a, b)


def _ground_errors(params: VehicleParams, seconds: float, seed: int = 2) -> np.ndarray:
    """x and heading estimate errors of a vehicle idle on the ground (the walk runs there too) at 20 Hz."""
    veh = VehicleModel(params, np.random.default_rng(seed))
    out = []
    for n in range(int(seconds * 20)):
        t = n * 0.05
        e, tr = veh.state_estimate(t), veh.truth(t)
        out.append((e.x_m - tr.x_m, wrap_pi(e.yaw_rad - tr.yaw_rad)))
    return np.array(out)


def _one_over_e_s(x: np.ndarray, dt: float) -> float:
    x = x - x.mean()
    ac = np.correlate(x, x, "full")[len(x) - 1:]
    return float(np.nonzero(ac / ac[0] < math.exp(-1.0))[0][0] * dt)


def test_the_heading_walk_has_its_own_correlation_time():
    p = _px4(gps_yaw_offset_sigma_rad=0.0, gps_yaw_offset_mean_rad=0.0)
    assert p.gps_yaw_walk_tau_s == PX4_SITL_VEHICLE["gps_yaw_walk_tau_s"] > 3 * p.gps_walk_tau_s
    e = _ground_errors(p, 1500.0)
    tau_x, tau_yaw = _one_over_e_s(e[:, 0], 0.05), _one_over_e_s(e[:, 1], 0.05)
    assert 2.0 < tau_x < 8.0  # the horizontal walk: 4.5 s
    assert 0.6 * p.gps_yaw_walk_tau_s < tau_yaw < 1.5 * p.gps_yaw_walk_tau_s
    assert float(np.std(e[:, 1])) == pytest.approx(p.gps_yaw_sigma_rad, rel=0.3)


def test_simulate_heading_is_the_models_yaw_walk():
    # the fit's vectorised process has the model's statistics (same std, same correlation time)
    p = _px4(gps_yaw_offset_sigma_rad=0.0, gps_yaw_offset_mean_rad=0.0)
    model = _ground_errors(p, 1500.0)[:, 1]
    # 8 simulated flights averaged: with a 24 s walk one 1500 s trace holds only ~60 correlation times, and its
    # 1/e time alone scatters 13-33 s
    sims = [tr["err"] for tr in simulate_heading(8, [1500.0], p.gps_yaw_sigma_rad, p.gps_yaw_walk_tau_s, 0.0, 0.0, 8.0, seed=3)]
    assert float(np.mean([np.std(x) for x in sims])) == pytest.approx(float(np.std(model)), rel=0.35)
    assert float(np.mean([_one_over_e_s(x, 0.05) for x in sims])) == pytest.approx(_one_over_e_s(model, 0.05), rel=0.5)


def test_the_heading_fit_recovers_known_values():
    truth = {"sigma_rad": math.radians(3.0), "walk_tau_s": 12.0, "offset_mean_rad": math.radians(2.0),
             "offset_sigma_rad": math.radians(4.0), "offset_tau_s": 6.0}
    traces = simulate_heading(60, [90.0], truth["sigma_rad"], truth["walk_tau_s"], truth["offset_mean_rad"],
                              truth["offset_sigma_rad"], truth["offset_tau_s"], seed=11)
    tau_o, offs = fit_offset_tau(traces)
    assert tau_o == pytest.approx(6.0, abs=2.5)
    assert len(offs) == 60
    fit = fit_heading(traces, n_sim=150, seed=5, walk_taus_s=[4.0, 8.0, 12.0, 16.0, 24.0, 40.0])
    assert fit["walk_tau_s"] in (8.0, 12.0, 16.0)
    assert fit["sigma_rad"] == pytest.approx(truth["sigma_rad"], rel=0.25)
    assert fit["offset_sigma_rad"] == pytest.approx(truth["offset_sigma_rad"], rel=0.3)
    assert fit["offset_mean_rad"] == pytest.approx(truth["offset_mean_rad"], abs=math.radians(1.5))
    # without an offset the fit finds (almost) none
    none = fit_heading(simulate_heading(60, [90.0], truth["sigma_rad"], 12.0, 0.0, 0.0, 6.0, seed=12), n_sim=150, seed=5,
                       walk_taus_s=[4.0, 8.0, 12.0, 16.0, 24.0, 40.0])
    assert none["offset_sigma_rad"] < math.radians(1.5)


def test_the_structure_function_ignores_a_constant_offset():
    t = np.arange(0.0, 90.0, 0.04)
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.standard_normal(len(t))) * 0.001
    a = structure_function([{"t": t, "err": walk, "t_down": 90.0}])
    b = structure_function([{"t": t, "err": walk + 0.3, "t_down": 90.0}])
    assert np.allclose(a, b) and a[0] < a[-1]


def test_stall_count(tmp_path):
    paths = []
    for i, s in enumerate((8.2, 16.8, 25.3, 11.0)):
        p = tmp_path / f"run-{i}_metrics.json"
        p.write_text(json.dumps({"summary": {"follow_start_s": {"mean": s}}}))
        paths.append(p)
    assert stall_count(paths) == (2, 4, [8.2, 16.8, 25.3, 11.0])


@pytest.mark.skipif(not (DATA / "run-21_estimate.csv").exists(), reason="no data/px4-sitl run-1..21")
def test_fit_heading_cli_reproduces_the_grade_values(capsys):
    # the heading values: fitted on run-10..21 (the build of the later runs; px4_sitl_grade.py says why)
    prefixes = [str(DATA / f"run-{n}") for n in range(10, 22)]
    tr = heading_trace(prefixes[2])  # run-12: the +8 deg offset run
    assert 80.0 < tr["t_down"] < 100.0 and math.degrees(float(np.mean(tr["err"][tr["t"] > 20.0]))) > 5.0
    assert main(["--fit-heading", *prefixes, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    h = out["heading"]
    for key, grade in (("sigma_rad", "gps_yaw_sigma_rad"), ("walk_tau_s", "gps_yaw_walk_tau_s"),
                       ("offset_mean_rad", "gps_yaw_offset_mean_rad"), ("offset_sigma_rad", "gps_yaw_offset_sigma_rad"),
                       ("offset_tau_s", "gps_yaw_offset_tau_s")):
        assert h[key] == pytest.approx(PX4_SITL_VEHICLE[grade], rel=0.01, abs=1e-4), key
    # the stall share: over all 21 traced runs and the 4 untraced take-offs, equally weighted, 14 of 25; the grade's
    # p is effective and larger (not every model stall delays the follow past 13 s: px4_sitl_grade.py)
    assert main(["--fit-heading", *[str(DATA / f"run-{n}") for n in range(1, 22)], "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stalls"]["traced"] == [12, 21]
    assert round(out["stalls"]["prob"], 2) == 0.56
    # the session-9 refit set p on this build's runs, run-10..27: 9 of 18 follows began after 13 s; the effective p
    # is larger than that share, and not so large that every take-off stalls
    assert stall_count([DATA / f"run-{n}_metrics.json" for n in range(10, 28)])[:2] == (9, 18)
    assert out["stalls"]["prob"] < PX4_SITL_VEHICLE["takeoff_stall_prob"] < 0.95


def test_fit_heading_cli_names_a_missing_run(capsys):
    assert main(["--fit-heading", "/nonexistent/run-1"]) == 2
    assert "--fit-heading" in capsys.readouterr().err
