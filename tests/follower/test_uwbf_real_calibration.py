"""The uwbf-real preset's bench calibration: the shipped file, where it comes from, and what it does to the law.

The file (services/follower/presets/uwb-ch5-range-calibration.json) is the range table `uwbf uwb characterize`
fits on the static CH5 bench recordings, with the AoA table left at zero (the real flights say the static AoA
table does not transfer: docs/beyond-the-paper.md). The paper's presets stay uncalibrated: they are the baseline.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import DATASETS, REPO
from schemas.vehicle import VehicleState
from services.follower.config import load_preset
from services.follower.controllers import make_controller
from services.follower.controllers.base import MountedMeasurement
from services.uwb_driver.calibration import Calibration

CAL = REPO / "services" / "follower" / "presets" / "uwb-ch5-range-calibration.json"
ROOT = DATASETS / "uwb-characterization"
needs_data = pytest.mark.skipif(not ROOT.is_dir(), reason="shared/datasets/uwb-characterization not available")


def test_uwbf_real_points_at_the_shipped_range_only_calibration():
    cfg = load_preset("uwbf-real")
    assert cfg.calibration_file is not None and (REPO / cfg.calibration_file).resolve() == CAL.resolve()
    cal = Calibration.load(CAL)
    assert cal.channel == 5 and cal.fade_m is None  # clamped at the 1.5 m row: the drone flies at 1.2 m
    assert all(v == 0.0 for row in cal.aoa_correction_rad for v in row)  # range only
    # the CH5 model's short range: about 2 cm at 1.5 m straight ahead (measured - true)
    assert -0.03 < cal.range_bias_m[0][cal.aoa_knots_rad.index(0.0)] < -0.01
    for name in ("paper-real", "paper-sim"):
        assert load_preset(name).calibration_file is None  # the baseline is the paper's own, uncalibrated


@needs_data
def test_the_shipped_table_is_the_characterization_fit():
    """Regenerates the table from the recordings (the same fit `uwbf uwb characterize` writes) and compares."""
    from services.uwb_driver import characterize as ch
    from services.uwb_driver.dataset import load_channel

    fit = ch.fit_channel(load_channel(ROOT, 5), 5, fade_m=None)
    shipped = Calibration.load(CAL)
    assert shipped.range_knots_m == fit.range_knots_m and shipped.aoa_knots_rad == fit.aoa_knots_rad
    np.testing.assert_allclose(np.array(shipped.range_bias_m), np.array(fit.range_bias_m), atol=1e-12)
    assert shipped.aoa_valid_rad == fit.aoa_valid_rad
    assert "uwb-characterization" in json.loads(CAL.read_text())["source"]


def test_the_law_controls_on_the_corrected_range():
    """The same sample with and without the calibration: the measured planar range the law holds grows by the
    table's bias (the tracker gets the same correction)."""
    cfg = load_preset("uwbf-real")
    bare = cfg.with_overrides({"calibration_file": None})
    v = VehicleState(stamp=0.0, x_m=0.0, y_m=0.0, z_m=-0.4, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.0, armed=True)
    out = {}
    for name, c in (("cal", cfg), ("bare", bare)):
        ctrl = make_controller("uwbf", c)
        assert (ctrl.tracker.calibration is not None) == (name == "cal")
        cmd = None
        for k in range(20):
            m = MountedMeasurement(stamp=0.1 * k, block=k, range_m=1.25, aoa_rad=0.0)
            cmd = ctrl.on_measurement(m, VehicleState(**{**_fields(v), "stamp": 0.1 * k}), 0.1 * k)
        out[name] = cmd.diagnostics.measured_planar_range_m
    bias = Calibration.load(CAL).correct(1.25, 0.0)[0] - 1.25
    assert 0.01 < bias < 0.03
    dh = 0.4 + 0.24 - 0.45
    assert out["bare"] == pytest.approx(math.sqrt(1.25**2 - dh**2), abs=1e-9)
    assert out["cal"] == pytest.approx(math.sqrt((1.25 + bias) ** 2 - dh**2), abs=1e-9)


def test_the_relative_path_is_read_beside_the_preset_from_any_directory(tmp_path, monkeypatch):
    """The preset names the file relative to itself: it is found from any working directory."""
    monkeypatch.chdir(tmp_path)
    cfg = load_preset("uwbf-real")
    assert Path(cfg.calibration_file).resolve() == CAL.resolve()
    assert make_controller("uwbf", cfg).tracker.calibration is not None


def _fields(v: VehicleState) -> dict:
    import msgspec

    return msgspec.structs.asdict(v)
