"""Every registered sensor model and target kind: built from a minimal table through the registry's one
constructor convention (``from_cfg(cfg, rng)``), it answers its protocol with the right types, and a bad key
or an unknown name is refused with a ValueError naming it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.uwb import UwbMeasurement
from services.geometry import quat_from_euler
from sim.sensors import MODELS, UwbSensor, build_uwb_sensor, other_models_keys
from sim.targets import KINDS, Target, build_target
from sim.targets.flight import default_flight_dir

HAVE_FLIGHT = (default_flight_dir() / "target_xy_pos.csv").exists()


def _kinds():
    return [pytest.param(k, marks=pytest.mark.skipif(k == "flight" and not HAVE_FLIGHT, reason="shared datasets not found")) for k in KINDS]


@pytest.mark.parametrize("kind", _kinds())
def test_every_target_kind_builds_and_answers_the_protocol(kind):
    cls = KINDS.load(kind)
    assert callable(getattr(cls, "from_cfg", None))
    tgt = build_target({"kind": kind}, np.random.default_rng(0))
    assert isinstance(tgt, Target) and tgt.kind == kind
    for t in (0.0, 12.3, 1e4):
        p, v, yaw = tgt.pose(t)
        assert isinstance(p, np.ndarray) and p.shape == (3,) and isinstance(v, np.ndarray) and v.shape == (3,)
        assert isinstance(yaw, float) and -math.pi < yaw <= math.pi
        assert p[2] == pytest.approx(-tgt.tag_height_m) and v[2] == 0.0
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(v))
        pf, vf, yf = tgt.pose_floats(t)
        assert all(type(x) is float for x in (*pf, *vf, yf))
        assert pf == pytest.approx(tuple(p)) and vf == pytest.approx(tuple(v)) and yf == pytest.approx(yaw)


@pytest.mark.parametrize("kind", _kinds())
def test_every_target_kind_refuses_an_unknown_key_naming_it(kind):
    with pytest.raises(ValueError, match="speed_mps"):
        build_target({"kind": kind, "speed_mps": 1.0}, np.random.default_rng(0))


@pytest.mark.parametrize("model", list(MODELS))
def test_every_sensor_model_builds_and_answers_the_protocol(model):
    cls = MODELS.load(model)
    assert callable(getattr(cls, "from_cfg", None)) and cls.MODEL_KEYS
    s = build_uwb_sensor({"model": model}, np.random.default_rng(0))
    assert isinstance(s, UwbSensor) and s.model == model
    q = quat_from_euler(0.0, 0.0, 0.3)
    ok = 0
    for block in range(20):
        m = s.measure(0.1 * block, block, (0.0, 0.0, -1.5), q, (2.0, 0.5, -0.5), tag_yaw_rad=math.pi)
        assert m is None or isinstance(m, UwbMeasurement)
        if m is not None and m.status == "ok":
            ok += 1
            assert isinstance(m.range_m, float) and m.range_m == pytest.approx(math.sqrt(4.0 + 0.25 + 1.0), abs=0.3)
            assert m.aoa_rad is None or (isinstance(m.aoa_rad, float) and abs(m.aoa_rad) <= math.pi / 2)
            assert m.block == block
    assert ok >= 15  # no dropouts or errors configured
    s.reset()


@pytest.mark.parametrize("model", list(MODELS))
def test_every_sensor_model_refuses_an_unknown_key_and_ignores_the_others_keys(model):
    with pytest.raises(ValueError, match="range_sigma_cm"):
        build_uwb_sensor({"model": model, "range_sigma_cm": 2.0}, np.random.default_rng(0))
    foreign = sorted(other_models_keys(model))
    assert not set(foreign) & set(MODELS.load(model).MODEL_KEYS)
    table = {"model": model, **{k: "not read" for k in foreign}}  # another model's keys: dropped unread
    assert build_uwb_sensor(table, np.random.default_rng(0)).ignored_keys == foreign


@pytest.mark.parametrize("build, table, what", [(build_target, {"kind": "teleport"}, "target.kind"), (build_uwb_sensor, {"model": "lidar"}, "sensor.model")])
def test_an_unknown_name_is_refused_naming_the_choices(build, table, what):
    registry = KINDS if what == "target.kind" else MODELS
    with pytest.raises(ValueError, match=what) as exc:
        build(table, np.random.default_rng(0))
    assert all(name in str(exc.value) for name in registry.names())


def test_a_model_whose_declared_keys_differ_from_what_it_reads_is_a_programming_error():
    from sim.sensors.gaussian import GaussianSensor

    class Forgetful(GaussianSensor):
        MODEL_KEYS = ("range_sigma_m", "aoa_sigma_deg", "range_bias_m", "aoa_bias_deg")  # range_noise_on missing

    with pytest.raises(TypeError, match="range_noise_on"):
        Forgetful.from_cfg({"model": "gaussian"}, np.random.default_rng(0))
