"""The scenario loader (sim/scenarios): settings that must agree between the sensor and the follower are written
once and derived, and a contradicting pair is refused naming both keys."""

from __future__ import annotations

import pytest

from sim.scenarios import ScenarioError, load_scenario, names, parse_scenario
from sim.world import follower_config


def _doc(sensor: dict, follower: dict | None = None) -> dict:
    return {"name": "x", "duration_s": 1.0, "target": {"kind": "paper"}, "sensor": sensor, "follower": follower or {}}


@pytest.mark.parametrize("sensor, want", [({}, "array"), ({"aoa_geometry": "3d"}, "array"), ({"aoa_geometry": "planar"}, "planar")])
def test_tracker_aoa_geometry_follows_the_sensor(sensor, want):
    sc = parse_scenario(_doc({"model": "gaussian", **sensor}))
    assert sc.follower_overrides["tracker_aoa_geometry"] == want
    assert follower_config(sc).tracker_aoa_geometry == want


def test_an_agreeing_follower_value_is_accepted_a_contradicting_one_refused():
    parse_scenario(_doc({"aoa_geometry": "planar"}, {"tracker_aoa_geometry": "planar"}))
    with pytest.raises(ScenarioError, match=r"tracker_aoa_geometry = 'array' contradicts sensor.aoa_geometry = 'planar'"):
        parse_scenario(_doc({"aoa_geometry": "planar"}, {"tracker_aoa_geometry": "array"}))
    with pytest.raises(ScenarioError, match="sensor.aoa_geometry = 'round'"):
        parse_scenario(_doc({"aoa_geometry": "round"}))


def test_a_sensor_override_carries_its_geometry_to_the_tracker(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[sensor]\nmodel = "measured"\nchannel = 5\n')  # the real kit: the two-antenna baseline
    sc = load_scenario("paper-sim")
    assert sc.follower_overrides["tracker_aoa_geometry"] == "planar"
    assert sc.with_overrides(sensor=str(p)).follower_overrides["tracker_aoa_geometry"] == "array"
    bad = parse_scenario(_doc({"aoa_geometry": "3d"}, {"tracker_aoa_geometry": "array"}))
    with pytest.raises(ScenarioError, match="--sensor"):
        q = tmp_path / "planar.toml"
        q.write_text('[sensor]\nmodel = "gaussian"\naoa_geometry = "planar"\n')
        bad.with_overrides(sensor=str(q))


def test_no_shipped_scenario_writes_the_tracker_geometry_itself():
    for n in names():
        sc = load_scenario(n)
        assert "tracker_aoa_geometry" not in sc.follower, n


@pytest.mark.parametrize("period_s", [0.1, 0.2])
def test_the_lockstep_follower_ticks_once_per_uwb_block_of_the_scenario(period_s):
    import numpy as np

    from sim.evaluate import run_scenario

    doc = _doc({"model": "gaussian", "aoa_geometry": "planar", "block_period_s": period_s})
    r = run_scenario(parse_scenario({**doc, "duration_s": 3.0}), seed=1)
    status_t, uwb_t = r.traces.st_t, r.traces.uwb_t
    assert np.diff(uwb_t) == pytest.approx(period_s)
    assert np.diff(status_t) == pytest.approx(period_s)
    # half a block after each block
    assert (status_t[0] - uwb_t[0]) % period_s == pytest.approx(period_s / 2)
