"""The drone-to-drone guard on the simulated vehicles: two drones of one lockstep fleet (sim/fleet.py, one world
NED frame) follow targets walking side by side 1 m apart, each FollowerCore fed the other's vehicle/state."""

from __future__ import annotations

import math

import pytest

from services.follower.core import FollowerCore
from sim.evaluate import resolve
from sim.fleet import Fleet
from sim.world import follower_config


def _fly_pair(peers: bool, spacing_m: float = 1.0, duration_s: float = 40.0, seed: int = 1) -> dict:
    sc = resolve("paper-sim").with_overrides(duration_s=duration_s)
    fcfg = follower_config(sc)
    fleet = Fleet(sc, 2, seed, spacing_m=spacing_m, follower_cfg=fcfg)
    cores = [FollowerCore(fcfg, controller=sc.controller, auto_start=True) for _ in fleet.names]
    pending: list[list] = [[], []]
    tick_every = fleet.worlds[0].uwb_every_steps
    seps: list[tuple[float, float]] = []  # (t, true horizontal distance) while both follow
    statuses = [[], []]
    for n in range(1, int(round(sc.duration_s / fleet.dt_s)) + 1):
        outs = fleet.step()
        for i, (world, core, out) in enumerate(zip(fleet.worlds, cores, outs)):
            def handle(o, world=world, i=i) -> None:
                if o.setpoint is not None:
                    world.apply_setpoint(o.setpoint)
                for cmd in o.commands:
                    pending[i].extend(world.command(cmd))
                if o.status is not None:
                    statuses[i].append(o.status)

            events, pending[i] = pending[i] + list(out.events), []
            for ev in events:
                handle(core.on_vehicle_event(ev, out.t))
            if out.state is not None:
                handle(core.on_vehicle_state(out.state, out.t))
                if peers:
                    cores[1 - i].on_peer_state(fleet.names[i], out.state, out.t)
            if out.uwb is not None:
                handle(core.on_uwb(out.uwb, out.t))
            if n % tick_every == tick_every // 2:
                handle(core.tick(out.t))
        a, b = outs[0].truth_vehicle, outs[1].truth_vehicle
        if a is not None and b is not None and all(c.mode == "follow" for c in cores):
            seps.append((outs[0].t, math.hypot(a.x_m - b.x_m, a.y_m - b.y_m)))
    assert seps, "the two drones never followed together"
    settled = [d for t, d in seps if t > seps[0][0] + 10.0]  # after they took off 1 m apart and spread
    return {"modes": [c.mode for c in cores], "min_m": min(d for _, d in seps), "settled_min_m": min(settled),
            "statuses": statuses}


@pytest.fixture(scope="module")
def unguarded():
    return _fly_pair(peers=False)


@pytest.fixture(scope="module")
def guarded():
    return _fly_pair(peers=True)


def test_without_the_guard_side_by_side_drones_stay_about_1_m_apart(unguarded):
    assert unguarded["modes"] == ["follow", "follow"]
    assert unguarded["settled_min_m"] < 1.1


def test_with_the_guard_they_keep_peer_min_distance_and_still_follow(guarded):
    assert guarded["modes"] == ["follow", "follow"]  # neither hovered nor landed
    assert guarded["min_m"] >= 0.95  # never closer than they took off
    assert guarded["settled_min_m"] >= 1.5  # peer_min_distance_m once spread
    st = guarded["statuses"][0][-1]
    assert st.peer_distance_m is not None and st.peer_distance_m >= 1.5
    assert any(s.peer_guard is not None and s.peer_guard.startswith("retreat uav2") for s in guarded["statuses"][0])
