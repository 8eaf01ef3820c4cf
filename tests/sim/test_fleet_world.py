"""`uwbf sim-world --vehicles 2` over a real router: each vehicle on its own keys in one NED frame, one clock,
and a lead bound that waits for the slowest follower."""

from __future__ import annotations

import threading

from schemas import FollowerStatus, SimClock
from schemas.keys import SIM_CLOCK, alive_key
from services.runtime.bus import Bus
from tests.conftest import wait_for


def test_two_vehicles_one_clock_and_the_slowest_follower_bounds_the_world(procs, router, bus, zsession):
    bus2 = Bus(zsession, "uav2")
    clock: list[float] = []
    tt = {"uav1": [], "uav2": []}
    bus.subscribe(SIM_CLOCK, lambda r: clock.append(r.msg.stamp), SimClock)
    bus.subscribe("truth/target", lambda r: tt["uav1"].append(r.msg))
    bus2.subscribe("truth/target", lambda r: tt["uav2"].append(r.msg))
    tokens = [zsession.liveliness().declare_token(alive_key(v, "follower")) for v in ("uav1", "uav2")]  # we play both followers
    s1, s2 = bus.publisher("follower/status"), bus2.publisher("follower/status")
    try:
        procs.uwbf("sim-world", "--connect", router, "--vehicles", "2", "--vehicle-spacing-m", "4", "--scenario", "paper-sim",
                   "--duration-s", "20", "--speed", "0", "--max-lead-s", "0.15", "--lead-timeout-s", "60", "--lead-nudge-s", "0",
                   "--wait-follower-s", "30")
        wait_for(lambda: clock, 20, what="the sim clock")

        def reached(t1: float, t2: float, bound: float) -> bool:  # followers repeat their status every tick; so do we
            s1.put(FollowerStatus(stamp=t1, mode="follow"))
            s2.put(FollowerStatus(stamp=t2, mode="follow"))
            return max(clock) >= bound - 1e-6

        # uav1 is far ahead, uav2 at 1 s: the world stops at uav2's bound
        wait_for(lambda: reached(10.0, 1.0, 1.15), 20, interval_s=0.1, what="the world to reach uav2's lead bound")
        threading.Event().wait(1.0)  # unpaced (speed 0): bounded by uav1 alone it would run to 10.15 meanwhile
        assert max(clock) <= 1.15 + 1e-6
        wait_for(lambda: reached(10.0, 3.0, 3.15), 20, interval_s=0.1, what="the world to move on with uav2")
        threading.Event().wait(0.5)
        assert max(clock) <= 3.15 + 1e-6
    finally:
        for tok in tokens:
            tok.undeclare()
        bus2.close()
    # each vehicle's own target, uav2's displaced 4 m east in the same frame, on the same clock
    wait_for(lambda: tt["uav1"] and tt["uav2"], 20, what="both vehicles' target truth")
    by_t = {m.stamp: m for m in tt["uav1"]}
    same = [(by_t[m.stamp], m) for m in tt["uav2"] if m.stamp in by_t]
    assert len(same) > 50
    for a, b in same:
        assert abs(b.y_m - a.y_m - 4.0) < 1e-9 and abs(b.x_m - a.x_m) < 1e-12
