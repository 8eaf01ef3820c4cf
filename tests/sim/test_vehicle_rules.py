"""The vehicle model's commander: arming rules, modes and their HEARTBEAT values, commands and their acks, land
and auto-disarm, hold, failsafe actions, bad input; plus position setpoints, tilt, wind, the estimate grades,
battery and settings. Values from shared/reference/px4-mavlink.md and px4-sih-response.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import VehicleSetpoint
from services.geometry import quat_from_euler, wrap_pi
from sim.vehicle import VehicleModel, VehicleParams, bench_steps_per_s

DT = 0.01
HOVER = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0)


class Flight:
    """Steps a model at 100 Hz, sending a setpoint at 10 Hz while ``sp`` is set; collects events."""

    def __init__(self, params: VehicleParams | None = None, seed: int = 0) -> None:
        self.veh = VehicleModel(params or VehicleParams(), np.random.default_rng(seed))
        self.t = 0.0
        self.n = 0
        self.sp: VehicleSetpoint | None = None
        self.events = []

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            if self.sp is not None and self.n % 10 == 0:
                self.veh.apply_setpoint(self.t, self.sp)
            self.veh.step(self.t, DT)
            self.n += 1
            self.t = self.n * DT
            self.events.extend(self.veh.drain_events())

    def cmd(self, action: str, **kw):
        out = self.veh.command(self.t, action, **kw)
        self.events.extend(self.veh.drain_events())
        return out

    def texts(self) -> list[str]:
        return [e.text for e in self.events if e.kind == "status_text"]

    def airborne(self, z: float = -2.0, settle_s: float = 10.0) -> None:
        """Stream, OFFBOARD, arm, take off to z and settle."""
        self.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=z, yaw_rad=0.0)
        self.run(1.5)
        assert self.cmd("offboard").result == "accepted"
        assert self.cmd("arm").result == "accepted"
        self.run(settle_s)
        est_z = self.veh.state_estimate(self.t).z_m  # PX4 flies on its estimate (gps grade: off by decimetres)
        assert self.veh.landed_state == "in_air" and abs(est_z - z) < 0.15


# --------------------------------------------------------------------------- modes and arming
def test_boot_state_is_disarmed_hold():
    veh = VehicleModel(VehicleParams(), np.random.default_rng(0))
    assert (veh.mode, veh.custom_mode, veh.base_mode) == ("AUTO.LOITER", 0x03040000, 0x1D)
    assert not veh.armed and veh.landed_state == "on_ground"
    st = veh.state_estimate(0.0)
    assert st.flight_mode == "AUTO.LOITER" and st.armed is False and st.landed_state == "on_ground"


def test_a_command_before_the_first_step_is_answered_and_the_model_steps_on():
    f = Flight()
    assert f.cmd("arm").result == "accepted"  # resets the loops before any step sized them
    f.run(0.5)
    assert f.veh.time_s == pytest.approx(0.5)
    assert f.veh.armed and f.veh.position_xyz[2] == pytest.approx(0.0)


def test_offboard_without_stream_is_accepted_but_arming_is_denied():
    """SIH session: DO_SET_MODE OFFBOARD, disarmed, no setpoints: ACK 0 twice, heartbeat OFFBOARD base 0x01;
    ARM without a stream: ACK 1 and STATUSTEXT severity 2 "Arming denied: Resolve system health failures first"."""
    f = Flight()
    out = f.cmd("offboard")
    assert (out.result, out.acks) == ("accepted", [0, 0])
    assert (f.veh.mode, f.veh.custom_mode, f.veh.base_mode, f.veh.system_status) == ("OFFBOARD", 0x00060000, 0x01, 0)
    assert any(e.kind == "mode_change" and e.text == "OFFBOARD" for e in f.events)
    f.run(1.0)
    out = f.cmd("arm")
    assert (out.result, out.acks) == ("temporarily_rejected", [1])
    assert out.reason == "Arming denied: Resolve system health failures first"
    denied = [e for e in f.events if e.kind == "status_text" and e.text.startswith("Arming denied")]
    assert denied and denied[-1].severity == 2
    assert not f.veh.armed


def test_arming_with_a_stream():
    """Stream on: heartbeat OFFBOARD base 0x11 status 3; ARM: ACK 0, "Armed by external command", base 0x91, status 4."""
    f = Flight()
    f.cmd("offboard")
    f.sp = HOVER
    f.run(1.5)
    assert (f.veh.base_mode, f.veh.system_status) == (0x11, 3)
    out = f.cmd("arm")
    assert (out.result, out.acks) == ("accepted", [0])
    assert "Armed by external command" in f.texts()
    assert (f.veh.base_mode, f.veh.system_status) == (0x91, 4) and f.veh.armed


def test_a_slow_stream_does_not_allow_arming():
    """PX4 wants the setpoints above 2 Hz: a 1 Hz stream is not enough (nor a stream that stopped 1 s ago)."""
    f = Flight()
    f.cmd("offboard")
    for k in range(4):
        f.veh.apply_setpoint(f.t, HOVER)
        f.run(1.0)
    assert f.cmd("arm").result == "temporarily_rejected"
    f.sp = HOVER
    f.run(1.5)
    f.sp = None
    f.run(1.1)
    assert f.cmd("arm").result == "temporarily_rejected"
    f.sp = HOVER
    f.run(1.0)
    assert f.cmd("arm").result == "accepted"


def test_arming_is_denied_in_a_mode_that_cannot_arm():
    f = Flight()
    f.sp = HOVER
    f.run(1.5)
    assert f.cmd("land").result == "accepted" and f.veh.mode == "AUTO.LAND"
    out = f.cmd("arm")
    assert out.result == "temporarily_rejected" and not f.veh.armed


def test_preflight_checks_delay_arming():
    f = Flight(VehicleParams(preflight_checks_s=3.0))
    f.sp = HOVER
    f.cmd("offboard")
    f.run(1.5)
    assert f.veh.system_status == 0 and f.cmd("arm").result == "temporarily_rejected"
    f.run(2.0)
    assert f.veh.system_status == 3 and f.cmd("arm").result == "accepted"


def _px4_default_loss_action() -> VehicleParams:
    """PX4's own default COM_OBL_RC_ACT 0 (Position) instead of the model's recommended 4 (Land)."""
    p = VehicleParams()
    p.px4["COM_OBL_RC_ACT"] = 0
    return p


def test_offboard_while_armed_without_stream_is_refused():
    """Armed, stream off (PX4's default COM_OBL_RC_ACT 0: POSCTL failsafe): DO_SET_MODE OFFBOARD is answered
    ACK 0 then ACK 1."""
    f = Flight(_px4_default_loss_action())
    f.airborne()
    f.sp = None
    f.run(1.5)
    assert f.veh.mode == "POSCTL"
    out = f.cmd("offboard")
    assert (out.result, out.acks) == ("temporarily_rejected", [0, 1])
    assert f.veh.mode == "POSCTL"
    # with the stream back it is accepted (acks 0, 0); PX4 had already returned by itself
    f.sp = HOVER
    f.run(0.2)
    assert f.veh.mode == "OFFBOARD"
    out = f.cmd("offboard")
    assert (out.result, out.acks) == ("accepted", [0, 0])


def test_disarm_in_the_air_is_refused_unless_forced():
    f = Flight()
    f.airborne()
    out = f.cmd("disarm")
    assert out.result == "temporarily_rejected" and f.veh.armed
    out = f.cmd("disarm", force=True)
    assert out.result == "accepted" and not f.veh.armed
    assert "Disarmed by external command" in f.texts()
    f.run(2.0)  # falls
    assert f.veh.position_ned[2] == 0.0 and f.veh.landed_state == "on_ground"
    assert f.veh.mode == "OFFBOARD" and f.veh.base_mode == 0x11


def test_disarm_on_the_ground_and_auto_preflight_disarm():
    f = Flight()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=0.0, yaw_rad=0.0)  # no take-off asked
    f.run(1.5)
    f.cmd("offboard")
    assert f.cmd("arm").result == "accepted"
    assert f.cmd("disarm").result == "accepted" and not f.veh.armed
    f.run(0.5)
    assert f.cmd("arm").result == "accepted"
    f.run(9.8)
    assert f.veh.armed
    f.run(0.4)  # COM_DISARM_PRFLT = 10 s without a take-off
    assert not f.veh.armed and "Disarmed by auto preflight disarming" in f.texts()


def test_take_off_timeline_and_landed_states():
    f = Flight()
    f.sp = HOVER
    f.run(1.5)
    f.cmd("offboard")
    f.cmd("arm")
    t_arm = f.t
    f.run(1.8)
    assert f.veh.landed_state == "on_ground" and f.veh.position_ned[2] == 0.0
    f.run(0.2)
    assert f.veh.landed_state == "in_air" and "Takeoff detected" in f.texts()
    ev = next(e for e in f.events if e.text == "Takeoff detected")
    assert abs(ev.stamp - t_arm - 1.9) < 0.05
    f.run(1.5)
    assert f.veh.position_ned[2] < -0.05  # lifted off


def test_land_command_lands_and_disarms():
    """land -> AUTO.LAND (landed_state landing), descends at about MPC_LAND_SPEED, "Landing detected",
    COM_DISARM_LAND later "Disarmed by landing", then OFFBOARD again (base 0x11)."""
    p = VehicleParams()
    p.px4["COM_DISARM_LAND"] = 1.0
    f = Flight(p)
    f.airborne()
    out = f.cmd("land")
    assert (out.result, out.acks) == ("accepted", [0])
    assert (f.veh.mode, f.veh.custom_mode, f.veh.landed_state) == ("AUTO.LAND", 0x06040000, "landing")
    x0, y0 = f.veh.position_ned[:2]
    vz = []
    for _ in range(150):
        f.run(0.1)
        vz.append(f.veh.velocity_ned[2])
        if not f.veh.armed:
            break
    assert 0.6 < max(vz) <= 0.71
    ld = next(e for e in f.events if e.text == "Landing detected")
    dis = next(e for e in f.events if e.text == "Disarmed by landing")
    assert abs(dis.stamp - ld.stamp - 1.0) < 0.02
    assert (f.veh.mode, f.veh.base_mode, f.veh.armed) == ("OFFBOARD", 0x11, False)
    assert math.hypot(f.veh.position_ned[0] - x0, f.veh.position_ned[1] - y0) < 0.1  # landed where it was


def test_hold_keeps_position_and_ignores_setpoints():
    f = Flight()
    f.airborne()
    out = f.cmd("hold")
    assert out.result == "accepted" and (f.veh.mode, f.veh.custom_mode) == ("AUTO.LOITER", 0x03040000)
    p0 = f.veh.position_ned.copy()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=2.0, vy_m_s=0.0, z_m=-3.0, yaw_rad=1.0)
    f.run(5.0)
    assert np.linalg.norm(f.veh.position_ned - p0) < 0.05 and abs(f.veh.yaw_rad) < 0.01
    assert f.cmd("offboard").result == "accepted"
    f.run(3.0)
    assert f.veh.velocity_ned[0] > 1.0  # offboard again: the setpoint acts


def test_hold_failsafe_does_not_clear_by_itself():
    """COM_OBL_RC_ACT 5 (Hold): after the loss it holds; the resumed stream does not return to OFFBOARD
    (only a mode command does)."""
    p = VehicleParams()
    p.px4["COM_OBL_RC_ACT"] = 5
    f = Flight(p)
    f.airborne()
    f.sp = None
    f.run(1.5)
    assert f.veh.mode == "AUTO.LOITER" and f.veh.failsafe
    f.sp = HOVER
    f.run(1.0)
    assert f.veh.mode == "AUTO.LOITER"
    assert f.cmd("offboard").result == "accepted" and f.veh.mode == "OFFBOARD" and not f.veh.failsafe


def test_landing_then_taking_off_again_is_not_disarmed():
    """POSCTL failsafe descent to the ground, landing detected; the stream resumes (OFFBOARD by itself) and the
    z setpoint asks to climb: it takes off again instead of being auto-disarmed (PX4's default COM_OBL_RC_ACT 0)."""
    f = Flight(_px4_default_loss_action())
    f.airborne()
    f.sp = None
    for _ in range(150):
        f.run(0.1)
        if "Landing detected" in f.texts():
            break
    f.run(1.0)
    assert f.veh.landed_state == "on_ground" and f.veh.armed and f.veh.mode == "POSCTL"
    f.sp = HOVER
    f.run(0.1)
    assert f.veh.mode == "OFFBOARD"
    f.run(12.0)
    assert f.veh.armed and f.veh.landed_state == "in_air" and abs(f.veh.position_ned[2] + 2.0) < 0.2


def test_land_on_the_ground_disarms():
    f = Flight()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=0.0, yaw_rad=0.0)
    f.run(1.5)
    f.cmd("offboard")
    f.cmd("arm")
    f.run(1.0)
    assert f.cmd("land").result == "accepted"
    f.run(2.1)
    assert not f.veh.armed and "Disarmed by landing" in f.texts()


def test_unknown_command_is_unsupported():
    f = Flight()
    out = f.cmd("takeoff")
    assert (out.result, out.acks) == ("unsupported", [3])


def test_bad_setpoints_are_counted_and_reported_not_fatal():
    f = Flight()
    f.cmd("offboard")
    f.veh.drain_events()
    f.veh.apply_setpoint(0.0, VehicleSetpoint(stamp=0.0, x_m=1.0))  # x without y
    f.veh.apply_setpoint(0.1, VehicleSetpoint(stamp=0.0, vx_m_s=float("nan"), vy_m_s=0.0))
    f.veh.apply_setpoint(0.2, VehicleSetpoint(stamp=0.0))  # controls nothing
    assert f.veh.rejected_setpoints == 3
    ev = f.veh.drain_events()
    assert [e.kind for e in ev] == ["setpoint_refused"]  # rate-limited: one event at once ...
    f.run(1.0)
    ev2 = [e for e in f.events if e.kind == "setpoint_refused"]
    # ... and the rest of the burst once it is over: the last refusal is never lost
    assert [e.text for e in ev + ev2] == ["setpoint refused: x/y (or vx/vy) must come as a pair",
                                          "setpoint refused: the setpoint controls nothing (+1 more refused)"]
    t_before = f.veh.time_s
    f.veh.step(0.2, -0.01)  # a bad step is counted and ignored
    f.veh.step(0.2, float("nan"))
    assert f.veh.time_s == t_before and f.veh.rejected_steps == 2
    assert f.cmd("arm").result == "temporarily_rejected"  # refused setpoints are no proof of life


# --------------------------------------------------------------------------- setpoint shapes and physics
def test_position_setpoint_with_feed_forward():
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, x_m=3.0, y_m=-2.0, z_m=-2.5, yaw_rad=0.5)
    f.run(12.0)
    x, y, z = f.veh.position_ned
    assert math.hypot(x - 3.0, y + 2.0) < 0.1 and abs(z + 2.5) < 0.05 and abs(f.veh.yaw_rad - 0.5) < 0.02
    # a moving position with its velocity as feed-forward is tracked with a small lag
    errs = []
    for k in range(60):
        t = k * 0.1
        f.sp = VehicleSetpoint(stamp=0.0, x_m=3.0 + 1.0 * t, y_m=-2.0, vx_m_s=1.0, vy_m_s=0.0, z_m=-2.5)
        f.run(0.1)
        errs.append(3.0 + 1.0 * (t + 0.1) - f.veh.position_ned[0])
    # (the velocity loop's slow integral leaves a lag of decimetres, as PX4's does)
    assert 0.0 < np.mean(errs[-20:]) < 0.6 and abs(f.veh.velocity_ned[0] - 1.0) < 0.1


def test_uncontrolled_fields_hold():
    """Only z controlled: the vehicle brakes to zero velocity and keeps its heading."""
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=1.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.3)
    f.run(4.0)
    f.sp = VehicleSetpoint(stamp=0.0, z_m=-2.0)
    yaw0 = f.veh.yaw_rad
    f.run(6.0)
    assert np.linalg.norm(f.veh.velocity_ned[:2]) < 0.12  # the SIH's 1 -> 0 step: 0.10 m/s left after 6 s
    f.run(6.0)
    assert np.linalg.norm(f.veh.velocity_ned[:2]) < 0.05
    assert abs(f.veh.yaw_rad - yaw0) < 0.03


def test_yaw_wraps_the_short_way_across_180():
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=math.radians(170))
    f.run(5.0)
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=math.radians(-170))
    seen = []
    for _ in range(40):
        f.run(0.1)
        seen.append(math.degrees(f.veh.yaw_rad))
    assert min(abs(a) for a in seen) > 150  # never swung back through 0
    assert abs(wrap_pi(f.veh.yaw_rad - math.radians(-170))) < math.radians(2)


def test_yaw_rate_setpoint_and_rate_limit():
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rate_rad_s=0.5)
    f.run(3.0)
    assert abs(f.veh.yaw_rate_rad_s - 0.5) < 0.02
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rate_rad_s=10.0)
    f.run(3.0)
    assert abs(math.degrees(f.veh.yaw_rate_rad_s) - 200.0) < 2.0  # MC_YAWRATE_MAX


def test_tilt_follows_the_commanded_acceleration_in_the_body_frame():
    """Accelerating forward pitches the nose down (pitch < 0); accelerating to the right rolls right; the
    quaternion (body FRD -> NED) agrees with roll, pitch and yaw."""
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=math.pi / 2)  # face east
    f.run(5.0)
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=2.0, z_m=-2.0, yaw_rad=math.pi / 2)  # east = forward
    f.run(0.6)
    roll, pitch = f.veh.roll_pitch_rad
    assert pitch < -math.radians(5) and abs(roll) < math.radians(2)
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=2.0, vy_m_s=2.0, z_m=-2.0, yaw_rad=math.pi / 2)  # + north = left
    f.run(0.6)
    roll, _ = f.veh.roll_pitch_rad
    assert roll < -math.radians(5)
    q = f.veh.q
    assert q == pytest.approx(quat_from_euler(*f.veh.roll_pitch_rad, f.veh.yaw_rad))
    w, x, y, z = q
    # body z axis (down) in NED leans against the acceleration: its horizontal part points away from it
    zb = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert zb[2] > 0.9 and zb[0] < 0  # accelerating north: the body's down axis points south
    st = f.veh.state_estimate(f.t)
    assert st.roll_rad == pytest.approx(roll) and abs(st.q[0] - w) < 0.01


def test_tilt_limit():
    f = Flight()
    f.airborne()
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=12.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0)
    worst = 0.0
    for _ in range(30):
        f.run(0.1)
        worst = max(worst, abs(f.veh.roll_pitch_rad[1]))
    assert math.radians(20) < worst <= math.radians(45.0) + 1e-6


def test_wind_is_rejected_by_the_velocity_loop():
    """A 2 m/s east wind: after a push the velocity loop's integral holds the vehicle still again, leaning
    into the wind (rolled left, to push west)."""
    f = Flight(VehicleParams(wind_ned_m_s=(0.0, 2.0)))
    f.airborne(settle_s=25.0)
    assert abs(f.veh.velocity_ned[1]) < 0.05
    roll, _ = f.veh.roll_pitch_rad
    assert roll < -math.radians(10)
    y0 = f.veh.position_ned[1]
    f.run(5.0)
    assert abs(f.veh.position_ned[1] - y0) < 0.3
    # gusts move it, but only a little
    g = Flight(VehicleParams(gust_sigma_m_s=1.0, gust_tau_s=2.0), seed=4)
    g.airborne()
    speeds = []
    for _ in range(100):
        g.run(0.1)
        speeds.append(np.linalg.norm(g.veh.velocity_ned[:2]))
    assert 0.02 < np.mean(speeds) < 0.6


# --------------------------------------------------------------------------- estimate grades
def _hover_errors(estimate: str, seconds: float = 120.0, seed: int = 1):
    f = Flight(VehicleParams(estimate=estimate), seed=seed)
    f.airborne()
    errs = []
    for _ in range(int(seconds / 0.02)):
        f.run(0.02)
        st = f.veh.state_estimate(f.t)
        tr = f.veh.truth(f.t)
        errs.append((st.x_m - tr.x_m, st.y_m - tr.y_m, st.z_m - tr.z_m, wrap_pi(st.yaw_rad - tr.yaw_rad)))
    return np.array(errs), f


def test_mocap_estimate_is_millimetres():
    e, f = _hover_errors("mocap", 20.0)
    assert np.all(e[:, :3].std(axis=0) < 0.003) and np.all(np.abs(e[:, :3].mean(axis=0)) < 0.002)
    tr = f.veh.truth(f.t)
    assert tr.body == "vehicle" and tr.z_m == pytest.approx(float(f.veh.position_ned[2]))


def test_gps_estimate_is_a_slow_random_walk():
    """SIH: estimate - truth std about 11-21 cm in x, y, z and 4.4 deg in yaw over a (12 s) hover, while the
    sample-to-sample jitter is only 2-3 mm: a random walk over seconds, not white noise."""
    e, _ = _hover_errors("gps", 120.0)
    w = 600  # 12 s at 50 Hz
    std = np.mean([e[k:k + w].std(axis=0) for k in range(0, len(e) - w + 1, w)], axis=0)
    assert np.all(std[:3] > 0.05) and np.all(std[:3] < 0.3), std
    assert math.radians(1.5) < std[3] < math.radians(9.0), math.degrees(std[3])
    jitter = np.abs(np.diff(e[:, :3], axis=0)).mean(axis=0)
    assert np.all(jitter < 0.004) and np.all(jitter > 0.001), jitter
    # correlated over seconds: errors 1 s apart are nearly the same
    lag = 50
    for k in range(3):
        assert np.corrcoef(e[:-lag, k], e[lag:, k])[0, 1] > 0.8


def test_estimate_is_deterministic_per_seed():
    a, _ = _hover_errors("gps", 5.0, seed=7)
    b, _ = _hover_errors("gps", 5.0, seed=7)
    c, _ = _hover_errors("gps", 5.0, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


# --------------------------------------------------------------------------- battery and settings
def test_battery_drains_linearly_while_armed():
    f = Flight(VehicleParams(battery_endurance_s=100.0, battery_start_frac=0.5))
    f.sp = HOVER
    f.run(10.0)
    assert f.veh.battery_remaining_frac == pytest.approx(0.5)
    f.cmd("offboard")
    f.cmd("arm")
    f.run(20.0)
    assert f.veh.battery_remaining_frac == pytest.approx(0.3, abs=0.002)
    st = f.veh.state_estimate(f.t)
    assert st.battery_remaining_frac == pytest.approx(0.3, abs=0.002) and 13.2 < st.battery_voltage_v < 16.8


def test_params_from_scenario_table():
    p = VehicleParams.from_cfg({"estimate": "gps", "COM_OBL_RC_ACT": 4, "wind_ned_m_s": [1.0, 0.5, 0.0],
                                "px4": {"COM_DISARM_LAND": 3.0}, "battery_endurance_s": 600.0})
    assert p.estimate == "gps" and p.px4["COM_OBL_RC_ACT"] == 4 and p.px4["COM_DISARM_LAND"] == 3.0
    assert p.wind_ned_m_s == (1.0, 0.5) and p.px4["COM_OF_LOSS_T"] == 1.0
    veh = VehicleModel(p, np.random.default_rng(0))
    assert veh.params["COM_OBL_RC_ACT"] == 4
    with pytest.raises(ValueError, match="vehicle.estimat"):
        VehicleParams.from_cfg({"estimat": "gps"})
    with pytest.raises(ValueError, match="vehicle.estimate"):
        VehicleParams.from_cfg({"estimate": "rtk"})
    with pytest.raises(ValueError, match="vehicle.z_tau_up_s"):
        VehicleParams.from_cfg({"z_tau_up_s": 0.0})
    with pytest.raises(ValueError, match="vehicle.COM_OF_LOSS_T"):
        VehicleParams.from_cfg({"COM_OF_LOSS_T": "soon"})


def test_param_change_takes_effect_live():
    """A PARAM_SET (as the MAVLink emulator does it) into veh.params changes the next failsafe."""
    f = Flight()
    f.airborne()
    f.veh.params["COM_OF_LOSS_T"] = 2.0
    f.veh.params["COM_OBL_RC_ACT"] = 4
    f.sp = None
    f.run(1.8)
    assert f.veh.mode == "OFFBOARD"
    f.run(0.5)
    assert f.veh.mode == "AUTO.LAND"


def test_bench_functions_run():
    from sim.vehicle import bench_summary

    assert bench_steps_per_s(duration_s=1.0) > 0
    s = bench_summary(duration_s=0.5)
    assert set(s) == {"vehicle_mocap_steps_per_s", "vehicle_mocap_us_per_step", "vehicle_gps_steps_per_s", "vehicle_gps_us_per_step"}


@pytest.mark.parametrize("dt", [0.005, 0.02, 0.1])
def test_response_does_not_depend_on_the_step_size(dt):
    """The same flight (take-off, a vx step, a yaw step) stepped at dt is the 10 ms flight within centimetres;
    steps above 10 ms are split inside."""

    def fly(step: float) -> np.ndarray:
        veh = VehicleModel(VehicleParams(), np.random.default_rng(0))
        out = []
        n = int(round(20.0 / step))
        every = max(1, int(round(0.1 / step)))
        for i in range(n):
            t = i * step
            if i % every == 0:
                fast = t >= 12.0
                veh.apply_setpoint(t, VehicleSetpoint(stamp=t, vx_m_s=1.0 if fast else 0.0, vy_m_s=0.0, z_m=-2.0,
                                                      yaw_rad=1.0 if fast else 0.0))
            if abs(t - 1.5) < step / 2:
                veh.command(t, "offboard")
                veh.command(t, "arm")
            veh.step(t, step)
            if abs((t + step) % 1.0) < step / 2 or abs((t + step) % 1.0 - 1.0) < step / 2:
                out.append((*veh.position_ned, veh.yaw_rad))
        return np.array(out)

    ref = fly(0.01)
    got = fly(dt)
    assert got.shape == ref.shape
    assert np.max(np.abs(got[:, :3] - ref[:, :3])) < 0.04
    assert np.max(np.abs(got[:, 3] - ref[:, 3])) < 0.02


def test_vision_axes_follow_the_ekf2_parameters():
    """Estimate "mocap" with EKF2_HGT_REF 0 (baro): x, y stay at millimetres, z walks like the gps grade;
    with EKF2_EV_CTRL 15 and EKF2_HGT_REF 3 again, z snaps back onto the vision height."""
    p = VehicleParams(estimate="mocap")
    p.px4["EKF2_HGT_REF"] = 0
    f = Flight(p, seed=2)
    f.airborne()
    errs = []
    for _ in range(1000):
        f.run(0.02)
        st, tr = f.veh.state_estimate(f.t), f.veh.truth(f.t)
        errs.append((st.x_m - tr.x_m, st.y_m - tr.y_m, st.z_m - tr.z_m))
    e = np.array(errs)
    assert np.all(e[:, :2].std(axis=0) < 0.003) and e[:, 2].std() > 0.02
    f.veh.params["EKF2_HGT_REF"] = 3
    f.run(0.1)
    st, tr = f.veh.state_estimate(f.t), f.veh.truth(f.t)
    assert abs(st.z_m - tr.z_m) < 0.005


# --------------------------------------------------------------------------- issue 12: defaults and home
def test_default_offboard_loss_action_is_the_recommended_land():
    """The simulated vehicle is the deployment docs/deploy.md recommends: COM_OBL_RC_ACT 4, so a lost stream
    lands in place (AUTO.LAND) and disarms on the ground, as real PX4 did (AUTO.LAND 1.1 s after the loss)."""
    f = Flight()
    assert f.veh.params["COM_OBL_RC_ACT"] == 4
    f.airborne()
    x0, y0, _ = f.veh.position_xyz
    f.sp = None
    t_loss = f.veh._last_sp_t  # the last setpoint sent
    f.run(1.3)
    assert f.veh.mode == "AUTO.LAND" and f.veh.failsafe
    fs = next(e for e in f.events if e.kind == "failsafe")
    assert 1.0 <= fs.stamp - t_loss <= 1.15 and "AUTO.LAND" in fs.text
    for _ in range(300):
        f.run(0.1)
        if not f.veh.armed:
            break
    assert not f.veh.armed and "Disarmed by landing" in f.texts()
    x, y, z = f.veh.position_xyz
    assert math.hypot(x - x0, y - y0) < 0.2 and z == pytest.approx(0.0, abs=1e-6)


def test_home_is_the_start_then_each_arming_point():
    """PX4's home (local NED) on vehicle/state: where the vehicle starts, then set again at every arming on the
    ground (from the estimate), never while flying."""
    p = VehicleParams(initial_position_ned_m=(2.0, -1.0, 0.0))
    f = Flight(p)
    st = f.veh.state_estimate(0.0)
    assert (st.home_x_m, st.home_y_m, st.home_z_m) == (2.0, -1.0, 0.0)
    f.airborne()
    # fly 3 m north and land there: home stays at the take-off point while flying
    f.sp = VehicleSetpoint(stamp=0.0, x_m=5.0, y_m=-1.0, z_m=-2.0, yaw_rad=0.0)
    f.run(10.0)
    st = f.veh.state_estimate(f.t)
    assert abs(st.x_m - 5.0) < 0.2 and (st.home_x_m, st.home_y_m) == pytest.approx((2.0, -1.0), abs=0.01)
    f.sp = None
    assert f.cmd("land").result == "accepted"
    for _ in range(300):
        f.run(0.1)
        if not f.veh.armed:
            break
    assert not f.veh.armed
    # armed again where it landed: the new take-off point is home
    f.sp = VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=0.0, yaw_rad=0.0)
    f.run(1.5)
    assert f.cmd("offboard").result == "accepted" and f.cmd("arm").result == "accepted"
    st = f.veh.state_estimate(f.t)
    assert (st.home_x_m, st.home_y_m) == pytest.approx((st.x_m, st.y_m), abs=0.01)
    assert st.home_x_m == pytest.approx(5.0, abs=0.2) and st.home_z_m == pytest.approx(0.0, abs=0.01)
