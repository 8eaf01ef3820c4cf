"""The drone-to-drone separation guard: a law's horizontal velocity never closes on another vehicle inside
``peer_min_distance_m``. Pure: states and ``now`` in, a velocity and a reason out; no I/O, no clock.

Every vehicle's VehicleState is in one shared local NED frame (the simulation world, a mocap lab's frame), m,
m/s, s. For each other vehicle ("peer") with a state at most ``stale_s`` old, both positions are carried to
``now`` along their velocities, and along the horizontal line of sight e (from this drone to the peer):

    u = this drone's velocity toward the peer,   w = the peer's velocity toward this drone (held),
    gap = distance - peer_min_distance_m - margin_m.

The toward-component of the command along e is limited with the target guard's prediction (guard.py:
``allowed_toward_m_s``: PX4's measured velocity response, dead time then first order, over the stopping horizon),
so the predicted gap stays >= 0: the drone brakes in time, and backs away (opens the gap at gap / 0.5 s) when
it is inside. The lateral part of the command is kept. The peer is assumed to hold its closing speed: when both
drones run this guard, each brakes for the whole closing speed, so together they stop short with room to
spare. With several peers the constraints are applied nearest first, in a few passes (a limit for one peer can
push the command toward another); a peer farther than anything can close within the prediction horizon is not
looked at (the command is the same: tests/follower/test_peers.py). A peer that even a full-speed retreat cannot
avoid (it closes faster than the drone can retreat) gives a full-speed retreat straight away from it ("outrun").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from schemas.vehicle import VehicleState
from services.follower.guard import SIH_RESPONSE, VehicleResponse, allowed_toward_m_s, split_radial

PEER_STALE_S = 1.0  # a peer's state older than this is ignored, s
_PASSES = 3  # passes over the peers (nearest first) so that each peer's limit holds after the others'


@dataclass(frozen=True)
class PeerParams:
    """``min_distance_m``: the horizontal separation kept to every peer, m; ``margin_m``: kept on top of it (as
    the target guard's margin: estimate noise, the peer's own manoeuvres), m; ``stale_s``: a peer state older
    than this is ignored, s; ``response``: the vehicle response the prediction uses."""

    min_distance_m: float = 1.5
    margin_m: float = 0.2
    stale_s: float = PEER_STALE_S
    response: VehicleResponse = SIH_RESPONSE


@dataclass(frozen=True)
class PeerOutput:
    """The command after the guard and why. ``reason``: "clear" (the command kept), else "<state> <vehicle>
    at <distance> m" with state brake / retreat / outrun for the peer that limited it most. ``nearest``:
    (vehicle, horizontal distance m) of the nearest fresh peer, None without one."""

    vx_m_s: float
    vy_m_s: float
    reason: str
    nearest: tuple[str, float] | None


@dataclass(frozen=True)
class _Peer:
    vehicle: str
    distance_m: float
    ex: float  # unit line of sight from this drone to the peer, NED
    ey: float
    peer_toward_m_s: float  # the peer's velocity toward this drone


def _fresh_peers(own: VehicleState, peers: Mapping[str, VehicleState], now: float, stale_s: float) -> list[tuple[float, str, float, float, float, float]]:
    """(horizontal distance m, vehicle, dx, dy, vx, vy) of the peers with a state at most ``stale_s`` old and a
    valid position, both positions carried to now (unsorted; plain tuples: this runs per peer per step)."""
    own_dt = max(now - own.stamp, 0.0)
    ox, oy = own.x_m + own.vx_m_s * own_dt, own.y_m + own.vy_m_s * own_dt
    out = []
    for name, p in peers.items():
        age = now - p.stamp
        if age > stale_s or not p.position_valid:
            continue
        dt = max(age, 0.0)
        dx, dy = p.x_m + p.vx_m_s * dt - ox, p.y_m + p.vy_m_s * dt - oy
        d = math.hypot(dx, dy)
        if math.isfinite(d):
            out.append((d, name, dx, dy, p.vx_m_s, p.vy_m_s))
    return out


def _peer(own: VehicleState, d: float, name: str, dx: float, dy: float, pvx: float, pvy: float) -> _Peer:
    if d > 1e-6:
        ex, ey = dx / d, dy / d
    else:  # on top of each other: along this drone's heading (any direction will do)
        ex, ey = math.cos(own.yaw_rad), math.sin(own.yaw_rad)
    return _Peer(name, d, ex, ey, -(pvx * ex + pvy * ey))


def nearest_peer(own: VehicleState, peers: Mapping[str, VehicleState], now: float, stale_s: float = PEER_STALE_S) -> tuple[str, float] | None:
    """(vehicle, horizontal distance m) of the nearest peer with a fresh state, carried to ``now``; None: none."""
    fresh = _fresh_peers(own, peers, now, stale_s)
    if not fresh:
        return None
    d, name = min(fresh)[:2]
    return name, d


def _limit(
    own: VehicleState, fresh: list[_Peer], vx: float, vy: float, max_speed_m_s: float, params: PeerParams,
) -> tuple[float, float, tuple[float, str, _Peer] | None]:
    """The command limited for each of ``fresh`` (nearest first, a few passes); the limit that cut most
    (cut m/s, state, peer), None when none did."""
    worst: tuple[float, str, _Peer] | None = None
    for _ in range(_PASSES):
        changed = False
        for q in fresh:
            u, lx, ly = split_radial(vx, vy, q.ex, q.ey)
            u0 = own.vx_m_s * q.ex + own.vy_m_s * q.ey
            gap = q.distance_m - params.min_distance_m - params.margin_m
            allowed, feasible = allowed_toward_m_s(gap, u0, q.peer_toward_m_s, u, max_speed_m_s, params.response)
            if feasible and allowed >= u - 1e-9:
                continue
            if feasible:
                state = "brake" if allowed >= 0.0 else "retreat"
                vx, vy = allowed * q.ex + lx, allowed * q.ey + ly
            else:
                state = "outrun"
                vx, vy = -max_speed_m_s * q.ex, -max_speed_m_s * q.ey  # everything into the retreat
            changed = True
            cut = u - (allowed if feasible else -max_speed_m_s)
            if worst is None or cut > worst[0] or state == "outrun":
                worst = (cut, state, q)
        if not changed:
            break
    return vx, vy, worst


def guard_peers(
    own: VehicleState, peers: Mapping[str, VehicleState], vx_m_s: float, vy_m_s: float, now: float,
    max_speed_m_s: float, params: PeerParams = PeerParams(),
) -> PeerOutput:
    """The commanded horizontal velocity (world NED, m/s) limited so it never closes on a peer inside
    ``params.min_distance_m`` (module docstring). ``own``: this drone's latest state; ``peers``: the latest
    state of each other vehicle by name (this drone's own name must not be among them)."""
    found = _fresh_peers(own, peers, now, params.stale_s)
    if not found:
        return PeerOutput(vx_m_s, vy_m_s, "clear", None)
    nearest = min(found)[1::-1]  # (vehicle, distance)
    # a peer farther than anything can close within the horizon cannot limit a command of at most ``speed``:
    # it is not looked at (the closing speed is at most this drone's speed, now or commanded, plus the peer's)
    speed = max(math.hypot(own.vx_m_s, own.vy_m_s), math.hypot(vx_m_s, vy_m_s), max_speed_m_s)
    reach_s = params.response.horizon_s
    keep = params.min_distance_m + params.margin_m
    near = [q for q in found if q[0] - keep <= (speed + math.hypot(q[4], q[5])) * reach_s]
    fresh = sorted((_peer(own, *q) for q in near), key=lambda q: q.distance_m)
    vx, vy, worst = _limit(own, fresh, vx_m_s, vy_m_s, max_speed_m_s, params)
    if len(near) < len(found) and math.hypot(vx, vy) > speed:
        # the limits for the near peers made the command faster than the bound the others were left out on
        fresh = sorted((_peer(own, *q) for q in found), key=lambda q: q.distance_m)
        vx, vy, worst = _limit(own, fresh, vx_m_s, vy_m_s, max_speed_m_s, params)
    if worst is None:
        return PeerOutput(vx_m_s, vy_m_s, "clear", nearest)
    _, state, q = worst
    return PeerOutput(vx, vy, f"{state} {q.vehicle} at {q.distance_m:.2f} m", nearest)
