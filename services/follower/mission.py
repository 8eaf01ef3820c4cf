"""The follower's mission state machine as one table: which mode goes to which on which event. Pure, no state.

FollowerCore (core.py) decides WHEN an event happens (its conditions: freshness, acknowledgements, the
vehicle's state); this table decides WHERE it leads, and ``next_mode`` is the one place a transition is
checked. An event the table does not list for the current mode is a bug of the core (InvalidTransition).
A reason-only update (the mode stays, the reason changes: "start pending: ...", a retry) is no event.

    idle --start--> arming --armed--> takeoff --height_reached--> follow <--stale / fresh--> hover
    arming --in_air_fresh--> follow, --in_air_stale--> hover (a start with the vehicle already in the air)
    follow, hover, hold, takeoff --geofence--> hover;  hold --resume--> follow, --resume_stale--> hover
    every mode --hold--> hold, --land--> landing (or --land_on_ground--> done);  landing --landed--> done
    the follower's modes --takeover--> pilot (the pilot switched away, or disarmed it in the air), pilot --landed--> done
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal, get_args

from schemas.follower import FollowerMode

MODES: tuple[FollowerMode, ...] = get_args(FollowerMode)

# modes in which the follower is (or is becoming) the one flying the vehicle through offboard
COMMANDING: frozenset[FollowerMode] = frozenset({"arming", "takeoff", "follow", "hover", "hold"})
# ... of them, those in which a start is ignored (already started: a start in hold follows again)
STARTED: frozenset[FollowerMode] = COMMANDING - {"hold"}
# the start-up before following: stream, offboard, arm (arming), climb (takeoff)
STARTING_UP: frozenset[FollowerMode] = frozenset({"arming", "takeoff"})
# after the arm, in the air on the follower's setpoints (the geofence applies)
FLYING: frozenset[FollowerMode] = COMMANDING - {"arming"}
# holding a position (a hold point, not the law)
HOLDING: frozenset[FollowerMode] = frozenset({"hover", "hold"})

MissionEvent = Literal[
    "start",           # a start-up begins: the vehicle and the UWB are ready (streaming, then offboard)
    "start_unready",   # the data went stale before the arm: back to idle, the start still pending
    "armed",           # the arm was accepted in offboard: take off
    "in_air_fresh",    # a start with the vehicle in the air has offboard, data fresh: follow from here
    "in_air_stale",    # ... the UWB or the state is not fresh: hover until it is
    "height_reached",  # the take-off height is reached
    "stale",           # following: the UWB or the vehicle state went stale (or a state gap): hover
    "fresh",           # hovering after a loss: the UWB and the vehicle state are fresh again
    "geofence",        # the vehicle left the geofence: hover, then land
    "resume",          # an operator's start in hold with fresh data: follow again
    "resume_stale",    # ... without fresh data: hover until it is
    "hold",            # an operator's hold
    "land",            # a landing (operator, low battery, geofence, UWB lost, take-off or commands failed)
    "land_on_ground",  # a landing asked for on the ground: nothing to land
    "landed",          # landed and disarmed (after the follower's, the pilot's or PX4's landing)
    "disarmed",        # disarmed on the ground without the follower asking
    "takeover",        # the flight mode changed, or the vehicle was disarmed in the air, without the follower asking
]
EVENTS: tuple[MissionEvent, ...] = get_args(MissionEvent)


def _rows(froms: Iterable[FollowerMode], event: MissionEvent, to: FollowerMode) -> dict[tuple[FollowerMode, MissionEvent], FollowerMode]:
    """The rows ``(f, event) -> to`` for every f in ``froms`` (in the order of MODES)."""
    froms = set(froms)
    return {(f, event): to for f in MODES if f in froms}


ALL: tuple[FollowerMode, ...] = MODES
# the modes that always stream (a flying vehicle under the follower: a landing there lands it); a hold after a
# stopped landing or start-up does not stream
ALWAYS_STREAMING: frozenset[FollowerMode] = frozenset({"takeoff", "follow", "hover"})

# (mode, event) -> next mode: every transition of the mission
TRANSITIONS: dict[tuple[FollowerMode, MissionEvent], FollowerMode] = {
    **_rows(("idle", "hold", "done", "pilot", "landing"), "start", "arming"),
    **_rows(("arming",), "start_unready", "idle"),
    **_rows(("arming",), "armed", "takeoff"),
    **_rows(("arming",), "in_air_fresh", "follow"),
    **_rows(("arming",), "in_air_stale", "hover"),
    **_rows(("takeoff",), "height_reached", "follow"),
    **_rows(("follow",), "stale", "hover"),
    **_rows(("hover",), "fresh", "follow"),
    **_rows(FLYING, "geofence", "hover"),
    **_rows(("hold",), "resume", "follow"),
    **_rows(("hold",), "resume_stale", "hover"),
    **_rows(ALL, "hold", "hold"),
    **_rows(ALL, "land", "landing"),
    **_rows(frozenset(ALL) - ALWAYS_STREAMING, "land_on_ground", "done"),
    **_rows(("landing", "pilot"), "landed", "done"),
    **_rows(COMMANDING, "disarmed", "done"),
    **_rows(COMMANDING, "takeover", "pilot"),
}


class InvalidTransition(ValueError):
    """The core raised an event the table does not allow in the current mode (a bug of the core)."""


def next_mode(mode: FollowerMode, event: MissionEvent) -> FollowerMode:
    """The mode ``event`` leads to from ``mode``; InvalidTransition when the table has no such row."""
    to = TRANSITIONS.get((mode, event))
    if to is None:
        raise InvalidTransition(f"no transition from mode {mode!r} on event {event!r}")
    return to
