"""sim/evaluate/replay_study.py: its online/oracle helpers on synthetic data, the corrected flight copy on the real
logs (stale rows kept), the study's oracle rows on one real direction, and its CLI's bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import DATASETS, REPO
from sim.evaluate import flight as fl
from sim.evaluate import replay_study as rs
from sim.evaluate.replay_flight import paper_raw_calibrated_estimate

FLIGHTS = DATASETS / "paper-flights"
A = FLIGHTS / "2024-05-27T16-30-37"
B = FLIGHTS / "2024-05-27T17-13-45"


def test_causal_mean_uses_only_the_past_and_centred_mean_the_window():
    a = np.array([0.0, 0.0, 3.0, 3.0, 3.0])
    assert rs.causal_mean(a, 2).tolist() == [0.0, 0.0, 1.5, 3.0, 3.0]
    c = rs.centred_mean(np.arange(7.0), 3)
    assert c[3] == pytest.approx(3.0) and len(c) == 7


def test_heading_from_track_follows_a_circle_and_holds_while_standing():
    t = np.arange(400) * 0.1
    w = 0.05  # rad/s on a 3 m circle: 0.15 m/s
    xy = np.c_[3 * np.cos(w * t), 3 * np.sin(w * t)]
    xy[300:] = xy[299]  # stands from row 300
    h = rs.heading_from_track(xy, 21)
    true = w * t[200] + math.pi / 2 - w * 1.0  # the 2-s chord's direction lags the tangent by half its arc
    assert abs(np.angle(np.exp(1j * (h[200] - true)))) < math.radians(0.5)
    assert h[399] == h[330]  # held once the chord's speed is below 0.05 m/s
    assert abs(np.angle(np.exp(1j * (h[399] - (w * t[299] + math.pi / 2))))) < math.radians(5)


def test_heading_from_path_needs_the_length_and_is_nan_before():
    xy = np.c_[np.arange(100) * 0.02, np.zeros(100)]  # 2 cm per row along +x
    h = rs.heading_from_path(xy, 1.0)
    assert np.isnan(h[49]) and h[50] == pytest.approx(0.0)
    xy2 = np.c_[np.zeros(100), -np.arange(100) * 0.02]
    assert rs.heading_from_path(xy2, 0.5)[80] == pytest.approx(-math.pi / 2)


def test_bin_table_and_its_interpolation():
    x = np.deg2rad(np.r_[np.full(20, 5.0), np.full(20, 25.0), np.full(3, 45.0)])
    y = np.r_[np.full(20, 1.0), np.full(20, 3.0), np.full(3, 9.0)]
    c, v = rs.bin_table(x, y, np.ones(len(x), bool))
    assert np.degrees(c).round().tolist() == [5.0, 25.0] and v.tolist() == [1.0, 3.0]  # the 3-row bin is left out
    out = rs.table_value(np.deg2rad([15.0, 90.0, np.nan]), c, v, -1.0)
    assert out.tolist() == [2.0, 3.0, -1.0]
    with pytest.raises(ValueError):
        rs.bin_table(x[:5], y[:5], np.ones(5, bool))


def test_relative_heading_wraps():
    assert rs.relative_heading(np.array([math.radians(170)]), np.array([math.radians(-170)]))[0] == pytest.approx(math.radians(-20))


@pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")
def test_corrected_copy_keeps_the_stale_rows_and_shifts_the_fresh_ones():
    f = fl.load_flight(B)
    c = rs.with_aoa_correction(f, np.full(len(f.t), math.radians(2.0)))
    assert np.array_equal(fl.stale_rows(c), fl.stale_rows(f))
    fresh = rs.fresh_mask(f)
    assert np.allclose((c.aoa_deg - f.aoa_deg)[fresh], 2.0)


@pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")
def test_oracle_rows_bound_the_filter_and_the_online_rows_stay_near_the_baseline():
    """One direction, quick mode: removing the true AoA error brings the tracker far below 0.15 m (the range
    and the filter are not the limit); no online row reaches the goal (the measured finding of issue 16)."""
    res = rs.study(fl.load_flight(A), fl.load_flight(B), quick=True)
    rows = {r["name"]: r for r in res["rows"]}
    assert rows["true AoA error removed (true angle, measured range)"]["tracker"]["rms_m"] < 0.06
    assert rows["true AoA error removed (true angle, measured range)"]["aoa_err_rms_deg"] == pytest.approx(0.0, abs=1e-9)
    base = rows["tracker as replay-flight reports it"]["tracker"]["rms_m"]
    assert 0.19 < base < 0.22
    online = [r["tracker"]["rms_m"] for r in res["rows"] if r["kind"] == "online"]
    assert min(online) > 0.15
    # a centred (future-using) moving average of the calibrated raw positions does what no causal setting does:
    # the AoA error swings at periods of seconds while the robot drives straight (measured 0.196 -> 0.162 m, 8 s)
    sm = next(r for r in res["rows"] if r["name"].startswith("calibrated raw estimate, centred moving average"))
    assert sm["kind"] == "bound" and sm["tracker"]["rms_m"] < 0.9 * sm["raw_calibrated"]["rms_m"] < base


def test_cli_bad_flight_exits_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "sim.evaluate.replay_study", str(tmp_path / "nope"), str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "replay_study:" in p.stderr and "Traceback" not in p.stderr


def test_fill_gaps_carries_the_last_finite_row_and_backfills_the_start():
    a = np.array([[np.nan, np.nan], [1.0, 2.0], [np.nan, 0.0], [3.0, 4.0], [np.nan, np.nan]])
    assert rs.fill_gaps(a).tolist() == [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0], [3.0, 4.0], [3.0, 4.0]]
    with pytest.raises(ValueError):
        rs.fill_gaps(np.full((3, 2), np.nan))


@pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")
def test_slow_fast_split_of_a_constant_offset_and_of_white_noise():
    f = fl.load_flight(B)
    off = rs.slow_fast_split(f.target[:, :2] + [0.1, 0.0], f)
    assert off["slow_m"] == pytest.approx(0.1) and off["fast_m"] == pytest.approx(0.0, abs=1e-12)
    noise = np.random.default_rng(1).normal(0.0, 0.05, (len(f.t), 2))
    sp = rs.slow_fast_split(f.target[:, :2] + noise, f)
    assert sp["fast_m"] > 0.06 and sp["slow_m"] < 0.025  # 0.05 * sqrt(2) total, 1/sqrt(20) of it slow


@pytest.mark.skipif(not A.is_dir(), reason="paper-flights dataset not available")
def test_latency_helpers_pair_the_sample_with_the_earlier_pose_and_the_raw_method_carries_it():
    f = fl.load_flight(B)
    g = rs.uwb_shifted(f, 2)
    assert np.array_equal(g.range[:-2], f.range[2:]) and np.array_equal(g.aoa_deg[:-2], f.aoa_deg[2:])
    assert np.array_equal(g.pos_est, f.pos_est) and rs.uwb_shifted(f, 0) is f
    params = fl.REPLAY_TUNED_PARAMS
    cal = rs.fl_calibration_self(f, params)
    r0 = rs.raw_with_latency(f, cal, params, 0)
    r2 = rs.raw_with_latency(f, cal, params, 2)
    row = 500  # row i of the 2-row version: sample i with pose i - 2 ... the 0-row version's row i - 2 with sample i
    want = paper_raw_calibrated_estimate(g, cal, params.antenna_height_m, params)[row - 2]
    assert np.allclose(r2[row], want, equal_nan=True) and not np.allclose(r2[row], r0[row])
    e0 = rs.run_tracker_with_latency(f, params, cal, 0)
    assert np.allclose(e0, fl.run_tracker(f, params, cal)["est"], equal_nan=True)  # 0 rows: the replay's own loop
