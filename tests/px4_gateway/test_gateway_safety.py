"""Flight-safety rules of the gateway: limits that agree with the follower's clamp, refusals that are
all accounted for, command results with their own reasons only, and the home position. The gateway runs as a
process over real UDP against the MAVLink vehicle emulator (the real VehicleModel), with real Zenoh."""

from __future__ import annotations

import math
import re
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.vehicle import VehicleCommand, VehicleSetpoint
from services.follower.safety import clamp_speed
from services.px4_gateway.refusals import RefusalReporter
from services.px4_gateway.setpoints import SetpointLimits, check_setpoint
from tests.conftest import wait_for
from tests.px4_gateway.mavpeer import make_vehicle
from tests.px4_gateway.rig import SetpointPublisher, health, result_of

MAX_SPEED_M_S = 3.0  # the follower's max_speed_m_s and the gateway's max_horizontal_speed_m_s (both defaults)


def scale_to(vx: float, vy: float, limit: float) -> tuple[float, float]:
    """The plain clamp any client may do (the follower's before it clamped into the limit): scale by limit / speed, which lands
    1 ulp above the limit in ~5 % of directions (3.0000000000000004 for 3.0)."""
    speed = math.hypot(vx, vy)
    if speed <= limit:
        return vx, vy
    k = limit / speed
    return vx * k, vy * k


# ---------------------------------------------------------------- pure: the boundary and the refusal count
@settings(max_examples=500, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), magnitude=st.floats(0.0, 60.0), limit=st.floats(0.1, 20.0))
def test_the_followers_clamp_is_never_refused(theta, magnitude, limit):
    """Whatever direction and magnitude, a velocity clamped to ``limit`` (by the follower's clamp, or by plain
    scaling that lands up to 1 ulp above the limit) passes a gateway with the same limit."""
    for clamp in (clamp_speed, scale_to):
        vx, vy = clamp(magnitude * math.cos(theta), magnitude * math.sin(theta), limit)
        sp = VehicleSetpoint(stamp=0.0, vx_m_s=vx, vy_m_s=vy, z_m=-2.0, yaw_rad=0.0)
        assert check_setpoint(sp, SetpointLimits(max_horizontal_speed_m_s=limit)) is None


def test_boundary_tolerance_is_tight():
    lim = SetpointLimits(max_horizontal_speed_m_s=3.0, max_vertical_speed_m_s=1.5, max_altitude_m=10.0)
    assert check_setpoint(VehicleSetpoint(stamp=0.0, vx_m_s=3.0000000000000004, vy_m_s=0.0), lim) is None
    assert check_setpoint(VehicleSetpoint(stamp=0.0, vx_m_s=3.00001, vy_m_s=0.0), lim) is not None
    assert check_setpoint(VehicleSetpoint(stamp=0.0, vz_m_s=-1.5000000000000002), lim) is None
    assert check_setpoint(VehicleSetpoint(stamp=0.0, vz_m_s=1.5001), lim) is not None
    assert check_setpoint(VehicleSetpoint(stamp=0.0, z_m=-10.000000000000002), lim) is None
    assert check_setpoint(VehicleSetpoint(stamp=0.0, z_m=1e-12), lim) is None  # min altitude 0: -1e-12 m
    assert check_setpoint(VehicleSetpoint(stamp=0.0, z_m=0.01), lim) is not None


def _covered(text: str) -> int:
    m = re.search(r"\(\+(\d+) more refused\)$", text)
    return 1 + (int(m.group(1)) if m else 0)


def test_refusal_reporter_accounts_for_every_refusal():
    rep = RefusalReporter(min_interval_s=1.0)
    texts = []
    for i in range(11):  # a burst at 10 Hz, 1.0 s long
        r = rep.refused(i * 0.1, f"reason {i}")
        if r is not None:
            texts.append(r.text)
        f = rep.flush(i * 0.1)
        if f is not None:
            texts.append(f.text)
    assert len(texts) == 2 and texts[0] == "reason 0" and texts[1] == "reason 10 (+9 more refused)"
    assert rep.flush(1.5) is None and rep.held == 0
    # a burst whose last refusals would stay held without a flush
    for i in range(5):
        r = rep.refused(3.0 + 0.1 * i, f"late {i}")
        if r is not None:
            texts.append(r.text)
    assert texts[-1] == "late 0" and rep.held == 4
    assert rep.flush(3.9) is None  # within the interval of the last event
    last = rep.flush(4.0)
    assert last is not None and last.text == "late 4 (+3 more refused)"
    texts.append(last.text)
    assert sum(_covered(t) for t in texts) == rep.total == rep.reported == 16


# ---------------------------------------------------------------- gateway process + emulator
def test_setpoints_at_the_clamp_in_360_directions_are_all_forwarded(rig_factory, bus, zsession):
    """Router + emulator + gateway (limit 3.0 m/s, its default, as the follower's): setpoints at exactly the clamp
    from 360 directions, with several raw magnitudes, scaled as a plain clamp does (1 ulp above 3.0 in some
    directions): zero refusals, all reach the vehicle."""
    rig = rig_factory("--environment", "indoor", "--max-horizontal-speed-m-s", str(MAX_SPEED_M_S))
    rig.wait_state(lambda s: s.link_ok, 15, "link up")
    pub = bus.publisher("vehicle/setpoint")
    raw = (3.2, 4.0, 7.5, 20.0)
    sent = []
    above = 0
    for deg in range(360):
        th = math.radians(deg)
        m = raw[deg % len(raw)]
        vx, vy = scale_to(m * math.cos(th), m * math.sin(th), MAX_SPEED_M_S)
        above += math.hypot(vx, vy) > MAX_SPEED_M_S
        sent.append((vx, vy))
        pub.put(VehicleSetpoint(stamp=time.time(), vx_m_s=vx, vy_m_s=vy, z_m=-2.0, yaw_rad=0.0))
        time.sleep(0.01)  # ~100 Hz: a pacing of the publisher, not a wait for a result
    assert above > 0  # the test does exercise the 1-ulp overshoot of the clamp
    # the vehicle received every one of them (MAVLink carries float32)
    wait_for(lambda: len(rig.emu.emu.setpoint_log) >= 360, 15, what="360 setpoints at the vehicle")
    got = list(rig.emu.emu.setpoint_log)[-360:]
    for (vx, vy), entry in zip(sent, got):
        assert (entry[5], entry[6]) == pytest.approx((vx, vy), abs=1e-6)
    h = wait_for(lambda: (lambda h: h if h and h.get("setpoints_forwarded", 0) >= 360 else None)(health(zsession)), 10,
                 what="gateway health")
    assert h["setpoints_refused"] == 0
    rig.pump()
    assert not [e for e in rig.events if e.kind == "setpoint_refused"]


def test_a_burst_of_refusals_is_reported_whole(rig_factory, bus, zsession):
    """11 refusals at 10 Hz: events at most 1/s, and together they count 11 (the last one of the burst is flushed
    once the burst is over, not lost)."""
    rig = rig_factory("--environment", "indoor")
    rig.wait_state(lambda s: s.link_ok, 15, "link up")
    pub = bus.publisher("vehicle/setpoint")
    for i in range(11):
        pub.put(VehicleSetpoint(stamp=time.time(), vx_m_s=3.5 + 0.1 * i, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0))
        time.sleep(0.1)

    def all_counted():
        rig.pump()
        evs = [e for e in rig.events if e.kind == "setpoint_refused"]
        return evs if sum(_covered(e.text) for e in evs) >= 11 else None

    evs = wait_for(all_counted, 6, what="refusal events covering all 11 refusals")
    assert sum(_covered(e.text) for e in evs) == 11 and len(evs) <= 3
    assert "horizontal speed 4.50 m/s" in evs[-1].text  # the last refusal's own reason
    stamps = [e.stamp for e in evs]
    assert all(b - a >= 0.9 for a, b in zip(stamps, stamps[1:]))
    assert health(zsession)["setpoints_refused"] == 11


def test_command_result_carries_only_its_own_status_text(rig_factory, bus):
    """Arming makes PX4 say "Armed by external command" and, from its logger, "[logger] ./log/...ulg" within the
    command's settle window: only the first is the arm result's reason; the log line is an event of its own."""
    rig = rig_factory("--environment", "indoor")
    rig.wait_state(lambda s: s.link_ok, 15, "link up")
    sp = SetpointPublisher(bus)
    try:
        cmd = bus.publisher("vehicle/command")
        cmd.put(VehicleCommand(stamp=time.time(), id=11, action="offboard"))
        assert result_of(rig, 11).result == "accepted"
        time.sleep(1.2)  # the stream must run for a second before PX4 arms (a precondition, not a wait for a result)
        cmd.put(VehicleCommand(stamp=time.time(), id=12, action="arm"))
        res = result_of(rig, 12)
        assert res.result == "accepted" and res.text == "Armed by external command"
        logger = rig.wait_event(lambda e: e.kind == "status_text" and e.text.startswith("[logger]"), 3, "logger status text")
        assert logger.text.endswith(".ulg") and "logger" not in res.text
        # the emulator said both, one after the other, in the arm's settle window
        texts = [t for _, t in rig.emu.emu.sent_texts]
        i = texts.index("Armed by external command")
        assert texts[i + 1] == logger.text
    finally:
        sp.stop()


def test_home_position_from_px4(rig_factory, zsession):
    """A vehicle with a global position: PX4 sends HOME_POSITION (requested at connect); vehicle/state carries it."""
    rig = rig_factory("--environment", "indoor", vehicle=make_vehicle(initial_position_ned_m=(3.0, -2.0, 0.0)))
    st = rig.wait_state(lambda s: s.link_ok and s.home_x_m is not None, 15, "state with a home")
    assert (st.home_x_m, st.home_y_m, st.home_z_m) == pytest.approx((3.0, -2.0, 0.0), abs=1e-6)
    assert health(zsession)["home_source"] == "home_position"
    assert rig.emu.emu.received.get("COMMAND_LONG", 0) >= 1


def test_home_position_without_a_global_position_is_the_arming_point(rig_factory, bus, zsession):
    """Indoors PX4 has no global home and sends no HOME_POSITION: home is unknown until the gateway sees the
    vehicle arm, then it is the position at arming."""
    veh = make_vehicle(initial_position_ned_m=(1.5, 0.5, 0.0), has_global_position=False)
    rig = rig_factory("--environment", "indoor", vehicle=veh)
    st = rig.wait_state(lambda s: s.link_ok, 15, "link up")
    time.sleep(1.5)  # HOME_POSITION would have come by now (requested at connect, 1 Hz stream); a check of absence
    rig.pump()
    assert all(s.home_x_m is None for s in rig.state_log) and "HOME_POSITION" not in health(zsession)["mavlink_received"]
    sp = SetpointPublisher(bus)
    try:
        cmd = bus.publisher("vehicle/command")
        cmd.put(VehicleCommand(stamp=time.time(), id=21, action="offboard"))
        assert result_of(rig, 21).result == "accepted"
        time.sleep(1.2)
        cmd.put(VehicleCommand(stamp=time.time(), id=22, action="arm"))
        assert result_of(rig, 22).result == "accepted"
        st = rig.wait_state(lambda s: s.armed and s.home_x_m is not None, 5, "armed state with a home")
        assert (st.home_x_m, st.home_y_m, st.home_z_m) == pytest.approx((1.5, 0.5, 0.0), abs=0.02)
        assert health(zsession)["home_source"] == "armed"
    finally:
        sp.stop()
