"""The gateway as a process (`uwbf px4-gateway`) over real UDP against the MAVLink vehicle emulator backed by
the real VehicleModel, with real Zenoh through the test's router."""

from __future__ import annotations

import math
import os
import signal
import threading
import time

import pytest

from schemas.vehicle import VehicleCommand, VehicleSetpoint, VehicleVision
from sim.devices.mavlink_vehicle import run_emulator_thread
from tests.conftest import wait_for
from tests.px4_gateway.mavpeer import Peer, free_udp_port, make_vehicle
from tests.px4_gateway.rig import SetpointPublisher, health, result_of

ML = __import__("pymavlink.mavutil", fromlist=["mavlink"]).mavlink


def test_session_commands_setpoints_failsafe(rig_factory, bus, zsession):
    # PX4's own default COM_OBL_RC_ACT 0 (the simulated vehicle defaults to the recommended 4)
    rig = rig_factory("--environment", "indoor", vehicle=make_vehicle(COM_OBL_RC_ACT=0))
    st = rig.wait_state(lambda s: s.link_ok, 15, "first state")
    assert st.flight_mode == "AUTO.LOITER" and not st.armed and st.landed_state == "on_ground"
    assert st.battery_remaining_frac == pytest.approx(1.0, abs=0.02) and st.position_valid
    # 30-50 Hz
    n0 = len(rig.state_log)
    time.sleep(1.0)
    rig.pump()
    assert 30 <= len(rig.state_log) - n0 <= 60
    # the parameter check at connect: PX4's default COM_OBL_RC_ACT 0 is unsafe indoors
    ev = rig.wait_event(lambda e: e.kind == "parameter" and "COM_OBL_RC_ACT" in e.text, 8, "parameter warning")
    assert "indoors" in ev.text and ev.severity == 4
    assert "POSCTL, descended at up to 0.8 m/s and disarmed 6.4 s after the loss" in ev.text  # what real PX4 did
    assert "COM_OBL_RC_ACT = 0" in rig.gateway_log()

    cmd = bus.publisher("vehicle/command")
    cmd.put(VehicleCommand(stamp=time.time(), id=1, action="offboard"))
    res = result_of(rig, 1)
    assert (res.result, res.action) == ("accepted", "offboard")  # PX4 acks 0, 0
    rig.wait_event(lambda e: e.kind == "mode_change" and e.text == "OFFBOARD", 3, "mode OFFBOARD")
    cmd.put(VehicleCommand(stamp=time.time(), id=2, action="arm"))  # no setpoint stream yet
    res = result_of(rig, 2)
    assert res.result == "temporarily_rejected" and "Arming denied" in res.text

    sp = SetpointPublisher(bus)
    time.sleep(1.3)
    cmd.put(VehicleCommand(stamp=time.time(), id=3, action="arm"))
    res = result_of(rig, 3)
    assert res.result == "accepted" and res.text == "Armed by external command"  # not the logger's line
    rig.wait_state(lambda s: s.armed and s.flight_mode == "OFFBOARD", 3, "armed in OFFBOARD")
    # an out-of-limit setpoint: refused with an event, never forwarded
    bus.publisher("vehicle/setpoint").put(VehicleSetpoint(stamp=time.time(), vx_m_s=8.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0))
    ev = rig.wait_event(lambda e: e.kind == "setpoint_refused", 3, "setpoint_refused")
    assert "horizontal speed 8.00" in ev.text
    # external vision -> ODOMETRY (VISION estimator, NED / FRD, variances at PX4's indices, velocity NaN)
    bus.publisher("vehicle/vision").put(VehicleVision(stamp=time.time(), x_m=1.0, y_m=2.0, z_m=-0.5, q=(0.0, 0.0, 0.0, 1.0),
                                                      position_variance_m2=(1e-4, 2e-4, 3e-4), angle_variance_rad2=(1e-3, 2e-3, 3e-3), reset_counter=4))
    odo = wait_for(lambda: rig.emu.emu.last_vision, 3, what="ODOMETRY")
    assert (odo.estimator_type, odo.frame_id, odo.child_frame_id, odo.reset_counter) == (2, 1, 12, 4)
    assert (odo.x, odo.y, odo.z) == pytest.approx((1.0, 2.0, -0.5)) and list(odo.q) == pytest.approx([0, 0, 0, 1])
    cov = odo.pose_covariance
    assert [cov[i] for i in (0, 6, 11, 15, 18, 20)] == pytest.approx([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3])
    assert math.isnan(odo.vx) and math.isnan(odo.velocity_covariance[0])

    # the follower dies: forwarding stops, PX4's own failsafe (COM_OBL_RC_ACT 0: POSCTL) acts ~1 s later
    n_events = len(rig.events)
    last = sp.stop()
    rig.wait_event(lambda e: e.kind == "failsafe", 5, "failsafe event", since=n_events)
    delay = time.monotonic() - last
    assert 0.9 <= delay <= 2.2  # COM_OF_LOSS_T 1.0 s
    rig.wait_event(lambda e: e.kind == "mode_change" and e.text == "POSCTL", 3, "failsafe mode change", since=n_events)
    assert any(e.kind == "status_text" and e.text == "Failsafe activated" for e in rig.events[n_events:])
    rig.wait_state(lambda s: s.flight_mode == "POSCTL" and s.armed, 2, "POSCTL state")
    log = list(rig.emu.emu.setpoint_log)
    assert log and all(entry[1] == 0x9E3 for entry in log)  # vx, vy, z, yaw
    assert max(abs(entry[5]) for entry in log) < 3.0  # the refused 8 m/s never reached the vehicle
    # no fake proof of life: nothing was sent after the follower stopped
    with rig.emu.lock:
        t_now = rig.emu.t
    assert t_now - log[-1][0] >= delay - 0.3
    def health_ok():
        h = health(zsession)
        ok = h is not None and h["link_ok"] and h["mode"] == "POSCTL" and h["setpoints_refused"] >= 1 and h["setpoints_forwarded"] >= 10
        return h if ok and h["params"]["COM_OBL_RC_ACT"] == 0 and h["vision_forwarded"] == 1 and h["command_results"]["accepted"] >= 2 else None

    try:
        wait_for(health_ok, 5, what="gateway health")
    except AssertionError as exc:  # say what it was
        raise AssertionError(f"{exc}: {health(zsession)}") from None


def test_link_loss_and_reconnect_with_parameter_recheck(rig_factory):
    rig = rig_factory("--environment", "indoor")
    rig.wait_state(lambda s: s.link_ok, 15, "link up")
    rig.wait_event(lambda e: e.kind == "parameter", 8, "first parameter check")
    rig.stop_emulator()
    n = len(rig.events)
    ev = rig.wait_event(lambda e: e.kind == "link" and e.text.startswith("lost"), 4, "link lost", since=n)
    assert ev.severity == 2
    st = rig.wait_state(lambda s: not s.link_ok, 3, "stale state")
    assert not st.position_valid and st.stamp < time.time() - 0.9  # the last known values, with their old stamp
    # PX4 comes back (a new process on a new port), this time with safe indoor parameters
    n = len(rig.events)
    rig.start_emulator(make_vehicle(COM_OBL_RC_ACT=4))
    rig.wait_event(lambda e: e.kind == "link" and e.text == "restored", 6, "link restored", since=n)
    rig.wait_state(lambda s: s.link_ok and s.position_valid, 3, "fresh state")
    ev = rig.wait_event(lambda e: e.kind == "parameter", 8, "parameter re-check", since=n)
    assert ev.text.startswith("parameters ok") and "COM_OBL_RC_ACT=4" in ev.text


def test_command_retransmission_timeout_and_modes_on_the_wire(rig_factory, bus):
    """A flight controller that never acks: resend every retry_s with confirmation 0, 1, 2, then timeout.
    Its HEARTBEAT then walks through main and sub modes, unknown ones included."""
    rig = rig_factory("--command-retry-s", "0.3", "--command-attempts", "3", "--no-check-params", "--no-request-rates", emulator=False)
    from pymavlink import mavutil

    px4 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{rig.port}", source_system=1, source_component=1)
    try:
        stop = threading.Event()
        mode = [0x03040000]

        def beat():
            while not stop.is_set():
                px4.mav.heartbeat_send(2, 12, 0x1D, mode[0], 3)
                stop.wait(0.05)

        threading.Thread(target=beat, daemon=True).start()
        rig.wait_event(lambda e: e.kind == "link", 10, "link up")
        bus.publisher("vehicle/command").put(VehicleCommand(stamp=time.time(), id=42, action="land"))
        seen = []
        end = time.monotonic() + 3
        while time.monotonic() < end and len(seen) < 3:
            m = px4.recv_match(type="COMMAND_LONG", blocking=True, timeout=0.1)
            if m is not None:
                seen.append(m)
        assert [m.confirmation for m in seen] == [0, 1, 2] and {m.command for m in seen} == {21}
        assert all(math.isnan(m.param1) and math.isnan(m.param7) for m in seen)
        assert (seen[0].target_system, seen[0].target_component) == (1, 1) and seen[0].get_srcSystem() == 245
        res = result_of(rig, 42, 3)
        assert res.result == "timeout" and "3 attempts" in res.text
        wire = [(0x08040000, "AUTO.FOLLOW_TARGET"), (0x01030000, "POSCTL.ORBIT"), (0x000A0000, "TERMINATION"),
                (0x0F040000, "AUTO.EXTERNAL5"), (0x000B0000, "UNKNOWN(11,0)"), (0x13040000, "UNKNOWN(4,19)"), (0x00070000, "STABILIZED")]
        for custom, name in wire:
            mode[0] = custom
            rig.wait_event(lambda e: e.kind == "mode_change" and e.text == name, 3, what=name)
        stop.set()
    finally:
        px4.close()


def test_gcs_forwarding_and_sigterm(rig_factory):
    gcs = Peer(sysid=255, compid=190)
    try:
        rig = rig_factory("--forward", f"udpout:127.0.0.1:{gcs.port}")
        rig.wait_state(lambda s: s.link_ok, 15, "link up")
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.autopilot == 12, 5, "PX4 heartbeat relayed to the GCS")
        assert hb.get_srcSystem() == 1
        gcs.gcs_heartbeat()
        gcs.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T", 5, "PARAM_VALUE relayed back")
        assert pv.param_value == pytest.approx(1.0)
        gcs.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, 245, 1_000_000)
        ack = gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 511 and m.target_system == 255, 5, "ack to the GCS")
        assert ack.result == 0
        assert rig.emu.emu.received.get("PARAM_REQUEST_READ", 0) >= 1 and rig.emu.emu.gcs_seen
        # a setpoint stamped 5 s ago is no proof that the follower lives: refused
        n_sp = len(rig.emu.emu.setpoint_log)
        rig.bus.publisher("vehicle/setpoint").put(VehicleSetpoint(stamp=time.time() - 5.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0))
        ev = rig.wait_event(lambda e: e.kind == "setpoint_refused", 3, "stale setpoint refused")
        assert ev.text.startswith("stale") and len(rig.emu.emu.setpoint_log) == n_sp
        # SIGTERM: clean exit within 2 s
        t0 = time.monotonic()
        os.killpg(rig.gw.pid, signal.SIGTERM)
        assert rig.gw.wait(5) == 0
        assert time.monotonic() - t0 < 2.0
        assert "stopped" in rig.gateway_log()
    finally:
        gcs.close()


def test_gateway_as_udp_client_of_a_listening_vehicle(procs, router, bus, tmp_path):
    """`--mavlink udpout:HOST:PORT` (PX4 SITL's receive port 14580 style): the vehicle listens, the gateway talks first."""
    port = free_udp_port()
    th = run_emulator_thread(make_vehicle(), f"udpin:127.0.0.1:{port}")
    try:
        states = bus.queue("vehicle/state")
        procs.uwbf("px4-gateway", "--connect", router, "--mavlink", f"udpout:127.0.0.1:{port}", "--no-check-params",
                   stdout=open(os.devnull, "w"), stderr=open(tmp_path / "gw.log", "w"))
        st = wait_for(lambda: next((r.msg for r in states.drain() if r.msg.link_ok), None), 15, what="state over udpout")
        assert st.flight_mode == "AUTO.LOITER"
        assert th.emu.peer_heartbeats >= 1 and th.emu.gcs_seen
        # the requested rates took effect: LOCAL_POSITION_NED and ATTITUDE_QUATERNION at 50 Hz
        wait_for(lambda: abs(th.emu.intervals[32] - 0.02) < 1e-9 and abs(th.emu.intervals[31] - 0.02) < 1e-9, 5, what="rates set")
    finally:
        th.stop()
