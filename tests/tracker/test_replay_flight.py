"""`uwbf replay-flight` on the paper's two real flights: the raw method's numbers, the tracker, stale rows, JSON."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from conftest import DATASETS, REPO, uwbf_cmd
from sim.evaluate import replay_flight as rf

FLIGHTS = DATASETS / "paper-flights"
A = FLIGHTS / "2024-05-27T16-30-37"
B = FLIGHTS / "2024-05-27T17-13-45"
PAPER = {A.name: (0.40, 0.87, 0.28), B.name: (0.52, 0.79, 0.26)}  # max |x|, max |y|, 2-D RMS (datasets/README.md)

pytestmark = pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")


@pytest.fixture(scope="module")
def flights():
    return {A.name: rf.load_flight(A), B.name: rf.load_flight(B)}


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
    f = rf.Flight("x", t, np.array([0.0, 1.5, 1.5, 1.6, 1.6, 1.6]), np.array([0.0, 3.0, 3.0, 3.0, 2.0, 2.0]), np.zeros(6), z, z, z)
    # row 0: start-up zero; row 2 repeats row 1 (range and angle); row 3 new range; row 5 repeats row 4
    assert rf.stale_rows(f).tolist() == [True, False, True, False, False, True]


def test_stale_rows_in_the_real_logs(flights):
    s = rf.stale_rows(flights[B.name])[rf.FIRST_ROW : rf.LAST_ROW]
    assert 50 < s.sum() < 200  # this flight has long runs of republished values


@pytest.mark.parametrize("name,other", [(A.name, B.name), (B.name, A.name)])
def test_tracker_beats_raw_calibrated_from_other_flight(flights, name, other):
    f = flights[name]
    cal = rf.calibration_from_flight(flights[other])
    raw = rf.error_metrics(rf.paper_raw_estimate(f), f)
    trk = rf.error_metrics(rf.run_tracker(f, rf.DEFAULT_PARAMS, cal)["est"], f)
    # honest bound of what it reaches (goal 0.15 m not met: 0.21 / 0.18 m, see the report)
    assert trk["rms_m"] <= 0.22
    assert trk["rms_m"] < raw["rms_m"] - 0.06
    assert trk["max_y_m"] < raw["max_y_m"]
    assert trk["rows"] == raw["rows"]


def test_calibrate_from_self_refused(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(A), "--calibrate-from", str(A)), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "another flight" in p.stderr


def test_json_output_and_figures(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(B), "--calibrate-from", str(A), "--json", "--out", str(tmp_path)),
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    for k in ("tracker", "paper_raw"):
        assert set(doc[k]) >= {"rms_m", "max_x_m", "max_y_m"}
        assert all(isinstance(doc[k][x], float) for x in ("rms_m", "max_x_m", "max_y_m"))
    assert abs(doc["paper_raw"]["rms_m"] - 0.26) <= 0.02
    assert doc["tracker"]["rms_m"] < doc["paper_raw"]["rms_m"]
    pngs = sorted(x.name for x in tmp_path.glob("fig*.png"))
    assert len(pngs) == 6 and pngs[0].startswith("fig25")
    assert "| tracker | other-flight |" in (tmp_path / "report.md").read_text()


def test_missing_file_exits_2(tmp_path):
    p = subprocess.run(uwbf_cmd("replay-flight", str(tmp_path)), cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "time_vec.csv" in p.stderr
