"""Vehicle-state gaps: after an outage or a clock jump the follower sends no setpoint until a fresh
state, and a mode that left OFFBOARD meanwhile is the pilot's or PX4's decision, never offboard again.

Against the simulated PX4 (sim/vehicle: its offboard-loss failsafe, and PX4's return to OFFBOARD by itself when
a stream resumes after a POSCTL failsafe) in lockstep, with a bus outage cut between the two."""

from __future__ import annotations

import msgspec
import pytest

from services.follower.core import FollowerCore
from services.follower.inputs import StampSync
from sim.scenarios import load_scenario
from sim.world import World, follower_config

from .harness import follow_rig


class Lockstep:
    """A World and a FollowerCore stepped together (as sim.evaluate.run_scenario), with a bus between them that
    can be cut (``cut``: nothing crosses either way; ``cut_up``: setpoints and commands, ``cut_down``: states,
    events and UWB, as two subscriptions that come back at different moments) and a follower clock that can lag (``freeze``: the
    follower's ``now`` stands still and it does not tick, as a --clock sim follower without clock samples) or
    run ``clock_offset_s`` off the world's. ``stamp_shift_s`` shifts the vehicle states' stamps (a clock-base
    jump of their source)."""

    def __init__(self, scenario: str = "paper-sim", seed: int = 1, auto_start: bool = True, px4: dict | None = None, **overrides) -> None:
        sc = load_scenario(scenario)
        cfg = follower_config(sc)
        self.config = cfg.with_overrides(overrides) if overrides else cfg
        self.world = World(sc, seed, follower_cfg=self.config)
        self.world.vehicle.params.update(px4 or {})
        self.core = FollowerCore(self.config, controller=sc.controller, auto_start=auto_start)
        self.cut_up = self.cut_down = False
        self.freeze = False
        self.clock_offset_s = 0.0
        self.stamp_shift_s = 0.0
        self._frozen_now = 0.0
        self.uwb = True
        self.pending: list = []
        self.n = 0
        self.sent: list = []  # (world t, setpoint, delivered)
        self.commands: list = []  # (world t, command, delivered)
        self.modes: list[tuple[float, str]] = []  # the follower's mode on each change
        self.px4_modes: list[tuple[float, str]] = []  # the simulated PX4's mode on each change
        self.truth = None
        self.state = None

    @property
    def cut(self) -> bool:
        return self.cut_up and self.cut_down

    @cut.setter
    def cut(self, value: bool) -> None:
        self.cut_up = self.cut_down = value

    @property
    def t(self) -> float:
        return self.world.t

    def now(self) -> float:
        if self.freeze:
            return self._frozen_now
        self._frozen_now = self.world.t + self.clock_offset_s
        return self._frozen_now

    def _handle(self, out) -> None:
        if out.setpoint is not None:
            self.sent.append((self.t, out.setpoint, not self.cut_up))
            if not self.cut_up:
                self.world.apply_setpoint(out.setpoint)
        for cmd in out.commands:
            self.commands.append((self.t, cmd, not self.cut_up))
            if not self.cut_up:
                self.pending.extend(self.world.command(cmd))

    def step(self) -> None:
        out = self.world.step()
        self.n += 1
        now = self.now()
        core = self.core
        events, self.pending = self.pending + out.events, []
        if out.state is not None:
            self.truth, self.state = out.truth_vehicle, out.state
        if not self.cut_down:
            for ev in events:
                self._handle(core.on_vehicle_event(ev, now))
            if out.state is not None:
                st = out.state
                if self.stamp_shift_s:
                    st = msgspec.structs.replace(st, stamp=st.stamp + self.stamp_shift_s)
                self._handle(core.on_vehicle_state(st, now))
            if out.uwb is not None and self.uwb:
                self._handle(core.on_uwb(out.uwb, now))
        if self.n % 10 == 5 and not self.freeze:
            self._handle(core.tick(now))
        if not self.modes or self.modes[-1][1] != core.mode:
            self.modes.append((self.t, core.mode))
        m = self.world.vehicle.mode
        if not self.px4_modes or self.px4_modes[-1][1] != m:
            self.px4_modes.append((self.t, m))

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.world.dt_s))):
            self.step()

    def run_until(self, mode: str, max_s: float = 40.0) -> None:
        for _ in range(int(round(max_s / self.world.dt_s))):
            if self.core.mode == mode:
                return
            self.step()
        raise AssertionError(f"follower mode {mode!r} not reached in {max_s} s: {self.core.mode} ({self.core.reason})")

    def follow_for(self, seconds: float) -> None:
        self.run_until("follow")
        self.run(seconds)
        assert self.core.mode == "follow", self.core.reason

    def px4_modes_after(self, t: float) -> list[str]:
        before = [m for tt, m in self.px4_modes if tt <= t]
        return before[-1:] + [m for tt, m in self.px4_modes if tt > t]

    def delivered_after(self, t: float) -> list:
        return [sp for tt, sp, ok in self.sent if tt > t and ok]


# --- outages against the simulated PX4 -----------------------------------------------------------------------------
def test_outage_past_px4s_failsafe_pilot_and_never_offboard_again():
    """A 1.5 s outage mid-follow, PX4 (COM_OBL_RC_ACT 0) fails over to POSCTL; when the bus is
    back the follower must not resume the stream, or PX4 would return to OFFBOARD by itself."""
    ls = Lockstep(px4={"COM_OBL_RC_ACT": 0})
    ls.follow_for(3.0)
    t_cut = ls.t
    ls.cut = True
    ls.run(1.5)
    assert ls.core.mode == "hover" and "no setpoints until a fresh vehicle state" in ls.core.reason
    during = [(tt, sp) for tt, sp, _ok in ls.sent if tt > t_cut]
    # the stream until the state is 0.5 s old, then one stop (zero velocity, or the hover's position hold), then nothing
    assert all(tt - t_cut <= 0.5 + 0.11 for tt, _sp in during)
    assert during[-1][1].vx_m_s == 0.0 and during[-1][1].vy_m_s == 0.0
    assert ls.world.vehicle.mode == "POSCTL"  # PX4's failsafe happened meanwhile
    t_back = ls.t
    ls.cut_up = False  # setpoints cross again 0.15 s before the states do: ticks come first
    ls.run(0.15)
    ls.cut_down = False
    ls.run(5.0)
    assert ls.core.mode == "pilot" and "POSCTL" in ls.core.reason and "gap" in ls.core.reason
    assert ls.delivered_after(t_back) == []  # not one setpoint: PX4 stays out of OFFBOARD
    assert "OFFBOARD" not in ls.px4_modes_after(t_back)
    assert [c.action for _t, c, _ok in ls.commands if _t > t_cut] == []  # no offboard request, no land
    assert ls.core.gaps == 1


def test_outage_with_px4_landing_by_itself_pilot_then_done():
    """The recommended deployment (COM_OBL_RC_ACT 4): PX4 lands on its own during the outage; the follower
    takes that as PX4's decision (pilot) and says done once the vehicle is down and disarmed, sending nothing."""
    ls = Lockstep()
    ls.follow_for(3.0)
    t_cut = ls.t
    ls.cut = True
    ls.run(1.5)
    ls.cut = False
    t_back = ls.t
    ls.run(1.0)
    assert ls.core.mode == "pilot" and "AUTO.LAND" in ls.core.reason
    for _ in range(300):
        if ls.core.mode == "done":
            break
        ls.run(0.1)
    assert ls.core.mode == "done" and not ls.world.vehicle.armed
    assert [m for _t, m in ls.modes if _t > t_cut] == ["hover", "pilot", "done"]
    assert ls.delivered_after(t_back) == [] and [c for _t, c, _ok in ls.commands if _t > t_cut] == []


def test_short_outage_before_the_failsafe_resumes_following():
    ls = Lockstep(px4={"COM_OBL_RC_ACT": 0})
    ls.follow_for(3.0)
    t_cut = ls.t
    ls.cut = True
    ls.run(0.7)
    assert ls.core.mode == "hover"
    ls.cut = False
    ls.run(0.05)
    assert ls.world.vehicle.mode == "OFFBOARD"
    ls.run(2.0)
    assert ls.core.mode == "follow"
    assert ls.px4_modes_after(t_cut) == ["OFFBOARD"]  # PX4 never left offboard
    assert len(ls.delivered_after(t_cut + 0.7)) >= 15
    assert [m for t, m in ls.modes if t > t_cut] == ["hover", "follow"]


def test_lagging_sim_clock_after_an_outage_no_stream_before_a_fresh_state():
    """13.4 as seen: after the outage the follower's sim clock lags (states look seconds in the future, and its
    first tick sees a state 1.6 s old); it must neither stream nor stop-brake into PX4's failsafe."""
    ls = Lockstep(px4={"COM_OBL_RC_ACT": 0})
    ls.follow_for(3.0)
    t_cut = ls.t
    ls.cut = ls.freeze = True  # no bus, and no clock samples: the follower's now stands still, no ticks
    ls.run(1.5)
    assert ls.sent[-1][0] <= t_cut  # frozen: nothing at all
    ls.cut = False  # the bus is back; states arrive before the first clock sample
    ls.run(0.1)
    assert ls.core.rejected_inputs > 0  # "in the future" on the lagging clock
    ls.freeze = False  # the clock catches up
    ls.run(3.0)
    assert ls.core.mode == "pilot" and "POSCTL" in ls.core.reason
    assert ls.delivered_after(t_cut) == []
    assert "OFFBOARD" not in ls.px4_modes_after(t_cut + 1.2)


def test_clock_base_jump_of_the_vehicle_state_is_adopted_not_rejected_forever():
    """The states' source jumps 6 s ahead for good (its host's clock stepped): after 1 s of consistent offset the
    follower reads them on its own base again, then decides by the mode PX4 is in."""
    ls = Lockstep()  # COM_OBL_RC_ACT 4 (land), the recommended deployment
    ls.follow_for(3.0)
    t_jump = ls.t
    ls.stamp_shift_s = 6.0
    ls.run(4.0)
    assert ls.core.clock_resyncs == 1
    st = ls.core.tick(ls.now()).status
    assert st.vehicle_age_s is not None and 0.0 <= st.vehicle_age_s < 0.1
    modes = ls.px4_modes_after(t_jump)
    if modes == ["OFFBOARD"]:  # resynchronised before PX4's failsafe: following again
        assert ls.core.mode == "follow"
    else:  # PX4 landed by itself: its decision
        assert ls.core.mode == "pilot" and modes.index("AUTO.LAND") > 0 and modes.count("OFFBOARD") == 1
    ls.run(2.0)
    assert ls.core.clock_resyncs == 1  # stays resynchronised


# --- the core's own rules ----------------------------------------------------------------------------------------
def test_a_state_from_before_the_gap_end_does_not_restart_the_stream():
    """PX4 may fail over right after the state it sent: the stream resumes on a state stamped at or after the
    moment the gap's end was noticed, never on an earlier one, however fresh."""
    rig = follow_rig()
    for _ in range(6):
        rig.step(state=False, uwb=False)
    assert rig.core.mode == "hover" and "no setpoints" in rig.core.reason
    n = len(rig.setpoints())
    rig.t += 0.3
    rig.state(stamp=rig.t - 0.2)  # fresh (0.2 s old) but from before this moment
    rig.tick()
    assert len(rig.setpoints()) == n
    rig.t += 0.02
    rig.state()  # stamped now: OFFBOARD and armed: stream again, a position hold where it is
    assert len(rig.setpoints()) == n + 1
    sp = rig.setpoints()[-1]
    assert sp.x_m == rig.x and sp.vx_m_s == 0.0
    assert "fresh again" in rig.core.reason


def test_no_automatic_command_during_a_gap_operator_land_still_goes():
    rig = follow_rig()
    for _ in range(40):  # 4 s without state and without UWB: the UWB-loss land waits for the state
        rig.step(state=False, uwb=False)
    assert rig.core.mode == "hover" and "land" not in rig.actions()
    rig.control("land", id=3)
    assert rig.core.mode == "landing" and rig.actions()[-1] == "land"
    assert rig.core.control_result == "accepted: landing"


def test_link_lost_is_a_gap():
    rig = follow_rig()
    n = len(rig.setpoints())
    rig.state(link_ok=False)
    rig.tick()
    assert rig.core.mode == "hover" and "link" in rig.core.reason
    assert len(rig.setpoints()) == n + 1  # the stop only
    rig.step(state=False)
    rig.state(link_ok=False)
    rig.tick()
    assert len(rig.setpoints()) == n + 1


# --- StampSync ---------------------------------------------------------------------------------------------------
def test_stamp_sync_adopts_a_steady_jump_only():
    s = StampSync(ahead_s=1.0, behind_s=0.5)
    assert s.judge(10.0, 10.01) == (10.0, None)
    got = [s.judge(16.0 + 0.02 * k, 10.02 + 0.02 * k) for k in range(49)]
    assert all(stamp is None and "future" in why for stamp, why in got)
    stamp, why = s.judge(16.0 + 0.02 * 50, 10.02 + 0.02 * 50 + 0.01)  # 1 s of stamps, one offset
    assert why is None and s.resyncs == 1 and stamp == pytest.approx(10.02 + 0.02 * 50 - 0.01 + 0.01, abs=0.02)
    assert s.judge(17.1, 11.1)[0] == pytest.approx(11.1, abs=0.02)
    # the source comes back to our base: late samples undo the offset, never below 0
    for k in range(60):
        stamp, why = s.judge(12.0 + 0.02 * k, 12.0 + 0.02 * k)
        assert why is None
    assert s.resyncs == 2 and s.offset_s == pytest.approx(0.0, abs=1e-9)
    assert s.judge(13.5, 13.5) == (13.5, None)


def test_stamp_sync_never_adopts_our_own_lagging_clock():
    s = StampSync(ahead_s=1.0, behind_s=0.5)
    for k in range(200):  # our now stands still while the stamps advance: the offset grows
        stamp, why = s.judge(20.0 + 0.02 * k, 15.0)
        assert stamp is None
    assert s.resyncs == 0


def test_stamp_sync_late_data_is_never_made_fresh():
    s = StampSync(ahead_s=1.0, behind_s=0.5)
    for k in range(200):  # 3 s of latency, steady: stays 3 s old
        stamp, why = s.judge(10.0 + 0.02 * k, 13.0 + 0.02 * k)
        assert why is None and stamp == 10.0 + 0.02 * k
    assert s.resyncs == 0 and s.offset_s == 0.0
