"""services/geometry.py: the shared angle, attitude and range maths."""

import math

import numpy as np
import pytest

from services.geometry import (
    antenna_height_above_tag_m,
    euler_from_quat,
    planar_range_m,
    quat_from_euler,
    wrap_pi,
    wrap_pi_array,
)


@pytest.mark.parametrize("a", [0.0, 1.0, -1.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 7.5, -7.5, 1e3])
def test_wrap_pi_range_and_equivalence(a):
    w = wrap_pi(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9) and math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert float(wrap_pi_array(a)) == pytest.approx(w, abs=1e-12)


def test_wrap_pi_keeps_pi_and_maps_minus_pi_to_pi():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi_array(np.array([-math.pi]))[0] == pytest.approx(math.pi)


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.1, -0.2, 1.5), (-0.3, 0.4, -2.9), (0.0, 0.0, math.pi / 2)])
def test_euler_round_trip(rpy):
    q = quat_from_euler(*rpy)
    assert sum(c * c for c in q) == pytest.approx(1.0)
    assert euler_from_quat(q) == pytest.approx(rpy, abs=1e-12)


def test_yaw_quarter_turn_quaternion():
    assert quat_from_euler(0.0, 0.0, math.pi / 2) == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))


def test_eq3_planar_range():
    dh = antenna_height_above_tag_m(z_ned_m=-2.0, antenna_height_m=0.1, tag_height_m=0.5)
    assert dh == pytest.approx(1.6)
    assert planar_range_m(2.0, dh) == pytest.approx(math.sqrt(4.0 - 2.56))
    assert planar_range_m(1.6, dh) is None  # rho == |dh|: the tag straight below
    assert planar_range_m(1.0, -dh) is None  # shorter than the height difference: no planar solution


def test_angle_difference_is_the_ieee_remainder():
    from services.geometry import angle_difference_rad

    assert angle_difference_rad(0.1) == 0.1  # small differences pass through bit for bit
    assert angle_difference_rad(2 * math.pi + 0.25) == pytest.approx(0.25)
    assert angle_difference_rad(-2 * math.pi - 0.25) == pytest.approx(-0.25)
    assert abs(angle_difference_rad(3.0 * math.pi)) == pytest.approx(math.pi)
