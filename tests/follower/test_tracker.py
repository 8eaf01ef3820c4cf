"""The target tracker on synthetic data: convergence, dropouts, gating, the working cone, elevation."""

from __future__ import annotations

import math

import numpy as np

from services.follower.tracker import TargetTracker, TrackerParams


def array_reading(target, antenna, yaw):
    """What a level two-antenna array along body y reads: asin(cos(el) sin(az))."""
    d = np.asarray(target, float) - np.asarray(antenna, float)
    az = math.atan2(d[1], d[0]) - yaw
    el = math.atan2(abs(d[2]), math.hypot(d[0], d[1]))
    return math.asin(math.cos(el) * math.sin(az))


def run_static(tr: TargetTracker, target_xy, drone, yaw, n, rng, t0=0.0, sigma_r=0.02, sigma_a=math.radians(2.0)):
    tz = tr.tag_z_ned
    antenna = np.array(drone, float) + np.array([0.0, 0.0, -tr.params.antenna_height_m])
    tgt = np.array([target_xy[0], target_xy[1], tz])
    for k in range(n):
        r = float(np.linalg.norm(tgt - antenna)) + rng.normal(0, sigma_r)
        a = array_reading(tgt, antenna, yaw) + rng.normal(0, sigma_a)
        tr.update(t0 + 0.1 * k, r, a, drone, yaw)
    return t0 + 0.1 * n


def test_converges_and_covariance_shrinks():
    rng = np.random.default_rng(1)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.45, antenna_height_m=0.24, accel_psd_m2_s3=0.01))
    run_static(tr, (2.0, 1.0), (0.0, 0.0, -1.0), 0.3, 1, rng)
    p0 = np.trace(tr.estimate()[2][:2, :2])
    t = run_static(tr, (2.0, 1.0), (0.0, 0.0, -1.0), 0.3, 100, rng, t0=0.1)
    pos, vel, cov = tr.estimate(t)
    assert np.hypot(*(pos - [2.0, 1.0])) < 0.05
    assert np.hypot(*vel) < 0.2
    assert np.trace(cov[:2, :2]) < 0.2 * p0
    assert tr.stats.rejected == 0


def test_moving_target_with_moving_average_has_no_lag():
    """A target walking across at 1 m/s, the angle averaged over 10 frames like the firmware: the
    augmented-state model removes the half-window lag that a plain filter shows."""
    rng = np.random.default_rng(2)
    errs = {}
    for n_model in (1, 10):
        tr = TargetTracker(TrackerParams(average_n=n_model, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.5,
                                         aoa_sigma_rad=math.radians(1.0), aoa_cone_rad=math.radians(80)))
        hist, e = [], []
        for k in range(200):
            t = 0.1 * k
            tgt = np.array([4.0, -3.0 + 0.03 * k, 0.0])
            drone = np.array([0.0, 0.0, -1.0])
            hist.append(array_reading(tgt, drone, 0.0))
            a = float(np.mean(hist[-10:])) + rng.normal(0, math.radians(0.3))
            tr.update(t, float(np.linalg.norm(tgt - drone)) + rng.normal(0, 0.01), a, drone, 0.0)
            if k > 100:
                e.append(np.hypot(*(tr.estimate(t)[0] - tgt[:2])))
        errs[n_model] = float(np.mean(e))
    assert errs[10] < 0.5 * errs[1], errs


def test_dropout_predicts_with_growing_covariance():
    rng = np.random.default_rng(3)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.5))
    drone = (0.0, 0.0, -1.0)
    for k in range(100):  # walking north at 0.5 m/s
        t = 0.1 * k
        tgt = np.array([2.0 + 0.05 * k, 0.5, 0.0])
        ant = np.array(drone)
        tr.update(t, float(np.linalg.norm(tgt - ant)) + rng.normal(0, 0.02), array_reading(tgt, ant, 0.0) + rng.normal(0, 0.02), drone, 0.0)
    t_last = 9.9
    covs = [np.trace(tr.estimate(t_last + dt)[2][:2, :2]) for dt in (0.0, 0.5, 1.0, 2.0)]
    assert all(b > a for a, b in zip(covs, covs[1:]))
    pos, vel, _ = tr.estimate(t_last + 1.0)  # predicted along the velocity
    assert abs(vel[0] - 0.5) < 0.15
    assert abs(pos[0] - (2.0 + 0.05 * 99 + 0.5)) < 0.2
    assert tr.t == t_last  # estimate() does not change the filter


def test_outlier_is_gated():
    rng = np.random.default_rng(4)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0))
    t = run_static(tr, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 50, rng)
    before = tr.estimate(t)[0].copy()
    res = tr.update(t, 3.16 + 2.0, math.radians(40.0), (0.0, 0.0, -1.0), 0.0)  # 2 m and 40 deg off
    assert res.kind == "rejected"
    assert tr.stats.rejected == 1
    assert np.hypot(*(tr.estimate(t)[0] - before)) < 0.02


def test_angle_outside_cone_is_range_only():
    rng = np.random.default_rng(5)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, aoa_cone_rad=math.radians(60)))
    t = run_static(tr, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 30, rng)
    y_before = tr.estimate(t)[0][1]
    res = tr.update(t + 0.1, math.hypot(3.0, 1.0), math.radians(80.0), (0.0, 0.0, -1.0), 0.0)  # behind-the-face garbage
    assert res.kind == "range" and not res.aoa_used
    assert tr.stats.range_only == 1
    assert abs(tr.estimate(t + 0.1)[0][1] - y_before) < 0.05  # the bad angle did not move it sideways
    wide = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, aoa_cone_rad=math.radians(89), gate_chi2_joint=1e9))
    run_static(wide, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 30, np.random.default_rng(5))
    assert wide.update(t + 0.1, math.hypot(3.0, 1.0), math.radians(80.0), (0.0, 0.0, -1.0), 0.0).kind == "joint"
    assert abs(wide.estimate(t + 0.1)[0][1] - y_before) > 0.2  # with the angle used, it would have


def test_elevation_compression_undone():
    """Tag 1.5 m below the antenna at 1.5 m planar, 40 deg to the right: the array reads about 30 deg. The
    tracker's estimate lands on the true point; the naive planar reading is 0.27 m off sideways."""
    rng = np.random.default_rng(6)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, aoa_cone_rad=math.radians(75)))
    az = math.radians(40.0)
    target = (1.5 * math.cos(az), 1.5 * math.sin(az))
    drone = (0.0, 0.0, -1.5)
    reading = array_reading((*target, 0.0), drone, 0.0)
    assert math.degrees(reading) < 33.0
    t = run_static(tr, target, drone, 0.0, 60, rng, sigma_r=0.01, sigma_a=math.radians(0.5))
    pos = tr.estimate(t)[0]
    assert np.hypot(*(pos - target)) < 0.05
    naive = 1.5 * np.array([math.cos(reading), math.sin(reading)])
    assert np.hypot(*(naive - target)) > 0.2


def test_bad_input_counted_not_raised():
    tr = TargetTracker(TrackerParams())
    assert tr.update(0.0, float("nan"), 0.1, (0, 0, -1), 0.0).kind == "bad"
    assert tr.update(0.0, 2.0, 0.1, (0, 0), 0.0).kind == "bad"
    assert tr.stats.bad_input == 2
    assert tr.estimate() is None
    assert tr.update(0.0, 2.0, None, (0, 0, -1), 0.0).kind == "waiting"  # no angle yet: cannot start


def test_calibration_is_applied():
    from services.uwb_driver.calibration import Calibration

    # a device reading 5 deg too far left and 0.1 m too long, corrected by a constant calibration
    cal = Calibration(5, (1.0,), (0.0,), ((math.radians(5.0),),), ((0.1,),))
    rng = np.random.default_rng(7)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0), calibration=cal)
    drone = np.array([0.0, 0.0, -1.0])
    tgt = np.array([2.5, 0.5, 0.0])
    for k in range(60):
        r = float(np.linalg.norm(tgt - drone)) + 0.1 + rng.normal(0, 0.01)
        a = array_reading(tgt, drone, 0.0) - math.radians(5.0) + rng.normal(0, 0.005)
        tr.update(0.1 * k, r, a, drone, 0.0)
    assert np.hypot(*(tr.estimate(5.9)[0] - tgt[:2])) < 0.04


def test_lost_filter_restarts_on_a_consistent_disagreeing_angle():
    """Same range, another bearing (the filter was lost on its range ring): after reinit_after samples whose
    angle fails the gate, it restarts on the measurement instead of riding the ring forever."""
    rng = np.random.default_rng(8)
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.01, aoa_sigma_rad=math.radians(2.0), imm_high_factor=None))
    t = run_static(tr, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 40, rng)
    az = math.radians(40.0)  # inside the cone, 40 deg away from the estimate, same range
    t = run_static(tr, (3.0 * math.cos(az), 3.0 * math.sin(az)), (0.0, 0.0, -1.0), 0.0, 15, rng, t0=t)
    assert tr.stats.reinits + tr.stats.maneuvers >= 1
    assert np.hypot(*(tr.estimate(t)[0] - [3.0 * math.cos(az), 3.0 * math.sin(az)])) < 0.15


def test_noise_adapts_to_a_noisier_sensor():
    rng = np.random.default_rng(9)
    # a plain CV filter configured for a 2 deg, 3 cm sensor
    tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.01, aoa_sigma_rad=math.radians(2.0), imm_high_factor=None))
    run_static(tr, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 300, rng, sigma_r=0.10, sigma_a=math.radians(10.0))
    assert tr.aoa_scale > 4.0 and tr.range_scale > 3.0  # 10 deg vs 2, 10 cm vs 3: variance x 25 and x 11
    assert tr.stats.rejected < 10


def test_soft_manoeuvre_detection_widens_after_a_surprising_but_accepted_sample():
    """A sample 2.7 sigma off (NIS about 7: accepted, under the 13.8 gate) leaves the covariance wider with
    soft manoeuvre detection (maneuver_nis 6) than without, so the next samples pull harder."""
    covs = {}
    for mn in (None, 6.0):
        rng = np.random.default_rng(11)
        tr = TargetTracker(TrackerParams(average_n=1, tag_height_m=0.0, antenna_height_m=0.0, accel_psd_m2_s3=0.05, maneuver_nis=mn))
        t = run_static(tr, (3.0, 0.0), (0.0, 0.0, -1.0), 0.0, 40, rng, sigma_r=0.0, sigma_a=0.0)
        pos, _, cov = tr.estimate(t)
        s_a = math.sqrt(tr.params.aoa_sigma_rad**2 + cov[1, 1] / 9.0)  # innovation sigma of the angle, rad
        a = array_reading((3.0, 0.0, 0.0), (0.0, 0.0, -1.0), 0.0) + 2.7 * s_a
        res = tr.update(t, math.hypot(3.0, 1.0), a, (0.0, 0.0, -1.0), 0.0)
        assert res.kind == "joint" and 6.0 < res.nis < 13.8
        covs[mn] = np.trace(tr.estimate(t)[2][:2, :2])
    assert covs[6.0] > 2.0 * covs[None]


def test_height_sigma_removes_the_mean_bias_of_an_unknown_height_error():
    """The drone's height estimate walks (GPS/baro): the true tag - antenna height difference dz is +-0.3 m
    while the tracker believes 0, so the slant range is always longer than the planar one and a filter that
    projects with dz = 0 puts the target too far away by ~E[dz^2] / (2 rho). ``height_sigma_m`` = the walk's
    std takes that mean out."""
    bias = {}
    for hs in (0.0, 0.3):
        rng = np.random.default_rng(7)
        errs = []
        for run in range(40):
            dz = float(rng.normal(0.0, 0.3))  # this run's height-estimate error
            tr = TargetTracker(TrackerParams(average_n=1, aoa_geometry="planar", tag_height_m=2.0, antenna_height_m=0.0,
                                             accel_psd_m2_s3=0.05, height_sigma_m=hs))
            for k in range(60):  # drone estimate at 2 m, the tag at 2 m: the tracker assumes dz = 0
                r = math.hypot(1.5, dz) + rng.normal(0, 0.02)
                tr.update(0.1 * k, r, rng.normal(0, math.radians(2.0)), (0.0, 0.0, -2.0), 0.0)
            errs.append(float(tr.estimate()[0][0]) - 1.5)
        bias[hs] = float(np.mean(errs))
    assert bias[0.0] > 0.02  # ~0.09 / 3 = 0.03 m too far
    assert abs(bias[0.3]) < 0.4 * bias[0.0]
    TrackerParams(height_sigma_m=0.0).validate()
    try:
        TrackerParams(height_sigma_m=-0.1).validate()
    except ValueError as exc:
        assert "height_sigma_m" in str(exc)
    else:
        raise AssertionError("a negative height_sigma_m was accepted")
