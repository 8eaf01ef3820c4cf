"""The mission state machine of FollowerCore on an injected clock: start-up, loss, takeover, safety, operator."""

from __future__ import annotations

import math

import pytest

from schemas.vehicle import VehicleSetpoint
from services.follower.mission import MODES

from .harness import Rig, follow_rig


def _is_hover(sp: VehicleSetpoint, z_m: float, yaw_rad: float, x_m: float = 0.0, y_m: float = 0.0) -> bool:
    """A position hold at (x_m, y_m) (zero velocity feed-forward), z_m, yaw held: not a bare zero velocity."""
    return (sp.vx_m_s == 0.0 and sp.vy_m_s == 0.0 and sp.z_m == z_m and sp.x_m == x_m and sp.y_m == y_m
            and math.isclose(sp.yaw_rad, yaw_rad, abs_tol=1e-9))


# --- start-up --------------------------------------------------------------------------------------------------
def test_idle_until_vehicle_and_fresh_uwb_even_with_auto_start():
    rig = Rig()
    rig.tick()
    rig.state()
    rig.tick()
    assert rig.core.mode == "idle" and "UWB" in rig.core.reason
    assert rig.setpoints() == [] and rig.commands() == []
    rig.uwb()
    assert rig.core.mode == "arming"


def test_without_auto_start_nothing_happens_until_operator_start():
    rig = Rig(auto_start=False)
    for _ in range(30):
        rig.step()
    assert rig.core.mode == "idle" and rig.commands() == [] and rig.setpoints() == []
    assert rig.last_status().reason == "ready; waiting for an operator start"
    rig.control("start")
    assert rig.core.mode == "arming"


def test_startup_streams_one_second_then_offboard_then_arm_then_takeoff_then_follow():
    rig = Rig()
    rig.state()
    rig.uwb()
    t0 = rig.t
    assert rig.core.mode == "arming" and rig.outputs[-1].setpoint is not None
    offboard_at = None
    while rig.core.mode != "follow":
        rig.step()
        if offboard_at is None and "offboard" in rig.actions():
            offboard_at = rig.t
            # every tick before the offboard request carried a setpoint (the stream PX4 needs first)
            ticks = [o for o in rig.outputs if o.status is not None]
            assert all(o.setpoint is not None for o in ticks)
        assert rig.t - t0 < 10
    assert offboard_at is not None and offboard_at - t0 >= 1.0 - 1e-9
    assert rig.actions() == ["offboard", "arm"]
    ids = [c.id for c in rig.commands()]
    assert len(set(ids)) == len(ids)
    # take-off: a position hold where it began (zero velocity feed-forward), z at -flight height, yaw held
    takeoff_sps = [sp for sp in rig.setpoints() if sp.stamp < rig.t]  # the last step already follows
    assert len(takeoff_sps) > 10 and all(_is_hover(sp, -2.0, 0.0) for sp in takeoff_sps)
    assert abs(-rig.z - 2.0) <= rig.config.takeoff_tolerance_m


def test_startup_stops_before_arming_when_uwb_goes_stale_and_resumes_when_back():
    rig = Rig()
    rig.state()
    rig.uwb()
    assert rig.core.mode == "arming"
    for _ in range(10):
        rig.step(uwb=False)  # the UWB stops during the 1 s stream
    assert rig.core.mode == "idle" and "UWB" in rig.core.reason
    assert rig.actions() == []  # neither offboard nor arm
    n = len(rig.setpoints())
    rig.step(uwb=False)
    assert len(rig.setpoints()) == n  # the stream stopped
    rig.run_until("follow")
    assert rig.actions() == ["offboard", "arm"]


def test_takeoff_needs_the_tolerance():
    rig = Rig()
    rig.run_until("takeoff")
    rig.z = -(2.0 - 0.06)  # 6 cm short with a 5 cm tolerance
    rig.state()
    assert rig.core.mode == "takeoff"
    rig.z = -(2.0 - 0.04)
    rig.state()
    assert rig.core.mode == "follow"


def test_takeoff_timeout_lands():
    rig = Rig(takeoff_timeout_s=2.0)
    rig.run_until("takeoff")
    start = rig.t
    for dt in (0.5, 1.0, 1.95):  # the vehicle is stuck at 0.5 m (reported z overrides the scripted climb)
        rig.t = start + dt
        rig.state(z_m=-0.5)
        rig.tick()
        assert rig.core.mode == "takeoff"
    rig.t = start + 2.05
    rig.state(z_m=-0.5)
    rig.tick()
    assert rig.core.mode == "landing" and "take-off height not reached" in rig.core.reason
    assert rig.actions()[-1] == "land"


@pytest.mark.parametrize("landed,mode", [("in_air", "pilot"), ("on_ground", "done")])
def test_disarmed_under_control(landed, mode):
    rig = follow_rig()
    rig.state(armed=False, landed_state=landed)
    assert rig.core.mode == mode and "disarmed" in rig.core.reason
    n = len(rig.setpoints())
    rig.tick()
    assert len(rig.setpoints()) == n  # the stream stopped


def test_follow_steps_on_each_new_block_only():
    rig = follow_rig()
    n = len(rig.setpoints())
    rig.uwb(block=rig.block, stamp=rig.t + 0.05)  # repeated block, newer stamp: stale
    rig.uwb(block=rig.block + 5, stamp=rig.t - 1.0)  # older stamp
    assert len(rig.setpoints()) == n
    assert rig.core.repeated_uwb == 2
    rig.t += 0.05
    rig.uwb()
    assert len(rig.setpoints()) == n + 1


# --- loss of the measurement ------------------------------------------------------------------------------------
def test_stale_uwb_hover_after_half_a_second_and_land_after_three():
    rig = follow_rig()
    last = rig.t  # the latest valid UWB sample's stamp
    yaw = rig.yaw
    for dt in (0.1, 0.2, 0.3, 0.4, 0.45):
        rig.t = last + dt
        rig.tick()
        rig.state()
        assert rig.core.mode == "follow", dt
    rig.t = last + 0.55
    out = rig.tick()
    assert rig.core.mode == "hover" and "UWB stale" in rig.core.reason
    assert _is_hover(out.setpoint, -2.0, yaw)
    assert out.status.measurement_age_s == pytest.approx(0.55)
    # repeated blocks do not count as fresh
    rig.uwb(block=rig.block, stamp=rig.t)
    for dt in (1.0, 2.0, 2.95):
        rig.t = last + dt
        rig.state()
        out = rig.tick()
        assert rig.core.mode == "hover", dt
        assert _is_hover(out.setpoint, -2.0, yaw)
    assert "land" not in rig.actions()
    rig.t = last + 3.05
    rig.state()
    out = rig.tick()
    assert rig.core.mode == "landing"
    assert [c.action for c in out.commands] == ["land"]


def test_hover_resets_integral_and_fresh_uwb_resumes():
    rig = follow_rig()
    rig.step()
    assert rig.core.controller._integral_m != 0.0
    for _ in range(7):
        rig.step(uwb=False)
    assert rig.core.mode == "hover"
    assert rig.core.controller._integral_m == 0.0
    rig.step()  # a fresh sample
    assert rig.core.mode == "follow"
    st = rig.core.controller
    # first step after the reset: I = d (one error accumulated)
    rig.tick()
    s = rig.last_status()
    assert s.integral_sum_m == pytest.approx(s.range_error_m)
    assert st._d_prev == pytest.approx(s.range_error_m)


def test_stale_vehicle_state_hovers_and_recovers():
    rig = follow_rig()
    last_state = rig.t
    for _ in range(4):
        rig.step(state=False)
    assert rig.core.mode == "follow"  # 0.4 s old
    rig.step(state=False)
    rig.step(state=False)
    assert rig.core.mode == "hover" and "vehicle state" in rig.core.reason
    assert rig.t - last_state > rig.config.vehicle_stale_s
    rig.step()
    assert rig.core.mode == "follow"


def test_link_lost_counts_as_stale_vehicle():
    rig = follow_rig()
    rig.state(link_ok=False)
    rig.tick()
    assert rig.core.mode == "hover" and "link" in rig.core.reason


# --- commands ---------------------------------------------------------------------------------------------------
def test_denied_offboard_is_retried_then_gives_up_on_the_ground():
    rig = Rig(command_retries=2, command_retry_wait_s=1.0)
    rig.ack = {"offboard": "denied"}
    rig.ack_text = "Offboard refused"
    rig.run_until("done", max_steps=100)
    assert rig.actions() == ["offboard"] * 3
    times = [c.stamp for c in rig.commands()]
    assert all(b - a >= 1.0 - 1e-9 for a, b in zip(times, times[1:]))
    assert "gave up after 3 attempts" in rig.core.reason and "Offboard refused" in rig.core.reason
    assert "arm" not in rig.actions()


def test_denied_command_in_the_air_retries_then_lands():
    rig = Rig(auto_start=False, command_retries=3)
    # the vehicle flies in PX4 Hold (e.g. after a takeover); the operator asks to start: no arm in the air
    rig.armed, rig.flight_mode, rig.z = True, "AUTO.LOITER", -1.5
    rig.step()
    rig.control("start")
    rig.ack = {"offboard": "temporarily_rejected"}
    rig.run_until("landing", max_steps=100)
    assert rig.actions() == ["offboard", "offboard", "offboard", "offboard", "land"]
    assert "disarm" not in rig.actions()


def test_command_without_result_times_out_and_is_retried():
    rig = Rig(command_timeout_s=2.0, command_retry_wait_s=0.5)
    rig.answer = False
    rig.run_until("arming")
    for _ in range(12):
        rig.step()
    assert rig.actions() == ["offboard"]
    for _ in range(30):  # 2 s timeout + 0.5 s wait
        rig.step()
    assert rig.actions() == ["offboard", "offboard"]
    assert "timeout" in rig.core.reason


def test_late_result_of_a_superseded_command_is_ignored():
    rig = Rig()
    rig.answer = False
    rig.run_until("arming")
    while "offboard" not in rig.actions():
        rig.step()
    old = rig.commands()[-1]
    rig.control("hold")
    rig.answer = True
    rig.unanswered = [old]
    rig.answer_commands()
    assert rig.core.mode == "hold" and "arm" not in rig.actions()


# --- pilot takeover ---------------------------------------------------------------------------------------------
def test_pilot_takeover_stops_commanding_until_operator_start():
    rig = follow_rig()
    rig.flight_mode = "POSCTL"  # the pilot flipped the switch
    rig.state()
    assert rig.core.mode == "pilot" and "POSCTL" in rig.core.reason
    n_sp, n_cmd = len(rig.setpoints()), len(rig.commands())
    for _ in range(50):
        rig.step()
    assert rig.core.mode == "pilot"
    assert len(rig.setpoints()) == n_sp and len(rig.commands()) == n_cmd  # no stream, no offboard request
    assert rig.last_status().mode == "pilot"
    # while the pilot flies in POSCTL a start is refused (a stream alone could pull PX4 back into OFFBOARD)
    rig.control("start", id=7)
    assert rig.core.mode == "pilot" and rig.core.control_result.startswith("refused:") and "POSCTL" in rig.core.control_result
    assert len(rig.setpoints()) == n_sp
    # the pilot hands back by switching to Hold: a start takes offboard, no arm, no take-off
    rig.flight_mode = "AUTO.LOITER"
    rig.step()
    rig.control("start")
    assert rig.core.mode == "arming"
    rig.run_until("follow")
    assert rig.actions()[n_cmd:] == ["offboard"]


def test_failsafe_mode_change_is_reported_with_the_flight_controllers_words():
    from schemas.vehicle import VehicleEvent

    rig = follow_rig()
    rig.core.on_vehicle_event(VehicleEvent(stamp=rig.t, kind="failsafe", severity=2, text="Failsafe: offboard lost, landing"), rig.t)
    rig.flight_mode = "AUTO.LAND"
    rig.state()
    assert rig.core.mode == "pilot"
    assert "AUTO.LAND" in rig.core.reason and "offboard lost" in rig.core.reason
    assert "land" not in rig.actions()


def test_own_land_is_not_a_takeover_and_never_disarms():
    rig = follow_rig()
    rig.control("land")
    assert rig.core.mode == "landing"
    rig.run_until("done", max_steps=50)
    assert "landed" in rig.core.reason
    assert "disarm" not in rig.actions()


# --- safety -----------------------------------------------------------------------------------------------------
def test_geofence_exit_hovers_then_lands():
    rig = follow_rig(geofence_radius_m=5.0, geofence_hover_s=1.0)
    rig.x = 5.5
    rig.state()
    assert rig.core.mode == "hover" and "geofence" in rig.core.reason
    for _ in range(9):
        rig.step()  # fresh UWB must not resume following
        assert rig.core.mode == "hover"
    rig.step()
    assert rig.core.mode == "landing"
    assert rig.actions()[-1] == "land"


@pytest.mark.parametrize("z_m,word", [(-10.5, "ceiling"), (-0.05, "floor")])
def test_geofence_height_limits(z_m, word):
    rig = follow_rig()
    rig.z = z_m
    rig.state()
    assert rig.core.mode == "hover" and word in rig.core.reason


def test_low_battery_lands():
    rig = follow_rig()
    rig.battery = 0.10
    rig.state()
    assert rig.core.mode == "landing" and "battery" in rig.core.reason
    assert rig.actions()[-1] == "land"


def test_low_battery_blocks_start():
    rig = Rig()
    rig.battery = 0.05
    for _ in range(10):
        rig.step()
    assert rig.core.mode == "idle" and "battery" in rig.core.reason and rig.commands() == []


def test_speed_clamped_direction_kept():
    rig = follow_rig(max_speed_m_s=1.0)
    rig.planar_m, rig.aoa_rad = 20.0, 0.4
    rig.step()
    sp = rig.outputs[-1].setpoint
    assert math.hypot(sp.vx_m_s, sp.vy_m_s) == pytest.approx(1.0)
    rig.tick()
    theta = rig.last_status().theta_rad
    assert math.atan2(sp.vy_m_s, sp.vx_m_s) == pytest.approx(theta)


def test_min_distance_bubble_never_commands_toward_the_target():
    # a large integral (built far away) would push toward the target even when it is close
    rig = follow_rig(ki=5.0, min_distance_m=0.6)
    rig.planar_m = 6.0
    for _ in range(10):
        rig.step()
    rig.planar_m, rig.aoa_rad = 0.4, 0.3
    rig.step()
    rig.tick()
    st = rig.last_status()
    assert st.speed_cmd_m_s > 0  # the law wants to approach
    sp = [o.setpoint for o in rig.outputs if o.setpoint is not None][-1]
    bearing = math.atan2(st.target_y_m - rig.y, st.target_x_m - rig.x)
    toward = sp.vx_m_s * math.cos(bearing) + sp.vy_m_s * math.sin(bearing)
    assert toward <= 1e-9


def test_yaw_setpoint_rate_limited():
    rig = follow_rig(max_yaw_rate_rad_s=0.5)
    rig.aoa_rad = 1.5  # the target jumps to the right
    prev = rig.setpoints()[-1].yaw_rad
    prev_t = rig.setpoints()[-1].stamp
    for _ in range(10):
        rig.step()
    sps = [sp for sp in rig.setpoints() if sp.stamp > prev_t]
    for sp in sps:
        assert abs(sp.yaw_rad - prev) <= 0.5 * min(sp.stamp - prev_t, 0.2) + 1e-9
        prev, prev_t = sp.yaw_rad, sp.stamp
    assert sps[-1].yaw_rad > sps[0].yaw_rad  # it does turn


@pytest.mark.parametrize(
    "fields,what",
    [
        ({"range_m": float("nan")}, "non-finite"),
        ({"range_m": 150.0}, "range"),
        ({"aoa_rad": 3.3}, "aoa"),
        ({"aoa_rad": float("inf")}, "non-finite"),
        ({"tag": "0x0002"}, "tag"),
    ],
)
def test_absurd_uwb_rejected_counted_and_treated_as_missing(fields, what):
    rig = follow_rig()
    for _ in range(8):
        rig.step(uwb=False)
        out = rig.uwb(**fields)
        assert out.notes and out.notes[0][0] == "rejected" and what in out.notes[0][1]
    assert rig.core.mode == "hover"
    rig.tick()
    assert rig.last_status().rejected_inputs == 8


def test_absurd_vehicle_state_rejected():
    rig = follow_rig()
    rig.state(x_m=float("nan"))
    rig.state(yaw_rad=7.0)
    assert rig.core.rejected_inputs == 2
    assert rig.core.vehicle.yaw_rad == rig.yaw


def test_error_blocks_and_missing_angle():
    rig = follow_rig()
    n = len(rig.setpoints())
    rig.t += 0.05
    rig.uwb(status="err", range_m=None)
    assert len(rig.setpoints()) == n and rig.core.error_blocks == 1 and rig.core.rejected_inputs == 0
    rig.t += 0.05
    rig.uwb(aoa_rad=None)  # range without angle: the law runs with theta = yaw
    assert len(rig.setpoints()) == n + 1
    rig.tick()
    st = rig.last_status()
    assert st.theta_rad == pytest.approx(rig.yaw) and st.aoa_rad is None


# --- hold and land from every state -------------------------------------------------------------------------------
def _rig_in(mode: str) -> Rig:
    if mode == "idle":
        rig = Rig(auto_start=False)
        rig.step()
    elif mode in ("arming", "takeoff", "follow"):
        rig = Rig()
        rig.run_until(mode)
    elif mode == "hover":
        rig = follow_rig()
        rig.run_until("hover", uwb=False)
    elif mode == "landing":
        rig = follow_rig()
        rig.control("land")
        rig.answer_commands()  # the flight controller accepted: PX4 lands by itself
    elif mode == "done":
        rig = follow_rig()
        rig.control("land")
        rig.run_until("done", max_steps=50)
    elif mode == "pilot":
        rig = follow_rig()
        rig.flight_mode = "POSCTL"
        rig.state()
    elif mode == "hold":
        rig = follow_rig()
        rig.control("hold")
    else:
        raise AssertionError(mode)
    assert rig.core.mode == mode
    return rig


ALL_MODES = list(MODES)


@pytest.mark.parametrize("mode", ALL_MODES)
def test_hold_from_every_mode(mode):
    rig = _rig_in(mode)
    airborne_under_control = rig.core.streaming and rig.armed
    rig.control("hold")
    assert rig.core.mode == "hold"
    out = rig.step()
    assert rig.core.mode == "hold"
    if airborne_under_control:
        assert out.setpoint is not None and out.setpoint.vx_m_s == 0.0 and out.setpoint.vy_m_s == 0.0
    if mode == "landing":
        assert rig.actions()[-1] == "hold"  # the flight controller is asked to hold instead of landing
    if mode in ("idle", "done", "pilot"):
        assert out.setpoint is None  # nothing to command (the pilot keeps the radio)
    assert "disarm" not in rig.actions()
    for _ in range(10):  # hold is not left by fresh data alone
        rig.step()
    assert rig.core.mode == "hold"


@pytest.mark.parametrize("mode", ALL_MODES)
def test_land_from_every_mode(mode):
    rig = _rig_in(mode)
    flying = rig.armed or rig.landed_state == "in_air"
    n = len(rig.commands())
    rig.control("land")
    if flying:
        assert rig.core.mode == "landing" and rig.actions()[n:] == ["land"]
        rig.run_until("done", max_steps=50)
    else:
        assert rig.core.mode == "done" and rig.actions()[n:] == []
    assert "disarm" not in rig.actions()


def test_start_from_hold_resumes_following():
    rig = follow_rig()
    rig.control("hold")
    rig.step()
    rig.control("start")
    assert rig.core.mode == "follow"
    n = len(rig.commands())
    rig.step()
    assert len(rig.commands()) == n


# --- status and determinism ---------------------------------------------------------------------------------------
def test_status_every_tick_with_intermediate_quantities():
    rig = follow_rig()
    rig.step()
    out = rig.tick()
    st = out.status
    assert st.stamp == rig.t and st.mode == "follow" and st.controller == "paper" and st.config == "paper-sim"
    for name in ("planar_range_m", "range_error_m", "aoa_rad", "theta_rad", "target_x_m", "target_y_m",
                 "speed_cmd_m_s", "vx_cmd_m_s", "vy_cmd_m_s", "yaw_cmd_rad", "z_cmd_m", "integral_sum_m", "integral_speed_m_s", "control_range_m",
                 "measurement_age_s", "vehicle_age_s"):
        assert getattr(st, name) is not None, name
    assert st.planar_range_m == pytest.approx(3.0) and st.control_range_m == pytest.approx(3.0)  # the paper law controls on it
    assert st.target_x_m == pytest.approx(3.0 * math.cos(0.1)) and st.target_y_m == pytest.approx(3.0 * math.sin(0.1))
    assert st.reason
    st.validate()


def _script(rig: Rig) -> list:
    rig.run_until("follow")
    for k in range(40):
        rig.planar_m = 2.0 + 0.05 * k
        rig.aoa_rad = 0.3 * math.sin(0.2 * k)
        rig.step(uwb=k % 7 != 3)
    rig.flight_mode = "POSCTL"
    rig.step()
    rig.control("start")
    for _ in range(30):
        rig.step()
    rig.control("land")
    rig.run_until("done", max_steps=50)
    return rig.outputs


def test_deterministic():
    a = _script(Rig())
    b = _script(Rig())
    assert len(a) == len(b) > 100
    assert a == b


def test_uwbf_tracker_settles_during_takeoff_without_commanding():
    """The samples that arrive while climbing feed the uwbf tracker (controller.observe), so following starts
    on a settled estimate; the take-off setpoints stay a pure climb."""
    from services.follower.core import FollowerCore

    rig = Rig(preset="uwbf-sim")
    rig.core = FollowerCore(rig.config, "uwbf", True)
    rig.state()
    rig.uwb()
    rig.run_until("takeoff")
    rig.run_until("follow")
    tracker = rig.core.controller.tracker
    assert tracker.initialized and tracker.updates_since_init >= 3  # it ran while climbing
    takeoff_sps = [sp for sp in rig.setpoints() if sp.stamp < rig.t]
    assert takeoff_sps and all(_is_hover(sp, -2.0, 0.0) for sp in takeoff_sps)


# --- position hold against the simulated vehicle with the gps-grade estimate ----------------------------------------
def hold_drift(seed: int, loss_at_s: float = 20.0, hover_s: float = 3.0) -> dict:
    """Take-off, follow, then a UWB loss long enough for a ``hover_s`` hover (land_after_s = hover_after_s +
    hover_s), in paper-sim-gps (the vehicle flies on its gps-grade estimate, a slow random walk). Per phase
    (take-off: arm to take-off height; hover: its start to hover_s later): the truth's horizontal drift (take-off:
    from where it stood; hover: from the hold point as it lay in the world when sent; ``hover_moved_m``: from
    where the hover began, braking included), the estimate's distance from the hold point the follower sent,
    and the walk of the estimate error (est - truth) over the phase, which no controller on the estimate can see."""
    from .test_gap import Lockstep

    ls = Lockstep("paper-sim-gps", seed=seed, land_after_s=0.5 + hover_s)
    ls.run_until("takeoff")
    t0, s0 = ls.truth, ls.state
    ls.run_until("follow")
    t1, s1 = ls.truth, ls.state
    hold_t = [sp for tt, sp, _ok in ls.sent if tt < ls.t][-1]
    takeoff_sps = [sp for tt, sp, _ok in ls.sent if tt < ls.t]
    ls.run(loss_at_s - ls.t)
    ls.uwb = False
    ls.run_until("hover", max_s=2.0)
    h0, hs0 = ls.truth, ls.state
    hold_h = ls.sent[-1][1]
    ls.run(hover_s - 0.05)
    assert ls.core.mode == "hover"
    h1, hs1 = ls.truth, ls.state
    hover_sps = [sp for tt, sp, _ok in ls.sent if tt >= h0.stamp]

    def d(ax, ay, bx, by):
        return math.hypot(ax - bx, ay - by)

    def walk(ta, sa, tb, sb):
        return d(sb.x_m - tb.x_m, sb.y_m - tb.y_m, sa.x_m - ta.x_m, sa.y_m - ta.y_m)

    return {
        "takeoff_truth_m": d(t1.x_m, t1.y_m, t0.x_m, t0.y_m),
        "takeoff_est_m": d(s1.x_m, s1.y_m, hold_t.x_m, hold_t.y_m) if hold_t.x_m is not None else d(s1.x_m, s1.y_m, s0.x_m, s0.y_m),
        "takeoff_walk_m": walk(t0, s0, t1, s1),
        # the hover's hold point in the world: the point sent, less the estimate error when it was sent
        "hover_truth_m": (d(h1.x_m, h1.y_m, hold_h.x_m - (hs0.x_m - h0.x_m), hold_h.y_m - (hs0.y_m - h0.y_m))
                          if hold_h.x_m is not None else d(h1.x_m, h1.y_m, h0.x_m, h0.y_m)),
        "hover_moved_m": d(h1.x_m, h1.y_m, h0.x_m, h0.y_m),
        "hover_est_m": d(hs1.x_m, hs1.y_m, hold_h.x_m, hold_h.y_m) if hold_h.x_m is not None else d(hs1.x_m, hs1.y_m, hs0.x_m, hs0.y_m),
        "hover_walk_m": walk(h0, hs0, h1, hs1),
        "holds": all(sp.x_m is not None and sp.vx_m_s == 0.0 and sp.vy_m_s == 0.0 for sp in takeoff_sps + hover_sps),
    }


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_takeoff_and_uwb_loss_hover_hold_position_with_the_gps_grade_estimate(seed):
    """Take-off and a 3 s UWB-loss hover are position holds; the estimate the vehicle flies on stays within
    0.3 m of the hold point, and the truth moves no more than 0.3 m beyond the estimate's own walk."""
    r = hold_drift(seed)
    assert r["holds"]
    for phase in ("takeoff", "hover"):
        assert r[f"{phase}_est_m"] <= 0.3, r
        assert r[f"{phase}_truth_m"] <= 0.3 + r[f"{phase}_walk_m"], r


def test_hover_hold_point_is_where_the_stop_ends():
    """A hover that begins at speed holds the point a zero-velocity stop would reach (0.72 s along the velocity,
    PX4's measured stop), not the point where it began: the vehicle is never flown back over its braking
    distance (toward a target it was backing away from)."""
    rig = follow_rig()
    rig.state(vx_m_s=-1.5, vy_m_s=0.5)  # backing away
    for _ in range(6):
        rig.t = round(rig.t + 0.1, 9)
        rig.state(vx_m_s=-1.5, vy_m_s=0.5)
        out = rig.tick()
    assert rig.core.mode == "hover"
    sp = out.setpoint
    assert (sp.x_m, sp.y_m) == pytest.approx((rig.x - 1.5 * 0.72, rig.y + 0.5 * 0.72))
    assert sp.vx_m_s == 0.0 and sp.vy_m_s == 0.0


def test_uwb_loss_at_speed_stops_without_flying_back():
    """The simulated vehicle following the paper's walk at ~1.4 m/s loses the UWB: it stops and holds, its
    speed along the old direction never turns back (a hold where the hover began flies it back at 0.12 m/s)."""
    from .test_gap import Lockstep

    ls = Lockstep("paper-sim", seed=1, land_after_s=4.0)
    ls.run_until("follow")
    ls.run(40.0 - ls.t)
    v0 = ls.truth
    speed = math.hypot(v0.vx_m_s, v0.vy_m_s)
    assert speed > 1.0
    ex, ey = v0.vx_m_s / speed, v0.vy_m_s / speed
    ls.uwb = False
    ls.run_until("hover", max_s=2.0)
    along = []
    for _ in range(300):  # 3 s of hover
        ls.step()
        along.append(ls.truth.vx_m_s * ex + ls.truth.vy_m_s * ey)
    assert ls.core.mode == "hover"
    assert min(along) >= -0.05, min(along)
    assert abs(along[-1]) < 0.1
