"""The pure safety limits (speed, approach bubble, yaw step, geofence)."""

from __future__ import annotations

import math

import pytest

from services.follower.safety import clamp_speed, clamp_to_circle, geofence_violation, limit_yaw_step, push_out_of_bubble, remove_approach


def test_clamp_speed_keeps_direction():
    assert clamp_speed(3.0, 4.0, 1.0) == pytest.approx((0.6, 0.8))
    assert clamp_speed(0.3, 0.4, 1.0) == (0.3, 0.4)
    assert clamp_speed(0.0, 0.0, 1.0) == (0.0, 0.0)


def test_remove_approach_only_removes_the_component_toward_the_target():
    # target to the north; velocity north-east: the north part goes, the east part stays
    assert remove_approach(1.0, 1.0, 0.0) == pytest.approx((0.0, 1.0))
    # moving away is left alone
    assert remove_approach(-1.0, 0.5, 0.0) == (-1.0, 0.5)
    vx, vy = remove_approach(2.0, -1.0, 0.7)
    assert vx * math.cos(0.7) + vy * math.sin(0.7) == pytest.approx(0.0, abs=1e-12)


def test_yaw_step_limit_takes_the_short_way_across_pi():
    assert limit_yaw_step(3.0, -3.0, 0.1) == pytest.approx(3.1)  # +0.28 rad the short way, limited to 0.1
    assert limit_yaw_step(3.1, -3.1, 0.2) == pytest.approx(-3.1)
    assert limit_yaw_step(0.0, 1.0, 0.25) == pytest.approx(0.25)
    assert limit_yaw_step(0.0, -1.0, 0.25) == pytest.approx(-0.25)


def test_geofence():
    home = (1.0, 1.0)
    assert geofence_violation(1.0, 5.9, -2.0, home, 5.0, 0.1, 10.0) is None
    assert "radius" in geofence_violation(1.0, 6.1, -2.0, home, 5.0, 0.1, 10.0)
    assert "ceiling" in geofence_violation(1.0, 1.0, -10.5, home, 5.0, 0.1, 10.0)
    assert "floor" in geofence_violation(1.0, 1.0, -0.05, home, 5.0, 0.1, 10.0)
    assert geofence_violation(1.0, 1.0, -0.05, home, 5.0, None, 10.0) is None  # before take-off: no floor


def test_position_limits():
    assert push_out_of_bubble(0.3, 0.0, 0.0, 0.0, 0.5) == pytest.approx((0.5, 0.0))
    assert push_out_of_bubble(2.0, 0.0, 0.0, 0.0, 0.5) == (2.0, 0.0)
    assert clamp_to_circle(10.0, 0.0, 0.0, 0.0, 5.0) == pytest.approx((5.0, 0.0))
    assert clamp_to_circle(1.0, 1.0, 0.0, 0.0, 5.0) == (1.0, 1.0)
