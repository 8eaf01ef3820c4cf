"""Calibration: bilinear application, robust fit (scattered and grid), files, and the honest validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import DATASETS
from services.uwb_driver import characterize as ch
from services.uwb_driver.calibration import Calibration, CalibrationError
from services.uwb_driver.dataset import load_channel, load_offsets

ROOT = DATASETS / "uwb-characterization"
needs_data = pytest.mark.skipif(not ROOT.is_dir(), reason="shared/datasets/uwb-characterization not available")
D = math.radians


def hand_made() -> Calibration:
    return Calibration(
        channel=5,
        range_knots_m=(1.0, 2.0),
        aoa_knots_rad=(D(-30), 0.0, D(30)),
        aoa_correction_rad=((D(-2), 0.0, D(4)), (D(-4), 0.0, D(8))),
        range_bias_m=((0.10, 0.00, 0.10), (0.20, 0.10, 0.20)),
        aoa_valid_rad=D(60),
    )


def test_correct_is_bilinear_and_clamped():
    cal = hand_made()
    r, a = cal.correct(1.0, D(30))
    assert r == pytest.approx(0.9) and a == pytest.approx(D(34))
    r, a = cal.correct(1.5, D(15))  # centre of a cell: mean of the four corners
    assert a == pytest.approx(D(15) + D((0 + 4 + 0 + 8) / 4))
    assert r == pytest.approx(1.5 - (0.0 + 0.1 + 0.1 + 0.2) / 4)
    r, a = cal.correct(5.0, D(50))  # beyond both edges: clamped to the corner
    assert a == pytest.approx(D(58)) and r == pytest.approx(5.0 - 0.2)
    r, a = cal.correct(1.0, D(-60.5))  # beyond aoa_valid: not trusted
    assert a is None and r == pytest.approx(0.9)
    r, a = cal.correct(2.0, None)  # no angle stays no angle; range bias taken at 0 rad
    assert a is None and r == pytest.approx(1.9)
    assert cal.correct(1.0, 0.0)[1] == 0.0


def test_fade_beyond_the_range_knots():
    base = hand_made()
    cal = Calibration(**{**base.__dict__, "fade_m": 1.0})
    assert cal.correct(2.5, D(30))[1] == pytest.approx(D(30) + 0.5 * D(8))
    assert cal.correct(3.5, D(30))[1] == pytest.approx(D(30))
    assert cal.correct(1.5, D(30))[1] == base.correct(1.5, D(30))[1]  # inside: untouched


def synthetic(rng, n, outliers=0.0):
    """A compressing, range-dependent kit: measured = true * (1 - 0.1 r) + 2 deg, range bias -5 cm - 3 cm * r."""
    tr = rng.uniform(1.0, 3.0, n)
    ta = rng.uniform(D(-60), D(60), n)
    ma = ta * (1 - 0.1 * tr) + D(2) + rng.normal(0, D(1.5), n)
    mr = tr - 0.05 - 0.03 * tr + rng.normal(0, 0.02, n)
    k = int(outliers * n)
    ma[:k] = rng.uniform(D(-90), D(90), k)
    mr[:k] = rng.uniform(0.2, 8.0, k)
    return ma, ta, mr, tr


@pytest.mark.parametrize("outliers", [0.0, 0.05])
def test_fit_on_scattered_samples_removes_the_bias(outliers):
    rng = np.random.default_rng(1)
    ma, ta, mr, tr = synthetic(rng, 20000, outliers)
    cal = Calibration.fit(ma, ta, mr, tr, (1.0, 2.0, 3.0), tuple(D(a) for a in range(-75, 76, 15)), channel=9)
    vma, vta, vmr, vtr = synthetic(np.random.default_rng(2), 3000)
    out = [cal.correct(r, a) for r, a in zip(vmr, vma)]
    ca = np.array([a for _, a in out], dtype=float)
    cr = np.array([r for r, _ in out])
    before = math.degrees(np.sqrt(np.mean((vma - vta) ** 2)))
    after = math.degrees(np.sqrt(np.nanmean((ca - vta) ** 2)))
    assert before > 4.0 and after < 2.0, (before, after)  # the noise alone is 1.5 deg
    assert np.sqrt(np.mean((vmr - vtr) ** 2)) > 0.09 and np.sqrt(np.mean((cr - vtr) ** 2)) < 0.03


def test_fit_on_a_grid_fills_empty_cells_and_ignores_nan():
    rng = np.random.default_rng(3)
    ta = np.repeat([D(-30), 0.0, D(30)], 200)
    tr = np.full(len(ta), 1.5)
    ma = ta + D(5) + rng.normal(0, D(1), len(ta))
    mr = tr + 0.1 + rng.normal(0, 0.01, len(ta))
    ma[:7] = np.nan
    cal = Calibration.fit(ma, ta, mr, tr, (1.0, 1.5, 3.0), tuple(D(a) for a in range(-90, 91, 15)))
    table = np.array(cal.aoa_correction_rad)
    assert np.all(np.isfinite(table)) and np.all(np.isfinite(cal.range_bias_m))
    # rows without data (1.0 m, 3.0 m) take the neighbour's values; cells beyond the data the nearest
    assert np.degrees(table[0]) == pytest.approx(np.degrees(table[1]), abs=0.3)
    assert math.degrees(cal.correct(1.5, D(35))[1]) == pytest.approx(30.0, abs=0.5)
    assert math.degrees(cal.correct(1.5, D(70))[1] - D(70)) == pytest.approx(-5.0, abs=0.6)
    assert cal.correct(2.5, 0.0)[0] == pytest.approx(2.4, abs=0.01)


def test_save_load_round_trip_and_clear_errors(tmp_path):
    cal = hand_made()
    p = tmp_path / "cal.json"
    cal.save(p)
    assert Calibration.load(p) == cal
    doc = json.loads(p.read_text())
    bad = {
        "missing": {k: v for k, v in doc.items() if k != "range_bias_m"},
        "shape": {**doc, "range_bias_m": [[0.0, 0.0]]},
        "order": {**doc, "range_knots_m": [2.0, 1.0]},
        "format": {**doc, "format": "something/9"},
        "string": {**doc, "aoa_valid_rad": "wide"},
    }
    for name, d in bad.items():
        q = tmp_path / f"{name}.json"
        q.write_text(json.dumps(d))
        with pytest.raises(CalibrationError, match=str(q)):
            Calibration.load(q)
    q = tmp_path / "nan.json"
    q.write_text(p.read_text().replace("0.1", "NaN", 1))
    with pytest.raises(CalibrationError):
        Calibration.load(q)
    q.write_text("{not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        Calibration.load(q)
    with pytest.raises(CalibrationError, match="cannot read"):
        Calibration.load(tmp_path / "absent.json")


@needs_data
def test_paper_distribution_numbers_are_reproduced():
    for channel, r, a, sig_a, sig_r, err_a, err_r in ((9, 200.0, -15.0, 1.79, 3.05, 3.30, 15.47), (5, 150.0, 15.0, 1.34, 1.66, 0.40, 0.68)):
        (p,) = [p for p in load_channel(ROOT, channel) if p.kind == "grid" and (p.range_cm, p.angle_deg) == (r, a)]
        assert np.std(p.aoa_deg) == pytest.approx(sig_a, abs=0.01)
        assert np.std(p.meas_range_cm) == pytest.approx(sig_r, abs=0.01)
        assert abs(np.mean(p.aoa_deg) - a) == pytest.approx(err_a, abs=0.01)
        assert abs(np.mean(p.meas_range_cm) - r) == pytest.approx(err_r, abs=0.01)


@needs_data
def test_offset_median_matches_the_offsets_the_authors_chose():
    offs = load_offsets(ROOT)
    assert len(offs) == 7
    for o in offs:
        assert ch.offset_estimate(o.pdoa_deg)["pdoaoff_deg"] == o.chosen_offset_deg


@needs_data
@pytest.mark.parametrize("channel", [5, 9])
def test_leave_one_range_out_never_worse_inside_60_deg(channel):
    placements = load_channel(ROOT, channel)
    held = ch.leave_one_range_out(placements, channel)
    assert len(held) == (2 if channel == 5 else 3)
    for h in held:
        e = h.errors
        assert e.n > 5000
        assert e.aoa_rms_after <= e.aoa_rms_before_trusted + 0.05, h
        assert e.range_rms_after <= e.range_rms_before + 0.05, h
        assert e.n_untrusted < 0.1 * e.n
    if channel == 9:  # 200 cm lies between the other two: the interpolated tables help clearly
        (mid,) = [h.errors for h in held if h.range_cm == 200.0]
        assert mid.aoa_rms_after < mid.aoa_rms_before_trusted - 2.0
        assert mid.range_rms_after < mid.range_rms_before - 5.0
    # in-sample, inside +-45 deg the calibration takes out most of the error (the paper's "future work")
    full = ch.evaluate(ch.fit_channel(placements, channel), ch.grid(placements, 45.0))
    assert full.aoa_rms_after < 0.5 * full.aoa_rms_before and full.aoa_rms_after < 2.5
    assert full.range_rms_after < 3.0
