"""FollowerConfig presets, overrides and validation; the controller registry."""

from __future__ import annotations

import pytest

from services.follower.config import FollowerConfig, load_preset
from services.follower.controllers import CONTROLLERS, make_controller
from services.follower.controllers.paper import PaperController


def test_paper_sim_preset():
    c = load_preset("paper-sim")
    assert (c.following_distance_m, c.flight_height_m, c.kp, c.kd, c.ki) == (1.5, 2.0, 1.5, 0.3, 0.6)
    assert (c.tag_height_m, c.antenna_height_m, c.integral_latch_m, c.heading_every_n, c.takeoff_tolerance_m) == (0.0, 0.0, None, 1, 0.05)
    assert c.name == "paper-sim" and (c.hover_after_s, c.land_after_s) == (0.5, 3.0)


def test_paper_real_preset():
    c = load_preset("paper-real")
    assert (c.following_distance_m, c.flight_height_m, c.kp, c.kd, c.ki) == (1.2, 0.4, 2.5, 0.4, 2.0)
    assert (c.tag_height_m, c.antenna_height_m, c.integral_latch_m, c.heading_every_n, c.takeoff_tolerance_m) == (0.45, 0.24, 0.05, 3, 0.1)


def test_overrides_convert_and_validate():
    c = load_preset("paper-real").with_overrides({"kp": "2.0", "integral_latch_m": "null", "aoa_sign": -1})
    assert c.kp == 2.0 and c.integral_latch_m is None and c.aoa_sign == -1
    assert load_preset("paper-real").kp == 2.5  # the preset is unchanged


@pytest.mark.parametrize(
    "overrides,field",
    [
        ({"kp": "fast"}, "kp"),
        ({"kp": -1.0}, "kp"),
        ({"aoa_sign": 2}, "aoa_sign"),
        ({"heading_every_n": 0}, "heading_every_n"),
        ({"nonsense_m": 1.0}, "nonsense_m"),
        ({"flight_height_m": 50.0}, "flight_height_m"),  # above the ceiling
        ({"land_after_s": 0.2}, "land_after_s"),  # shorter than hover_after_s
        ({"close_kp": -1.0}, "close_kp"),  # the uwbf law's stop-braking and take-off settings (issue 16)
        ({"close_from_m": "far"}, "close_from_m"),
        ({"radial_release_m": -0.1}, "radial_release_m"),
        ({"ff_fade_m": -0.1}, "ff_fade_m"),
        ({"close_lead_s": -0.1}, "close_lead_s"),
        ({"radial_from_range": 1.5}, "radial_from_range"),
        ({"observe_max_climb_m_s": -0.1}, "observe_max_climb_m_s"),
        ({"tracker_range_sigma_m": 0.0}, "tracker_range_sigma_m"),
        ({"ff_tau_s": -0.5}, "ff_tau_s"),  # the feed-forward's low-pass and caution
        ({"ff_caution": -1.0}, "ff_caution"),
    ],
)
def test_bad_overrides_name_the_field(overrides, field):
    with pytest.raises(ValueError, match=f"`{field}`"):
        load_preset("paper-sim").with_overrides(overrides)


def test_load_by_path_and_unknown_name(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('following_distance_m = 2.5\nflight_height_m = 1.0\n')
    c = load_preset(str(p))
    assert c.name == "mine" and c.following_distance_m == 2.5 and c.kp == FollowerConfig().kp
    with pytest.raises(ValueError, match="paper-real, paper-sim"):
        load_preset("no-such-preset")
    p.write_text("kp = [")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_preset(str(p))


def test_direct_construction_checks_cross_fields():
    with pytest.raises(ValueError, match="min_distance_m"):
        FollowerConfig(min_distance_m=2.0, following_distance_m=1.5)


def test_controller_registry():
    assert isinstance(make_controller("paper", load_preset("paper-sim")), PaperController)
    assert CONTROLLERS["uwbf"] == "services.follower.controllers.uwbf:UwbfController"
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        make_controller("pid", load_preset("paper-sim"))


def test_the_uwbf_law_and_tracker_settings_reach_the_controller():
    c = load_preset("uwbf-sim").with_overrides(
        {"close_kp": "4", "close_from_m": 0.02, "radial_release_m": 0.05, "ff_fade_m": 0.1, "radial_from_range": 0.5,
         "observe_max_climb_m_s": 0.2, "tracker_range_sigma_m": 0.015, "close_lead_s": 0.3}
    )
    ctrl = make_controller("uwbf", c)
    p = ctrl.params
    assert (p.close_kp, p.close_from_m, p.radial_release_m, p.ff_fade_m, p.radial_from_range, p.observe_max_climb_m_s) == (4.0, 0.02, 0.05, 0.1, 0.5, 0.2)
    assert ctrl.tracker.params.range_sigma_m == 0.015
    assert p.close_lead_s == 0.3
    assert make_controller("uwbf", load_preset("uwbf-sim")).tracker.params.range_sigma_m == 0.03  # null: the tracker's


def test_the_feed_forward_settings_reach_the_law():
    """ff_tau_s and ff_caution: null keeps the law's defaults (no low-pass, caution 1), a value reaches the law."""
    bare = make_controller("uwbf", load_preset("uwbf-sim"))
    assert (bare.params.ff_tau_s, bare.params.ff_caution, bare._ff_filter) == (0.0, 1.0, None)
    ctrl = make_controller("uwbf", load_preset("uwbf-sim").with_overrides({"ff_tau_s": "0.4", "ff_caution": 3}))
    assert (ctrl.params.ff_tau_s, ctrl.params.ff_caution) == (0.4, 3.0)
    assert ctrl._ff_filter is not None
