"""The paper's target (Sec. VII.A): start, still phase, straight walk, the serpentine of half-circles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.targets import build_target

V = 5.0 / 3.6


def test_paper_start_still_and_straight():
    tgt = build_target({"kind": "paper", "tag_height_m": 1.2}, np.random.default_rng(0))
    p, v, yaw = tgt.pose(0.0)
    assert p == pytest.approx([2.3, 0.0, -1.2])
    assert np.allclose(v, 0.0)
    p, v, _ = tgt.pose(27.99)
    assert p == pytest.approx([2.3, 0.0, -1.2])
    p, v, yaw = tgt.pose(28.0 + 10.0)
    assert p == pytest.approx([2.3 + 10 * V, 0.0, -1.2])
    assert v == pytest.approx([V, 0.0, 0.0])
    assert yaw == pytest.approx(0.0)
    t_end_straight = 28.0 + 30.0 / V
    p, _, _ = tgt.pose(t_end_straight - 1e-6)
    assert p[0] == pytest.approx(32.3, abs=1e-4)


def test_paper_serpentine_geometry():
    tgt = build_target({"kind": "paper"}, np.random.default_rng(0))
    t0 = 28.0 + 30.0 / V
    quarter = (math.pi * 5.0 / 2) / V  # a quarter circle's walking time
    # first half-circle starts heading +y (east) at (32.3, 0)
    _, v, yaw = tgt.pose(t0 + 1e-3)
    assert yaw == pytest.approx(math.pi / 2, abs=1e-3)
    assert v[1] == pytest.approx(V, rel=1e-3)
    # its apex is at +5 m in y, 5 m back in x; it ends 10 m back, heading -y
    p, _, _ = tgt.pose(t0 + quarter)
    assert p[:2] == pytest.approx([27.3, 5.0], abs=1e-6)
    p, _, yaw = tgt.pose(t0 + 2 * quarter + 1e-4)
    assert p[:2] == pytest.approx([22.3, 0.0], abs=1e-3)
    assert abs(abs(yaw) - math.pi / 2) < 1e-2 and yaw < 0  # heading -y (west)
    # the second half-circle alternates: apex at -5 m
    p, _, _ = tgt.pose(t0 + 3 * quarter)
    assert p[:2] == pytest.approx([17.3, -5.0], abs=1e-6)
    # four half-circles: 40 m back along -x, about 62.8 m and 45 s, then still
    t_end = t0 + 8 * quarter
    assert 8 * quarter == pytest.approx(45.2, abs=0.1)
    p, v, _ = tgt.pose(t_end + 5)
    assert p[:2] == pytest.approx([-7.7, 0.0], abs=1e-6)
    assert np.allclose(v, 0.0)
    # the serpentine never leaves +-5 m and the speed is always 5 km/h while walking
    for t in np.linspace(t0, t_end - 1e-3, 200):
        p, v, _ = tgt.pose(float(t))
        assert abs(p[1]) <= 5.0 + 1e-9
        assert np.linalg.norm(v) == pytest.approx(V, rel=1e-9)


def test_paper_path_is_continuous():
    tgt = build_target({"kind": "paper"}, np.random.default_rng(0))
    ts = np.arange(0.0, 100.0, 0.01)
    ps = np.array([tgt.pose(float(t))[0] for t in ts])
    steps = np.linalg.norm(np.diff(ps, axis=0), axis=1)
    assert steps.max() <= V * 0.01 + 1e-9


def test_bad_target_cfg_names_the_key():
    with pytest.raises(ValueError, match="target.radius_m"):
        build_target({"kind": "paper", "radius_m": -1.0})
    with pytest.raises(ValueError, match="target.kind"):
        build_target({"kind": "teleport"})
    with pytest.raises(ValueError, match="speeed_m_s"):
        build_target({"kind": "paper", "speeed_m_s": 1.0})
