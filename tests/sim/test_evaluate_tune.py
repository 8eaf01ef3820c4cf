"""`uwbf tune` on a tiny search: it runs, checks hold-out seeds, and writes a preset that loads back."""

from __future__ import annotations

import json
import subprocess

from conftest import REPO, uwbf_cmd
from services.follower.config import load_preset
from sim.evaluate.tune import candidates, run_cost


def test_cost_orders_runs():
    good = {"follow_start_s": 8.0, "range_err_rms_m": 0.1, "loc_err_rms_m": 0.05, "aoa_within_15deg_frac": 1.0, "land_events": 0, "hover_events": 0}
    landed = dict(good, land_events=1)
    assert run_cost(good) < run_cost(landed)
    assert run_cost({"follow_start_s": None}) == 10.0


def test_candidates_start_with_the_base_and_are_seeded():
    import numpy as np

    base = {"kp": 1.5, "kd": 0.3, "ki": 0.6}
    a = candidates(base, 4, np.random.default_rng(0))
    b = candidates(base, 4, np.random.default_rng(0))
    assert a[0] == base and a == b and len(a) == 4
    assert all(base[g] / 3 - 1e-3 <= c[g] <= base[g] * 3 + 1e-3 for c in a for g in base)


def test_tiny_tune_writes_a_valid_preset(tmp_path):
    out = tmp_path / "uwbf-tuned.toml"
    p = subprocess.run(
        uwbf_cmd("tune", "--scenario", "paper-sim", "--controller", "paper", "--seeds", "1", "--holdout-seeds", "1",
                 "--candidates", "2", "--duration", "25", "--out", str(out), "--json"),
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["holdout_seeds"] and doc["holdout_seeds"][0] not in (1,)  # checked on a seed it did not tune on
    cfg = load_preset(str(out))
    assert cfg.name == "uwbf-tuned"
    assert (cfg.kp, cfg.kd, cfg.ki) == (doc["best_gains"]["kp"], doc["best_gains"]["kd"], doc["best_gains"]["ki"])
    assert cfg.following_distance_m == 1.5  # the scenario's preset carried over
    assert "hold-out" in out.read_text()


def test_bad_setting_exits_2():
    p = subprocess.run(uwbf_cmd("tune", "--seeds", "0"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "seeds" in p.stderr


def test_params_name_any_numeric_field_and_null_starts_from_the_law_default():
    from services.follower.controllers.uwbf import LAW_DEFAULTS
    from services.follower.config import load_preset
    from sim.evaluate.tune import base_values

    cfg = load_preset("uwbf-sim")
    base = base_values(cfg, ("kp", "ff_gain", "max_accel_m_s2"))
    assert base == {"kp": cfg.kp, "ff_gain": LAW_DEFAULTS["ff_gain"], "max_accel_m_s2": LAW_DEFAULTS["max_accel_m_s2"]}
    tuned = load_preset("uwbf-sim-tuned")
    assert base_values(tuned, ("ff_gain",)) == {"ff_gain": tuned.ff_gain}  # a value in the preset wins


def test_unknown_or_non_numeric_param_exits_2_naming_it():
    p = subprocess.run(uwbf_cmd("tune", "--params", "kp,warp_drive"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "warp_drive" in p.stderr
    p = subprocess.run(uwbf_cmd("tune", "--params", "tracker_aoa_geometry"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "tracker_aoa_geometry" in p.stderr and "numeric" in p.stderr


def test_candidates_stay_inside_the_config_bounds():
    import numpy as np

    from services.follower.config import load_preset
    from sim.evaluate.tune import field_bounds

    assert field_bounds("ff_gain") == (0.0, 3.0) and field_bounds("kp") == (0.0, 100.0)
    base = {"ff_gain": 2.5, "kp": 1.0}
    cs = candidates(base, 40, np.random.default_rng(1), {g: field_bounds(g) for g in base})
    assert max(c["ff_gain"] for c in cs) == 3.0  # 2.5 x up to 3 would leave the field's range: clipped
    for c in cs:  # every candidate is a config the follower accepts
        load_preset("uwbf-sim-tuned").with_overrides(c)
