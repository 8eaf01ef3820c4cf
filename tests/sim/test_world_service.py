"""`uwbf sim-world` over a real router: the drivers' keys, the clock, command results, the bounded lead, the end."""

from __future__ import annotations

import threading
import time

from schemas import FollowerStatus, SimClock, VehicleCommand
from schemas.keys import SIM_CLOCK, alive_key
from tests.conftest import wait_for


def _collect(bus):
    got = {"clock": [], "uwb": [], "state": [], "tv": [], "tt": [], "event": []}
    lock = threading.Lock()

    def add(name):
        def cb(r):
            with lock:
                got[name].append(r.msg)
        return cb

    bus.subscribe(SIM_CLOCK, add("clock"), SimClock)
    for name, topic in (("uwb", "uwb/measurement"), ("state", "vehicle/state"), ("tv", "truth/vehicle"), ("tt", "truth/target"), ("event", "vehicle/event")):
        bus.subscribe(topic, add(name))
    return got


def test_world_publishes_the_drivers_keys_answers_commands_and_ends(procs, router, bus):
    got = _collect(bus)
    p = procs.uwbf("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "3", "--speed", "4", "--wait-follower-s", "0")
    wait_for(lambda: got["clock"], 20, what="the sim clock")
    cmd = bus.publisher("vehicle/command")
    cmd.put(VehicleCommand(stamp=0.0, id=7, action="offboard"))
    cmd.put(VehicleCommand(stamp=0.0, id=8, action="arm"))  # offboard without a setpoint stream: denied
    wait_for(lambda: any(not c.running for c in got["clock"]), 30, what="the end of the scenario")
    assert p.wait(10) == 0
    results = {e.command_id: e for e in got["event"] if e.kind == "command_result"}
    assert results[7].result == "accepted" and results[7].action == "offboard"
    assert results[8].result == "temporarily_rejected" and results[8].text
    clocks = [c.stamp for c in got["clock"] if c.running]
    assert max(clocks) <= 3.0 + 1e-9 and [c for c in got["clock"] if not c.running][0].stamp == 3.0
    assert len(clocks) > 200  # 100 Hz of sim time (a few may be dropped under load)
    blocks = [m.block for m in got["uwb"]]
    assert blocks == sorted(blocks) and len(blocks) >= 25 and blocks[-1] == 30
    assert len(got["state"]) > 100 and len(got["tv"]) > 100 and len(got["tt"]) > 100
    assert abs(got["tt"][0].x_m - 2.3) < 1e-6  # the paper's target, 2.3 m ahead


def test_world_never_leads_the_follower_by_more_than_max_lead(procs, router, bus, zsession):
    got = _collect(bus)
    token = zsession.liveliness().declare_token(alive_key("uav1", "follower"))  # we play a follower
    status = bus.publisher("follower/status")
    try:
        procs.uwbf("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "20", "--speed", "0",
                   "--max-lead-s", "0.15", "--lead-timeout-s", "60", "--lead-nudge-s", "0", "--wait-follower-s", "30")
        wait_for(lambda: got["clock"], 20, what="the sim clock")
        def reached(stamp):  # a follower repeats its status every tick; so do we until the world moves
            status.put(FollowerStatus(stamp=stamp, mode="follow"))
            return max(c.stamp for c in got["clock"]) >= stamp + 0.15 - 1e-6

        wait_for(lambda: reached(1.0), 20, interval_s=0.1, what="the world to reach the lead bound")
        threading.Event().wait(1.0)  # unpaced (speed 0): without the bound it would run to the end meanwhile
        assert max(c.stamp for c in got["clock"]) <= 1.15 + 1e-6
        wait_for(lambda: reached(3.0), 20, interval_s=0.1, what="the world to move on")
        threading.Event().wait(0.5)
        assert max(c.stamp for c in got["clock"]) <= 3.15 + 1e-6
    finally:
        token.undeclare()
    # the follower is gone: the world is free again and runs to its end
    wait_for(lambda: any(not c.running for c in got["clock"]), 30, what="the end once no follower is alive")


def test_a_lost_status_only_delays_the_world(procs, router, bus, zsession):
    """With nudging on (the default), a follower whose status stops is waited for 0.25 s per tick, not forever."""
    got = _collect(bus)
    token = zsession.liveliness().declare_token(alive_key("uav1", "follower"))
    status = bus.publisher("follower/status")
    try:
        procs.uwbf("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "20", "--speed", "0", "--wait-follower-s", "30")
        wait_for(lambda: got["clock"], 20, what="the sim clock")
        wait_for(lambda: status.put(FollowerStatus(stamp=0.5, mode="follow")) or max(c.stamp for c in got["clock"]) >= 0.65 - 1e-6, 20, interval_s=0.1)
        t0 = time.monotonic()
        wait_for(lambda: max(c.stamp for c in got["clock"]) >= 1.05 - 1e-6, 20, what="nudges past the silent follower")
        assert time.monotonic() - t0 > 0.8  # about 0.25 s of wall time per 0.1 s tick: it did wait
    finally:
        token.undeclare()


def test_bad_scenario_exits_2(procs):
    p = procs.uwbf("sim-world", "--scenario", "no-such-scenario")
    assert p.wait(30) == 2
    assert "scenario" in p.stderr.read()


def _clock_watch(bus):
    """(wall monotonic, sim stamp) of every running clock sample, as a subscriber of uwbf/@sim/clock sees it."""
    seen: list[tuple[float, float]] = []
    lock = threading.Lock()

    def on_clock(r):
        if r.msg.running:
            with lock:
                seen.append((r.received_monotonic, r.msg.stamp))

    bus.subscribe(SIM_CLOCK, on_clock, SimClock)
    return seen, lock


def _longest_stall_s(seen, lock, t_from: float, t_to: float) -> float:
    """The longest wall time between `t_from` and `t_to` during which the sim clock did not move."""
    with lock:
        pts = [(w, s) for w, s in seen if t_from <= w <= t_to]
    worst, last_w, last_s = 0.0, t_from, None
    for w, s in pts:
        if last_s is None or s > last_s + 1e-9:
            worst = max(worst, w - last_w)
            last_w, last_s = w, s
    return max(worst, t_to - last_w)


def test_a_follower_token_without_status_does_not_stall_the_world(procs, router, bus, zsession):
    """13.2: a follower that is alive but not yet known (no status since its token appeared) is not waited for."""
    seen, lock = _clock_watch(bus)
    procs.uwbf("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "60", "--speed", "1", "--wait-follower-s", "0")
    wait_for(lambda: seen and seen[-1][1] > 0.5, 30, what="the sim clock running")
    t_join = time.monotonic()
    token = zsession.liveliness().declare_token(alive_key("uav1", "follower"))  # joins, never says anything
    try:
        wait_for(lambda: time.monotonic() > t_join + 3.0, 10, what="3 s of wall time")
        stall = _longest_stall_s(seen, lock, t_join - 0.5, time.monotonic())
        print(f"\ntoken without status: longest clock stall {stall:.3f} s of wall time")
        assert stall < 0.5, f"the world stood still for {stall:.2f} s of wall time after a follower's token appeared"
    finally:
        token.undeclare()


def test_a_real_follower_joining_a_running_sim_causes_no_stall(procs, router, bus):
    """13.2 Must show: `uwbf follower --clock sim` joins a running bus-level world; over the join and the
    following seconds the world's clock never stands still for 0.5 s of wall time, and once the follower is
    known the world paces itself on it (the follower's status stamps keep up with the clock)."""
    seen, lock = _clock_watch(bus)
    statuses = bus.queue("follower/status", maxlen=1000)
    procs.uwbf("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "60", "--speed", "1", "--wait-follower-s", "0")
    wait_for(lambda: seen and seen[-1][1] > 0.5, 30, what="the sim clock running")
    t_join = time.monotonic()
    procs.uwbf("follower", "--connect", router, "--clock", "sim")
    first = wait_for(lambda: statuses.get(timeout=0.1), 30, what="the joining follower's first status")
    with lock:
        sim_at_first = seen[-1][1]
    assert first.msg.stamp > 0.5  # it took up the clock where the world was, not from 0
    assert sim_at_first - first.msg.stamp < 1.0
    wait_for(lambda: time.monotonic() > first.received_monotonic + 3.0, 10, what="3 s of following")
    t_end = time.monotonic()
    stall = _longest_stall_s(seen, lock, t_join - 0.5, t_end)
    print(f"\nreal follower joining: longest clock stall {stall:.3f} s of wall time; first status at sim {first.msg.stamp:.2f} s "
          f"(world at {sim_at_first:.2f} s)")
    assert stall < 0.5, f"the world stood still for {stall:.2f} s of wall time around the follower's join"
    with lock:
        progress = [s for w, s in seen if first.received_monotonic <= w <= t_end]
    assert progress[-1] - progress[0] > 1.5  # 1x for 3 s: it kept going while paced on the follower
    latest = [r.msg.stamp for r in statuses.drain()]
    assert latest and progress[-1] - max(latest) < 0.5  # and the follower kept up with it


def test_follower_watch_bounds_only_a_known_follower():
    """Pure: alive alone does not bound the world; a sample after the token does; any token change forgets it."""
    from types import SimpleNamespace

    from sim.lead import FollowerWatch

    w = FollowerWatch(nudge_s=0.0)
    stamp = lambda t: w.on_stamp(SimpleNamespace(msg=SimpleNamespace(stamp=t)))  # noqa: E731
    assert w.allows(100.0, 0.15)  # nobody there
    w.set_alive(True)
    assert not w.known and w.allows(100.0, 0.15)  # alive, not heard from: not waited for (it joins)
    stamp(5.0)
    assert w.known and w.allows(5.15, 0.15) and not w.allows(5.2, 0.15)
    w.set_alive(False)
    assert w.allows(50.0, 0.15) and w.leaves == 1
    w.set_alive(True)  # back after an outage: its old time says nothing
    assert not w.known and w.allows(50.0, 0.15) and w.joins == 2
    stamp(49.9)
    assert w.allows(50.0, 0.15) and not w.allows(50.1, 0.15)
    beats = []
    assert w.wait_lead(50.1, 0.15, 0.35, threading.Event(), heartbeat=lambda: beats.append(1), heartbeat_s=0.1) is False
    assert len(beats) >= 2  # the clock was repeated while it waited
