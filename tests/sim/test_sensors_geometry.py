"""UWB sensor geometry: slant range, AoA in the antenna frame with elevation and tilt, quantization, rates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.sensors import build_uwb_sensor
from sim.sensors.geometry import quat_from_euler

LEVEL = (1.0, 0.0, 0.0, 0.0)
NOISELESS = {"model": "gaussian", "range_sigma_m": 0.0, "aoa_sigma_deg": 0.0, "range_quantum_m": 0.0}


def sensor(**kw):
    return build_uwb_sensor({**NOISELESS, **kw}, np.random.default_rng(3))


def test_level_azimuth_and_slant_range():
    s = sensor()
    m = s.measure(1.0, 7, [0, 0, -2.0], LEVEL, [1.5, 1.5, -2.0])
    assert m.status == "ok" and m.block == 7 and m.stamp == 1.0
    assert m.range_m == pytest.approx(math.hypot(1.5, 1.5))
    assert m.aoa_rad == pytest.approx(math.radians(45))  # right of the nose: + clockwise
    m = s.measure(1.0, 8, [0, 0, -2.0], LEVEL, [1.0, -1.0 * math.tan(math.radians(30)), -2.0])
    assert m.aoa_rad == pytest.approx(-math.radians(30))


def test_elevation_compresses_the_angle_and_range_is_slant():
    s = sensor()
    # tag 1.5 m ahead-right at 45 deg azimuth, 1.5 m below the antenna (hand-computed)
    d = np.array([1.5 / math.sqrt(2), 1.5 / math.sqrt(2), 1.5])
    m = s.measure(0.0, 0, [0, 0, -2.0], LEVEL, [d[0], d[1], -0.5])
    el = math.atan2(1.5, 1.5)
    assert m.range_m == pytest.approx(math.sqrt(1.5**2 + 1.5**2))
    assert m.aoa_rad == pytest.approx(math.asin(math.cos(el) * math.sin(math.radians(45))))
    assert m.aoa_rad < math.radians(45) - 0.1  # clearly under-read


def test_yaw_and_roll_tilt_the_reading():
    s = sensor()
    # drone yawed 90 deg (facing east); a tag due east is straight ahead
    m = s.measure(0.0, 0, [0, 0, -1.0], quat_from_euler(0, 0, math.pi / 2), [0.0, 3.0, -1.0])
    assert m.aoa_rad == pytest.approx(0.0, abs=1e-12)
    # rolled 30 deg right: a tag straight ahead but 1 m below the antenna appears to the right
    # body y of the world-down vector is sin(30 deg): aoa = asin(sin(roll) * dz / r)
    roll = math.radians(30)
    m = s.measure(0.0, 0, [0, 0, -2.0], quat_from_euler(roll, 0, 0), [2.0, 0.0, -1.0])
    r = math.hypot(2.0, 1.0)
    assert m.aoa_rad == pytest.approx(math.asin(math.sin(roll) * 1.0 / r))
    # pitch does not move an ahead tag sideways, but changes the elevation seen by a side tag
    m = s.measure(0.0, 0, [0, 0, -2.0], quat_from_euler(0, math.radians(20), 0), [2.0, 0.0, -1.0])
    assert m.aoa_rad == pytest.approx(0.0, abs=1e-12)


def test_antenna_yaw_offset():
    s = sensor(antenna_yaw_offset_rad=math.radians(10))
    m = s.measure(0.0, 0, [0, 0, 0], LEVEL, [5.0, 0.0, 0.0])
    assert m.aoa_rad == pytest.approx(-math.radians(10))


def test_range_quantized_to_1cm():
    s = build_uwb_sensor({"model": "gaussian", "range_sigma_m": 0.03}, np.random.default_rng(5))
    vals = [s.measure(0.0, i, [0, 0, 0], LEVEL, [1.234, 0.0, 0.0]).range_m for i in range(200)]
    cm = np.array(vals) * 100
    assert np.allclose(cm, np.round(cm), atol=1e-6)
    assert len(set(np.round(cm))) > 3  # noise is there
    assert np.mean(vals) == pytest.approx(1.234, abs=0.01)


def test_gaussian_sigmas():
    s = build_uwb_sensor({"model": "gaussian", "range_sigma_m": 0.02, "aoa_sigma_deg": 2.0, "range_quantum_m": 0.0}, np.random.default_rng(11))
    ms = [s.measure(0.0, i, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0]) for i in range(4000)]
    r = np.array([m.range_m for m in ms])
    a = np.degrees([m.aoa_rad for m in ms])
    assert r.std() == pytest.approx(0.02, rel=0.08)
    assert a.std() == pytest.approx(2.0, rel=0.08)
    assert abs(a.mean()) < 0.15
    # white: lag-1 autocorrelation near 0
    ac1 = np.corrcoef(a[:-1], a[1:])[0, 1]
    assert abs(ac1) < 0.06


def test_dropout_and_error_rates():
    s = build_uwb_sensor({"model": "gaussian", "dropout_rate": 0.1, "block_error_rate": 0.05}, np.random.default_rng(2))
    out = [s.measure(0.1 * i, i, [0, 0, 0], LEVEL, [2.0, 0.0, 0.0]) for i in range(5000)]
    drops = sum(m is None for m in out)
    errs = [m for m in out if m is not None and m.status == "err"]
    assert drops / 5000 == pytest.approx(0.1, abs=0.015)
    assert len(errs) / 5000 == pytest.approx(0.05 * 0.9, abs=0.01)
    assert all(m.range_m is None and m.aoa_rad is None for m in errs)
    assert all(m.range_m is not None for m in out if m is not None and m.status == "ok")


def test_working_region_degrades_and_behind_is_chaotic():
    def spread(az_deg):
        s = build_uwb_sensor({"model": "gaussian", "aoa_sigma_deg": 2.0}, np.random.default_rng(4))
        tgt = [3 * math.cos(math.radians(az_deg)), 3 * math.sin(math.radians(az_deg)), 0.0]
        a = np.degrees([s.measure(0.0, i, [0, 0, 0], LEVEL, tgt).aoa_rad for i in range(600)])
        return a

    inside = spread(30)
    edge = spread(85)
    behind = spread(150)
    assert inside.std() == pytest.approx(2.0, rel=0.15)
    assert edge.std() > 2 * inside.std()
    assert behind.std() > 15  # chaotic
    assert np.median(behind) == pytest.approx(30, abs=8)  # mostly the mirrored front angle
    assert np.all(np.abs(behind) <= 90)


def test_planar_geometry_ignores_elevation():
    s = sensor(aoa_geometry="planar")
    m = s.measure(0.0, 0, [0, 0, -2.0], LEVEL, [1.0, 1.0, 0.0])
    assert m.aoa_rad == pytest.approx(math.radians(45))
    assert m.range_m == pytest.approx(math.sqrt(1 + 1 + 4))


def test_bad_sensor_cfg_names_the_key():
    with pytest.raises(ValueError, match="sensor.dropout_rate"):
        build_uwb_sensor({"model": "gaussian", "dropout_rate": 1.5})
    with pytest.raises(ValueError, match="sensor.model"):
        build_uwb_sensor({"model": "lidar"})
    with pytest.raises(ValueError, match="aoa_sigma"):
        build_uwb_sensor({"model": "gaussian", "aoa_sigma": 2})


from hypothesis import given, settings
from hypothesis import strategies as st

finite = st.floats(-50, 50, allow_nan=False)
anyfloat = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=150, deadline=None)
@given(
    model=st.sampled_from(["gaussian", "firmware", "measured"]),
    ant=st.tuples(finite, finite, finite),
    tgt=st.tuples(finite, finite, finite),
    q=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
    yaw=st.one_of(st.none(), st.floats(-10, 10)),
)
def test_any_geometry_gives_a_valid_sample_or_none(model, ant, tgt, q, yaw):
    s = build_uwb_sensor({"model": model, "orientation_bias_deg_per_rad": 5.0}, np.random.default_rng(0))
    for block in range(3):
        m = s.measure(1.0, block, ant, q, tgt, yaw)
        if m is not None:
            m.validate()  # finite, inside the schema's bounds
            assert m.status in ("ok", "err")
            if m.aoa_rad is not None:
                assert abs(m.aoa_rad) <= math.pi / 2


@settings(max_examples=60, deadline=None)
@given(bad=st.tuples(anyfloat, anyfloat, anyfloat))
def test_non_finite_input_is_counted_not_raised(bad):
    s = build_uwb_sensor({"model": "firmware"}, np.random.default_rng(0))
    m = s.measure(0.0, 0, [0, 0, 0], LEVEL, bad)
    if not all(math.isfinite(v) for v in bad):
        assert m is None and s.counts["bad_input"] == 1


def test_models_ignore_the_other_models_keys_but_refuse_typos():
    table = {"model": "measured", "channel": 5, "range_sigma_m": 0.02, "aoa_sigma_deg": 2.0, "pavrg": 10}
    for model in ("gaussian", "firmware", "measured"):
        s = build_uwb_sensor({**table, "model": model}, np.random.default_rng(0))
        assert s.model == model
    assert build_uwb_sensor({**table, "model": "measured"}).ignored_keys == ["aoa_sigma_deg", "range_sigma_m"]
    with pytest.raises(ValueError, match="chanel"):
        build_uwb_sensor({"model": "firmware", "chanel": 5})


def test_range_noise_on_the_planar_range_like_the_paper():
    s = build_uwb_sensor({"model": "gaussian", "range_sigma_m": 0.02, "range_noise_on": "planar", "range_quantum_m": 0.0},
                         np.random.default_rng(9))
    # 1.5 m ahead, 2 m below: slant 2.5 m; the projection (eq. 3) gives back the planar range with 2 cm noise
    rho = np.array([s.measure(0.0, i, [0, 0, -2.0], LEVEL, [1.5, 0.0, 0.0]).range_m for i in range(3000)])
    planar = np.sqrt(rho**2 - 2.0**2)
    assert rho.mean() == pytest.approx(2.5, abs=0.005)
    assert planar.std() == pytest.approx(0.02, rel=0.08)
    slant = build_uwb_sensor({"model": "gaussian", "range_sigma_m": 0.02, "range_quantum_m": 0.0}, np.random.default_rng(9))
    rho2 = np.array([slant.measure(0.0, i, [0, 0, -2.0], LEVEL, [1.5, 0.0, 0.0]).range_m for i in range(3000)])
    assert np.sqrt(rho2**2 - 4.0).std() == pytest.approx(0.02 * 2.5 / 1.5, rel=0.08)  # slant noise, amplified
