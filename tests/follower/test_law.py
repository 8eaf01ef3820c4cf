"""The paper's equations (3, 6, 7, 8) and the real node's latch / heading decimation, against hand-computed values."""

from __future__ import annotations

import math

import pytest

from schemas.vehicle import VehicleState
from services.follower.config import load_preset
from services.follower.controllers.base import MountedMeasurement
from services.follower.controllers.paper import PaperController, antenna_height_above_tag_m, planar_range_m, wrap_pi
from services.follower.inputs import mount_aoa_rad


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
    assert out.status["range_error_m"] == pytest.approx(1.0)
    assert out.status["speed_cmd_m_s"] == pytest.approx(1.56)
    # k=2 (dt 0.2): d = 0.5, I = 1.5: 0.75 + 0.3 (0.5 - 1.0) / 0.2 + 0.6 * 1.5 * 0.2 = 0.18
    out = c.on_measurement(MountedMeasurement(1.2, 2, 2.0, 0.0), v, 1.2)
    assert out.status["integral_m_s"] == pytest.approx(1.5)
    assert out.status["speed_cmd_m_s"] == pytest.approx(0.18)
    # k=3 (dt 0.1): d = -0.2, I = 1.3: -0.3 + 0.3 (-0.7) / 0.1 + 0.6 * 1.3 * 0.1 = -2.322
    out = c.on_measurement(MountedMeasurement(1.3, 3, 1.3, 0.0), v, 1.3)
    assert out.status["speed_cmd_m_s"] == pytest.approx(-2.322)
    # reset: the next sample is a first sample again
    c.reset()
    out = c.on_measurement(MountedMeasurement(1.4, 4, 2.5, 0.0), v, 1.4)
    assert out.status["speed_cmd_m_s"] == pytest.approx(1.56)


def test_eqs7_8_velocity_along_bearing_yaw_setpoint_height_and_target_estimate():
    c = PaperController(load_preset("paper-sim"))
    v = _veh(x=1.0, y=2.0, z=0.0, yaw=0.5)
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.5, 0.25), v, 1.0)
    # theta = 0.25 + 0.5 = 0.75; cos = 0.7316889, sin = 0.6816388; V_s = 1.56
    assert out.status["theta_rad"] == pytest.approx(0.75)
    assert out.vx_m_s == pytest.approx(1.56 * 0.7316889)
    assert out.vy_m_s == pytest.approx(1.56 * 0.6816388)
    assert out.yaw_rad == pytest.approx(0.75)
    assert out.z_m == -2.0 and out.x_m is None and out.y_m is None
    # target = drone + rho* (cos, sin) theta = (1 + 2.5 * 0.7316889, 2 + 2.5 * 0.6816388)
    assert out.status["target_x_m"] == pytest.approx(2.8292222)
    assert out.status["target_y_m"] == pytest.approx(3.7040969)


def test_eq8_bearing_wraps():
    c = PaperController(load_preset("paper-sim"))
    out = c.on_measurement(MountedMeasurement(1.0, 1, 2.5, 0.5), _veh(yaw=3.0), 1.0)
    assert out.yaw_rad == pytest.approx(3.5 - 2 * math.pi)  # -2.7831853
    assert wrap_pi(math.pi) == pytest.approx(math.pi) and wrap_pi(-math.pi) == pytest.approx(math.pi)


def test_no_planar_range_holds_still():
    c = PaperController(load_preset("paper-sim"))
    out = c.on_measurement(MountedMeasurement(1.0, 1, 1.5, 0.2), _veh(z=-2.0, yaw=0.3), 1.0)  # rho 1.5 < dh 2.0
    assert out.status["planar_range_m"] is None
    assert (out.vx_m_s, out.vy_m_s, out.z_m, out.yaw_rad) == (0.0, 0.0, -2.0, 0.3)


def test_real_node_integral_latch():
    c = PaperController(load_preset("paper-real"))  # Kp 2.5, Kd 0.4, Ki 2.0, rho_w 1.2, h_d 0.24, h_t 0.45
    v = _veh(z=-0.21)  # dh = 0.21 + 0.24 - 0.45 = 0
    # d = 0.3: the latch is still off -> I = 0: V = 2.5 * 0.3 = 0.75
    out = c.on_measurement(MountedMeasurement(0.0, 1, 1.5, 0.0), v, 0.0)
    assert out.status["integral_m_s"] == 0.0 and out.status["speed_cmd_m_s"] == pytest.approx(0.75)
    # d = 0.04 <= 0.05: latched on, I = 0.04: 0.1 + 0.4 (0.04 - 0.3) / 0.1 + 2.0 * 0.04 * 0.1 = -0.932
    out = c.on_measurement(MountedMeasurement(0.1, 2, 1.24, 0.0), v, 0.1)
    assert out.status["integral_m_s"] == pytest.approx(0.04) and out.status["speed_cmd_m_s"] == pytest.approx(-0.932)
    # d = 0.2: stays on, I = 0.24: 0.5 + 0.4 * 0.16 / 0.1 + 2.0 * 0.24 * 0.1 = 1.188
    out = c.on_measurement(MountedMeasurement(0.2, 3, 1.4, 0.0), v, 0.2)
    assert out.status["integral_m_s"] == pytest.approx(0.24) and out.status["speed_cmd_m_s"] == pytest.approx(1.188)
    out = c.on_measurement(MountedMeasurement(0.3, 4, 2.2, 0.0), v, 0.3)  # d = 1.0 far outside the latch
    assert out.status["integral_m_s"] == pytest.approx(1.24)


def test_real_node_heading_every_third_step():
    c = PaperController(load_preset("paper-real"))
    v = _veh(z=-0.21, yaw=0.2)
    thetas = [c.on_measurement(MountedMeasurement(0.1 * k, k, 2.0, 0.3), v, 0.1 * k).status["theta_rad"] for k in range(6)]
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
    assert out.status["planar_range_m"] == pytest.approx(2.5)
    assert out.status["aoa_rad"] == pytest.approx(0.45)
    with pytest.raises(ValueError, match="missing.json"):
        PaperController(cfg.with_overrides({"calibration_file": str(tmp_path / "missing.json")}))
