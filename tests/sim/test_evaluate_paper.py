"""`uwbf evaluate` reproduces the paper's simulation (Sec. VII.A) with the paper's controller, and is
deterministic per seed. The report's full run uses 20 seeds (`uwbf evaluate --scenario paper-sim --seeds 20`)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.evaluate import run_scenario, summarize
from sim.scenarios import load_scenario

SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def paper_runs():
    return [run_scenario("paper-sim", seed) for seed in SEEDS]


def test_paper_sim_reproduces_the_paper(paper_runs):
    s = summarize(paper_runs)
    assert s["loc_err_max_x_m"]["worst"] < 0.3  # "never greater than 0.3 m for both axes"
    assert s["loc_err_max_y_m"]["worst"] < 0.3
    assert s["aoa_within_15deg_frac_outside_turn"]["worst"] > 0.95  # within +-15 deg except at the sharp turn
    assert s["aoa_within_15deg_frac"]["worst"] < s["aoa_within_15deg_frac_outside_turn"]["worst"]  # the turn is outside
    assert s["min_separation_m"]["worst"] > 0.7
    assert s["hover_events"]["worst"] == 0 and s["land_events"]["worst"] == 0
    assert abs(s["range_err_mean_m"]["worst"]) < 0.1  # "on average the demanded following distance is achieved"
    assert s["height_err_rms_m"]["worst"] < 0.1  # "the flight height is well respected"
    assert s["modes_agree"] and s["mode_sequence"][-1] == "follow"
    assert s["mode_sequence"][:1] == ["idle"] or "takeoff" in s["mode_sequence"]
    # the run really followed the target over the whole walk (not a parked drone far away)
    tr = paper_runs[0].traces
    assert tr.tv_pos[:, 0].max() > 29.0 and tr.tv_pos[:, 1].min() < -3.5 and tr.tv_pos[:, 1].max() > 3.5


def test_high_noise_still_follows():
    runs = [run_scenario("paper-high-noise", seed) for seed in (1, 2)]
    s = summarize(runs)
    assert s["land_events"]["worst"] == 0
    assert s["min_separation_m"]["worst"] > 0.5
    assert s["range_err_rms_m"]["worst"] < 0.6
    # and it is noisier than the nominal run: the estimate's error grows with the sensor noise
    assert s["loc_err_rms_m"]["mean"] > 2 * 0.09


def test_deterministic_per_seed(paper_runs):
    again = run_scenario("paper-sim", SEEDS[0])
    a, b = paper_runs[0].metrics, again.metrics
    for k in ("loc_err_rms_m", "range_err_rms_m", "min_separation_m", "loc_err_max_x_m"):
        assert a[k] == b[k]
    assert (paper_runs[0].traces.uwb_range_m == again.traces.uwb_range_m).all()
    assert paper_runs[0].metrics["loc_err_rms_m"] != paper_runs[1].metrics["loc_err_rms_m"]  # seeds differ


def test_config_overrides_reach_the_follower():
    sc = load_scenario("paper-sim").with_overrides(duration_s=40.0)
    near = run_scenario(sc, 1, config_overrides={"following_distance_m": 2.5})
    assert near.spec.following_distance_m == 2.5
    assert near.metrics["range_err_rms_m"] < 0.5  # it held 2.5 m, judged against 2.5 m
    assert near.metrics["min_separation_m"] > 1.8


def test_cli_json_prints_one_object_and_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run(
        [sys.executable, "-m", "services.cli", "evaluate", "--scenario", "paper-sim", "--seeds", "2", "--duration", "40", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    doc = json.loads(lines[0])
    for k in ("loc_err_max_x_m", "loc_err_max_y_m", "loc_err_rms_m", "rel_err_rms_m", "range_err_rms_m", "range_err_max_m",
              "aoa_within_15deg_frac", "height_err_rms_m", "min_separation_m", "hover_events", "land_events"):
        assert set(doc[k]) == {"mean", "worst"}, k
    assert doc["seeds"] == [1, 2]
    assert (out / "metrics.json").is_file() and (out / "report.md").is_file() and (out / "fig19_aoa.png").is_file()


def test_cli_bad_scenario_exits_2():
    p = subprocess.run([sys.executable, "-m", "services.cli", "evaluate", "--scenario", "no-such", "--no-write"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "unknown scenario" in p.stderr and p.stdout == ""
    p = subprocess.run([sys.executable, "-m", "services.cli", "evaluate", "--set", "kp=-3", "--no-write"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "kp" in p.stderr
