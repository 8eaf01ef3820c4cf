"""The other target kinds: the real flight's path, circle, figure eight, stop-and-go, seeded random walk."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.targets import build_target
from sim.targets.flight import default_flight_dir, drop_stale_rows

FLIGHT_DIR = default_flight_dir()
needs_flight = pytest.mark.skipif(not (FLIGHT_DIR / "target_xy_pos.csv").exists(), reason="shared datasets not found")


def samples(tgt, t0, t1, dt=0.01):
    ts = np.arange(t0, t1, dt)
    poses = [tgt.pose(float(t)) for t in ts]
    return ts, np.array([p[0] for p in poses]), np.array([p[1] for p in poses]), np.array([p[2] for p in poses])


def test_drop_stale_rows_keeps_the_first_of_each_run():
    rows = np.array([[1, 1, 0], [1, 1, 0], [1, 1, 0], [2, 1, 0], [2, 1, 0.001]], dtype=float)
    t, kept = drop_stale_rows(np.arange(5) * 0.1, rows)
    assert t == pytest.approx([0.0, 0.3, 0.4])
    assert kept[:, 0] == pytest.approx([1, 2, 2])


@needs_flight
def test_flight_path_relative_to_the_drone_start_and_smooth():
    tgt = build_target({"kind": "flight"})
    raw_t = np.genfromtxt(FLIGHT_DIR / "target_xy_pos.csv", delimiter=",")
    raw_d = np.genfromtxt(FLIGHT_DIR / "drone_xy_pos.csv", delimiter=",")
    origin = raw_d[15, :2]
    assert tgt.rows_dropped == 20  # the logger's exact repeats in this flight
    p, v, _ = tgt.pose(0.0)
    assert p[:2] == pytest.approx(raw_t[15, :2] - origin)
    assert p[2] == pytest.approx(-0.45)
    # every fresh row is reproduced exactly at its time
    for row in (100, 500, 900, 1500):
        if np.all(raw_t[row] == raw_t[row - 1]):
            continue
        p, _, _ = tgt.pose((row - 15) * 0.1)
        assert p[:2] == pytest.approx(raw_t[row, :2] - origin, abs=1e-9)
    # smooth: no jump from the stale runs (raw rows after a run jump up to 0.14 m in 0.1 s)
    ts, ps, vs, yaws = samples(tgt, 0.0, 199.0, 0.02)
    speed = np.linalg.norm(vs[:, :2], axis=1)
    assert speed.max() < 0.6
    step = np.linalg.norm(np.diff(ps[:, :2], axis=0), axis=1)
    assert step.max() < 0.6 * 0.02
    # mostly still with bursts, like the robot
    assert np.mean(speed < 0.03) > 0.3 and np.mean(speed > 0.1) > 0.1
    # stays in the lab's few metres
    assert np.all(np.abs(ps[:, :2]) < 6.0)


@needs_flight
def test_flight_heading_held_while_still_and_along_motion():
    tgt = build_target({"kind": "flight", "time_offset_s": 10.0})
    p0, _, _ = tgt.pose(0.0)
    p1, _, _ = tgt.pose(9.9)
    assert p0 == pytest.approx(p1)  # waits at the first pose during the offset
    ts, ps, vs, yaws = samples(tgt, 10.0, 200.0, 0.05)
    speed = np.linalg.norm(vs[:, :2], axis=1)
    moving = speed > 0.1
    assert np.allclose(yaws[moving], np.arctan2(vs[moving, 1], vs[moving, 0]))
    still = np.where(speed < 1e-3)[0]
    # while still the heading does not chatter with the mocap noise
    d = np.abs(np.diff(yaws))
    runs = [i for i in still if i + 1 in set(still)]
    assert np.all(d[runs] < 1e-9)


def test_flight_missing_dir_names_the_setting(tmp_path):
    with pytest.raises(ValueError, match="target.flight_dir"):
        build_target({"kind": "flight", "flight_dir": str(tmp_path)})


def test_circle_radius_speed_and_laps():
    tgt = build_target({"kind": "circle", "radius_m": 3.0, "speed_m_s": 1.5, "laps": 1.0, "still_s": 2.0})
    assert tgt.pose(1.0)[0][:2] == pytest.approx([2.3, 0.0])
    ts, ps, vs, yaws = samples(tgt, 2.0, 2.0 + 2 * math.pi * 3.0 / 1.5, 0.05)
    r = np.linalg.norm(ps[:, :2] - tgt.center, axis=1)
    assert r == pytest.approx(np.full_like(r, 3.0))
    assert np.linalg.norm(vs[1:, :2], axis=1) == pytest.approx(np.full(len(vs) - 1, 1.5))
    # clockwise seen from above in NED: the first motion is north, then the target swings east
    assert tgt.pose(2.0 + 1.0)[0][1] > 0
    p_end, v_end, _ = tgt.pose(100.0)
    assert p_end[:2] == pytest.approx([2.3, 0.0], abs=1e-9) and np.allclose(v_end, 0)


def test_figure8_two_loops_crossing_at_the_start():
    tgt = build_target({"kind": "figure8", "radius_m": 2.0, "speed_m_s": 1.0, "laps": 1, "still_s": 0.0})
    loop = 2 * math.pi * 2.0
    assert tgt.pose(loop)[0][:2] == pytest.approx([2.3, 0.0], abs=1e-9)
    ts, ps, vs, _ = samples(tgt, 0.0, 2 * loop, 0.05)
    assert ps[:, 1].max() == pytest.approx(4.0, abs=0.01) and ps[:, 1].min() == pytest.approx(-4.0, abs=0.01)
    assert np.linalg.norm(np.diff(ps, axis=0), axis=1).max() <= 0.05 + 1e-9


def test_stop_and_go_square():
    tgt = build_target({"kind": "stop_and_go", "legs": 4, "leg_m": 4.0, "speed_m_s": 1.0, "stop_s": 2.0, "still_s": 1.0})
    # driving the first leg north, then standing at its end, then east
    p, v, yaw = tgt.pose(1.0 + 2.0)
    assert p[:2] == pytest.approx([4.3, 0.0]) and v[:2] == pytest.approx([1.0, 0.0])
    p, v, yaw = tgt.pose(1.0 + 4.0 + 1.0)
    assert p[:2] == pytest.approx([6.3, 0.0]) and np.allclose(v, 0) and yaw == pytest.approx(0.0)
    p, v, yaw = tgt.pose(1.0 + 6.0 + 2.0)
    assert p[:2] == pytest.approx([6.3, 2.0]) and v[:2] == pytest.approx([0.0, 1.0]) and yaw == pytest.approx(math.pi / 2)
    # a square: back at the start after four legs
    p, v, _ = tgt.pose(1000.0)
    assert p[:2] == pytest.approx([2.3, 0.0], abs=1e-9) and np.allclose(v, 0)


def test_random_walk_seeded_bounded_and_speed_limited():
    cfg = {"kind": "random_walk", "duration_s": 300.0, "bound_radius_m": 6.0, "speed_max_m_s": 1.2}
    a = build_target(cfg, np.random.default_rng(42))
    b = build_target(cfg, np.random.default_rng(42))
    c = build_target(cfg, np.random.default_rng(43))
    for t in (10.0, 77.7, 250.0):
        assert a.pose(t)[0] == pytest.approx(b.pose(t)[0])
    assert not np.allclose(a.pose(150.0)[0], c.pose(150.0)[0])
    ts, ps, vs, _ = samples(a, 0.0, 310.0, 0.05)
    assert np.all(np.linalg.norm(ps[:, :2] - [2.3, 0.0], axis=1) < 6.0 * 1.6)
    assert np.linalg.norm(vs[:, :2], axis=1).max() < 1.2 * 1.3  # the interpolation may overshoot a little
    assert np.ptp(ps[:, 0]) > 2.0  # it does wander
    assert np.allclose(vs[ts < 4.9], 0.0)  # still at first
