"""The tracker's hand-derived Jacobians against central finite differences of its own measurement functions.

The EKF linearizes the slant range and the (moving-averaged) angle about the state; a wrong sign or a missing
term there would not crash anything, it would make the filter quietly over- or under-trust a measurement.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.follower.tracker import TargetTracker, TrackerParams, _angle_and_grad, array_angle_rad

POSES = [  # drone NED position, yaw, roll, pitch (rad)
    ((0.0, 0.0, -2.0), 0.0, 0.0, 0.0),
    ((1.3, -0.7, -2.4), 0.8, 0.05, -0.04),
    ((-2.0, 3.0, -1.6), -2.7, -0.12, 0.09),
    ((0.4, 0.2, -3.0), math.pi - 0.01, 0.2, 0.15),
]
TARGETS = [(3.0, 0.5), (-1.5, 2.5), (0.3, -4.0), (6.0, 6.0)]


def _fd_grad(f, p: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    g = np.zeros(len(p))
    for i in range(len(p)):
        dp = np.zeros(len(p))
        dp[i] = eps
        g[i] = (f(p + dp) - f(p - dp)) / (2 * eps)
    return g


@pytest.mark.parametrize("geometry", ["array", "planar"])
def test_angle_gradient_matches_finite_differences(geometry: str) -> None:
    trk = TargetTracker(TrackerParams(aoa_geometry=geometry, average_n=1))
    tz = trk.tag_z_ned
    for pos, yaw, roll, pitch in POSES:
        frame = trk.make_frame(pos, yaw, roll, pitch)
        for tx, ty in TARGETS:
            a, g0, g1 = _angle_and_grad(tx, ty, tz, frame, geometry == "planar")

            def ang(p: np.ndarray) -> float:
                return _angle_and_grad(float(p[0]), float(p[1]), tz, frame, geometry == "planar")[0]

            fd = _fd_grad(ang, np.array([tx, ty]))
            assert np.allclose([g0, g1], fd, rtol=1e-5, atol=1e-7), (geometry, pos, yaw, (tx, ty), (g0, g1), fd)
            if geometry == "array":  # the angle itself: what the public reading function says
                assert a == pytest.approx(array_angle_rad((tx, ty), tz, frame), abs=1e-12)
            else:  # the planar sensor: the horizontal bearing minus the heading
                want = math.remainder(math.atan2(ty - frame.ay, tx - frame.ax) - yaw, 2 * math.pi)
                assert a == pytest.approx(want, abs=1e-9)


def test_array_angle_is_the_baseline_reading() -> None:
    """The angle is asin of the body-y component of the unit line of sight, with the full rotation."""
    trk = TargetTracker(TrackerParams(aoa_geometry="array", average_n=1))
    for pos, yaw, roll, pitch in POSES:
        frame = trk.make_frame(pos, yaw, roll, pitch)
        for tx, ty in TARGETS:
            d = np.array([tx, ty, trk.tag_z_ned]) - frame.antenna_ned
            u = frame.r_body_to_ned.T @ d
            want = math.asin(u[1] / np.linalg.norm(u))
            assert array_angle_rad((tx, ty), trk.tag_z_ned, frame) == pytest.approx(want, abs=1e-12)


def _warm_tracker(params: TrackerParams) -> TargetTracker:
    """A tracker with a filled moving-average window (its past positions spread out, noises non-zero)."""
    trk = TargetTracker(params)
    rng = np.random.default_rng(7)
    for k in range(40):
        t = 0.1 * k
        drone = (0.3 * math.sin(t), 0.1 * t, -2.0)
        yaw = 0.4 * math.sin(0.5 * t)
        tgt = np.array([3.0 + 0.8 * t, 1.0 + 0.5 * math.sin(t)])
        d = np.array([tgt[0] - drone[0], tgt[1] - drone[1], trk.tag_z_ned - drone[2] + params.antenna_height_m])
        aoa = math.atan2(d[1], d[0]) - yaw + rng.normal(0, 0.01)
        trk.update(t, float(np.linalg.norm(d)) + rng.normal(0, 0.02), aoa, drone, yaw, 0.03 * math.sin(t), 0.02)
    assert trk.updates_since_init > 20
    return trk


# every measurement model: angle geometry x moving average (none / a window) x the height-walk term of the range
MODELS = [
    TrackerParams(average_n=n, aoa_geometry=geometry, height_sigma_m=hs)
    for geometry in ("array", "planar")
    for n in (1, 4)
    for hs in (0.0, 0.3)
] + [
    TrackerParams(average_n=10, aoa_geometry="array"),  # the device (PAVRG 10)
    TrackerParams(average_n=1, aoa_geometry="planar", imm_high_factor=30.0),  # the IMM does not change the rows
]


@pytest.mark.parametrize(
    "params", MODELS, ids=[f"{m.aoa_geometry}-n{m.average_n}-hs{m.height_sigma_m}-imm{m.imm_high_factor}" for m in MODELS]
)
def test_measurement_jacobians_match_finite_differences(params: TrackerParams) -> None:
    """h_range and h_aoa (the whole augmented row: current and past positions, per-frame noises) against
    central differences of the tracker's own predicted measurements, perturbing one state at a time."""
    trk = _warm_tracker(params)
    frame = trk.make_frame((0.2, 0.5, -2.1), 0.3, 0.04, -0.03)
    trk._frames.appendleft(frame)  # the window as an update sees it: the current pose first
    x0 = trk.x.copy()
    r0, h_r = trk._h_range(frame)
    a0, h_a = trk._h_aoa()
    eps = 1e-6
    fd_r, fd_a = np.zeros(len(x0)), np.zeros(len(x0))
    for i in range(len(x0)):
        vals = []
        for s in (+1, -1):
            trk.x = x0.copy()
            trk.x[i] += s * eps
            vals.append((trk._h_range(frame)[0], trk._h_aoa()[0]))
        fd_r[i] = (vals[0][0] - vals[1][0]) / (2 * eps)
        fd_a[i] = (vals[0][1] - vals[1][1]) / (2 * eps)
    trk.x = x0
    assert np.allclose(h_r, fd_r, rtol=1e-5, atol=1e-8), (h_r, fd_r)
    assert np.allclose(h_a, fd_a, rtol=1e-5, atol=1e-8), (h_a, fd_a)
    # the structure: range sees the current position only; the angle averages N frames and N noises
    n = params.average_n
    assert np.count_nonzero(h_r) == 2
    assert np.allclose(h_a[trk._iw : trk._iw + n], 1.0 / n)
    assert math.isfinite(r0) and math.isfinite(a0)


@pytest.mark.parametrize("geometry", ["array", "planar"])
def test_a_first_sample_initializes_where_the_measurement_model_reproduces_it(geometry: str) -> None:
    """The start is the measurement model's inverse (level poses, no height walk): the initial state's predicted
    range and angle are the sample's."""
    for pos, yaw, _roll, _pitch in POSES:
        for rng_m, aoa in ((4.0, 0.2), (5.5, -0.7), (3.3, 0.0)):  # all longer than the height difference
            trk = TargetTracker(TrackerParams(aoa_geometry=geometry, average_n=1))
            assert trk.update(1.0, rng_m, aoa, pos, yaw).kind == "init"
            frame = trk._frames[0]
            assert trk._h_range(frame)[0] == pytest.approx(rng_m, abs=1e-9)
            assert trk._h_aoa()[0] == pytest.approx(aoa, abs=1e-9), (geometry, pos, yaw, rng_m, aoa)


def _dq_matrix(dq: tuple[float, float, float]) -> np.ndarray:
    """The IMM's per-axis (pos-pos, pos-vel, vel-vel) extra covariance as the 4x4 on (x, y, vx, vy)."""
    p, c, v = dq
    return np.array([[p, 0, c, 0], [0, p, 0, c], [c, 0, v, 0], [0, c, 0, v]], dtype=float)


def test_predict_matches_the_transition_matrices() -> None:
    """The structured in-place predict equals x <- F x, P <- F P F^T + Q with the (F, Q) of _transition,
    with and without velocity decay; the IMM's extra covariance follows D <- F D F^T + (k - 1) Q."""
    for tau in (None, 2.5):
        params = TrackerParams(average_n=3, velocity_tau_s=tau, imm_high_factor=20.0)
        trk = _warm_tracker(params)
        trk._dq = None
        want_dq = np.zeros((4, 4))
        for dt in (0.137, 0.09):
            x, P = trk.x.copy(), trk.P.copy()
            f, q = trk._transition(dt)
            trk.predict(trk.t + dt)
            F = np.eye(len(x))
            F[:4, :4] = f
            Q = np.zeros_like(P)
            Q[:4, :4] = q
            assert np.allclose(trk.x, F @ x, atol=1e-12)
            assert np.allclose(trk.P, F @ P @ F.T + Q, atol=1e-12)
            want_dq = f @ want_dq @ f.T + (params.imm_high_factor - 1.0) * q
            assert np.allclose(_dq_matrix(trk._dq), want_dq, atol=1e-12)


def test_estimate_extrapolates_with_the_transition_matrices() -> None:
    """estimate(t) is F x, F P F^T + Q on the kinematic block (with and without velocity decay), and leaves
    the filter as it was."""
    for tau in (None, 1.7):
        trk = _warm_tracker(TrackerParams(average_n=2, velocity_tau_s=tau))
        x, P, t0 = trk.x.copy(), trk.P.copy(), trk.t
        f, q = trk._transition(0.21)
        pos, vel, cov = trk.estimate(t0 + 0.21)
        assert np.allclose(np.concatenate([pos, vel]), f @ x[:4], atol=1e-12)
        assert np.allclose(cov, f @ P[:4, :4] @ f.T + q, atol=1e-12)
        assert np.array_equal(trk.x, x) and np.array_equal(trk.P, P) and trk.t == t0
        pos, vel, cov = trk.estimate(t0 - 1.0)  # the past: the filter's own state, no extrapolation
        assert np.array_equal(np.concatenate([pos, vel]), x[:4]) and np.array_equal(cov, P[:4, :4])
