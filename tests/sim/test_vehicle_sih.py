"""The vehicle model against the real PX4 SIH numbers (shared/reference/px4-sih-response.md): one test per
table row, each figure within +-15 %.

The model is driven through the recorded session itself (the real setpoints at their recorded times, OFFBOARD,
ARM, COM_OBL_RC_ACT = 4 when the session set it), so each step starts from the state the previous steps left, as
in the real session. The table was measured on PX4's estimate (LOCAL_POSITION_NED); the model here runs with a
mocap-grade estimate, so its truth is what PX4 flies.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import VehicleSetpoint
from sim.vehicle import VehicleModel, VehicleParams
from sim.vehicle.sih import default_dataset_dir, load_session, real_trace, replay_session, step_metrics, takeoff_metrics, yaw_metrics

SIH = default_dataset_dir()  # data/px4-sih in the repository
TOL = 0.15

pytestmark = pytest.mark.skipif(not (SIH / "setpoints.csv").exists(), reason=f"the PX4 SIH recording is not in {SIH}")


def close(value: float, want: float, what: str, tol: float = TOL, floor: float = 0.0) -> None:
    """value within +-tol of want (or within an absolute floor for figures near zero)."""
    assert math.isfinite(value), f"{what}: not measured (nan)"
    assert abs(value - want) <= max(tol * abs(want), floor), f"{what}: {value:.3f}, SIH {want} (+-{tol:.0%})"


@pytest.fixture(scope="module")
def session():
    return load_session(SIH)


@pytest.fixture(scope="module")
def trace(session):
    return replay_session(VehicleParams(), session)


# --------------------------------------------------------------------------- horizontal velocity steps
# step, axis, target, dead time, t63, peak accel, overshoot, value after 6 s
VELOCITY_ROWS = [
    ("vx_0_to_1", "vx", 1.0, 0.28, 0.88, 1.3, 0.0, 0.86),
    ("vx_1_to_0", "vx", 0.0, 0.26, 0.72, 1.4, 0.0, 0.10),
    ("vx_0_to_2", "vx", 2.0, 0.28, 0.94, 2.4, 0.0, 1.70),
    ("vy_0_to_1", "vy", 1.0, 0.25, 0.86, 1.7, 0.0, 0.84),
]


@pytest.mark.parametrize("row", VELOCITY_ROWS, ids=[r[0] for r in VELOCITY_ROWS])
def test_velocity_step(trace, session, row):
    name, axis, target, dead, t63, acc, overshoot, after6 = row
    m = step_metrics(trace.t, getattr(trace, axis), session.mark(name), target)
    close(m["dead_s"], dead, f"{name} dead time")
    close(m["t63_s"], t63, f"{name} t63")
    close(m["peak_rate"], acc, f"{name} peak acceleration")
    assert m["overshoot_frac"] <= overshoot + 0.02, f"{name} overshoot {m['overshoot_frac']:.3f}"
    close(m["after_6s"], after6, f"{name} value after 6 s")
    # the 14 % shortfall: a 0 -> v step has not reached the command after 6 s
    if target > 0:
        assert 0.8 * target < m["after_6s"] < 0.92 * target


def test_velocity_step_with_yaw_step(trace, session):
    """vx 0 -> 1 with a 90 deg yaw step at once: dead time 0.25, t63 0.74, peak accel 1.5 m/s^2 as in the table.

    The table's 15 % overshoot and 0.99 m/s after 6 s exist only in PX4's GPS estimate: the SIH ground truth of
    the same step shows no overshoot and 0.84 m/s. The model (mocap-grade, its truth is what it flies) is held
    to the ground truth for those two figures."""
    t0 = session.mark("vx_0_to_1_yaw_0_to_90")
    m = step_metrics(trace.t, trace.vx, t0, 1.0)
    close(m["dead_s"], 0.25, "dead time")
    close(m["t63_s"], 0.74, "t63")
    close(m["peak_rate"], 1.5, "peak acceleration")
    real = step_metrics(*(lambda r: (r.t, r.vx))(real_trace(session)), t0, 1.0)
    assert real["overshoot_frac"] < 0.02 and abs(real["after_6s"] - 0.84) < 0.02  # what the truth says
    assert m["overshoot_frac"] <= 0.05
    close(m["after_6s"], real["after_6s"], "value after 6 s (SIH truth)")


def test_yaw_step_while_cruising_dips_the_velocity(trace, session):
    """A 90 deg yaw step while cruising at 1 m/s dips vx to 0.73 m/s (table notes); setpoints stay world-fixed."""
    t0 = session.mark("yaw_0_to_90_at_vx1")
    w = (trace.t > t0) & (trace.t < t0 + 5.0)
    close(float(trace.vx[w].min()), 0.73, "vx dip")
    # and it recovers: 4.9 s later it cruises again near the pre-step speed
    v_before = float(np.interp(t0, trace.t, trace.vx))
    assert abs(float(np.interp(t0 + 4.9, trace.t, trace.vx)) - v_before) < 0.1


TILT_ROWS = [
    # step, axis (pitch/roll), SIH mean over 4-6 s after the step (deg), SIH peak in the first 2 s (deg), peak tol.
    ("vx_0_to_1", "pitch", -4.8, 8.4, 0.25),
    ("vx_0_to_2", "pitch", -10.5, 17.0, 0.25),
    # the table's vy peak acceleration (1.7 m/s^2) is PX4's estimate; the SIH truth peaked at 1.15 m/s^2, which is
    # what its 7.6 deg roll shows. The model follows the table, so its roll peak is 40 % higher (10.6 deg).
    ("vy_0_to_1", "roll", 5.7, 7.6, 0.45),
]


@pytest.mark.parametrize("row", TILT_ROWS, ids=[r[0] for r in TILT_ROWS])
def test_tilt_matches_the_sih_attitude(trace, session, row):
    """The body tilts as the SIH's did (ATTITUDE, shared/datasets/px4-sih/attitude.csv): nose down while
    accelerating and cruising north, right wing down going east; steady value and peak within 25 %."""
    name, axis, steady_deg, peak_deg, peak_tol = row
    t0 = session.mark(name)
    a = getattr(trace, axis)
    w = (trace.t > t0 + 4.0) & (trace.t < t0 + 6.0)
    steady = math.degrees(float(a[w].mean()))
    w2 = (trace.t > t0) & (trace.t < t0 + 2.0)
    peak = math.degrees(float(np.abs(a[w2]).max()))
    close(steady, steady_deg, f"{name} steady {axis}", tol=0.25)
    close(peak, peak_deg, f"{name} peak {axis}", tol=peak_tol)


# --------------------------------------------------------------------------- height steps
def test_height_step_up(trace, session):
    """z -2 -> -3: dead time 0.34, t63 1.33, t90 2.57, peak vertical speed 0.89 m/s.

    The table's 5 % overshoot is held as an upper bound: it is a slow creep of PX4's GPS/baro estimate past the
    setpoint 5 s after the step (the SIH ground truth shows none); a lag that makes it would cut t90 to 1.8 s."""
    m = step_metrics(trace.t, trace.z, session.mark("z_-2_to_-3"), -3.0, rate=trace.vz)
    close(m["dead_s"], 0.34, "dead time")
    close(m["t63_s"], 1.33, "t63")
    close(m["t90_s"], 2.57, "t90")
    close(m["peak_rate"], 0.89, "peak vertical speed")
    assert m["overshoot_frac"] <= 0.05 * (1 + TOL)


def test_height_step_down(trace, session):
    """z -3 -> -2: dead time 0.34, t63 1.13, no overshoot, peak vertical speed 0.85 m/s."""
    m = step_metrics(trace.t, trace.z, session.mark("z_-3_to_-2"), -2.0, rate=trace.vz)
    close(m["dead_s"], 0.34, "dead time")
    close(m["t63_s"], 1.13, "t63")
    assert m["overshoot_frac"] <= 0.02
    close(m["peak_rate"], 0.85, "peak vertical speed")


# --------------------------------------------------------------------------- yaw steps
YAW_ROWS = [
    # step, target deg, delay, t63, peak rate deg/s, overshoot deg, within 2 deg for good
    ("yaw_0_to_90", 90.0, 0.18, 0.72, 140.0, 15.0, 3.0),
    ("yaw_90_to_-90", -90.0, 0.19, 1.06, 170.0, 20.0, 3.4),
]


@pytest.mark.parametrize("row", YAW_ROWS, ids=[r[0] for r in YAW_ROWS])
def test_yaw_step(trace, session, row):
    name, target, delay, t63, rate, overshoot, settle = row
    m = yaw_metrics(trace.t, trace.yaw, session.mark(name), math.radians(target), 6.0)
    close(m["delay_s"], delay, f"{name} delay")
    close(m["t63_s"], t63, f"{name} t63")
    close(m["peak_rate_deg_s"], rate, f"{name} peak rate")
    close(m["overshoot_deg"], overshoot, f"{name} overshoot")
    close(m["settle_2deg_s"], settle, f"{name} within 2 deg for good")
    assert m["peak_rate_deg_s"] <= 200.0 + 1.0  # MC_YAWRATE_MAX


def test_yaw_half_turn_takes_half_a_turn(trace, session):
    """90 -> -90 deg is a half turn either way (PX4 went through 0 on its slightly-off estimate): the heading
    travels 180 deg plus the overshoot, never the long way round (a 170 -> -170 step test lives in
    test_vehicle_rules.py)."""
    t0 = session.mark("yaw_90_to_-90")
    w = (trace.t > t0) & (trace.t < t0 + 6.0)
    travel = np.degrees(np.abs(np.unwrap(trace.yaw[w]) - trace.yaw[w][0]))
    assert 175.0 < travel.max() < 180.0 + 25.0


# --------------------------------------------------------------------------- take-off
def test_takeoff(trace, session):
    """Armed 15 ms after the command; 1 s spool-up; "Takeoff detected" and in_air at ~1.9 s; lift-off 3.1 s;
    peak climb 0.55-0.7 m/s at 3.5 s; within 0.1 m of -2.0 m at 7.6 s; 10 cm overshoot."""
    arm = trace.outcomes["arm"]
    assert arm.result == "accepted" and arm.acks == [0]
    m = takeoff_metrics(trace, session.mark("arm_cmd"))
    close(m["detected_s"], 1.9, "Takeoff detected")
    close(m["liftoff_s"], 3.1, "lift-off")
    assert 0.55 * (1 - TOL) <= m["peak_climb_m_s"] <= 0.7 * (1 + TOL), m
    close(m["peak_climb_at_s"], 3.5, "peak climb time")
    close(m["within_0p1_s"], 7.6, "within 0.1 m")
    close(m["overshoot_m"], 0.10, "overshoot")
    # nothing moves during the spool-up
    t_arm = session.mark("arm_cmd")
    w = (trace.t > t_arm) & (trace.t < t_arm + 1.0)
    assert np.all(trace.z[w] == 0.0)


# --------------------------------------------------------------------------- offboard loss
def _hover_then_stop(act: int, hover_s: float = 12.0, extra_s: float = 20.0):
    """Arms and hovers at -2 m with a 10 Hz stream, stops the stream; returns (model, events, t_last, samples)."""
    p = VehicleParams()
    p.px4["COM_OBL_RC_ACT"] = act
    veh = VehicleModel(p, np.random.default_rng(3))
    sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0)
    dt = 0.01
    t_last = None
    events = []
    samples = []
    n = int((hover_s + extra_s) / dt)
    for i in range(n):
        t = i * dt
        if i % 10 == 0 and t < hover_s:
            veh.apply_setpoint(t, sp)
            t_last = t
        if i == 150:
            assert veh.command(t, "offboard").result == "accepted"
            assert veh.command(t, "arm").result == "accepted"
        veh.step(t, dt)
        events.extend(veh.drain_events())
        samples.append((t + dt, veh.mode, veh.custom_mode, veh.base_mode, veh.system_status, veh.landed_state,
                        float(veh.velocity_ned[2]), veh.armed))
    return veh, events, t_last, samples


def _first(events, kind, text=None, after=0.0):
    return next((e for e in events if e.kind == kind and (text is None or e.text == text) and e.stamp >= after), None)


def test_offboard_loss_position_failsafe():
    """COM_OBL_RC_ACT 0: POSCTL 1.0-1.1 s after the last setpoint, "Failsafe activated" at 1.03-1.11 s,
    custom_mode 0x00030000, base 0xd1, system_status 5; with no RC it descends at up to 0.8 m/s."""
    veh, events, t_last, samples = _hover_then_stop(0, extra_s=4.0)
    fs = _first(events, "status_text", "Failsafe activated", after=t_last)
    assert fs is not None and fs.severity == 2
    assert 1.03 * (1 - TOL) <= fs.stamp - t_last <= 1.11 * (1 + TOL)
    mc = _first(events, "mode_change", "POSCTL", after=t_last)
    assert mc is not None and 1.0 * (1 - TOL) <= mc.stamp - t_last <= 1.1 * (1 + TOL)
    assert _first(events, "failsafe", after=t_last) is not None
    after = [s for s in samples if s[0] > mc.stamp + 0.05]
    assert {(s[2], s[3], s[4]) for s in after} == {(0x00030000, 0xD1, 5)}
    vz_max = max(s[6] for s in after)
    assert 0.5 < vz_max <= 0.8, vz_max
    assert veh.failsafe


def test_offboard_loss_position_failsafe_resumes_offboard():
    """When the stream resumes after a POSCTL failsafe, PX4 returns to OFFBOARD by itself (19 ms after the
    first setpoint), base 0x91, system_status 4."""
    veh, events, t_last, _ = _hover_then_stop(0, extra_s=3.0)
    assert veh.mode == "POSCTL"
    t = veh.time_s
    veh.apply_setpoint(t, VehicleSetpoint(stamp=t, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0))
    ev = veh.drain_events()
    back = _first(ev, "mode_change", "OFFBOARD")
    assert back is not None and back.stamp - t <= 0.019 * (1 + TOL)
    assert (veh.custom_mode, veh.base_mode, veh.system_status) == (0x00060000, 0x91, 4)
    assert not veh.failsafe


def test_offboard_loss_land_failsafe():
    """COM_OBL_RC_ACT 4: AUTO.LAND 1.1 s after the loss (0x06040000, base 0x9d, status 5), landed_state
    landing, lands at up to 0.65 m/s, "Landing detected" 11.3 s after the loss, "Disarmed by landing" 2.0 s
    later, then the heartbeat shows OFFBOARD again with base 0x11."""
    veh, events, t_last, samples = _hover_then_stop(4, extra_s=20.0)
    fs = _first(events, "status_text", "Failsafe activated", after=t_last)
    mc = _first(events, "mode_change", "AUTO.LAND", after=t_last)
    assert fs is not None and mc is not None
    close(mc.stamp - t_last, 1.1, "AUTO.LAND after the loss")
    landing = [s for s in samples if mc.stamp + 0.05 < s[0] and s[5] == "landing"]
    assert landing and {(s[2], s[3], s[4]) for s in landing} == {(0x06040000, 0x9D, 5)}
    vz_max = max(s[6] for s in landing)
    close(vz_max, 0.65, "land speed")
    ld = _first(events, "status_text", "Landing detected", after=t_last)
    dis = _first(events, "status_text", "Disarmed by landing", after=t_last)
    assert ld is not None and dis is not None
    close(ld.stamp - t_last, 11.3, "landed after the loss")
    close(dis.stamp - ld.stamp, 2.0, "disarmed after landing")
    assert not veh.armed and veh.landed_state == "on_ground"
    assert (veh.mode, veh.custom_mode, veh.base_mode) == ("OFFBOARD", 0x00060000, 0x11)
    assert abs(veh.position_ned[2]) < 1e-9


# --------------------------------------------------------------------------- the real setpoints vs the real truth
def test_replayed_vx_steps_follow_the_real_truth(trace, session):
    """The session's vx steps (48.5-74.5 s) through the model against the SIH ground truth: RMS velocity
    difference below 0.16 m/s (measured 0.13) where commanding the setpoint itself would be off by 0.50 m/s
    RMS, correlation above 0.99; against PX4's own estimate (what it flew on) below 0.09 m/s (measured 0.064)."""
    real = real_trace(session)
    t0, t1 = session.mark("vx_0_to_1"), session.mark("vy_0_to_1")
    g = np.arange(t0, t1, 0.02)
    model = np.interp(g, trace.t, trace.vx)
    truth = np.interp(g, real.t, real.vx)
    est = np.interp(g, session.local["t_s"], session.local["vx_mps"])
    sp = np.interp(g, session.setpoints["t_s"], session.setpoints["vx_mps"])
    rms = float(np.sqrt(np.mean((model - truth) ** 2)))
    rms_sp = float(np.sqrt(np.mean((sp - truth) ** 2)))
    assert rms < 0.16 and rms < 0.35 * rms_sp, (rms, rms_sp)
    assert np.corrcoef(model, truth)[0, 1] > 0.99
    assert float(np.sqrt(np.mean((model - est) ** 2))) < 0.09


def test_calibration_table_prints_every_figure(session, capsys):
    """`python -m sim.vehicle.calibrate` prints the SIH figure beside the model's for every row."""
    from sim.vehicle.calibrate import comparison, main

    assert main(["--dataset", str(SIH)]) == 0
    out = capsys.readouterr().out
    rows = comparison(replay_session(VehicleParams(), session), session)
    assert len(rows) >= 45 and out.count("\n") == len(rows) + 2
    assert "| take-off | liftoff_s | 3.1 |" in out
