"""Safe restarts: a follower (re)started under a vehicle already in the air sends no arm and no
take-off, takes offboard only when the pilot has not taken over, follows from the current height, keeps the
geofence centre at the take-off point (the vehicle's home), and never takes over with --auto-start."""

from __future__ import annotations

import time

import pytest

from .harness import Rig
from .test_gap import Lockstep


def _airborne_rig(mode: str = "AUTO.LOITER", auto_start: bool = False, home: tuple | None = (0.0, 0.0), **kw) -> Rig:
    rig = Rig(auto_start=auto_start, **kw)
    rig.armed, rig.flight_mode, rig.z = True, mode, -2.3
    rig.x, rig.y = 25.0, 8.0  # 26 m from the take-off point
    rig.home = home
    orig = rig.state

    def state(**f):
        if rig.home is not None:
            f.setdefault("home_x_m", rig.home[0])
            f.setdefault("home_y_m", rig.home[1])
            f.setdefault("home_z_m", 0.0)
        return orig(**f)

    rig.state = state
    return rig


@pytest.mark.parametrize("mode", ["AUTO.LOITER", "AUTO.RTL", "OFFBOARD"])
def test_start_in_the_air_no_arm_no_takeoff_follows_from_the_current_height(mode):
    rig = _airborne_rig(mode)
    for _ in range(3):
        rig.step()
    rig.control("start", id=11)
    assert rig.core.mode == "arming" and rig.core.control_result.startswith("accepted: vehicle in the air")
    sp = rig.setpoints()[-1]
    assert (sp.x_m, sp.y_m, sp.z_m, sp.vx_m_s, sp.vy_m_s) == (25.0, 8.0, rig.z, 0.0, 0.0)  # holds here, at this height
    assert rig.z < -0.5
    rig.run_until("follow", max_steps=40)
    assert rig.actions() == ([] if mode == "OFFBOARD" else ["offboard"])  # never arm, never a take-off
    assert "no arm, no take-off" in rig.core.reason
    assert rig.core._fence_centre() == (0.0, 0.0)  # the vehicle's home, not (25, 8)
    rig.tick()
    assert rig.last_status().control_id == 11


def test_start_in_a_pilots_mode_is_refused():
    rig = _airborne_rig("POSCTL")
    rig.step()
    rig.control("start", id=4)
    assert rig.core.mode == "idle" and rig.core.control_result.startswith("refused:") and "POSCTL" in rig.core.control_result
    for _ in range(20):
        rig.step()
    assert rig.setpoints() == [] and rig.commands() == []
    rig.tick()
    st = rig.last_status()
    assert st.control_id == 4 and st.control_result.startswith("refused:")


def test_start_in_the_air_disarmed_is_refused():
    rig = _airborne_rig()
    rig.armed = False
    rig.step()
    rig.control("start", id=5)
    assert rig.core.control_result.startswith("refused:") and "disarmed" in rig.core.control_result
    assert rig.setpoints() == [] and rig.commands() == []


@pytest.mark.parametrize("mode", ["AUTO.LOITER", "OFFBOARD", "POSCTL"])
def test_auto_start_never_takes_over_a_flying_vehicle(mode):
    rig = _airborne_rig(mode, auto_start=True)
    for _ in range(30):
        rig.step()
    assert rig.core.mode == "idle" and "auto-start refused" in rig.core.reason
    assert rig.setpoints() == [] and rig.commands() == []
    if mode != "POSCTL":  # an operator still can
        rig.control("start")
        rig.run_until("follow", max_steps=40)
        assert "arm" not in rig.actions()


def test_auto_start_never_starts_an_armed_vehicle_on_the_ground():
    rig = Rig()
    rig.armed, rig.flight_mode = True, "AUTO.LOITER"
    for _ in range(20):
        rig.step()
    assert rig.core.mode == "idle" and "armed" in rig.core.reason and rig.commands() == []


def test_geofence_centre_is_the_vehicles_home_then_the_first_armed_position():
    rig = _airborne_rig(geofence_radius_m=30.0)
    rig.step()
    rig.control("start")
    rig.run_until("follow", max_steps=40)
    rig.x = 31.0  # 31 m from home, 6 m from where the follower started
    rig.state()
    assert rig.core.mode == "hover" and "geofence" in rig.core.reason
    # no home on the wire: a ground start centres on the take-off (first armed) position
    rig = Rig()
    rig.x, rig.y = 3.0, -2.0
    rig.run_until("follow")
    assert rig.core._fence_centre() == (3.0, -2.0)
    # and a restart in the air without a home: the local origin (PX4 sets it at the take-off point)
    rig = _airborne_rig(home=None)
    rig.step()
    rig.control("start")
    rig.run_until("follow", max_steps=40)
    assert rig.core._fence_centre() == (0.0, 0.0)


def test_pilot_takes_over_during_an_airborne_start():
    rig = _airborne_rig()
    rig.step()
    rig.control("start")
    rig.answer = False
    for _ in range(12):
        rig.step()
    assert rig.actions() == ["offboard"] and rig.core.mode == "arming"
    rig.flight_mode = "POSCTL"  # the pilot grabs the sticks before the offboard answer
    rig.state()
    assert rig.core.mode == "pilot"
    n = len(rig.setpoints())
    for _ in range(10):
        rig.step()
    assert len(rig.setpoints()) == n and rig.actions() == ["offboard"]


# --- a real restart against the simulated PX4 ----------------------------------------------------------------------
def test_follower_restarted_under_the_flying_simulated_vehicle():
    """Follower A flies, dies; PX4 fails over (COM_OBL_RC_ACT 5: Hold, so it stays up); follower B starts with
    --auto-start: no takeover. An operator start: offboard only, following again, fence centred on the take-off."""
    from services.follower.core import FollowerCore

    ls = Lockstep(px4={"COM_OBL_RC_ACT": 5})
    ls.follow_for(8.0)
    ls.core = None

    class Dead:  # follower A is gone: no ticks, no setpoints
        def __getattr__(self, name):
            return lambda *a, **k: type("O", (), {"setpoint": None, "commands": [], "status": None})()

    ls.core = Dead()
    ls.run(2.0)
    assert ls.world.vehicle.mode == "AUTO.LOITER" and ls.world.vehicle.armed
    ls.core = b = FollowerCore(ls.config, controller="paper", auto_start=True)
    n_cmd = len(ls.commands)
    ls.run(3.0)
    assert b.mode == "idle" and "auto-start refused" in b.reason and len(ls.commands) == n_cmd
    from schemas.follower import FollowerControl

    ls._handle(b.on_control(FollowerControl(stamp=ls.t, action="start", id=1), ls.now()))
    ls.run_until("follow", max_s=5.0)
    ls.run(3.0)
    assert [c.action for _t, c, _ok in ls.commands[n_cmd:]] == ["offboard"]
    assert b.mode == "follow" and ls.world.vehicle.mode == "OFFBOARD"
    cx, cy = b._fence_centre()
    assert abs(cx) < 0.05 and abs(cy) < 0.05  # the take-off point, not where B started


# --- the service over real Zenoh, on the wall clock ---------------------------------------------------------------
class ScriptedVehicle:
    """A flight controller and UWB module on the bus (wall clock): vehicle/state at 20 Hz and uwb/measurement at
    10 Hz from a thread, commands answered (accepted) with the mode they ask for. In the air at (25, 8), 2 m up,
    home at the origin."""

    def __init__(self, bus, mode: str = "AUTO.LOITER") -> None:
        import threading

        self.bus = bus
        self.mode, self.armed = mode, True
        self.x, self.y, self.z = 25.0, 8.0, -2.0
        self.pub_state, self.pub_uwb = bus.publisher("vehicle/state"), bus.publisher("uwb/measurement")
        self.pub_event = bus.publisher("vehicle/event")
        self.commands: list = []
        self.sent_at: list[float] = []  # wall time of each vehicle state published
        bus.subscribe("vehicle/command", lambda r: self._on_command(r.msg))
        self.stop = threading.Event()
        self.block = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_command(self, cmd) -> None:
        import time as _t

        from schemas.vehicle import VehicleEvent

        self.commands.append(cmd.action)
        if cmd.action == "offboard":
            self.mode = "OFFBOARD"
        elif cmd.action == "arm":
            self.armed = True
        self.pub_event.put(VehicleEvent(stamp=_t.time(), kind="command_result", command_id=cmd.id, action=cmd.action, result="accepted"))

    def _run(self) -> None:
        import math
        import time as _t

        from schemas.uwb import UwbMeasurement
        from schemas.vehicle import VehicleState

        k = 0
        while not self.stop.wait(0.05):
            now = _t.time()
            self.sent_at.append(now)
            self.pub_state.put(VehicleState(stamp=now, x_m=self.x, y_m=self.y, z_m=self.z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
                                            armed=self.armed, flight_mode=self.mode, landed_state="in_air",
                                            home_x_m=0.0, home_y_m=0.0, home_z_m=0.0))
            k += 1
            if k % 2 == 0:
                self.block += 1
                self.pub_uwb.put(UwbMeasurement(stamp=now, block=self.block, range_m=math.hypot(2.0, 0.0), aoa_rad=0.05))

    def gaps(self, longer_than_s: float) -> list[tuple[float, float]]:
        """(start, end) of the pauses in its own publishing longer than ``longer_than_s`` (a stalled test process)."""
        t = list(self.sent_at)
        return [(a, b) for a, b in zip(t, t[1:]) if b - a > longer_than_s]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)


def test_service_restarted_under_a_flying_vehicle(procs, router, bus, zsession):
    """`uwbf follower --auto-start` started under a vehicle already flying: no takeover, no arm, no take-off;
    `start` takes offboard only and follows; the fence centre is the vehicle's home, not where it started."""
    from schemas.follower import FollowerControl
    from tests.conftest import wait_for

    from .test_service import _health

    veh = ScriptedVehicle(bus)
    setpoints = bus.queue("vehicle/setpoint")
    statuses = bus.queue("follower/status")
    try:
        p = procs.uwbf("follower", "--connect", router, "--auto-start", "--config", "paper-sim")

        def refused():
            rec = statuses.get(timeout=0.2)
            return rec is not None and "auto-start refused" in rec.msg.reason

        wait_for(refused, timeout_s=20, what="the auto-start refusing the flying vehicle")
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.5:  # 1.5 s more of fresh state and UWB: still hands off
            rec = statuses.get(timeout=0.2)
            assert rec is None or rec.msg.mode == "idle"
        assert len(setpoints) == 0 and veh.commands == []
        bus.publisher("follower/control").put(FollowerControl(stamp=time.time(), action="start", id=77))

        def following():
            rec = statuses.get(timeout=0.2)
            return rec.msg if rec is not None and rec.msg.mode == "follow" else None

        st = wait_for(following, timeout_s=15, what="following after the operator's start")
        assert st.control_id == 77 and st.control_result.startswith("accepted: vehicle in the air")
        assert veh.commands == ["offboard"]  # no arm, no take-off
        first = setpoints.get(timeout=2.0).msg
        assert (first.x_m, first.y_m, first.z_m) == (25.0, 8.0, -2.0)  # a hold where it flies
        h = _health(zsession)
        assert h["fence_centre_m"] == [0.0, 0.0] and h["mode"] == "follow"
        p.terminate()
        p.wait(timeout=10)
    finally:
        veh.close()
