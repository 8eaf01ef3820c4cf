"""`uwbf control` confirms (issue 13.3): it exits 0 only once a follower acknowledged the request (its status
carries the request's id), and non-zero saying why otherwise: no follower, a follower without a clock, no
acknowledgement, a refusal. Real router, real processes; where the follower's side is played by the test, it
is a real Zenoh session speaking the same keys (token, health queryable, follower/status)."""

from __future__ import annotations

import json
import subprocess
import threading

from schemas import FollowerStatus
from schemas.follower import FollowerControl
from schemas.keys import alive_key
from schemas.keys import health_key
from services.tools.control import EXIT_CONFIRMED, EXIT_REFUSED, exit_status
from tests.conftest import uwbf_cmd, wait_for


def _control(router: str, *args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(uwbf_cmd("control", *args, "--connect", router), capture_output=True, text=True, timeout=timeout_s)


def test_exit_status_of_a_result():
    assert exit_status("accepted: arming") == EXIT_CONFIRMED
    assert exit_status("ignored: already following") == EXIT_CONFIRMED
    assert exit_status("refused: vehicle state stale") == EXIT_REFUSED


def test_no_follower_exits_1_saying_so(router):
    r = _control(router, "start", "--timeout", "2")
    assert r.returncode == 1, r
    assert "no follower alive for vehicle 'uav1'" in r.stderr and "not sent" in r.stderr
    assert "Traceback" not in r.stderr
    r = _control(router, "land", "--vehicle", "uav2", "--timeout", "2")
    assert r.returncode == 1 and "'uav2'" in r.stderr


def test_a_follower_without_a_clock_exits_1_saying_so(procs, router, bus):
    """A `--clock sim` follower with no simulation running: alive, but it cannot take a request."""
    log = []
    f = procs.uwbf("follower", "--connect", router, "--clock", "sim")
    threading.Thread(target=lambda: log.extend(f.stderr), daemon=True).start()
    wait_for(lambda: any("started" in line for line in log), 30, what="the follower to start")
    r = _control(router, "start", "--timeout", "2")
    assert r.returncode == 1, r
    assert "alive but has no clock yet" in r.stderr and "uwbf/@sim/clock" in r.stderr and "not sent" in r.stderr
    assert f.poll() is None


def test_a_live_follower_confirms_start_and_land(procs, router, bus):
    """With a real follower (wall clock) the tool exits 0 once the follower's status echoes the request's id.
    Needs the follower's side of the contract (FollowerStatus.control_id / control_result)."""
    statuses = bus.queue("follower/status")
    procs.uwbf("follower", "--connect", router)
    wait_for(lambda: statuses.get(timeout=0.2), 30, what="the follower's status")
    controls = bus.queue("follower/control")
    r = _control(router, "start", "--timeout", "5")
    assert r.returncode == 0, r.stderr
    assert "follower uav1: start: " in r.stdout
    result = r.stdout.split("follower uav1: start: ", 1)[1]
    assert result.startswith(("accepted", "ignored")), r.stdout
    sent = [rec.msg for rec in controls.drain()]
    assert len(sent) == 1 and sent[0].action == "start" and sent[0].id is not None
    assert f"request {sent[0].id}" in r.stdout
    echoed = wait_for(lambda: next((rec.msg for rec in statuses.drain() if rec.msg.control_id == sent[0].id), None), 5,
                      what="the acknowledging status on the bus")
    assert echoed.control_result.split(":")[0] in ("accepted", "ignored")
    r = _control(router, "land", "--timeout", "5", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    assert doc["action"] == "land" and doc["confirmed"] is True and doc["id"] is not None


class _PlayedFollower:
    """The follower's side of the contract played on the test's own session: token, health, status."""

    def __init__(self, zsession, bus, answer):
        self.token = zsession.liveliness().declare_token(alive_key("uav1", "follower"))
        self.health = zsession.declare_queryable(health_key("uav1", "follower"),
                                                 lambda q: q.reply(health_key("uav1", "follower"), json.dumps({"clock": "wall", "clock_ready": True})))
        self.pub = bus.publisher("follower/status")
        self.stop = threading.Event()
        self.last: FollowerControl | None = None
        bus.subscribe("follower/control", lambda r: setattr(self, "last", r.msg), FollowerControl)
        self.answer = answer
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import time

        while not self.stop.wait(0.1):
            got = self.last
            cid, result = (None, "") if got is None or self.answer is None else (got.id, self.answer)
            self.pub.put(FollowerStatus(stamp=time.time(), mode="idle", control_id=cid, control_result=result))

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.health.undeclare()
        self.token.undeclare()


def test_a_refusal_exits_4_and_silence_exits_1(router, bus, zsession):
    played = _PlayedFollower(zsession, bus, "refused: no vehicle state")
    try:
        r = _control(router, "start", "--timeout", "5")
        assert r.returncode == EXIT_REFUSED, r
        assert "refused: no vehicle state" in r.stderr
        played.answer = None  # alive, healthy, publishing its status, but never acknowledging
        r = _control(router, "hold", "--timeout", "1.5")
        assert r.returncode == 1, r
        assert "is alive, its status arrives" in r.stderr and "did not acknowledge request" in r.stderr
    finally:
        played.close()


def test_no_wait_sends_without_an_id_and_exits_0(router, bus):
    controls = bus.queue("follower/control")
    r = _control(router, "hold", "--no-wait")
    assert r.returncode == 0, r.stderr
    rec = wait_for(lambda: controls.get(timeout=0.2), 10, what="the request on the bus")
    assert rec.msg.action == "hold" and rec.msg.id is None


def test_bad_arguments_exit_2(router):
    r = _control(router, "takeoff")
    assert r.returncode == 2 and "invalid choice" in r.stderr
    r = _control(router, "start", "--timeout", "-1")
    assert r.returncode == 2 and "setting `timeout`" in r.stderr
