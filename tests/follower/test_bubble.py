"""The minimum-distance bubble holds on the MEASURED range, target motion included, whatever the law says."""

from __future__ import annotations

import math

import pytest

from services.follower.safety import closing_speed_limit_m_s, limit_closing
from tests.follower.harness import follow_rig


def _toward(rig) -> float:
    """Commanded velocity component toward the target (it is straight ahead on the body x axis), m/s."""
    sp = rig.setpoints()[-1]
    b = rig.yaw + rig.aoa_rad
    return sp.vx_m_s * math.cos(b) + sp.vy_m_s * math.sin(b)


def test_closing_limit_stops_before_the_bubble():
    assert closing_speed_limit_m_s(0.0, 2.0, 0.4) == 0.0
    assert closing_speed_limit_m_s(-0.1, 2.0, 0.4) < 0.0  # inside: move apart
    v = closing_speed_limit_m_s(1.0, 2.0, 0.4)
    # from that speed: reaction distance + braking distance = the gap
    assert v * 0.4 + v * v / (2 * 2.0) == pytest.approx(1.0)
    # a target walking into the drone at 1.4 m/s 0.6 m out: the drone backs away although it wanted to approach
    vx, vy = limit_closing(1.0, 0.0, 0.0, 0.6, 1.4, 0.5, 2.0, 0.4)
    assert vx < -1.0 and vy == pytest.approx(0.0)
    # moving apart is never cut
    assert limit_closing(-0.5, 0.3, 0.0, 0.6, -1.0, 0.5, 2.0, 0.4) == (-0.5, 0.3)


def test_target_walking_into_the_drone_makes_it_back_away():
    """The target closes at 2 m/s from 2.2 m (the drone holds still): before the measured range reaches the
    bubble the setpoint moves away faster than the law alone asks (paper law: kp (rho - D) only)."""
    rig = follow_rig(min_distance_m=0.5)
    rig.aoa_rad = 0.0
    rig.planar_m = 2.2
    for _ in range(5):
        rig.step()
    worst = 0.0
    n = 0
    while rig.planar_m > 0.9:
        rig.planar_m -= 0.2
        rig.step()
        n += 1
        gap = rig.planar_m - 0.5
        allowed = closing_speed_limit_m_s(gap, 2.0, 0.4) - 2.0
        if n >= 5:  # once the range-rate window (0.45 s) sees only the closing
            worst = max(worst, _toward(rig) - allowed)
    assert worst <= 0.05
    assert _toward(rig) < -0.8  # clearly backing away at 0.9 m


@pytest.mark.parametrize("seed", [105, 109])
def test_gps_turn_keeps_the_bubble(seed):
    """The cases that came within 0.03 m (105) and 0.45 m (109): paper-sim-gps, uwbf, the target turns into the drone."""
    from sim.evaluate import run_scenario

    r = run_scenario("paper-sim-gps", seed=seed, controller="uwbf", duration_s=56.0)
    assert r.metrics["min_separation_m"] > 0.5
    assert r.metrics["land_events"] == 0


def test_actual_closing_beyond_the_envelope_brakes_harder():
    """The vehicle lags its setpoint: when its ACTUAL closing speed already exceeds the envelope the
    command asks for more than the envelope alone (here: the law says 0, the drone still closes at 1.5 m/s)."""
    env = closing_speed_limit_m_s(0.5, 2.0, 0.4)
    plain = limit_closing(0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 2.0, 0.4)
    hard = limit_closing(0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 2.0, 0.4, drone_toward_m_s=1.5, overdrive=4.0)
    assert plain == (0.0, 0.0)  # the law's 0 is within the envelope
    assert hard[0] == pytest.approx(env - 4.0 * (1.5 - env))
    assert hard[0] < -1.0
