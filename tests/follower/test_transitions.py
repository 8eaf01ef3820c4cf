"""The mission's transition table (services/follower/mission.py): its shape, and the core walking it."""

from __future__ import annotations

from collections import deque
from typing import get_args

import msgspec
import pytest

from schemas.follower import FollowerMode, FollowerStatus
from services.follower import core as core_module
from services.follower.mission import (
    COMMANDING,
    EVENTS,
    MODES,
    TRANSITIONS,
    InvalidTransition,
    next_mode,
)

from .harness import Rig, follow_rig


def test_the_table_speaks_the_schema_s_modes_and_uses_every_event():
    assert set(MODES) == set(get_args(FollowerMode))
    _, defs = msgspec.json.schema_components([FollowerStatus])
    assert set(defs["FollowerStatus"]["properties"]["mode"]["enum"]) == set(MODES)  # on the wire: the same modes
    for (mode, event), to in TRANSITIONS.items():
        assert mode in MODES and to in MODES and event in EVENTS
    assert {event for _, event in TRANSITIONS} == set(EVENTS)  # no event without a row


def test_every_mode_is_reachable_from_idle_and_can_end_in_done():
    graph: dict[str, set[str]] = {}
    for (mode, _), to in TRANSITIONS.items():
        graph.setdefault(mode, set()).add(to)
    seen, todo = {"idle"}, deque(["idle"])
    while todo:
        for to in graph.get(todo.popleft(), ()):
            if to not in seen:
                seen.add(to)
                todo.append(to)
    assert seen == set(MODES)
    for mode in MODES:  # from every mode a landing (or nothing to land) ends in done
        assert next_mode(mode, "hold") == "hold"
        assert next_mode(mode, "land") == "landing" and next_mode("landing", "landed") == "done"


def test_an_event_the_table_does_not_list_is_refused():
    with pytest.raises(InvalidTransition, match="no transition from mode 'idle' on event 'armed'"):
        next_mode("idle", "armed")
    with pytest.raises(InvalidTransition):
        next_mode("follow", "land_on_ground")  # following always streams: a landing there lands the vehicle
    for mode in COMMANDING:
        assert next_mode(mode, "takeover") == "pilot"
    assert ("idle", "takeover") not in TRANSITIONS  # nothing to take over from a follower that does not command


@pytest.fixture
def walked(monkeypatch):
    """Every (mode, event, next mode) the core asks the table for, in order."""
    log: list[tuple[str, str, str]] = []

    def spy(mode, event):
        to = next_mode(mode, event)
        log.append((mode, event, to))
        return to

    monkeypatch.setattr(core_module, "next_mode", spy)
    return log


def test_a_mission_walks_the_table_from_idle_to_done(walked):
    rig = follow_rig()  # idle -> arming -> takeoff -> follow
    for _ in range(8):  # the target's tag goes silent: hover
        rig.step(uwb=False)
    assert rig.core.mode == "hover"
    rig.run_until("follow")  # fresh again
    rig.control("hold")
    rig.step()
    rig.control("start")  # follow again from hold
    rig.step()
    rig.control("land")
    rig.run_until("done", max_steps=50)
    assert [(m, e) for m, e, _ in walked] == [
        ("idle", "start"), ("arming", "armed"), ("takeoff", "height_reached"), ("follow", "stale"), ("hover", "fresh"),
        ("follow", "hold"), ("hold", "resume"), ("follow", "land"), ("landing", "landed"),
    ]
    modes = [to for _, _, to in walked]
    assert modes == ["arming", "takeoff", "follow", "hover", "follow", "hold", "follow", "landing", "done"]


def test_a_takeover_and_a_start_in_the_air_walk_the_table(walked):
    rig = follow_rig()
    rig.flight_mode = "POSCTL"  # the pilot switched away
    rig.step()
    assert rig.core.mode == "pilot"
    rig.flight_mode = "AUTO.LOITER"  # handed back: an operator's start takes the vehicle in the air
    rig.step()
    rig.control("start")
    rig.run_until("follow")
    events = [(m, e) for m, e, _ in walked]
    assert events[-3:] == [("follow", "takeover"), ("pilot", "start"), ("arming", "in_air_fresh")]


def test_a_start_up_whose_data_goes_stale_falls_back_to_idle(walked):
    rig = Rig()
    rig.state()
    rig.uwb()
    assert rig.core.mode == "arming"
    for _ in range(15):  # past the 1 s stream before offboard, without UWB
        rig.step(uwb=False)
    assert rig.core.mode == "idle" and walked[-1][:2] == ("arming", "start_unready")
