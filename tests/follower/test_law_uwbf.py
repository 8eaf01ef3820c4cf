"""The uwbf control law on hand-made cases (pure: measurements and vehicle states built by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas.vehicle import VehicleState
from services.follower.config import load_preset
from services.follower.controllers import make_controller
from services.follower.controllers.base import ControlCommand, Controller, MountedMeasurement


def cfg(**kw):
    return load_preset("uwbf-sim").with_overrides({"tag_height_m": 0.0, "antenna_height_m": 0.0, **kw})


def state(x=0.0, y=0.0, yaw=0.0, vx=0.0, vy=0.0, t=0.0):
    return VehicleState(stamp=t, x_m=x, y_m=y, z_m=-2.0, vx_m_s=vx, vy_m_s=vy, vz_m_s=0.0, yaw_rad=yaw, armed=True)


def meas(t, target, drone, yaw, block):
    """A perfect sample of a tag on the ground seen from a level drone at 2 m: slant range, and the planar
    azimuth (the paper's simulated sensor, which the uwbf-sim preset's tracker profile expects)."""
    d = np.array([target[0] - drone[0], target[1] - drone[1], 2.0])
    az = math.atan2(d[1], d[0]) - yaw
    return MountedMeasurement(stamp=t, block=block, range_m=float(np.linalg.norm(d)), aoa_rad=az)


def feed(ctrl, target_fn, drone, yaw, n, t0=0.0):
    cmd = None
    for k in range(n):
        t = t0 + 0.1 * k
        cmd = ctrl.on_measurement(meas(t, target_fn(t), drone, yaw, k), state(*drone, yaw=yaw, t=t), t)
    return cmd


def test_registry_builds_it():
    c = make_controller("uwbf", cfg())
    assert isinstance(c, Controller) and c.name == "uwbf"
    assert c.tracker.params.aoa_geometry == "planar" and c.tracker.params.average_n == 1  # uwbf-sim profile
    real = make_controller("uwbf", load_preset("uwbf-real"))
    assert real.tracker.params.aoa_geometry == "array" and real.tracker.params.average_n == 10  # the device
    assert real.tracker.params.tag_height_m == 0.45 and real.tracker.params.antenna_height_m == 0.24


def test_far_static_target_approach_and_face_it():
    c = make_controller("uwbf", cfg())
    cmd = feed(c, lambda t: (4.0, 1.0), (0.0, 0.0), 0.0, 30)
    assert isinstance(cmd, ControlCommand)
    v = np.array([cmd.vx_m_s, cmd.vy_m_s])
    u = np.array([4.0, 1.0]) / math.hypot(4.0, 1.0)
    assert v @ u > 0.5 and abs(u[0] * v[1] - u[1] * v[0]) < 0.15 * np.linalg.norm(v)  # toward the target
    assert abs(cmd.yaw_rad - math.atan2(1.0, 4.0)) < math.radians(2)
    assert abs(cmd.diagnostics.target_x_m - 4.0) < 0.05 and abs(cmd.diagnostics.target_y_m - 1.0) < 0.05
    assert cmd.diagnostics.range_error_m > 2.0
    assert cmd.z_m == -2.0
    assert np.hypot(*v) <= c.config.max_speed_m_s + 1e-9


def test_too_close_backs_off():
    c = make_controller("uwbf", cfg())
    cmd = feed(c, lambda t: (1.0, 0.0), (0.0, 0.0), 0.0, 30)  # 1.0 m, wanted 1.5 m
    assert cmd.vx_m_s < -0.2 and abs(cmd.vy_m_s) < 0.1


def test_inside_bubble_never_approaches():
    c = make_controller("uwbf", cfg(min_distance_m=0.6))
    cmd = feed(c, lambda t: (0.4, 0.0), (0.0, 0.0), 0.0, 20)  # target walking away would pull: still no approach
    assert cmd.vx_m_s <= 1e-9


def test_moving_target_gets_feed_forward_and_tick_predicts():
    c = make_controller("uwbf", cfg())
    walk = lambda t: (1.5 + 1.0 * t, 0.0)  # noqa: E731  north at 1 m/s, the drone keeping station 1.5 m behind
    cmd = None
    for k in range(60):
        t = 0.1 * k
        drone = (1.0 * t, 0.0)
        cmd = c.on_measurement(meas(t, walk(t), drone, 0.0, k), state(*drone, vx=1.0, t=t), t)
    assert abs(cmd.diagnostics.target_vx_m_s - 1.0) < 0.15
    assert 0.8 < cmd.vx_m_s < 1.3  # mostly feed-forward: the range error is ~0
    assert abs(cmd.diagnostics.range_error_m) < 0.1
    # a dropout: on_tick keeps predicting the target forward
    t_last = 5.9
    tick = c.on_tick(state(1.0 * t_last, 0.0, vx=1.0, t=t_last + 0.5), t_last + 0.5)
    assert tick is not None
    assert 0.4 < tick.vx_m_s < 2.0  # still following (feed-forward weighted down as the prediction ages)
    assert abs(tick.diagnostics.target_x_m - walk(t_last)[0]) < 0.1  # diagnostics: the estimate at the last sample
    pos, _, cov = c.tracker.estimate(t_last + 0.5)  # the prediction the law used, with a grown covariance
    assert abs(pos[0] - walk(t_last + 0.5)[0]) < 0.15
    assert cov[0, 0] > cmd.diagnostics.target_cov_m2[0]


def test_diagnostics_keep_the_measured_and_the_controlled_range_apart():
    """measured_planar_range_m is eq. 3 of the sample; control_range_m the tracker's predicted distance (the
    bubble's); the angle only on measurement steps; the speed signed along the heading; the integrals' speed."""
    c = make_controller("uwbf", cfg(radial_ki=1.0))
    cmd = feed(c, lambda t: (4.0, 0.0), (0.0, 0.0), 0.0, 30)
    d = cmd.diagnostics
    assert d.measured_planar_range_m == pytest.approx(4.0, abs=1e-9)  # exact sample: sqrt(rho^2 - 2^2)
    assert d.control_range_m == pytest.approx(4.0, abs=0.05)
    assert d.range_error_m == pytest.approx(d.control_range_m - 1.5)
    assert d.aoa_rad == pytest.approx(0.0, abs=1e-12) and d.theta_rad == pytest.approx(0.0, abs=math.radians(3))
    assert d.speed_cmd_m_s == pytest.approx(cmd.vx_m_s * math.cos(d.theta_rad) + cmd.vy_m_s * math.sin(d.theta_rad))
    assert d.speed_cmd_m_s > 0 and d.integral_speed_m_s > 0 and d.integral_sum_m is None
    # a tick after the drone moved 1 m closer: the controlled range follows, the measured one is the last sample's
    tick = c.on_tick(state(x=1.0, t=2.95), 2.95).diagnostics
    assert tick.aoa_rad is None and tick.measured_planar_range_m == d.measured_planar_range_m
    assert tick.control_range_m == pytest.approx(3.0, abs=0.05)
    # too close, facing the target: the command backs off, a negative speed along the heading
    close = feed(make_controller("uwbf", cfg()), lambda t: (1.0, 0.0), (0.0, 0.0), 0.0, 30)
    assert close.vx_m_s < 0 and close.diagnostics.speed_cmd_m_s < 0


def test_acceleration_limited():
    c = make_controller("uwbf", cfg())
    feed(c, lambda t: (1.5, 0.0), (0.0, 0.0), 0.0, 10)  # at the stand-off point: ~zero command
    # the target jumps 3 m away (re-init after a loss): the command may not jump by more than a_max * dt
    c.tracker.reset()
    cmd = c.on_measurement(meas(1.0, (4.5, 0.0), (0.0, 0.0), 0.0, 99), state(t=1.0), 1.0)
    assert math.hypot(cmd.vx_m_s, cmd.vy_m_s) <= c.params.max_accel_m_s2 * 0.1 + 0.05


def test_no_command_before_the_first_angle():
    c = make_controller("uwbf", cfg())
    m = MountedMeasurement(stamp=0.0, block=0, range_m=3.0, aoa_rad=None)
    assert c.on_measurement(m, state(), 0.0) is None
    assert c.on_tick(state(), 0.1) is None


def test_jump_of_own_position_estimate_is_not_a_range_error():
    """The drone's estimate jumps 0.5 m toward the target (GPS) while the UWB still measures 1.5 m: the radial
    command comes from the measured range, so the drone does not back off by Kp * 0.5."""
    c = make_controller("uwbf", cfg())
    tgt = (4.0, 0.0)
    for k in range(30):
        t = 0.1 * k
        c.on_measurement(meas(t, tgt, (2.5, 0.0), 0.0, k), state(2.5, 0.0, t=t), t)
    t = 3.0
    cmd = c.on_measurement(meas(t, tgt, (2.5, 0.0), 0.0, 30), state(3.0, 0.0, t=t), t)  # estimate jumped +0.5 m
    assert abs(cmd.vx_m_s) < 0.25 < c.config.kp * 0.5


def _follow_a_slow_vehicle(ctrl, steps=400):
    """The target walks north at 1 m/s; the vehicle delivers only 70 % of the commanded velocity (PX4's
    response before its slow integral, shared/reference/px4-sih-response.md). Returns the mean range error over
    the last 10 s, m (+: too far)."""
    d, v, errs = np.zeros(2), np.zeros(2), []
    for k in range(steps):
        t = 0.1 * k
        tgt = (1.5 + 1.0 * t, 0.0)
        cmd = ctrl.on_measurement(meas(t, tgt, tuple(d), 0.0, k), state(*d, vx=v[0], vy=v[1], t=t), t)
        if cmd is not None:
            v = 0.7 * np.array([cmd.vx_m_s, cmd.vy_m_s])
        d = d + 0.1 * v
        errs.append(math.hypot(tgt[0] - d[0], tgt[1] - d[1]) - 1.5)
    return float(np.mean(errs[-100:]))


def test_radial_integral_and_feed_forward_gain_remove_a_velocity_deficit():
    lag = _follow_a_slow_vehicle(make_controller("uwbf", cfg(ki=0.0)))
    assert lag > 0.2  # a PD with feed-forward of the target velocity trails a vehicle that under-delivers
    with_integral = _follow_a_slow_vehicle(make_controller("uwbf", cfg(ki=0.0, radial_ki=1.0)))
    assert abs(with_integral) < 0.25 * lag
    with_gain = _follow_a_slow_vehicle(make_controller("uwbf", cfg(ki=0.0, ff_gain=1.0 / 0.7)))
    assert abs(with_gain) < 0.25 * lag


def test_law_constants_come_from_the_config_and_zero_is_a_value():
    c = make_controller("uwbf", cfg(ff_gain=0.0, lead_s=0.3, max_accel_m_s2=12.0))
    assert c.params.ff_gain == 0.0 and c.params.lead_s == 0.3 and c.params.max_accel_m_s2 == 12.0
    d = make_controller("uwbf", cfg())
    assert d.params.ff_gain == 1.0 and d.params.radial_ki == 0.0 and d.params.max_accel_m_s2 == 5.0  # null: default
    # no feed-forward at all: the drone trails a walking target by about v / kp
    assert _follow_a_slow_vehicle(c) > _follow_a_slow_vehicle(d) + 0.3


def test_slow_target_pulls_the_drone_behind_it_when_the_blend_starts_low():
    """The lab robot drives at 0.15 m/s: with the blend starting at 0.3 m/s (the default) the stand-off point
    stays on the line of sight, 45 deg off the robot's back; behind_from_m_s 0.05 (uwbf-real) moves it behind
    the robot's velocity, where the tag faces the drone (the tag-orientation AoA bias is smallest there)."""

    def lateral_command(**kw):
        c = make_controller("uwbf", cfg(**kw))
        speed = 0.15
        drone = (-1.5 * math.cos(math.radians(45)), -1.5 * math.sin(math.radians(45)))  # 45 deg off the back

        def target(t):
            return (speed * t, 0.0)

        cmd = None
        for k in range(60):  # the drone keeps its place; the command says where it wants to go
            t = 0.1 * k
            d = (drone[0] + speed * t, drone[1])
            yaw = math.atan2(-d[1], target(t)[0] - d[0])
            cmd = c.on_measurement(meas(t, target(t), d, yaw, k), state(*d, yaw=yaw, vx=speed, t=t), t)
        return cmd.vy_m_s  # + toward the robot's path (y = 0): swinging in behind it

    line_of_sight = lateral_command()
    behind = lateral_command(behind_from_m_s=0.05, behind_blend_m_s=0.2)
    assert behind > line_of_sight + 0.3
    assert behind > 0.3


def _stop_dip(ctrl, tau_s=0.4, speed=0.2, stop_t=20.0, steps=300):
    """The target drives north at ``speed`` and stops dead at ``stop_t``; the vehicle takes a velocity command
    with a first-order lag ``tau_s`` (PX4 is slow to take a velocity change) and delivers 70 % of it (its
    velocity deficit). Returns the smallest planar range after the stop, m (the wanted range is 1.5 m)."""
    d, v, after = np.zeros(2), np.zeros(2), []
    for k in range(steps):
        t = 0.1 * k
        tgt = (1.5 + speed * min(t, stop_t), 0.0)
        cmd = ctrl.on_measurement(meas(t, tgt, tuple(d), 0.0, k), state(*d, vx=v[0], vy=v[1], t=t), t)
        if cmd is not None:
            v = v + (0.7 * np.array([cmd.vx_m_s, cmd.vy_m_s]) - v) * (0.1 / tau_s)
        d = d + 0.1 * v
        if t >= stop_t:
            after.append(math.hypot(tgt[0] - d[0], tgt[1] - d[1]))
    return min(after)


def test_a_target_that_stops_is_met_by_braking_sooner():
    """uwbf-real's close_kp and radial_release_m: inside the following distance the drone backs off harder, and
    the radial integral's pull toward the target (PX4's deficit on a moving target) is dropped; each keeps more
    distance after a dead stop, and neither moves the drone off the wanted range on a target that keeps going."""
    base = dict(ki=0.0, radial_ki=1.0)
    plain = _stop_dip(make_controller("uwbf", cfg(**base)))
    assert plain < 1.5 - 0.1  # the vehicle's lag carries it well inside the wanted range
    for extra in ({"close_kp": 5.0}, {"radial_release_m": 0.06}):
        assert _stop_dip(make_controller("uwbf", cfg(**base, **extra))) > plain + 0.04, extra
    both = dict(base, close_kp=5.0, ff_fade_m=0.1, radial_release_m=0.06)
    assert _stop_dip(make_controller("uwbf", cfg(**both))) > plain + 0.06
    assert abs(_follow_a_slow_vehicle(make_controller("uwbf", cfg(**both)))) < 0.05


def test_uwbf_real_s_stop_braking_keeps_more_distance_after_a_dead_stop():
    """The preset's close_kp / close_from_m on the hand-made stop: more distance kept, the follow unchanged."""
    real = load_preset("uwbf-real")
    assert real.close_kp and real.close_from_m is not None
    base = dict(ki=0.0, radial_ki=1.0)
    plain = _stop_dip(make_controller("uwbf", cfg(**base)))
    braked = dict(base, close_kp=real.close_kp, close_from_m=real.close_from_m)
    assert _stop_dip(make_controller("uwbf", cfg(**braked))) > plain + 0.03
    assert abs(_follow_a_slow_vehicle(make_controller("uwbf", cfg(**braked)))) < 0.05


def test_close_lead_s_sees_the_stop_sooner_and_leaves_the_follow_alone():
    """close_lead_s: the back-off term judges the range predicted ahead by the closing speed (the drone's velocity
    minus the tracked target's): after a dead stop the drone keeps more distance than with close_kp alone (the
    drone still flies on while the tracked target has stopped); on a target that keeps going it holds the wanted
    range as before."""
    base = dict(ki=0.0, radial_ki=1.0, close_kp=6.0, close_from_m=0.02)
    braked = _stop_dip(make_controller("uwbf", cfg(**base)))
    led = dict(base, close_lead_s=0.5)
    assert _stop_dip(make_controller("uwbf", cfg(**led))) > braked + 0.01
    assert abs(_follow_a_slow_vehicle(make_controller("uwbf", cfg(**led)))) < 0.05


def test_feed_forward_toward_the_target_is_gone_ff_fade_m_inside_the_following_distance():
    """The target drives away at 1 m/s with the drone 0.1 m inside the wanted 1.5 m: by default the feed-forward
    fades over the whole way to min_distance_m (a little is gone); with ff_fade_m 0.1 all of it is gone."""

    def forward_command(**kw):
        c = make_controller("uwbf", cfg(kp=0.0, kd=0.0, ki=0.0, **kw))
        cmd = None
        for k in range(40):
            t = 0.1 * k
            drone = (1.0 * t, 0.0)
            cmd = c.on_measurement(meas(t, (1.4 + 1.0 * t, 0.0), drone, 0.0, k), state(*drone, vx=1.0, t=t), t)
        return cmd.vx_m_s

    default, faded = forward_command(), forward_command(ff_fade_m=0.1)
    assert 0.7 < default < 1.0 and abs(faded) < 0.1


def test_ff_caution_and_ff_tau_s_shape_the_feed_forward():
    """The target drives away at 1 m/s with the drone at the following distance and the feedback gains at 0: the
    command is the feed-forward alone. A large ff_caution weighs the tracked velocity's variance more (less is
    fed forward); ff_tau_s low-passes it (it rises slower and, after 4 s, is still a little below the default)."""

    def commands(**kw):
        c = make_controller("uwbf", cfg(kp=0.0, kd=0.0, ki=0.0, **kw))
        out = []
        for k in range(40):
            t = 0.1 * k
            drone = (1.0 * t, 0.0)
            out.append(c.on_measurement(meas(t, (1.5 + 1.0 * t, 0.0), drone, 0.0, k), state(*drone, vx=1.0, t=t), t).vx_m_s)
        return np.array(out)

    default, cautious, slow = commands(), commands(ff_caution=100.0), commands(ff_tau_s=1.0)
    assert 0.7 < default[-1] <= 1.0
    assert cautious[-1] < 0.2 * default[-1]
    assert slow[5] < 0.4 * default[5] and 0.8 * default[-1] < slow[-1] < default[-1]


def test_the_new_law_constants_default_to_off():
    p = make_controller("uwbf", cfg()).params
    assert (p.close_kp, p.ff_fade_m, p.radial_release_m, p.observe_max_climb_m_s) == (0.0, 0.0, 0.0, 0.0)
    assert p.close_lead_s == 0.0


def test_samples_taken_in_a_fast_climb_are_not_observed():
    """observe_max_climb_m_s: during the take-off a sample taken while the vehicle climbs faster than that does
    not reach the tracker; a level (or slow) one does; 0 (the default) observes every sample."""
    def observed(limit, vz):
        c = make_controller("uwbf", cfg(observe_max_climb_m_s=limit))
        s = VehicleState(stamp=0.0, x_m=0.0, y_m=0.0, z_m=-1.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=vz, yaw_rad=0.0, armed=True)
        for k in range(5):
            c.observe(meas(0.1 * k, (3.0, 0.0), (0.0, 0.0), 0.0, k), s, 0.1 * k)
        return c.tracker.updates_since_init

    assert observed(0.1, -0.5) == 0 and observed(0.1, 0.5) == 0  # climbing or sinking fast
    assert observed(0.1, -0.05) == 5 and observed(0.0, -0.5) == 5
