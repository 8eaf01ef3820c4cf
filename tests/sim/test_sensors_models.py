"""The firmware and measured UWB models: moving-average noise, PDOAOFF, wrap, lag; model vs recordings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim.sensors import build_uwb_sensor
from sim.sensors.firmware import pdoa_full_scale_deg, wrap_pdoa_deg
from sim.sensors.fit_measured import autocorr, default_data_dir, load_cells, summarize
from sim.sensors.measured import params_path

LEVEL = (1.0, 0.0, 0.0, 0.0)


def run(cfg, az_deg, range_m=2.0, n=3000, seed=1, skip=20, el_m=0.0):
    s = build_uwb_sensor(cfg, np.random.default_rng(seed))
    a = math.radians(az_deg)
    tgt = [range_m * math.cos(a), range_m * math.sin(a), el_m]
    ms = [s.measure(0.1 * i, i, [0, 0, 0], LEVEL, tgt) for i in range(n + skip)][skip:]
    return np.degrees([m.aoa_rad for m in ms]), np.array([m.range_m for m in ms])


def test_wavelength_full_scale():
    assert pdoa_full_scale_deg(5) == pytest.approx(139.3, abs=0.3)
    assert pdoa_full_scale_deg(9) == pytest.approx(171.5, abs=0.3)
    assert wrap_pdoa_deg(170.0, 15.0) == pytest.approx(-190.0)  # CH5 wraps early on the + side
    assert wrap_pdoa_deg(-170.0, 15.0) == pytest.approx(-170.0)
    assert wrap_pdoa_deg(-160.0, -22.0) == pytest.approx(200.0)  # CH9 on the - side


def test_firmware_noise_is_a_moving_average():
    aoa, _ = run({"model": "firmware", "channel": 5}, 10.0, n=4000)
    assert autocorr(aoa, 1) == pytest.approx(0.9, abs=0.04)
    assert autocorr(aoa, 5) == pytest.approx(0.5, abs=0.1)
    assert abs(autocorr(aoa, 10)) < 0.1
    assert aoa.std() == pytest.approx(1.4 / math.cos(math.radians(10)), rel=0.15)
    assert aoa.mean() == pytest.approx(10.0, abs=0.4)


def test_firmware_pavrg_sets_the_window():
    aoa1, _ = run({"model": "firmware", "channel": 5, "pavrg": 1}, 0.0, n=3000)
    aoa10, _ = run({"model": "firmware", "channel": 5, "pavrg": 10, "pdoa_sigma_deg": 10.6}, 0.0, n=3000)
    aoa1b, _ = run({"model": "firmware", "channel": 5, "pavrg": 1, "pdoa_sigma_deg": 10.6}, 0.0, n=3000)
    assert abs(autocorr(aoa1b, 1)) < 0.06  # no average: white
    assert aoa1b.std() / aoa10.std() == pytest.approx(math.sqrt(10), rel=0.15)
    # aoa_sigma_deg fixes the averaged spread whatever the window
    assert aoa1.std() == pytest.approx(1.4, rel=0.1)


def test_firmware_lags_a_step_by_half_the_window():
    s = build_uwb_sensor({"model": "firmware", "channel": 5, "pdoa_sigma_deg": 0.0}, np.random.default_rng(0))
    out = []
    for i in range(30):
        az = 0.0 if i < 10 else math.radians(20)
        out.append(math.degrees(s.measure(0.1 * i, i, [0, 0, 0], LEVEL, [2 * math.cos(az), 2 * math.sin(az), 0]).aoa_rad))
    assert out[9] == pytest.approx(0.0, abs=1e-9)
    assert 8.0 < out[14] < 12.0  # half-way after half the window
    assert out[19] == pytest.approx(20.0, abs=1e-6)  # there after the full window


def test_firmware_pdoaoff_corrects_the_device_offset():
    k = pdoa_full_scale_deg(5)
    off, _ = run({"model": "firmware", "channel": 5, "pdoa_offset_deg": 10.0, "pdoa_sigma_deg": 0.0}, 0.0, n=20)
    assert off.mean() == pytest.approx(math.degrees(math.asin(10.0 / k)), abs=1e-6)
    ok, _ = run({"model": "firmware", "channel": 5, "pdoa_offset_deg": 10.0, "pdoaoff_deg": 10.0, "pdoa_sigma_deg": 0.0}, 0.0, n=20)
    assert ok.mean() == pytest.approx(0.0, abs=1e-9)
    # a PDoA beyond full scale (but inside the wrap) is clamped to 90 deg; beyond CH5's wrap it flips to -90
    hi, _ = run({"model": "firmware", "channel": 5, "pdoa_offset_deg": 30.0, "pdoa_sigma_deg": 0.0}, 70.0, n=20)
    assert np.allclose(hi, 90.0)
    flip, _ = run({"model": "firmware", "channel": 5, "pdoa_offset_deg": 30.0, "pdoa_sigma_deg": 0.0}, 80.0, n=20)
    assert np.allclose(flip, -90.0)


def test_firmware_wrap_makes_the_edge_chaotic():
    clean, _ = run({"model": "firmware", "channel": 9}, 45.0, n=1500)
    edge, _ = run({"model": "firmware", "channel": 9}, -70.0, n=1500)
    assert clean.std() < 4.0
    assert edge.std() > 10.0 and edge.max() > 0  # sign flips


def test_orientation_term_grows_with_the_off_facing_angle():
    cfg = {"model": "gaussian", "aoa_sigma_deg": 0.0, "range_sigma_m": 0.0, "orientation_bias_deg_per_rad": 10.0}
    s = build_uwb_sensor(cfg, np.random.default_rng(0))
    # the tag at (2, 0) faces north (yaw 0); by default its antenna faces backwards (towards a follower)
    facing = s.measure(0.0, 0, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0], tag_yaw_rad=0.0)
    # turned by -1 rad, the tag's antenna faces 1 rad clockwise of the line of sight: +10 deg
    turned = s.measure(0.0, 1, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0], tag_yaw_rad=-1.0)
    other = s.measure(0.0, 1, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0], tag_yaw_rad=0.5)
    assert facing.aoa_rad == pytest.approx(0.0, abs=1e-12)
    assert math.degrees(turned.aoa_rad) == pytest.approx(10.0, abs=1e-9)
    assert math.degrees(other.aoa_rad) == pytest.approx(-5.0, abs=1e-9)
    assert s.measure(0.0, 2, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0], tag_yaw_rad=None).aoa_rad == pytest.approx(0.0)
    fw = build_uwb_sensor({"model": "firmware", "pdoa_sigma_deg": 0.0, "orientation_bias_deg_per_rad": 10.0}, np.random.default_rng(0))
    outs = [fw.measure(0.0, i, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0], tag_yaw_rad=-1.0) for i in range(12)]
    assert math.degrees(outs[-1].aoa_rad) == pytest.approx(10.0, abs=0.2)


# --- measured: model vs recordings ----------------------------------------------------------------------

def _cells(channel):
    params = json.loads(params_path(channel).read_text())
    return [c for c in params["data"] if c["reliable"] and abs(c["angle_deg"]) <= 60]


@pytest.mark.parametrize("channel", [5, 9])
def test_measured_reproduces_the_recordings_inside_60_deg(channel):
    """Per-angle mean within 0.8 deg, spread within 25 %, range bias within 1 cm, range spread within 30 %;
    AoA autocorrelation (averaged over the cells) within 0.05 at lag 1, 0.1 at lags 5 and 10."""
    cells = _cells(channel)
    assert len(cells) == (18 if channel == 5 else 21)
    ac_model, ac_data = [], []
    for k, c in enumerate(cells):
        aoa, rng_m = run({"model": "measured", "channel": channel}, c["angle_deg"], range_m=c["range_m"], n=1000, seed=100 + k, skip=10)
        assert aoa.mean() == pytest.approx(c["aoa_mean_deg"], abs=0.8), c
        assert aoa.std() == pytest.approx(c["aoa_std_deg"], rel=0.25), c
        assert rng_m.mean() == pytest.approx(c["range_mean_m"], abs=0.01), c
        assert rng_m.std() == pytest.approx(c["range_std_m"], rel=0.3), c
        ac_model.append([autocorr(aoa, lag) for lag in (1, 5, 10)])
        ac_data.append([c["aoa_ac1"], c["aoa_ac5"], c["aoa_ac10"]])
    m, d = np.mean(ac_model, axis=0), np.mean(ac_data, axis=0)
    assert m[0] == pytest.approx(d[0], abs=0.05)
    assert m[1] == pytest.approx(d[1], abs=0.1)
    assert m[2] == pytest.approx(d[2], abs=0.1)


def test_measured_keeps_the_recorded_biases():
    # CH5 compresses the + side with range (2.5 m, +45 deg reads 28.7); CH9 reads 21 cm short at 2 m, 0 deg
    aoa, _ = run({"model": "measured", "channel": 5}, 45.0, range_m=2.5, n=800)
    assert aoa.mean() == pytest.approx(28.7, abs=1.0)
    _, r = run({"model": "measured", "channel": 9}, 0.0, range_m=2.0, n=800)
    assert r.mean() == pytest.approx(1.789, abs=0.01)
    # between recorded ranges the mapping is blended: 2 m, +45 deg lies between 36.9 (1.5 m) and 28.7 (2.5 m)
    aoa, _ = run({"model": "measured", "channel": 5, "distance_offset": False}, 45.0, range_m=2.0, n=800)
    assert 29.5 < aoa.mean() < 36.0


def test_measured_edges_and_behind_are_chaotic():
    edge, _ = run({"model": "measured", "channel": 9}, 75.0, range_m=2.0, n=1000)
    assert edge.std() > 5.0
    behind, _ = run({"model": "measured", "channel": 5}, 170.0, range_m=1.0, n=500)
    assert np.all(np.abs(behind) <= 90.0)
    front, _ = run({"model": "measured", "channel": 5}, 10.0, range_m=1.0, n=500)
    assert abs(np.mean(behind) - np.mean(front)) > 3.0 or behind.std() > 3 * front.std()


@pytest.mark.skipif(not default_data_dir().is_dir(), reason="shared datasets not found")
def test_committed_parameters_match_the_datasets():
    """measured_ch5.json's data summary is what the recordings say (rerun fit_measured if this fails)."""
    params = json.loads(params_path(5).read_text())
    got = {(c["range_m"], c["angle_deg"]): c for c in params["data"]}
    for cell in load_cells(default_data_dir(), 5, "RANGE_150"):
        s = summarize(cell["aoa_deg"], cell["range_cm"])
        ref = got[(cell["range_m"], cell["angle_deg"])]
        assert s["aoa_mean_deg"] == pytest.approx(ref["aoa_mean_deg"], abs=1e-6)
        assert s["aoa_std_deg"] == pytest.approx(ref["aoa_std_deg"], abs=1e-6)


def test_measured_pdoaoff_shifts_like_the_firmware():
    """The recordings were taken with PDOAOFF 7 (CH5): setting 0 leaves the device's 7 deg offset in."""
    k = pdoa_full_scale_deg(5)
    cal, _ = run({"model": "measured", "channel": 5}, 0.0, range_m=1.5, n=1500, seed=5)
    raw, _ = run({"model": "measured", "channel": 5, "pdoaoff_deg": 0.0}, 0.0, range_m=1.5, n=1500, seed=5)
    assert raw.mean() - cal.mean() == pytest.approx(math.degrees(math.asin(7.0 / k)), abs=0.3)


def test_measured_chaotic_cells_keep_their_spread():
    """Outside the working cone (CH9 beyond +-60 deg) the model draws the recording's own distribution."""
    params = json.loads(params_path(9).read_text())
    chaotic = [c for c in params["data"] if not c["reliable"] and c["range_m"] == 3.0]
    assert len(chaotic) >= 5
    for k, c in enumerate(chaotic):
        aoa, _ = run({"model": "measured", "channel": 9}, c["angle_deg"], range_m=c["range_m"], n=1000, seed=300 + k, skip=10)
        assert c["aoa_std_deg"] / 2.5 < aoa.std() < c["aoa_std_deg"] * 2.5, c
        assert aoa.std() > 3.0  # never the clean working-cone spread
