"""`uwbf follower` as a process over real Zenoh: lockstep on the simulation clock against a scripted vehicle and
UWB publisher; what it publishes must equal what a FollowerCore computes for the same inputs in the same order."""

from __future__ import annotations

import json
import math
import signal
import time

from schemas.follower import FollowerStatus
from schemas.keys import SIM_CLOCK
from schemas.sim import SimClock
from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleCommand, VehicleEvent, VehicleSetpoint, VehicleState
from services.follower.config import load_preset
from services.follower.core import FollowerCore
from services.runtime.service import health_key

from tests.conftest import wait_for

PERIOD_S = 1.0 / 10.0  # the service's tick period (tick_hz 10): the same float arithmetic as ctx.periodic


def _health(zsession) -> dict:
    for reply in zsession.get(health_key("uav1", "follower"), timeout=1.0):
        try:
            return json.loads(reply.ok.payload.to_bytes())
        except Exception:
            pass
    return {}


def _next_status(queue, stamp: float, timeout_s: float = 10.0) -> FollowerStatus:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec = queue.get(timeout=0.2)
        if rec is not None and rec.msg.stamp == stamp:
            return rec.msg
    raise AssertionError(f"no follower/status stamped {stamp}")


def test_service_publishes_what_the_core_computes(procs, router, bus, zsession):
    p = procs.uwbf("follower", "--connect", router, "--auto-start", "--clock", "sim", "--config", "paper-sim")
    setpoints = bus.queue("vehicle/setpoint")
    commands = bus.queue("vehicle/command")
    statuses = bus.queue("follower/status")
    pub_clock = bus.publisher(SIM_CLOCK)
    pubs = {"uwb": bus.publisher("uwb/measurement"), "state": bus.publisher("vehicle/state"), "event": bus.publisher("vehicle/event")}

    t = 100.0
    log: list[tuple[str, object, float]] = []  # what the service was fed, in order, with its `now`

    def first_tick() -> bool:
        pub_clock.put(SimClock(stamp=t))
        rec = statuses.get(timeout=0.3)
        return rec is not None and rec.msg.stamp == t

    wait_for(first_tick, timeout_s=20, what="the follower's first tick on the sim clock")
    log.append(("tick", None, t))
    processed = 0

    def feed(kind: str, msg) -> None:
        nonlocal processed
        pubs[kind].put(msg)
        log.append((kind, msg, t))
        processed += 1
        wait_for(lambda: _health(zsession).get("inputs_processed", -1) >= processed, timeout_s=10, what=f"{kind} processed")

    z, armed, mode = 0.0, False, "POSCTL"
    block = 0
    pending: list[VehicleCommand] = []
    seen_modes = set()
    for k in range(75):
        # the scripted flight controller answers last step's commands
        for cmd in pending:
            if cmd.action == "offboard":
                mode = "OFFBOARD"
            elif cmd.action == "arm":
                armed = True
            feed("event", VehicleEvent(stamp=t, kind="command_result", command_id=cmd.id, action=cmd.action, result="accepted"))
        pending = []
        if armed and mode == "OFFBOARD":
            z = max(-2.0, z - 0.5)
        feed("state", VehicleState(stamp=t, x_m=0.1 * k if k > 30 else 0.0, y_m=0.0, z_m=z, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
                                   yaw_rad=0.02 * k, armed=armed, flight_mode=mode, landed_state="in_air" if z < -0.05 else "on_ground"))
        if not 45 <= k < 52:  # a 0.7 s gap: the follower hovers, then follows again
            block += 1
            planar = 2.0 + 0.5 * math.sin(0.15 * k)
            feed("uwb", UwbMeasurement(stamp=t, block=block, range_m=math.hypot(planar, -z), aoa_rad=0.3 * math.sin(0.1 * k)))
        if k == 20:
            feed("uwb", UwbMeasurement(stamp=t, block=block + 1000, tag="0x0bad", range_m=1.0, aoa_rad=0.0))  # rejected
        t = t + PERIOD_S
        pub_clock.put(SimClock(stamp=t))
        st = _next_status(statuses, t)
        log.append(("tick", None, t))
        seen_modes.add(st.mode)
        pending = [r.msg for r in commands.drain()]
    assert {"arming", "takeoff", "follow", "hover"} <= seen_modes

    health = _health(zsession)
    assert health["mode"] == "follow" and health["rejected_inputs"] == 1

    # the same inputs, in the same order, with the same `now`, into a core of our own
    sent_cmds = [e[1] for e in log if e[0] == "event"]
    core = FollowerCore(load_preset("paper-sim"), "paper", auto_start=True, command_id_base=sent_cmds[0].command_id)
    want_sp: list[VehicleSetpoint] = []
    handlers = {"uwb": core.on_uwb, "state": core.on_vehicle_state, "event": core.on_vehicle_event}
    for kind, msg, now in log:
        out = core.tick(now) if kind == "tick" else handlers[kind](msg, now)
        if out.setpoint is not None:
            want_sp.append(out.setpoint)
    # the last tick's setpoint may reach us after its status (two keys): gather until as many as the core made
    got_sp: list[VehicleSetpoint] = []

    def gathered() -> bool:
        got_sp.extend(r.msg for r in setpoints.drain())
        return len(got_sp) >= len(want_sp)

    wait_for(gathered, timeout_s=10, what=f"the {len(want_sp)} setpoints the core made")
    assert len(got_sp) > 60
    assert got_sp == want_sp
    assert [c.command_id for c in sent_cmds] == [sent_cmds[0].command_id, sent_cmds[0].command_id + 1]
    assert core.mode == "follow" and core.rejected_inputs == 1

    # SIGTERM: clean exit, and the rejected sample was warned about
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=5)
    assert p.returncode == 0
    assert "rejected uwb sample" in err and "0x0bad" in err


def test_single_instance_operator_start_and_sigterm(procs, router, bus):
    """A second follower is refused; idle until `uwbf control start`; SIGTERM exits 0 within 2 s."""
    statuses = bus.queue("follower/status")
    first = procs.uwbf("follower", "--connect", router)
    wait_for(lambda: statuses.get(timeout=0.2) is not None, timeout_s=20, what="the first follower's status")
    second = procs.uwbf("follower", "--connect", router)
    _, err = second.communicate(timeout=20)
    assert second.returncode not in (0, None)
    assert "already running" in err
    assert first.poll() is None  # the first one is unharmed
    st = statuses.get(timeout=2.0)
    assert st is not None and st.msg.mode == "idle"  # no auto start: a real drone never arms because a process started
    # live vehicle and fresh UWB: still idle until the operator's `uwbf control start`
    pub_state, pub_uwb = bus.publisher("vehicle/state"), bus.publisher("uwb/measurement")
    setpoints = bus.queue("vehicle/setpoint")

    def feed() -> None:
        now = time.time()
        pub_state.put(VehicleState(stamp=now, x_m=0.0, y_m=0.0, z_m=0.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, landed_state="on_ground"))
        feed.block += 1
        pub_uwb.put(UwbMeasurement(stamp=now, block=feed.block, range_m=2.0, aoa_rad=0.0))

    feed.block = 0
    for _ in range(5):
        feed()
        time.sleep(0.1)
    statuses.drain()
    feed()
    assert wait_for(lambda: statuses.get(timeout=0.2), timeout_s=3).msg.mode == "idle" and len(setpoints) == 0
    ctl = procs.uwbf("control", "start", "--connect", router)
    assert ctl.wait(timeout=20) == 0

    def arming() -> bool:
        feed()
        rec = statuses.get(timeout=0.1)
        return rec is not None and rec.msg.mode == "arming"

    wait_for(arming, timeout_s=10, what="arming after `uwbf control start`")
    wait_for(lambda: len(setpoints) > 0, timeout_s=3, what="the setpoint stream")
    t0 = time.monotonic()
    first.send_signal(signal.SIGTERM)
    first.wait(timeout=5)
    assert time.monotonic() - t0 < 2.0
    assert first.returncode == 0


def test_bad_override_exits_2_naming_it(procs):
    p = procs.uwbf("follower", "--set", "kp=fast")
    _, err = p.communicate(timeout=20)
    assert p.returncode == 2 and "`kp`" in err and "setting `set`" in err
    p = procs.uwbf("follower", "--config", "nope")
    _, err = p.communicate(timeout=20)
    assert p.returncode == 2 and "setting `config`" in err


# --- the bounded inbox ----------------------------------------------------------------------------------------------
def test_inbox_keeps_the_newest_uwb_one_tick_and_bounded_queues_in_order():
    from services.follower.service import Inbox

    box = Inbox(per_kind=3)
    u = lambda stamp: UwbMeasurement(stamp=stamp, block=int(stamp * 10), range_m=2.0)  # noqa: E731
    box.put("state", "s1")
    box.put("uwb", u(1.0))
    box.put("tick", 1.0)
    box.put("uwb", u(1.1))  # replaces the waiting one, takes its place at the end
    box.put("uwb", u(0.5))  # older than the waiting one: dropped
    box.put("tick", 1.1)
    for k in range(2, 6):
        box.put("state", f"s{k}")  # 5 states, 3 kept: the oldest two dropped
    got = []
    while (item := box.get(0.0)) is not None:
        got.append(item if item[0] != "uwb" else ("uwb", item[1].stamp))
    assert got == [("uwb", 1.1), ("tick", 1.1), ("state", "s3"), ("state", "s4"), ("state", "s5")]
    assert box.dropped == {"uwb": 2, "state": 2} and box.ticks_merged == 1 and len(box) == 0
    for k in range(1000):  # a flood leaves one sample and no backlog of dropped entries behind
        box.put("uwb", u(10.0 + k * 0.001))
    assert len(box) == 1 and len(box._q) <= 4 * box.per_kind + 1


FLOOD_RATE_HZ = 5000  # what one loopback link and the follower's decoding carry on 2 busy cores (a faster flood
# delays every sample in the transport, the vehicle state included, before the inbox sees it: then a hover is right)
_FLOOD = """
import sys, time
from schemas.uwb import UwbMeasurement
from services.runtime.bus import Bus
from services.runtime.config import CommonSettings
from services.runtime.session import open_session
s = open_session(CommonSettings(connect=[sys.argv[1]]))
deadline = time.monotonic() + 5
while not list(s.info.routers_zid()) and time.monotonic() < deadline:
    time.sleep(0.02)
bus = Bus(s, "uav1")
pub = bus.publisher("uwb/measurement")
rate = float(sys.argv[3])
t0 = time.monotonic()
n, block, end = 0, 10**6, t0 + float(sys.argv[2])
print("start", time.time(), flush=True)
while time.monotonic() < end:
    block += 1
    pub.put(UwbMeasurement(stamp=time.time() - 0.45, block=block, range_m=2.0, aoa_rad=0.3))
    n += 1
    if n % 50 == 0:
        ahead = t0 + n / rate - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
print("end", time.time(), n, flush=True)
bus.close()
s.close()
"""


def test_a_flood_of_valid_stale_uwb_does_not_flip_hover_and_follow(procs, router, bus, zsession):
    """Following a flying vehicle (the airborne start), then 3 s of valid UWB samples 0.45 s old from another
    process at up to FLOOD_RATE_HZ: the follower keeps following (no hover), keeps publishing its status, and
    drops and counts what it cannot use."""
    import sys

    from schemas.follower import FollowerControl

    from .test_restart import ScriptedVehicle

    veh = ScriptedVehicle(bus, mode="OFFBOARD")
    statuses = bus.queue("follower/status", maxlen=100000)
    try:
        p = procs.uwbf("follower", "--connect", router, "--config", "paper-sim")
        wait_for(lambda: _health(zsession).get("mode") == "idle", timeout_s=20, what="the follower up")
        bus.publisher("follower/control").put(FollowerControl(stamp=time.time(), action="start", id=1))

        def following():
            rec = statuses.get(timeout=0.2)
            return rec is not None and rec.msg.mode == "follow"

        wait_for(following, timeout_s=15, what="following")
        flood = procs.start([sys.executable, "-c", _FLOOD, router, "3.0", str(FLOOD_RATE_HZ)])
        out, err = flood.communicate(timeout=60)
        assert flood.returncode == 0, err
        lines = dict((ln.split()[0], ln.split()[1:]) for ln in out.splitlines() if ln.split())
        t0, t1, sent = float(lines["start"][0]), float(lines["end"][0]), int(lines["end"][1])
        time.sleep(0.5)
        seen = [r.msg for r in statuses.drain() if t0 <= r.msg.stamp <= t1]
        h = _health(zsession)
        print(f"flood: {sent} samples in {t1 - t0:.1f} s; statuses {len(seen)}; dropped {h['inbox_dropped']}, "
              f"repeated {h['repeated_uwb']}, ticks merged {h['ticks_merged']}")
        assert sent >= 1500  # at least 500 Hz (50 times the sensor's rate) even when a loaded machine cannot give 5 kHz
        # a hover is right only when the scripted vehicle itself paused (a test process stalled by the machine's
        # load): every hover must follow such a pause of its state and UWB stream, none may come from the flood
        pauses = veh.gaps(0.3)
        unexplained = [(st.stamp, st.reason) for st in seen if st.mode != "follow"
                       and not any(a - 0.2 <= st.stamp <= b + 1.0 for a, b in pauses)]
        assert not unexplained, (unexplained, pauses)
        assert {st.mode for st in seen} <= {"follow", "hover"}
        # the loop never starved (the unbounded queue it replaces published no status at all during the flood);
        # its rate under a flood is measured by `uwbf bench`, not timed here
        stamps = [t0] + sorted(st.stamp for st in seen) + [t1]
        assert max(b - a for a, b in zip(stamps, stamps[1:])) <= 1.0, stamps
        wait_for(lambda: _health(zsession).get("mode") == "follow", timeout_s=10, what="still following after the flood")
        p.terminate()
        p.wait(timeout=10)
    finally:
        veh.close()
