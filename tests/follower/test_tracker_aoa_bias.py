"""The tracker's opt-in AoA error models: the Gauss-Markov bias state (TrackerParams.aoa_bias_sigma_rad > 0): off by
default, its variance bounded, and observable (and estimated) when the drone's motion makes the range geometry
informative; the correction by the angle's own jitter (aoa_jitter_gain != 0): off by default, what it computes and adds."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from services.follower.tracker import FOLLOWER_PARAMS, REPLAY_TUNED_PARAMS, AoaJitter, TargetTracker, TrackerParams


def array_reading(target, antenna, yaw):
    d = np.asarray(target, float) - np.asarray(antenna, float)
    az = math.atan2(d[1], d[0]) - yaw
    el = math.atan2(abs(d[2]), math.hypot(d[0], d[1]))
    return math.asin(math.cos(el) * math.sin(az))


def test_off_by_default_and_in_the_named_sets():
    for p in (TrackerParams(), FOLLOWER_PARAMS, REPLAY_TUNED_PARAMS):
        assert p.aoa_bias_sigma_rad == 0.0
    off = TargetTracker(TrackerParams(average_n=10))
    on = TargetTracker(TrackerParams(average_n=10, aoa_bias_sigma_rad=math.radians(7.0)))
    assert off._ib is None and on._ib == off._dim and on._dim == off._dim + 1


def test_bias_variance_is_bounded_by_its_stationary_sigma():
    sig = math.radians(7.0)
    tr = TargetTracker(TrackerParams(average_n=1, aoa_bias_sigma_rad=sig, aoa_bias_tau_s=2.0, tag_height_m=0.0, antenna_height_m=0.0))
    tr.update(0.0, 2.0, 0.0, (0.0, 0.0, -1.0), 0.0)
    for k in range(1, 200):  # one angle update, then prediction only: a random walk would grow without bound
        tr.predict(0.5 * k)
    assert abs(tr.P[tr._ib, tr._ib] - sig**2) < 1e-3 * sig**2


def _lateral_pass(params: TrackerParams, bias_rad: float, rng) -> tuple[float, TargetTracker]:
    """A static target 3 m ahead; the drone slides 2 m sideways and back (yaw fixed), the angle carries a
    constant bias. Returns the final planar error (m) and the tracker."""
    tr = TargetTracker(params)
    tgt = np.array([3.0, 0.0, 0.0])
    err = float("nan")
    for k in range(600):
        t = 0.1 * k
        drone = np.array([0.0, 2.0 * math.sin(2 * math.pi * t / 20.0), -1.0])
        a = array_reading(tgt, drone, 0.0) + bias_rad + rng.normal(0, math.radians(1.0))
        tr.update(t, float(np.linalg.norm(tgt - drone)) + rng.normal(0, 0.01), a, drone, 0.0)
        pos = tr.estimate(t)[0]
        err = float(np.hypot(*(pos - tgt[:2])))
    return err, tr


def test_a_constant_bias_is_estimated_when_the_drone_moves_across_the_line_of_sight():
    base = TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.001, aoa_sigma_rad=math.radians(1.0),
                         imm_high_factor=None, adapt_rate=0.0, aoa_cone_rad=math.radians(80))
    bias = math.radians(8.0)
    e_off, _ = _lateral_pass(base, bias, np.random.default_rng(3))
    e_on, tr = _lateral_pass(replace(base, aoa_bias_sigma_rad=math.radians(10.0), aoa_bias_tau_s=100.0), bias, np.random.default_rng(3))
    assert e_off > 0.3  # the bias turns the estimate about the drone: ~ 3 m x 8 deg
    assert e_on < 0.1
    assert abs(tr.x[tr._ib] - bias) < math.radians(1.5)


# ---------------------------------------------------------------------------------------------- AoA jitter correction
def test_aoa_jitter_is_the_rms_difference_of_consecutive_angles_over_its_window():
    j = AoaJitter(3)
    assert j.push(0.0) == 0.0  # one angle: no difference yet
    assert j.push(0.1) == pytest.approx(0.1)
    assert j.push(0.1) == pytest.approx(math.sqrt(0.01 / 2))
    j.push(0.1)
    assert j.push(0.1) == 0.0  # the 0.1 step has left the 3-difference window


def test_jitter_correction_is_off_by_default_and_shifts_the_angle_by_offset_plus_gain_times_jitter():
    for p in (TrackerParams(), FOLLOWER_PARAMS, REPLAY_TUNED_PARAMS):
        assert p.aoa_jitter_gain == 0.0
    assert TargetTracker(TrackerParams())._jitter is None
    base = TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, aoa_sigma_rad=math.radians(0.5), imm_high_factor=None,
                         adapt_rate=0.0, accel_psd_m2_s3=1e-4)
    gain, offset = 2.0, math.radians(-3.0)
    on = TargetTracker(replace(base, aoa_jitter_gain=gain, aoa_jitter_offset_rad=offset, aoa_jitter_window=50))
    off = TargetTracker(base)
    rng = np.random.default_rng(5)
    drone = np.array([0.0, 0.0, 0.0])
    angles = rng.normal(0.0, math.radians(3.0), 300)  # a jittery reading of a target straight ahead
    for k, a in enumerate(angles):
        for tr in (on, off):
            tr.update(0.1 * k, 3.0, float(a), drone, 0.0)
    want = float(np.sqrt(np.mean(np.diff(angles[-51:]) ** 2)))
    assert on.aoa_jitter_rad == pytest.approx(want, rel=1e-9) and off.aoa_jitter_rad is None
    shift = math.atan2(on.estimate()[0][1], on.estimate()[0][0]) - math.atan2(off.estimate()[0][1], off.estimate()[0][0])
    assert shift == pytest.approx(offset + gain * want, abs=math.radians(0.5))


def test_jitter_settings_are_checked():
    for kw in ({"aoa_jitter_window": 1}, {"aoa_jitter_gain": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            TargetTracker(TrackerParams(**kw))


def test_jitter_settings_reach_the_tracker_from_a_config_that_has_them():
    """params_from_config maps tracker_aoa_jitter_gain / _window as they are and _offset_deg to rad (a config
    without the fields keeps the correction off)."""
    from types import SimpleNamespace

    from services.follower.tracker import params_from_config

    base = SimpleNamespace(tag_height_m=0.1, antenna_height_m=0.05)
    assert params_from_config(base).aoa_jitter_gain == 0.0
    p = params_from_config(SimpleNamespace(**vars(base), tracker_aoa_jitter_gain=6.5, tracker_aoa_jitter_window=12,
                                           tracker_aoa_jitter_offset_deg=-5.7))
    assert (p.aoa_jitter_gain, p.aoa_jitter_window) == (6.5, 12)
    assert p.aoa_jitter_offset_rad == pytest.approx(math.radians(-5.7))
