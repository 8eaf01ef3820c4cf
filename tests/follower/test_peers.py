"""The drone-to-drone guard (services/follower/peers.py), pure: converging drones keep their separation, a stale
peer is ignored, a drone inside the separation backs away, the lateral part of a command is kept."""

from __future__ import annotations

import math

import msgspec
import pytest

from schemas.vehicle import VehicleState
from services.follower.peers import PeerParams, guard_peers, nearest_peer

MAX_SPEED_M_S = 3.0


def _state(x: float, y: float = 0.0, vx: float = 0.0, vy: float = 0.0, stamp: float = 0.0, yaw: float = 0.0) -> VehicleState:
    return VehicleState(stamp=stamp, x_m=x, y_m=y, z_m=-2.0, vx_m_s=vx, vy_m_s=vy, vz_m_s=0.0, yaw_rad=yaw, armed=True, flight_mode="OFFBOARD")


class _Drone:
    """A horizontal velocity response like PX4's (0.3 s dead time, then first order, tau 0.4 s: a bit slower than
    the 0.35 s the guard assumes, and reaching the full command where the guard assumes only 60 %)."""

    DEAD_S, TAU_S, DT_S = 0.3, 0.4, 0.01

    def __init__(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        self.x, self.y, self.vx, self.vy = x, y, vx, vy
        self._cmds: list[tuple[float, float, float]] = [(-1.0, vx, vy)]  # (time, vx, vy) commanded

    def command(self, t: float, vx: float, vy: float) -> None:
        self._cmds.append((t, vx, vy))

    def step(self, t: float) -> None:
        acting = [c for c in self._cmds if c[0] <= t - self.DEAD_S]
        _, cx, cy = acting[-1] if acting else self._cmds[0]
        a = self.DT_S / self.TAU_S
        self.vx += a * (cx - self.vx)
        self.vy += a * (cy - self.vy)
        self.x += self.vx * self.DT_S
        self.y += self.vy * self.DT_S

    def state(self, t: float) -> VehicleState:
        return _state(self.x, self.y, self.vx, self.vy, stamp=t)


def _fly(drones: dict[str, _Drone], wanted: dict[str, tuple[float, float]], seconds: float, guarded: bool = True) -> tuple[float, list[str]]:
    """Every drone commanded ``wanted`` at 10 Hz, through the guard (each seeing the others' states); the
    smallest horizontal distance between any two, and the reasons the guard gave."""
    t, next_cmd, closest, reasons = 0.0, 0.0, math.inf, []
    while t < seconds:
        if t >= next_cmd - 1e-9:
            states = {n: d.state(t) for n, d in drones.items()}
            for name, d in drones.items():
                vx, vy = wanted[name]
                if guarded:
                    out = guard_peers(states[name], {n: s for n, s in states.items() if n != name}, vx, vy, t, MAX_SPEED_M_S)
                    vx, vy = out.vx_m_s, out.vy_m_s
                    reasons.append(out.reason)
                d.command(t, vx, vy)
            next_cmd += 0.1
        for d in drones.values():
            d.step(t)
        t += _Drone.DT_S
        names = list(drones)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                closest = min(closest, math.hypot(drones[a].x - drones[b].x, drones[a].y - drones[b].y))
    return closest, reasons


@pytest.mark.parametrize("speed_m_s", [1.0, 2.0, 3.0])
def test_two_drones_converging_head_on_never_get_closer_than_1_m(speed_m_s):
    drones = {"uav1": _Drone(0.0, 0.0), "uav2": _Drone(12.0, 0.0)}
    wanted = {"uav1": (speed_m_s, 0.0), "uav2": (-speed_m_s, 0.0)}
    unguarded, _ = _fly({"uav1": _Drone(0.0, 0.0), "uav2": _Drone(12.0, 0.0)}, wanted, 8.0, guarded=False)
    assert unguarded < 0.1  # without the guard they meet
    closest, reasons = _fly(drones, wanted, 8.0)
    assert closest >= 1.0, closest
    assert any(r.startswith(("brake", "retreat")) for r in reasons)


def test_a_drone_at_rest_keeps_away_from_a_peer_flying_into_it():
    drones = {"uav1": _Drone(0.0, 0.0), "uav2": _Drone(8.0, 0.0)}
    # uav2 is not guarded (a vehicle flown by hand): uav1 must get out of its way by itself
    wanted = {"uav1": (0.0, 0.0), "uav2": (-1.0, 0.0)}
    t, closest = 0.0, math.inf
    next_cmd = 0.0
    while t < 10.0:
        if t >= next_cmd - 1e-9:
            out = guard_peers(drones["uav1"].state(t), {"uav2": drones["uav2"].state(t)}, *wanted["uav1"], t, MAX_SPEED_M_S)
            drones["uav1"].command(t, out.vx_m_s, out.vy_m_s)
            drones["uav2"].command(t, *wanted["uav2"])
            next_cmd += 0.1
        for d in drones.values():
            d.step(t)
        closest = min(closest, math.hypot(drones["uav1"].x - drones["uav2"].x, drones["uav1"].y - drones["uav2"].y))
        t += _Drone.DT_S
    assert closest >= 1.0, closest
    assert drones["uav1"].x < -3.0  # it backed away along the line of approach


def test_a_stale_peer_is_ignored():
    own = _state(0.0, vx=2.0, stamp=10.0)
    peer = _state(2.0, stamp=10.0 - 1.5)  # 1.5 s old: more than the 1 s the guard trusts
    out = guard_peers(own, {"uav2": peer}, 2.0, 0.0, 10.0, MAX_SPEED_M_S)
    assert (out.vx_m_s, out.vy_m_s, out.reason, out.nearest) == (2.0, 0.0, "clear", None)
    fresh = guard_peers(own, {"uav2": msgspec.structs.replace(peer, stamp=9.8)}, 2.0, 0.0, 10.0, MAX_SPEED_M_S)
    assert fresh.vx_m_s < 0.0 and fresh.reason.endswith("uav2 at 2.00 m")  # the same peer, fresh: acted on
    assert nearest_peer(own, {"uav2": peer}, 10.0) is None


def test_a_peer_without_a_valid_position_is_ignored():
    own = _state(0.0, stamp=1.0)
    peer = msgspec.structs.replace(_state(1.0, stamp=1.0), position_valid=False)
    assert guard_peers(own, {"uav2": peer}, 1.0, 0.0, 1.0, MAX_SPEED_M_S).reason == "clear"


def test_inside_the_separation_the_drone_backs_away_and_keeps_its_lateral_command():
    own = _state(0.0, stamp=0.0)
    out = guard_peers(own, {"uav2": _state(1.0, stamp=0.0)}, 0.5, 0.8, 0.0, MAX_SPEED_M_S)
    assert out.vx_m_s < 0.0  # away from the peer (north of it)
    assert out.vy_m_s == pytest.approx(0.8)  # the lateral part is the law's
    assert out.reason == "retreat uav2 at 1.00 m" and out.nearest == ("uav2", pytest.approx(1.0))


def test_a_far_peer_leaves_the_command_untouched():
    own = _state(0.0, stamp=0.0)
    out = guard_peers(own, {"uav2": _state(30.0, stamp=0.0), "uav3": _state(0.0, 25.0, stamp=0.0)}, 1.0, 0.5, 0.0, MAX_SPEED_M_S)
    assert (out.vx_m_s, out.vy_m_s, out.reason) == (1.0, 0.5, "clear")
    assert out.nearest == ("uav3", pytest.approx(25.0))


def test_between_two_peers_the_drone_keeps_away_from_both():
    own = _state(0.0, stamp=0.0)
    peers = {"uav2": _state(2.2, 0.0, stamp=0.0), "uav3": _state(0.0, 2.2, stamp=0.0)}
    out = guard_peers(own, peers, 2.0, 2.0, 0.0, MAX_SPEED_M_S, PeerParams(min_distance_m=1.5))
    alone = guard_peers(own, {"uav2": peers["uav2"]}, 2.0, 0.0, 0.0, MAX_SPEED_M_S, PeerParams(min_distance_m=1.5))
    assert 0.0 < alone.vx_m_s < 2.0  # one peer 0.5 m beyond the separation and margin: a braked approach
    # toward each no faster than that peer alone allows (the limit for one did not push it toward the other)
    assert out.vx_m_s <= alone.vx_m_s + 1e-9 and out.vy_m_s <= alone.vx_m_s + 1e-9


def test_leaving_out_the_far_peers_gives_the_command_all_peers_give():
    import random

    from services.follower.peers import _fresh_peers, _limit, _peer

    rnd = random.Random(7)
    params = PeerParams()
    acted = 0
    for _ in range(300):
        own = _state(0.0, 0.0, rnd.uniform(-3, 3), rnd.uniform(-3, 3), stamp=0.0)
        peers = {f"uav{i}": _state(rnd.uniform(-30, 30), rnd.uniform(-30, 30), rnd.uniform(-3, 3), rnd.uniform(-3, 3), stamp=0.0)
                 for i in range(2, 12)}
        vx, vy = rnd.uniform(-4, 4), rnd.uniform(-4, 4)
        out = guard_peers(own, peers, vx, vy, 0.0, MAX_SPEED_M_S, params)
        every = sorted((_peer(own, *q) for q in _fresh_peers(own, peers, 0.0, params.stale_s)), key=lambda q: q.distance_m)
        ref_vx, ref_vy, worst = _limit(own, every, vx, vy, MAX_SPEED_M_S, params)
        assert (out.vx_m_s, out.vy_m_s) == (ref_vx, ref_vy)
        acted += worst is not None
    assert 20 < acted < 280  # both kinds of case were drawn

# --- in the core: after the law and the target guard, before the speed limit ----------------------------------------
def _peer_at(rig, x: float, y: float = 0.0, **kw) -> VehicleState:
    return _state(x, y, stamp=rig.t, **kw)


def test_core_limits_the_law_for_a_peer_in_the_way_and_reports_it():
    from tests.follower.harness import follow_rig

    free = follow_rig()
    free.step()
    law_vx = free.setpoints()[-1].vx_m_s
    assert law_vx > 0.5  # the paper law flies toward the target 3 m ahead
    st = free.last_status()
    assert st.peer_distance_m is None and st.peer_guard is None  # no peers: nothing to report

    rig = follow_rig()
    rig.core.on_peer_state("uav2", _peer_at(rig, rig.x + 1.6, rig.y), rig.t)  # inside 1.5 m + 0.2 m margin
    rig.step()
    sp = rig.setpoints()[-1]
    assert sp.vx_m_s < 0.0  # backs away from the peer instead of flying into it
    rig.step()
    st = rig.last_status()
    assert st.peer_distance_m == pytest.approx(1.6)
    assert st.peer_guard == "retreat uav2 at 1.60 m"
    assert any(kind == "guard" and "drone-to-drone guard: retreat uav2" in text for o in rig.outputs for kind, text in o.notes)


def test_core_ignores_a_stale_or_bad_peer_state():
    from tests.follower.harness import follow_rig

    rig = follow_rig()
    rig.core.on_peer_state("uav2", _state(rig.x + 1.6, stamp=rig.t - 2.0), rig.t)  # 2 s old
    out = rig.core.on_peer_state("uav3", _state(float("nan"), stamp=rig.t), rig.t)
    assert out.notes and out.notes[0][0] == "rejected" and rig.core.rejected_peer_states == 1
    rig.step()
    assert rig.setpoints()[-1].vx_m_s > 0.5  # the law's command, untouched
    assert rig.last_status().peer_distance_m is None


def test_peer_min_distance_is_a_config_setting():
    from tests.follower.harness import follow_rig

    rig = follow_rig(peer_min_distance_m=0.5)
    rig.core.on_peer_state("uav2", _peer_at(rig, rig.x + 1.6), rig.t)  # far beyond 0.5 m + margin
    rig.step()
    assert rig.setpoints()[-1].vx_m_s > 0.0


# --- in the service: every other vehicle's vehicle/state over Zenoh, only with the setting `peers` --------------------
def test_service_reads_other_vehicles_states_only_with_peers_on(procs, router, bus):
    import signal
    import time

    from schemas.keys import vehicle_key
    from tests.conftest import wait_for

    statuses = bus.queue("follower/status")
    pub_own, pub_peer = bus.publisher("vehicle/state"), bus.publisher(vehicle_key("uav2", "vehicle/state"))

    def feed(dx_m: float) -> None:
        now = time.time()
        pub_own.put(_state(0.0, stamp=now))
        pub_peer.put(_state(dx_m, 4.0, stamp=now))

    def peer_distance(expected: float | None):
        def check():
            feed(3.0)
            rec = statuses.get(timeout=0.2)
            return rec is not None and rec.msg.peer_distance_m is not None and (expected is None or abs(rec.msg.peer_distance_m - expected) < 0.05)
        return check

    p = procs.uwbf("follower", "--connect", router, "--peers")
    # 5 m to uav2; its own state (uav1, at distance 0) is not a peer
    wait_for(peer_distance(5.0), timeout_s=20, what="peer_distance_m = 5 m to uav2 in follower/status")
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=10) == 0
    statuses.drain()

    off = procs.uwbf("follower", "--connect", router)  # the default: peers off, a single drone pays nothing
    wait_for(lambda: (feed(3.0), statuses.get(timeout=0.2))[1] is not None, timeout_s=20, what="a status with peers off")
    for _ in range(5):
        feed(3.0)
        rec = statuses.get(timeout=0.5)
        assert rec is None or rec.msg.peer_distance_m is None
    off.send_signal(signal.SIGTERM)
    assert off.wait(timeout=10) == 0
