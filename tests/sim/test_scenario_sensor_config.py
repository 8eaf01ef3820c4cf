"""The tracker learns the sensor from FollowerConfig.tracker_* fields (no guess from the preset's name)."""

from __future__ import annotations

import math

import pytest

from services.follower.config import FollowerConfig, load_preset
from services.follower.controllers.uwbf import UwbfController
from sim.scenarios import load_scenario
from sim.world import follower_config


def test_fields_reach_the_tracker():
    cfg = FollowerConfig(tracker_aoa_geometry="planar", tracker_average_n=1, tracker_aoa_sigma_deg=4.0, tracker_accel_psd_m2_s3=0.7)
    p = UwbfController(cfg).tracker.params
    assert (p.aoa_geometry, p.average_n) == ("planar", 1)
    assert p.aoa_sigma_rad == pytest.approx(math.radians(4.0)) and p.accel_psd_m2_s3 == pytest.approx(0.7)


def test_the_name_no_longer_decides():
    # a config named like the simulation preset but without tracker fields: the real device's defaults
    p = UwbfController(load_preset("paper-sim")).tracker.params
    assert (p.aoa_geometry, p.average_n) == ("array", 10)


@pytest.mark.parametrize("name", ["paper-sim", "paper-sim-gps", "paper-high-noise", "paper-sim-stop", "circle", "figure8", "stop-and-go", "random-walk", "paper-real"])
def test_scenarios_match_their_sensor(name):
    sc = load_scenario(name)
    planar = sc.sensor.get("aoa_geometry") == "planar"
    for cfg_name in (None, "uwbf-sim-tuned", "uwbf-real"):
        p = UwbfController(follower_config(sc.with_overrides(config=cfg_name) if cfg_name else sc)).tracker.params
        assert p.aoa_geometry == ("planar" if planar else "array")
        assert p.average_n == (1 if planar else 10)


@pytest.mark.parametrize("bad", [{"tracker_average_n": 0}, {"tracker_average_n": 65}, {"tracker_aoa_geometry": "round"}, {"tracker_aoa_sigma_deg": 0}])
def test_bad_values_name_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        FollowerConfig().with_overrides(bad)


def test_imm_settings_come_from_the_follower_config_and_are_validated():
    import pytest

    from services.follower.config import load_preset
    from services.follower.controllers import make_controller

    cfg = load_preset("uwbf-sim-tuned").with_overrides({"tracker_imm_high_factor": 10.0, "tracker_imm_p_enter": 0.01, "tracker_imm_p_leave": 0.4})
    p = make_controller("uwbf", cfg).tracker.params
    assert (p.imm_high_factor, p.imm_p_enter, p.imm_p_leave) == (10.0, 0.01, 0.4)
    default = make_controller("uwbf", load_preset("uwbf-sim-tuned")).tracker.params
    assert default.imm_high_factor == 30.0  # the controller's default when the config says nothing
    with pytest.raises(ValueError, match="tracker_imm_p_enter"):
        load_preset("uwbf-sim-tuned").with_overrides({"tracker_imm_p_enter": 1.5})


def test_presets_describe_the_physical_set_up_and_the_scenario_its_sensor():
    """uwbf-sim-tuned has the tag on the ground like every physical set-up; the paper's planar-range sensor is
    modelled by its scenarios (follower tag height = flight height there), not by the preset."""
    for preset in ("uwbf-sim", "uwbf-sim-tuned", "paper-sim"):
        assert load_preset(preset).tag_height_m == 0.0
    for name in ("paper-sim", "paper-sim-gps", "paper-high-noise"):
        sc = load_scenario(name).with_overrides(controller="uwbf", config="uwbf-sim-tuned")
        cfg = follower_config(sc)
        assert cfg.tag_height_m == cfg.flight_height_m == 2.0
