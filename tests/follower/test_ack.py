"""Operator acknowledgement, follower side: each handled FollowerControl's id and what became of it
("accepted: ...", "ignored: ...", "refused: ...") are echoed in every following status; a --clock sim follower
without a clock keeps controls (bounded, newest kept) and handles them once the clock starts."""

from __future__ import annotations

import time

from schemas.follower import FollowerControl
from schemas.keys import SIM_CLOCK
from schemas.sim import SimClock

from tests.conftest import wait_for

from .harness import Rig, follow_rig
from .test_service import _health


def _ack(rig: Rig, action: str, cid: int) -> str:
    rig.control(action, id=cid)
    st = rig.tick().status
    assert st.control_id == cid
    assert st.control_result == rig.core.control_result and "\n" not in st.control_result
    return st.control_result


def test_results_say_accepted_ignored_or_refused_and_why():
    rig = Rig(auto_start=False)
    rig.step()
    assert _ack(rig, "start", 1) == "accepted: starting (stream, offboard, arm, take-off)"
    rig.run_until("follow")
    assert _ack(rig, "start", 2) == "ignored: already follow"
    assert _ack(rig, "hold", 3) == "accepted: hovering here"
    assert _ack(rig, "start", 4) == "accepted: following again"
    assert _ack(rig, "land", 5) == "accepted: landing"
    rig.run_until("done", max_steps=50)
    assert _ack(rig, "land", 6) == "accepted: on the ground, nothing to land"
    rig = Rig(auto_start=False)
    rig.tick()  # no vehicle state yet
    assert _ack(rig, "start", 7).startswith("accepted: start pending: no vehicle state")


def test_every_following_status_echoes_the_latest_id_and_a_control_without_id_keeps_it():
    rig = follow_rig()
    rig.control("hold", id=21)
    for _ in range(5):
        rig.step()
        assert rig.last_status().control_id == 21
    rig.control("start")  # no id: no acknowledgement wanted, the last one stays
    rig.step()
    st = rig.last_status()
    assert st.control_id == 21 and st.control_result == "accepted: hovering here" and st.mode == "follow"


def test_refused_start_is_said():
    rig = Rig(auto_start=False)
    rig.armed, rig.flight_mode, rig.z = True, "ALTCTL", -2.0
    rig.step()
    r = _ack(rig, "start", 8)
    assert r.startswith("refused: the vehicle flies in ALTCTL") and len(r) <= 128


# --- the service -------------------------------------------------------------------------------------------------
def test_control_before_the_sim_clock_is_kept_and_handled_once_it_starts(procs, router, bus, zsession):
    p = procs.uwbf("follower", "--connect", router, "--clock", "sim", "--config", "paper-sim")
    statuses = bus.queue("follower/status")
    wait_for(lambda: "controls_queued" in _health(zsession), timeout_s=20, what="the follower's loop up (its health)")
    pub = bus.publisher("follower/control")
    for cid in range(1, 11):  # 10 before the clock: the newest 8 are kept
        pub.put(FollowerControl(stamp=0.0, action="hold" if cid % 2 else "start", id=cid))
    # all 10 in (the queue is full at the 8th: wait for the last two to be dropped, not for the 8th to arrive)
    h = wait_for(lambda: (lambda h: h if h.get("controls_queued") == 8 and h.get("controls_dropped_before_clock", 0) >= 2 else None)(_health(zsession)),
                 timeout_s=10, what="8 controls queued before the clock, the 2 oldest dropped")
    assert h["clock_ready"] is False and h["controls_dropped_before_clock"] == 2
    assert statuses.get(timeout=0.5) is None  # no clock: no tick, no status
    clock = bus.publisher(SIM_CLOCK)

    def acked():
        clock.put(SimClock(stamp=50.0 + time.monotonic() % 1))
        rec = statuses.get(timeout=0.2)
        return rec.msg if rec is not None and rec.msg.control_id is not None else None

    st = wait_for(acked, timeout_s=15, what="a status with the acknowledgement")
    assert st.control_id == 10 and st.control_result.startswith("accepted: start pending")
    h = _health(zsession)
    assert h["clock_ready"] is True and h["controls_queued"] == 0 and h["inputs_processed"] == 8
    p.terminate()
    p.wait(timeout=10)
