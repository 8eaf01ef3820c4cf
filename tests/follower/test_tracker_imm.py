"""The turn-aware two-mode IMM in the tracker (TrackerParams.imm_*): a synthetic instant 90 deg turn."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.follower.tracker import TargetTracker, TrackerParams

SPEED_M_S = 1.39  # the paper-sim target's walking speed
T_TURN_S = 6.0


def target_at(t: float) -> np.ndarray:
    """NED x, y of a target walking +x, then (instant 90 deg turn at T_TURN_S) +y."""
    if t <= 0.0:
        return np.array([-4.0, 3.0])
    if t <= T_TURN_S:
        return np.array([-4.0 + SPEED_M_S * t, 3.0])
    return np.array([-4.0 + SPEED_M_S * T_TURN_S, 3.0 + SPEED_M_S * (t - T_TURN_S)])


def params(imm: bool) -> TrackerParams:
    # the paper's simulated sensor (planar azimuth, no moving average), as in the uwbf-sim-tuned preset
    return TrackerParams(
        aoa_geometry="planar", average_n=1, aoa_sigma_rad=math.radians(3.0), accel_psd_m2_s3=0.3,
        tag_height_m=0.0, antenna_height_m=0.0, maneuver_nis=None,
        imm_high_factor=30.0 if imm else None, imm_p_enter=0.002, imm_p_leave=0.3,
    )


def run(imm: bool, seed: int) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Drone following 1.1 s behind on the path, facing the target; 10 Hz samples; returns times (s), position errors (m), P(manoeuvre) per sample."""
    rng = np.random.default_rng(seed)
    tr = TargetTracker(params(imm))
    ts, errs, pm = [], [], []
    for k in range(12, 110):
        t = 0.1 * k
        p = target_at(t)
        d = target_at(t - 1.1)  # the drone: 1.1 s behind on the target's path (about 1.5 m)
        drone = (float(d[0]), float(d[1]), 0.0)
        los = p - d
        r = math.hypot(*los) + rng.normal(0, 0.03)
        yaw = math.atan2(los[1], los[0]) + 0.2 * math.sin(t)  # the drone faces the target, roughly
        a = math.atan2(los[1], los[0]) - yaw + rng.normal(0, math.radians(3.0))
        tr.update(t, r, a, drone, yaw)
        pos, _, _ = tr.estimate(t)
        ts.append(t)
        errs.append(float(np.hypot(*(pos - p))))
        pm.append(tr.info()["p_maneuver"])
    return np.array(ts), np.array(errs), pm


def test_lag_through_an_instant_turn_is_smaller_than_with_cv_alone():
    after = lambda ts: (ts > T_TURN_S) & (ts <= T_TURN_S + 2.0)  # noqa: E731
    straight = lambda ts: (ts > 3.0) & (ts <= T_TURN_S)  # noqa: E731
    worst = {True: [], False: []}
    calm = {True: [], False: []}
    for seed in range(6):
        for imm in (False, True):
            ts, e, _ = run(imm, seed)
            worst[imm].append(e[after(ts)].max())
            calm[imm].append(math.sqrt(np.mean(e[straight(ts)] ** 2)))
    # through the turn: a clearly smaller worst error (mean over seeds)
    assert np.mean(worst[True]) < 0.85 * np.mean(worst[False]), (worst, calm)
    # on the straight: hardly noisier than the CV filter
    assert np.mean(calm[True]) < 1.1 * np.mean(calm[False]), (worst, calm)


def test_manoeuvre_mode_rises_at_the_turn_and_falls_back():
    """P(manoeuvre) is small on the straight, several times higher just after the turn, small again later."""
    before, at, late = [], [], []
    for seed in range(6):
        ts, _, pm = run(True, seed)
        pm = np.array(pm)
        before.append(pm[(ts > 3.0) & (ts <= T_TURN_S)].max())
        at.append(pm[(ts > T_TURN_S) & (ts <= T_TURN_S + 1.5)].max())
        late.append(pm[-5:].max())
    assert np.mean(at) > 4.0 * np.mean(before), (before, at)
    assert np.mean(late) < 0.3 * np.mean(at), (late, at)


def test_without_imm_the_mode_stays_cv():
    _, _, pm = run(False, 0)
    assert max(pm) == 0.0


@pytest.mark.parametrize("field, value", [("imm_high_factor", 1.0), ("imm_p_enter", 0.0), ("imm_p_leave", 1.5)])
def test_imm_settings_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        TargetTracker(TrackerParams(**{field: value}))
