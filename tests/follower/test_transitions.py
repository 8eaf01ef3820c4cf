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


def _random_mission(seed: int, steps: int = 160) -> None:
    """A coherent scripted vehicle with random disturbances: the core must stay inside the table (a transition
    the table does not list is counted in invalid_transitions, the mode kept)."""
    import random

    rnd = random.Random(seed)
    rig = Rig(auto_start=rnd.random() < 0.5)
    for _ in range(steps):
        r = rnd.random()
        if r < 0.55:
            rig.step()
        elif r < 0.62:
            rig.step(uwb=False)
        elif r < 0.66:
            rig.step(state=False)  # a vehicle-state gap
        elif r < 0.72:
            rig.control(rnd.choice(["start", "hold", "land"]))
        elif r < 0.76:
            rig.flight_mode = rnd.choice(["POSCTL", "AUTO.LOITER", "OFFBOARD", "AUTO.LAND"])
            rig.step()
        elif r < 0.79:
            rig.armed = not rig.armed
            rig.step()
        elif r < 0.82:
            rig.x = rnd.choice([0.0, 40.0])  # inside / outside the geofence
            rig.step()
        elif r < 0.84:
            rig.battery = rnd.choice([0.9, 0.05])
            rig.step()
        elif r < 0.88:
            rig.ack = {a: rnd.choice(["accepted", "denied", "failed"]) for a in ("offboard", "arm", "land", "hold")}
            rig.step()
        elif r < 0.92:
            rig.answer = not rig.answer
            rig.step()
        elif r < 0.96:
            rig.z = rnd.choice([0.0, -2.0, -rig.config.flight_height_m])
            rig.step()
        else:
            for _ in range(rnd.randint(5, 40)):  # time passes without data
                rig.t = round(rig.t + 0.1, 9)
                rig.tick()
        assert rig.core.mode in MODES
    assert rig.core.invalid_transitions == 0  # every event the core raised has a row in the table


@pytest.mark.parametrize("seed", range(30))
def test_random_missions_stay_inside_the_table(seed):
    _random_mission(seed)


def test_an_event_without_a_row_keeps_the_mode_and_is_counted_not_raised():
    """A bug of the core must not kill the follower in flight: the mode is kept, counted and said."""
    rig = follow_rig()
    assert rig.core.mode == "follow"
    rig.core._transition("armed", "a bug")  # no row (follow, armed)
    assert rig.core.mode == "follow" and rig.core.invalid_transitions == 1
    assert rig.core.health()["invalid_transitions"] == 1
    assert any("no transition from mode 'follow' on event 'armed'" in text for _, text in rig.core._out.notes)
