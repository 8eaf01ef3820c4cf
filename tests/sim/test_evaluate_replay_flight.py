"""`uwbf replay-flight` on the paper's two real flights: the raw method's numbers, the tracker, stale rows, JSON,
and the other-flight calibration (sim/evaluate/flight_fit.py): its fit, its selection and the rule that it never
sees the reported flight."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import DATASETS, REPO, uwbf_cmd
from sim.evaluate import flight as fl
from sim.evaluate import flight_fit as ff
from sim.evaluate import replay_flight as rf

FLIGHTS = DATASETS / "paper-flights"
A = FLIGHTS / "2024-05-27T16-30-37"
B = FLIGHTS / "2024-05-27T17-13-45"
PAPER = {A.name: (0.40, 0.87, 0.28), B.name: (0.52, 0.79, 0.26)}  # max |x|, max |y|, 2-D RMS (datasets/README.md)

pytestmark = pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")


@pytest.fixture(scope="module")
def flights():
    return {A.name: fl.load_flight(A), B.name: fl.load_flight(B)}


@pytest.mark.parametrize("name", [A.name, B.name])
def test_paper_raw_method_reproduced(flights, name):
    m = rf.error_metrics(rf.paper_raw_estimate(flights[name]), flights[name])
    mx, my, rms = PAPER[name]
    assert abs(m["max_x_m"] - mx) <= 0.02
    assert abs(m["max_y_m"] - my) <= 0.02
    assert abs(m["rms_m"] - rms) <= 0.02


def test_stale_rows_dropped():
    t = np.arange(6) * 0.1
    z = np.zeros((6, 3))
    f = fl.Flight("x", t, np.array([0.0, 1.5, 1.5, 1.6, 1.6, 1.6]), np.array([0.0, 3.0, 3.0, 3.0, 2.0, 2.0]), np.zeros(6), z, z, z)
    # row 0: start-up zero; row 2 repeats row 1 (range and angle); row 3 new range; row 5 repeats row 4
    assert fl.stale_rows(f).tolist() == [True, False, True, False, False, True]


def test_stale_rows_in_the_real_logs(flights):
    s = fl.stale_rows(flights[B.name])[fl.FIRST_ROW : fl.LAST_ROW]
    assert 50 < s.sum() < 200  # this flight has long runs of republished values


@pytest.fixture(scope="module")
def selections(flights):
    """The CLI's other-flight calibration for each reported flight: chosen and fitted on the OTHER flight only."""
    return {name: ff.select_flight_calibration(flights[other]) for name, other in ((A.name, B.name), (B.name, A.name))}


@pytest.mark.parametrize("name", [A.name, B.name])
def test_tracker_beats_raw_calibrated_from_other_flight(flights, selections, name):
    f = flights[name]
    model, params, best, _ = selections[name]
    raw = rf.error_metrics(rf.paper_raw_estimate(f), f)
    trk = rf.error_metrics(fl.run_tracker(f, params, model)["est"], f)
    # honest bound of what it reaches (goal 0.15 m not met: 0.191 / 0.173 m, see docs/beyond-the-paper.md)
    assert trk["rms_m"] <= 0.20
    assert trk["rms_m"] < raw["rms_m"] - 0.06
    assert trk["max_y_m"] < raw["max_y_m"]
    assert trk["rows"] == raw["rows"]


@pytest.mark.parametrize("name", [A.name, B.name])
def test_other_flight_bias_model_reduces_the_error_vs_no_calibration(flights, selections, name):
    f = flights[name]
    model, params, _, _ = selections[name]
    none = rf.error_metrics(fl.run_tracker(f, params, None)["est"], f)
    cal = rf.error_metrics(fl.run_tracker(f, params, model)["est"], f)
    assert cal["rms_m"] < none["rms_m"] - 0.04
    # the flights' AoA reads about 5.5 deg too low; the fitted constant says so
    assert math.radians(4.0) < model.coef_rad[0] < math.radians(7.0)


def test_selection_never_sees_the_reported_flight(flights, monkeypatch):
    seen = set()
    for fn in ("run_tracker", "true_measurements", "stale_rows", "setup_geometry"):
        orig = getattr(fl, fn)

        def spy(f, *a, _orig=orig, **k):
            seen.add(f.name)
            return _orig(f, *a, **k)

        monkeypatch.setattr(fl, fn, spy)
    ff.select_flight_calibration(flights[B.name], candidates=ff.CANDIDATES[:2])
    assert seen == {B.name}


def test_check_other_flight_refuses_the_same_logs(flights):
    a = flights[A.name]
    with pytest.raises(ValueError, match="another flight"):
        ff.check_other_flight(a, replace(a, name="renamed-copy"))
    with pytest.raises(ValueError, match="another flight"):
        ff.check_other_flight(a, a)
    ff.check_other_flight(a, flights[B.name])  # a different flight passes


def test_block_folds_hold_out_disjoint_blocks():
    folds = ff.block_folds(15, 1200, 2000, 2)
    assert [(ev.start, ev.stop) for _, ev in folds] == [(15, 608), (608, 1200)]
    for fit, ev in folds:
        assert not fit[ev].any()  # nothing fitted on the evaluated rows
        assert fit[15:1200].sum() == 1185 - (ev.stop - ev.start)
        assert not fit[:15].any() and not fit[1200:].any()


def _synthetic(n=600, seed=3):
    rng = np.random.default_rng(seed)
    ta = rng.uniform(-0.3, 0.3, n)
    tr = rng.uniform(1.3, 1.9, n)
    bias = 0.08 - 0.5 * (tr - ff.RANGE_REF_M)  # true - measured, rad: grows as the range shrinks
    ma = ta - bias + rng.normal(0, 0.01, n)
    mr = tr + 0.05 + rng.normal(0, 0.01, n)
    return ma, ta, mr, tr


def test_fit_aoa_bias_recovers_a_range_dependent_bias_despite_outliers():
    ma, ta, mr, tr = _synthetic()
    ma = ma.copy()
    ma[::25] += 0.6  # 4 % wild angles (a multipath flip)
    m = ff.fit_aoa_bias(ma, ta, mr, tr, aoa_degree=0, range_degree=1, ridge=0.0)
    assert m.range_bias_m == pytest.approx(0.05, abs=0.005)
    for r in (1.4, 1.5, 1.8):
        assert m.aoa_correction_rad(r, 0.0) == pytest.approx(0.08 - 0.5 * (r - 0.05 - ff.RANGE_REF_M), abs=0.01)
    const = ff.fit_aoa_bias(ma, ta, mr, tr)
    err = lambda mod: np.sqrt(np.mean((mod.aoa_correction_rad(mr, ma) - (ta - ma))[1::25] ** 2))  # noqa: E731
    assert err(m) < 0.5 * err(const)


def test_fit_aoa_bias_ridge_shrinks_slopes_and_support_clamps():
    ma, ta, mr, tr = _synthetic()
    free = ff.fit_aoa_bias(ma, ta, mr, tr, range_degree=1, ridge=0.0)
    stiff = ff.fit_aoa_bias(ma, ta, mr, tr, range_degree=1, ridge=1e4)
    assert abs(stiff.coef_rad[1]) < 0.05 * abs(free.coef_rad[1])
    # no extrapolation of the polynomial beyond the measured ranges
    assert free.aoa_correction_rad(10.0, 0.0) == pytest.approx(free.aoa_correction_rad(free.range_support_m[1], 0.0))
    r, a = free.correct(1.5, None)
    assert a is None and r == pytest.approx(1.5 - free.range_bias_m)
    assert free.correct(1.5, math.radians(80.0))[1] is None
    assert free.correct(1.5, float("nan"))[1] is None


def test_fit_aoa_bias_bad_input_errors():
    ma, ta, mr, tr = _synthetic()
    with pytest.raises(ValueError, match="differ in length"):
        ff.fit_aoa_bias(ma[:-1], ta, mr, tr)
    with pytest.raises(ValueError, match="usable samples"):
        ff.fit_aoa_bias(ma[:10], ta[:10], mr[:10], tr[:10])
    with pytest.raises(ValueError, match="usable samples"):
        ff.fit_aoa_bias(np.full(len(ma), np.nan), ta, mr, tr)
    with pytest.raises(ValueError, match="degrees"):
        ff.fit_aoa_bias(ma, ta, mr, tr, aoa_degree=5)
    with pytest.raises(ValueError, match="ridge"):
        ff.fit_aoa_bias(ma, ta, mr, tr, ridge=-1.0)


def test_calibrate_from_self_refused(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(A)), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "another flight" in p.stderr


def test_calibrate_from_a_copy_of_the_reported_flight_refused(tmp_path):
    copy = tmp_path / "renamed"
    shutil.copytree(A, copy)
    p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(copy)), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "another flight" in p.stderr


def test_json_output_and_figures(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(B), "--calibrate-from", str(A), "--json", "--out", str(tmp_path)),
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    for k in ("tracker", "paper_raw", "paper_raw_calibrated"):
        assert set(doc[k]) >= {"rms_m", "max_x_m", "max_y_m"}
        assert all(isinstance(doc[k][x], float) for x in ("rms_m", "max_x_m", "max_y_m"))
    assert abs(doc["paper_raw"]["rms_m"] - 0.26) <= 0.02
    assert doc["tracker"]["rms_m"] < doc["paper_raw"]["rms_m"]
    assert doc["selection"]["fitted_on"] == A.name
    assert set(doc["selection"]) >= {"aoa_jitter", "aoa_jitter_gain", "aoa_jitter_offset_rad"}
    assert doc["tracker"]["rms_m"] < doc["variants"]["none"]["rms_m"]
    # B's 14 lost-truth rows: out of the metrics, kept in all_rows (one of them is the tracker's worst y over every row)
    assert doc["truth_glitch_rows"] == 14 and doc["tracker"]["rows"] == doc["all_rows"]["tracker"]["rows"] - 14
    assert doc["all_rows"]["tracker"]["max_y_m"] > doc["tracker"]["max_y_m"] + 0.1
    pngs = sorted(x.name for x in tmp_path.glob("fig*.png"))
    assert len(pngs) == 6 and pngs[0].startswith("fig25")
    report = (tmp_path / "report.md").read_text()
    assert "| tracker | other-flight |" in report and "| paper raw | other-flight |" in report
    assert "left out of every metric below: 14" in report and "Over every row" in report
    assert doc["run_dir"] == str(tmp_path)
    # the goals judged against the CALIBRATED raw method (issue 16): the same constants the tracker gets
    assert doc["goals"]["worst_axis_m"]["limit"] == pytest.approx(rf.worst_axis(doc["paper_raw_calibrated"]))
    assert doc["goals"]["rms_vs_calibrated_raw"]["limit"] == pytest.approx(0.8 * doc["paper_raw_calibrated"]["rms_m"])


@pytest.mark.parametrize("name", [A.name, B.name])
def test_calibrated_raw_gets_the_trackers_constants(flights, selections, name):
    """The calibrated raw baseline is the raw method given the tracker's own calibration: most of the
    tracker's gain over the paper's script is those constants (issue 16), so they must be credited to it."""
    f = flights[name]
    model, _, _, _ = selections[name]
    raw = rf.error_metrics(rf.paper_raw_estimate(f), f)
    cal = rf.error_metrics(rf.paper_raw_calibrated_estimate(f, model), f)
    assert cal["rows"] >= raw["rows"] - 5
    assert cal["rms_m"] < raw["rms_m"] - 0.05
    assert cal["rms_m"] < 0.22


def test_figures_go_to_a_run_folder_by_default(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(B), "--json"),
                       cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    run = Path(json.loads(p.stdout)["run_dir"])
    run = run if run.is_absolute() else tmp_path / run
    assert run.parent == tmp_path / "runs" and run.name.startswith(f"replay-{A.name}")
    assert (run / "report.md").is_file() and len(list(run.glob("fig*.png"))) == 6
    q = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(B), "--json", "--no-figures"),
                       cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert q.returncode == 0 and json.loads(q.stdout)["run_dir"] is None


def test_missing_file_exits_2(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(tmp_path)), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "time_vec.csv" in p.stderr


def test_jitter_model_fitted_on_one_flight_lowers_the_others_aoa_error(flights):
    """The AoA jitter correction (issue 16): fitted on one flight's mocap, it lowers the OTHER flight's AoA error
    RMS (what is left after the fitting flight's constant offset); the averaged angle reads low while it jitters.
    Measured: 16-30-37 -> 17-13-45 5.85 -> 5.71 deg, 17-13-45 -> 16-30-37 6.93 -> 6.39 deg."""
    for fit_name, judge_name in ((A.name, B.name), (B.name, A.name)):
        fo, fj = flights[fit_name], flights[judge_name]
        rows = np.zeros(len(fo.t), dtype=bool)
        rows[fl.FIRST_ROW : fl.LAST_ROW] = True
        model = ff.fit_flight_calibration(fo, rows, ff.Candidate(0, 0, 1.0))
        gain, offset = ff.fit_jitter_model(fo, rows, model)
        assert gain > 3.0 and offset < 0.0
        _, avg = fl.true_measurements(fj, fl.setup_geometry(fj), 10)
        m = fl.stale_rows(fj) == 0
        m[: fl.FIRST_ROW + 20] = False
        m[fl.LAST_ROW :] = False
        left = avg - np.deg2rad(fj.aoa_deg) - model.coef_rad[0]
        corr = offset + gain * ff.jitter_series(fj)
        assert np.sqrt(np.mean((left - corr)[m] ** 2)) < np.sqrt(np.mean(left[m] ** 2)) - math.radians(0.1)


def test_jitter_series_is_what_the_tracker_computes(flights):
    f = flights[B.name]
    p = replace(rf.REPLAY_TUNED_PARAMS, aoa_jitter_gain=1e-9)
    g = fl.setup_geometry(f)
    tr = fl.TargetTracker(replace(p, tag_height_m=g.tag_height_m, ground_z_m=g.ground_below_takeoff_m))
    series = ff.jitter_series(f, p.aoa_jitter_window)
    stale = fl.stale_rows(f)
    for i in range(fl.FIRST_ROW, 400):
        if not stale[i]:
            tr.update(float(f.t[i]), float(f.range[i]) - 0.1, math.radians(float(f.aoa_deg[i])), f.pos_est[i], float(f.yaw[i]))
            assert tr.aoa_jitter_rad == pytest.approx(series[i], rel=1e-12, abs=1e-15)


def test_calibrated_raw_gets_the_same_jitter_correction(flights, selections):
    """With the jitter correction selected, the calibrated raw method gets it too (the filter is not credited with it)."""
    f = flights[A.name]
    model, params, best, _ = selections[A.name]
    assert best.jitter and params.aoa_jitter_gain != 0.0  # chosen by the cross-validation inside the other flight
    with_j = rf.paper_raw_calibrated_estimate(f, model, params.antenna_height_m, params)
    without = rf.paper_raw_calibrated_estimate(f, model, params.antenna_height_m)
    assert not np.allclose(with_j[fl.FIRST_ROW : fl.LAST_ROW], without[fl.FIRST_ROW : fl.LAST_ROW])
    r = rf.replay(A, model, params)
    assert r["paper_raw_calibrated"] == rf.error_metrics(with_j, f)


def test_aoa_bias_flags_reach_the_tracker_and_bad_values_exit_2(tmp_path):
    """--aoa-bias-sigma-deg / --aoa-bias-tau-s (the opt-in Gauss-Markov AoA bias state, issue 16): a bad value is
    refused naming the flag; a valid one changes the tracker's numbers (and not the raw methods')."""
    for flag, val in (("--aoa-bias-sigma-deg", "-1"), ("--aoa-bias-tau-s", "0"), ("--accel-psd", "nan"), ("--average-n", "0")):
        p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--no-figures", flag, val), cwd=REPO, capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and flag in p.stderr and "Traceback" not in p.stderr, p.stderr
    docs = []
    for extra in ((), ("--aoa-bias-sigma-deg", "5", "--aoa-bias-tau-s", "3")):
        p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(B), "--no-select", "--json", "--no-figures", *extra),
                           cwd=REPO, capture_output=True, text=True, timeout=180)
        assert p.returncode == 0, p.stderr
        docs.append(json.loads(p.stdout))
    assert docs[0]["paper_raw_calibrated"] == docs[1]["paper_raw_calibrated"]
    assert docs[0]["tracker"]["rms_m"] != docs[1]["tracker"]["rms_m"]


def test_flight_target_by_name_drives_the_other_flights_path():
    """paper-real-17-13-45 (the flight-path scenario): the robot path of the other flight, chosen by name."""
    from sim.scenarios import load_scenario
    from sim.targets.flight import FlightTarget

    rng = np.random.default_rng(0)
    sc = load_scenario("paper-real-17-13-45")
    a = FlightTarget.from_cfg({"kind": "flight"}, rng)
    b = FlightTarget.from_cfg(sc.target, rng)
    assert b.flight_dir.name == B.name and a.flight_dir.name == A.name
    with pytest.raises(ValueError, match="not both"):
        FlightTarget.from_cfg({"kind": "flight", "flight": B.name, "flight_dir": str(B)}, rng)
    with pytest.raises(ValueError, match="target.flight"):
        FlightTarget.from_cfg({"kind": "flight", "flight": "../x"}, rng)


def test_flight_path_drops_the_motion_capture_glitches():
    """17-13-45's mocap track jumps 0.4 m in 0.1 s (4 m/s) three times near t = 46-51 s; a simulated target
    that teleports is no ground robot (the uwbf tracker lost it and the drone flew off with its estimate)."""
    from sim.targets.flight import load_flight_path

    t, xy, _ = load_flight_path(B, max_speed_m_s=None)
    assert np.max(np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)) > 3.0
    for flight in (A, B):
        t, xy, dropped = load_flight_path(flight)
        assert np.max(np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)) <= 0.5
        assert dropped < 80 and t[-1] > 190.0
    t16, xy16, _ = load_flight_path(A)
    t0, xy0, _ = load_flight_path(A, max_speed_m_s=None)
    assert len(t16) == len(t0)  # the clean flight loses nothing


def test_truth_glitch_rows_are_the_mocap_losing_the_robots_tag(flights):
    """17-13-45 has 14 rows where the tag's mocap height jumps ~0.48 m (below the lab origin) and its x, y 0.3-0.5 m:
    the truth is wrong there, for every method alike; 16-30-37 has none. The logger's start-up rows are not flagged."""
    b = fl.truth_glitch_rows(flights[B.name])
    assert np.flatnonzero(b).tolist() == [479, 480, 481, 482, *range(528, 538)]
    assert not fl.truth_glitch_rows(flights[A.name]).any()
    spread = fl.truth_glitch_rows(flights[B.name], spread_rows=9)
    assert spread[479:492].all() and not spread[492] and spread[528:547].all() and not spread[547]


def test_error_metrics_leave_out_the_truth_glitches_unless_told(flights):
    f = flights[B.name]
    est = f.target[:, :2].copy()  # a perfect estimate of the (glitchy) truth, then one glitch row's truth "fixed"
    est[480] = f.target[478, :2]
    good = rf.error_metrics(est, f)
    every = rf.error_metrics(est, f, drop_truth_glitches=False)
    assert good["rows"] == every["rows"] - 14 and good["rms_m"] == 0.0
    assert every["max_y_m"] > 0.3
