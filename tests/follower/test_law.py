"""The control laws: the paper's equations (3, 6, 7, 8) and the real node's latch / heading decimation against
hand-computed values; the filters the uwbf law is built from; the laws' parameter structs; every registered law
against the Controller protocol."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.vehicle import VehicleState
from services.follower.config import load_preset, preset_names
from services.follower.controllers import CONTROLLERS, law_params, make_controller
from services.follower.controllers.base import ControlCommand, Controller, MountedMeasurement
from services.follower.controllers.paper import PaperController, PaperParams
from services.follower.controllers.uwbf import LAW_DEFAULTS, UwbfParams
from services.follower.filters import LowPass, ReversalDetector, ScalarIntegrator, SlewLimiter, VectorIntegrator
from services.follower.inputs import mount_aoa_rad
from services.geometry import antenna_height_above_tag_m, planar_range_m, wrap_pi


def _veh(x=0.0, y=0.0, z=0.0, yaw=0.0) -> VehicleState:
    return VehicleState(stamp=0.0, x_m=x, y_m=y, z_m=z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=yaw, armed=True, flight_mode="OFFBOARD")


def test_eq3_height_difference_uses_ned_z_antenna_and_tag_heights():
    # dh = (-z_ned + h_d) - h_t = (2.0 + 0.24) - 0.45 = 1.79
    assert antenna_height_above_tag_m(-2.0, 0.24, 0.45) == pytest.approx(1.79)


def test_eq3_planar_range_hand_values():
    # 3-4-5: z_ned = -3.21, h_d = 0.24, h_t = 0.45 -> dh = 3.0; rho = 5 -> rho* = 4
    assert planar_range_m(5.0, antenna_height_above_tag_m(-3.21, 0.24, 0.45)) == pytest.approx(4.0)
    # rho = 2.5, dh = 1.79: sqrt(6.25 - 3.2041) = sqrt(3.0459) = 1.7452507
    assert planar_range_m(2.5, 1.79) == pytest.approx(1.7452507, abs=1e-7)
    # the sign of dh does not matter (tag above the antenna)
    assert planar_range_m(5.0, -3.0) == pytest.approx(4.0)


@pytest.mark.parametrize("rho", [2.9, 3.0, 0.0])
def test_eq3_no_planar_range_when_slant_not_above_height_difference(rho):
    assert planar_range_m(rho, 3.0) is None


def test_eq6_pid_with_stamp_dt_and_no_derivative_on_the_first_sample():
    c = PaperController(load_preset("paper-sim"))  # Kp 1.5, Kd 0.3, Ki 0.6, rho_w 1.5, h_d = h_t = 0
    v = _veh(z=0.0)  # dh = 0: rho* = rho
    # k=1: d = 1.0, I = 1.0, no derivative, integral over the nominal 0.1 s: 1.5 + 0.6 * 1.0 * 0.1 = 1.56
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.5, 0.0), v, 1.0)
    assert out.diagnostics.range_error_m == pytest.approx(1.0)
    assert out.diagnostics.speed_cmd_m_s == pytest.approx(1.56)
    # the same range measured and controlled on; the integral term Ki I dt = 0.6 * 1.0 * 0.1, in m/s
    assert out.diagnostics.measured_planar_range_m == out.diagnostics.control_range_m == pytest.approx(2.5)
    assert out.diagnostics.integral_speed_m_s == pytest.approx(0.06) and out.diagnostics.integral_sum_m == pytest.approx(1.0)
    # k=2 (dt 0.2): d = 0.5, I = 1.5: 0.75 + 0.3 (0.5 - 1.0) / 0.2 + 0.6 * 1.5 * 0.2 = 0.18
    out = c.on_measurement(MountedMeasurement(1.2, 2, 2.0, 0.0), v, 1.2)
    assert out.diagnostics.integral_sum_m == pytest.approx(1.5)
    assert out.diagnostics.speed_cmd_m_s == pytest.approx(0.18)
    # k=3 (dt 0.1): d = -0.2, I = 1.3: -0.3 + 0.3 (-0.7) / 0.1 + 0.6 * 1.3 * 0.1 = -2.322
    out = c.on_measurement(MountedMeasurement(1.3, 3, 1.3, 0.0), v, 1.3)
    assert out.diagnostics.speed_cmd_m_s == pytest.approx(-2.322)
    # reset: the next sample is a first sample again
    c.reset()
    out = c.on_measurement(MountedMeasurement(1.4, 4, 2.5, 0.0), v, 1.4)
    assert out.diagnostics.speed_cmd_m_s == pytest.approx(1.56)


def test_eqs7_8_velocity_along_bearing_yaw_setpoint_height_and_target_estimate():
    c = PaperController(load_preset("paper-sim"))
    v = _veh(x=1.0, y=2.0, z=0.0, yaw=0.5)
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.5, 0.25), v, 1.0)
    # theta = 0.25 + 0.5 = 0.75; cos = 0.7316889, sin = 0.6816388; V_s = 1.56
    assert out.diagnostics.theta_rad == pytest.approx(0.75)
    assert out.vx_m_s == pytest.approx(1.56 * 0.7316889)
    assert out.vy_m_s == pytest.approx(1.56 * 0.6816388)
    assert out.yaw_rad == pytest.approx(0.75)
    assert out.z_m == -2.0 and out.x_m is None and out.y_m is None
    # target = drone + rho* (cos, sin) theta = (1 + 2.5 * 0.7316889, 2 + 2.5 * 0.6816388)
    assert out.diagnostics.target_x_m == pytest.approx(2.8292222)
    assert out.diagnostics.target_y_m == pytest.approx(3.7040969)


def test_eq8_bearing_wraps():
    c = PaperController(load_preset("paper-sim"))
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.5, 0.5), _veh(yaw=3.0), 1.0)
    assert out.yaw_rad == pytest.approx(3.5 - 2 * math.pi)  # -2.7831853
    assert wrap_pi(math.pi) == pytest.approx(math.pi) and wrap_pi(-math.pi) == pytest.approx(math.pi)


def test_no_planar_range_holds_still():
    c = PaperController(load_preset("paper-sim"))
    out = c.on_measurement(MountedMeasurement(1.0, 1, 1.5, 0.2), _veh(z=-2.0, yaw=0.3), 1.0)  # rho 1.5 < dh 2.0
    assert out.diagnostics.measured_planar_range_m is None and out.diagnostics.control_range_m is None
    assert (out.vx_m_s, out.vy_m_s, out.z_m, out.yaw_rad) == (0.0, 0.0, -2.0, 0.3)


def test_real_node_integral_latch():
    c = PaperController(load_preset("paper-real"))  # Kp 2.5, Kd 0.4, Ki 2.0, rho_w 1.2, h_d 0.24, h_t 0.45
    v = _veh(z=-0.21)  # dh = 0.21 + 0.24 - 0.45 = 0
    # d = 0.3: the latch is still off -> I = 0: V = 2.5 * 0.3 = 0.75
    out = c.on_measurement(MountedMeasurement(0.0, 1, 1.5, 0.0), v, 0.0)
    assert out.diagnostics.integral_sum_m == 0.0 and out.diagnostics.speed_cmd_m_s == pytest.approx(0.75)
    # d = 0.04 <= 0.05: latched on, I = 0.04: 0.1 + 0.4 (0.04 - 0.3) / 0.1 + 2.0 * 0.04 * 0.1 = -0.932
    out = c.on_measurement(MountedMeasurement(0.1, 2, 1.24, 0.0), v, 0.1)
    assert out.diagnostics.integral_sum_m == pytest.approx(0.04) and out.diagnostics.speed_cmd_m_s == pytest.approx(-0.932)
    # d = 0.2: stays on, I = 0.24: 0.5 + 0.4 * 0.16 / 0.1 + 2.0 * 0.24 * 0.1 = 1.188
    out = c.on_measurement(MountedMeasurement(0.2, 3, 1.4, 0.0), v, 0.2)
    assert out.diagnostics.integral_sum_m == pytest.approx(0.24) and out.diagnostics.speed_cmd_m_s == pytest.approx(1.188)
    out = c.on_measurement(MountedMeasurement(0.3, 4, 2.2, 0.0), v, 0.3)  # d = 1.0 far outside the latch
    assert out.diagnostics.integral_sum_m == pytest.approx(1.24)


def test_real_node_heading_every_third_step():
    c = PaperController(load_preset("paper-real"))
    v = _veh(z=-0.21, yaw=0.2)
    thetas = [c.on_measurement(MountedMeasurement(0.1 * k, k, 2.0, 0.3), v, 0.1 * k).diagnostics.theta_rad for k in range(6)]
    assert thetas == pytest.approx([0.5, 0.2, 0.2, 0.5, 0.2, 0.2])


def test_mounting_sign_and_yaw_offset():
    assert mount_aoa_rad(0.3, -1, 0.1) == pytest.approx(-0.2)
    assert mount_aoa_rad(0.3, 1, math.pi / 2) == pytest.approx(0.3 + math.pi / 2)
    assert mount_aoa_rad(3.0, 1, 0.5) == pytest.approx(3.5 - 2 * math.pi)


def test_mounting_is_applied_by_the_core():
    from .harness import follow_rig

    rig = follow_rig(aoa_sign=-1, antenna_yaw_offset_rad=0.1)
    rig.aoa_rad = 0.3
    rig.step()
    rig.tick()
    assert rig.last_status().aoa_rad == pytest.approx(-0.2)


def test_calibration_file_corrects_range_and_antenna_angle(tmp_path):
    from services.uwb_driver.calibration import Calibration

    path = tmp_path / "cal.json"
    # constant tables: measured range reads 0.1 m long; the true antenna angle is 0.05 rad more than measured
    Calibration(5, (0.0, 10.0), (-1.0, 1.0), ((0.05, 0.05), (0.05, 0.05)), ((0.1, 0.1), (0.1, 0.1))).save(path)
    cfg = load_preset("paper-sim").with_overrides({"calibration_file": str(path), "aoa_sign": -1, "antenna_yaw_offset_rad": 0.2})
    c = PaperController(cfg)
    # body AoA 0.5 = -1 * antenna + 0.2 -> antenna -0.3; corrected -0.25 -> body 0.45; range 2.6 -> 2.5
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.6, 0.5), _veh(z=0.0), 1.0)
    assert out.diagnostics.measured_planar_range_m == pytest.approx(2.5)
    assert out.diagnostics.aoa_rad == pytest.approx(0.45)
    with pytest.raises(ValueError, match="missing.json"):
        PaperController(cfg.with_overrides({"calibration_file": str(tmp_path / "missing.json")}))


# --- the filters (services/follower/filters.py) ---------------------------------------------------------------


def test_low_pass_first_value_passes_then_one_time_constant_is_halfway():
    f = LowPass(0.2)
    assert np.array_equal(f.step(np.array([1.0, -2.0]), 0.1), [1.0, -2.0])
    # a = dt / (tau + dt) = 0.2 / 0.4 = 0.5: halfway to the new input
    assert f.step(np.array([3.0, 0.0]), 0.2) == pytest.approx([2.0, -1.0])
    assert f.step(np.array([9.0, 9.0]), 0.0) == pytest.approx([2.0, -1.0])  # no time: no change
    f.reset()
    assert np.array_equal(f.step(np.array([5.0, 5.0]), 0.1), [5.0, 5.0])
    with pytest.raises(ValueError, match="time constant"):
        LowPass(0.0)


def test_vector_integrator_clamps_its_contribution_keeping_the_direction():
    i = VectorIntegrator(gain=0.5, limit=0.3)
    i.add(np.array([0.4, 0.0]), 0.5)  # I = (0.2, 0): contribution 0.1 m/s
    assert i.output() == pytest.approx([0.1, 0.0])
    i.add(np.array([3.0, 4.0]), 1.0)  # I = (3.2, 4.0): |0.5 I| = 2.56 > 0.3 -> scaled to 0.3
    out = i.output()
    assert math.hypot(*out) == pytest.approx(0.3)
    assert out[1] / out[0] == pytest.approx(4.0 / 3.2)
    i.reset()
    assert np.array_equal(i.output(), [0.0, 0.0])
    free = VectorIntegrator(gain=0.0, limit=0.3)  # no gain: nothing to clamp, the integral still counts
    free.add(np.array([10.0, 0.0]), 1.0)
    assert np.array_equal(free.value, [10.0, 0.0])


def test_scalar_integrator_bounds_gain_times_integral():
    i = ScalarIntegrator(gain=2.0, limit=0.5)
    i.add(0.1, 0.5)
    assert i.output() == pytest.approx(0.1)
    i.add(10.0, 1.0)
    assert i.value == pytest.approx(0.25) and i.output() == pytest.approx(0.5)
    i.add(-100.0, 1.0)
    assert i.output() == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="gain"):
        ScalarIntegrator(gain=0.0, limit=0.5)


def test_slew_limiter_speeds_up_slowly_and_brakes_harder():
    s = SlewLimiter(max_rate=5.0, brake_factor=3.0)
    assert np.array_equal(s.step(np.array([2.0, 0.0]), 0.1), [2.0, 0.0])  # the first passes
    assert s.step(np.array([4.0, 0.0]), 0.1) == pytest.approx([2.5, 0.0])  # +5 m/s^2 * 0.1 s
    assert s.step(np.array([0.0, 0.0]), 0.1) == pytest.approx([1.0, 0.0])  # braking: 3 x 0.5 m/s
    assert s.step(np.array([1.0, 0.3]), 0.1) == pytest.approx([1.0, 0.3])  # within the bound: unchanged
    assert np.array_equal(s.step(np.array([9.0, 9.0]), 0.0), [9.0, 9.0])  # no time: not limited (and remembered)
    s.reset()
    assert np.array_equal(s.step(np.array([-3.0, 0.0]), 0.1), [-3.0, 0.0])


def test_reversal_detector_needs_speed_and_more_than_90_degrees():
    r = ReversalDetector(min_speed_m_s=0.3)
    assert not r.step(np.array([1.0, 0.0]))
    assert not r.step(np.array([0.1, 1.0]))  # 84 deg: a turn, not a reversal
    assert r.step(np.array([-1.0, -0.2]))  # (-1, -0.2) . (0.1, 1) < 0: more than 90 deg from the last direction
    assert not r.step(np.array([0.2, 0.0]))  # too slow: no direction, not remembered
    assert not r.step(np.array([-1.0, 0.0]))  # compared with (-1, -0.2), not with the slow one
    r.reset()
    assert not r.step(np.array([1.0, 0.0]))


# --- the laws' parameters ---------------------------------------------------------------------------------------


def test_paper_params_are_the_config_fields():
    cfg = load_preset("paper-real")
    p = PaperParams.from_config(cfg)
    assert (p.kp, p.kd, p.ki, p.following_distance_m, p.integral_latch_m, p.heading_every_n) == (
        cfg.kp, cfg.kd, cfg.ki, cfg.following_distance_m, cfg.integral_latch_m, cfg.heading_every_n)
    assert PaperController(cfg).params == p


def test_uwbf_params_default_where_the_config_is_null_and_name_the_thresholds():
    cfg = load_preset("uwbf-sim")
    p = UwbfParams.from_config(cfg.with_overrides({"ff_gain": 1.2, "max_accel_m_s2": None}))
    assert p.ff_gain == 1.2 and p.max_accel_m_s2 == LAW_DEFAULTS["max_accel_m_s2"] == 5.0
    assert (p.turn_reset_speed_m_s, p.range_max_age_s, p.yaw_min_distance_m) == (0.3, 0.5, 0.2)
    assert p.kp == cfg.kp and p.following_distance_m == cfg.following_distance_m
    assert "kp" not in LAW_DEFAULTS  # the gains have no law default: the config always has them


def test_law_params_refuses_a_field_the_config_does_not_have():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Odd:
        no_such_field_m: float

    with pytest.raises(ValueError, match="no_such_field_m"):
        law_params(Odd, load_preset("paper-sim"))


# --- every registered law against the Controller protocol ------------------------------------------------------


def _check_command(cmd) -> None:
    assert cmd is None or isinstance(cmd, ControlCommand), cmd
    if cmd is None:
        return
    for name in ("vx_m_s", "vy_m_s", "x_m", "y_m", "z_m", "yaw_rad"):
        v = getattr(cmd, name)
        assert v is None or (isinstance(v, float) and math.isfinite(v)), (name, v)


@pytest.mark.parametrize("preset", preset_names())
@pytest.mark.parametrize("name", CONTROLLERS.names())
def test_every_registered_controller_builds_from_every_preset_and_keeps_the_protocol(name, preset):
    law = make_controller(name, load_preset(preset))
    assert isinstance(law, Controller) and law.name == name
    assert law.reset() is None
    flying = _veh(x=0.0, y=0.0, z=-2.0, yaw=0.1)
    # a target 3 m ahead: slant range with the preset's heights
    cfg = load_preset(preset)
    dh = antenna_height_above_tag_m(-2.0, cfg.antenna_height_m, cfg.tag_height_m)
    rng = math.hypot(3.0, dh)
    assert law.observe(MountedMeasurement(0.0, 0, rng, 0.05), flying, 0.0) is None
    commanded = 0
    for k in range(1, 12):
        cmd = law.on_measurement(MountedMeasurement(0.1 * k, k, rng, 0.05 if k % 4 else None), flying, 0.1 * k)
        _check_command(cmd)
        commanded += cmd is not None
        _check_command(law.on_tick(flying, 0.1 * k + 0.05))
    assert commanded > 0  # every law commands on a steady target
    assert law.reset() is None
    _check_command(law.on_tick(flying, 2.0))


def test_an_unknown_controller_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="unknown controller 'pid'") as err:
        make_controller("pid", load_preset("paper-sim"))
    assert {"paper", "uwbf"} <= set(CONTROLLERS.names())
    assert all(name in str(err.value) for name in CONTROLLERS.names())
