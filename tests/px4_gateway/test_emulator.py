"""The MAVLink vehicle emulator over real UDP, checked with a plain pymavlink peer (no gateway)."""

from __future__ import annotations

import math
import struct
import time

import pytest

from services.px4_gateway.modes import decode_custom_mode
from services.px4_gateway.params import pack_int
from sim.devices.mavlink_vehicle import run_emulator_thread
from tests.px4_gateway.mavpeer import Peer, SetpointStream, make_vehicle

ML = __import__("pymavlink.mavutil", fromlist=["mavlink"]).mavlink


@pytest.fixture
def rig():
    peer = Peer()
    veh = make_vehicle()
    th = run_emulator_thread(veh, f"udpout:127.0.0.1:{peer.port}", home=(47.0, 8.0, 400.0))
    peer.wait(lambda m: m.get_type() == "HEARTBEAT", 30.0, "first heartbeat")  # the peer learns the vehicle's address
    yield peer, veh, th
    th.stop()
    peer.close()


# The emulator runs on its own thread at 1x of the wall clock, and a loaded machine slows that thread down (it
# re-anchors rather than catching up in a burst). Windows and waits are therefore measured on the emulator's
# own clock (th.t), and waits on conditions get generous wall-clock timeouts: under load a fixed wall-time
# window held fewer messages than PX4 sends in that time (a 1 Hz HEARTBEAT was seen missing from 1.2 s).
def vehicle_time(th) -> float:
    with th.lock:
        return th.t


def drain(peer) -> list:
    """What is in the peer's socket now (non-blocking)."""
    out = []
    while (m := peer.conn.recv_match(blocking=False)) is not None:
        if m.get_type() != "BAD_DATA":
            out.append(m)
    peer.log.extend(out)
    return out


def pump_vehicle_s(peer, th, seconds: float, timeout_s: float = 60.0) -> list:
    """Everything the emulator sent while its clock advanced by ``seconds``."""
    t_end = vehicle_time(th) + seconds
    deadline = time.monotonic() + timeout_s
    out = []
    while vehicle_time(th) < t_end:
        assert time.monotonic() < deadline, f"the emulator's clock did not advance {seconds} s in {timeout_s} s"
        out.extend(peer.pump(0.02))
    return out + drain(peer)  # sent up to t_end (under the emulator's lock): already in the socket


def acks(peer, th, command: int, timeout_s: float = 30.0, settle_s: float = 0.2) -> list[int]:
    """The results of every COMMAND_ACK for ``command`` until none came for ``settle_s`` of the emulator's time."""
    first = peer.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, f"ack of {command}")
    return [first.result] + [m.result for m in pump_vehicle_s(peer, th, settle_s) if m.get_type() == "COMMAND_ACK" and m.command == command]


def test_heartbeat_and_default_streams(rig):
    peer, veh, th = rig
    msgs = pump_vehicle_s(peer, th, 1.2)
    kinds = {}
    for m in msgs:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    hb = next(m for m in msgs if m.get_type() == "HEARTBEAT")
    assert (hb.autopilot, hb.type) == (12, 2)
    assert decode_custom_mode(hb.custom_mode) == "AUTO.LOITER" and hb.base_mode & 128 == 0
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    # PX4's default rates on the API link (loose bounds: a shared machine)
    assert kinds["ATTITUDE"] >= 60 and kinds["LOCAL_POSITION_NED"] >= 20 and kinds["ODOMETRY"] >= 20
    assert kinds["ATTITUDE_QUATERNION"] >= 30 and kinds["GLOBAL_POSITION_INT"] >= 30
    assert 3 <= kinds["EXTENDED_SYS_STATE"] <= 9 and 3 <= kinds["SYS_STATUS"] <= 9
    ext = next(m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert ext.landed_state == 1  # on ground
    gpi = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
    assert gpi.lat == pytest.approx(47.0e7, abs=2) and gpi.lon == pytest.approx(8.0e7, abs=2)
    assert gpi.alt == pytest.approx(400_000, abs=5) and abs(gpi.relative_alt) < 5
    home = next(m for m in msgs if m.get_type() == "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (470000000, 80000000, 400000)
    sysst = next(m for m in msgs if m.get_type() == "SYS_STATUS")
    assert sysst.battery_remaining == 100 and sysst.voltage_battery > 10000


def test_statustext_only_after_gcs_heartbeat_and_arm_denied(rig):
    peer, veh, th = rig
    pump_vehicle_s(peer, th, 0.3)
    peer.command(ML.MAV_CMD_DO_SET_MODE, 1, 6)  # OFFBOARD, disarmed, no stream: ACK 0 twice
    assert acks(peer, th, ML.MAV_CMD_DO_SET_MODE) == [0, 0]
    peer.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert acks(peer, th, ML.MAV_CMD_COMPONENT_ARM_DISARM) == [1]
    assert not [m for m in peer.log if m.get_type() == "STATUSTEXT"]  # no GCS heartbeat yet: no texts
    peer.gcs_heartbeat()
    peer.pump(0.1)
    peer.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert acks(peer, th, ML.MAV_CMD_COMPONENT_ARM_DISARM, settle_s=0.3) == [1]
    texts = [m for m in peer.log if m.get_type() == "STATUSTEXT"]
    # the 51-character reason arrives in two chunks with one id, as PX4 sends it
    assert [t.text for t in texts[:2]] == ["Arming denied: Resolve system health failures firs", "t"]
    assert texts[0].severity == 2 and texts[0].id == texts[1].id != 0 and [t.chunk_seq for t in texts[:2]] == [0, 1]


def test_offboard_arm_with_stream_and_double_ack_when_stream_lost(rig):
    peer, veh, th = rig
    peer.gcs_heartbeat()
    stream = SetpointStream(peer)
    pump_vehicle_s(peer, th, 1.5)
    peer.command(ML.MAV_CMD_DO_SET_MODE, 1, 6)
    assert acks(peer, th, ML.MAV_CMD_DO_SET_MODE)[-1] == 0
    peer.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert acks(peer, th, ML.MAV_CMD_COMPONENT_ARM_DISARM) == [0]
    hb = peer.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128, 20.0, "armed heartbeat")
    assert decode_custom_mode(hb.custom_mode) == "OFFBOARD"
    assert any(m.get_type() == "STATUSTEXT" and m.text == "Armed by external command" for m in peer.log)
    assert th.emu.setpoint_log[-1][1] == 0x9E3
    stream.stop()
    # stream stopped: PX4's offboard-loss failsafe (the recommended COM_OBL_RC_ACT 4, the simulated vehicle's
    # default -> AUTO.LAND) about 1 s later, on the vehicle's clock: from its last setpoint to the text
    txt = peer.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Failsafe activated", 60.0, "failsafe text")
    t_text = vehicle_time(th)
    with th.lock:
        t_last_sp = th.emu.setpoint_log[-1][0]
    assert 1.0 <= t_text - t_last_sp <= 2.0  # COM_OF_LOSS_T 1.0 s + 0.05 s latency (+ this thread's reading delay)
    hb = peer.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == "AUTO.LAND", 10.0, "AUTO.LAND")
    assert hb.system_status == 5 and txt.severity == 2
    peer.command(ML.MAV_CMD_DO_SET_MODE, 1, 6)  # armed, stream off: ACK 0 then ACK 1
    assert acks(peer, th, ML.MAV_CMD_DO_SET_MODE) == [0, 1]


def test_parameter_protocol_byte_packed(rig):
    peer, veh, th = rig
    peer.mav.param_request_list_send(1, 1)
    got = {}
    end_count = None

    def listed(m) -> bool:
        nonlocal end_count
        if m.get_type() == "PARAM_VALUE":
            got[m.param_id] = m
            end_count = m.param_count
        return end_count is not None and len(got) >= end_count

    peer.wait(listed, 30.0, "the whole parameter list")
    for m in pump_vehicle_s(peer, th, 0.3):  # and nothing more
        listed(m)
    assert end_count == len(veh.params) + len(th.emu.extra_params) == len(got)
    assert got["MIS_TAKEOFF_ALT"].param_type == 9
    assert sorted(m.param_index for m in got.values()) == list(range(end_count))
    m = got["COM_OBL_RC_ACT"]
    assert m.param_type == 6 and struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 4  # the recommended Land
    assert got["COM_OF_LOSS_T"].param_type == 9 and got["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert struct.unpack("<i", struct.pack("<f", got["EKF2_EV_CTRL"].param_value))[0] == 15
    peer.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", pack_int(0), 6)  # back to PX4's own default
    m = peer.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT", 20.0)
    assert m.param_value == pack_int(0) and m.param_type == 6
    with th.lock:
        assert veh.params["COM_OBL_RC_ACT"] == 0 and isinstance(veh.params["COM_OBL_RC_ACT"], int)
    peer.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, 9)
    peer.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T" and m.param_value == 0.5, 20.0)
    peer.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    assert not [m for m in pump_vehicle_s(peer, th, 0.3) if m.get_type() == "PARAM_VALUE" and m.param_id == "NO_SUCH_PARAM"]


def test_message_interval_request_message_and_version(rig):
    peer, veh, th = rig
    peer.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100_000)  # LOCAL_POSITION_NED at 10 Hz
    assert acks(peer, th, ML.MAV_CMD_SET_MESSAGE_INTERVAL) == [0]
    peer.command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)  # ATTITUDE off
    assert acks(peer, th, ML.MAV_CMD_SET_MESSAGE_INTERVAL) == [0]
    msgs = pump_vehicle_s(peer, th, 1.0)
    n_lpn = sum(1 for m in msgs if m.get_type() == "LOCAL_POSITION_NED")
    assert 7 <= n_lpn <= 13
    assert sum(1 for m in msgs if m.get_type() == "ATTITUDE") <= 2
    peer.command(ML.MAV_CMD_REQUEST_MESSAGE, 148)
    av = peer.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 20.0)
    assert av.capabilities & ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert av.flight_sw_version >> 24 == 1
    peer.command(ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    peer.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 20.0)
    peer.command(31000)  # a command PX4 does not know: still acked, unsupported
    assert acks(peer, th, 31000) == [3]


def test_takeoff_and_land_commands(rig):
    """NAV_TAKEOFF refused while disarmed; armed it shows AUTO.TAKEOFF and climbs; NAV_LAND -> AUTO.LAND.
    (The whole flight to touchdown and disarm is the MAVSDK test's.)"""
    peer, veh, th = rig
    peer.command(ML.MAV_CMD_NAV_TAKEOFF)
    assert acks(peer, th, ML.MAV_CMD_NAV_TAKEOFF) == [1]
    peer.command(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # Hold with a global position: armable
    assert acks(peer, th, ML.MAV_CMD_COMPONENT_ARM_DISARM) == [0]
    peer.command(ML.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 400.0 + 1.0)  # AMSL: 1 m above home
    assert acks(peer, th, ML.MAV_CMD_NAV_TAKEOFF) == [0]
    hb = peer.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == "AUTO.TAKEOFF", 20.0, "AUTO.TAKEOFF")
    assert hb.base_mode & 128
    peer.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == 2, 20.0, "in air")
    peer.command(ML.MAV_CMD_NAV_LAND, *([math.nan] * 7))
    assert acks(peer, th, ML.MAV_CMD_NAV_LAND) == [0]
    peer.wait(lambda m: m.get_type() == "HEARTBEAT" and decode_custom_mode(m.custom_mode) == "AUTO.LAND", 20.0, "AUTO.LAND")


def test_standalone_runner_process(procs):
    """`python -m sim.devices.mavlink_vehicle` for manual use: parameters from flags, SIGTERM ends it cleanly."""
    import os
    import signal
    import sys

    peer = Peer()
    try:
        p = procs.start([sys.executable, "-m", "sim.devices.mavlink_vehicle", "--connect", f"udpout:127.0.0.1:{peer.port}",
                         "--scenario", "paper-sim-gps", "--param", "COM_OBL_RC_ACT=0", "--param", "COM_OF_LOSS_T=0.5"])
        peer.wait(lambda m: m.get_type() == "HEARTBEAT" and m.autopilot == 12, 90, "heartbeat from the runner")  # a process start under load
        peer.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
        m = peer.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT", 20)
        assert m.param_value == pack_int(0) and m.param_type == 6
        peer.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        m = peer.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T", 20)
        assert m.param_value == pytest.approx(0.5) and m.param_type == 9
        os.killpg(p.pid, signal.SIGTERM)
        assert p.wait(30) == 0
        assert "estimate gps, seed 1" in p.stderr.read()  # the scenario's vehicle and seed
        bad = procs.start([sys.executable, "-m", "sim.devices.mavlink_vehicle", "--scenario", "no-such-scenario"])
        assert bad.wait(30) == 2
        err = bad.stderr.read()
        assert err.startswith("--scenario:") and "Traceback" not in err
    finally:
        peer.close()


# ---------------------------------------------------------------- the estimate at device level
def _device_level_errors(scenario: str, seconds: float = 30.0):
    """The world of a scenario feeding the emulator as `uwbf sim-world --devices` does (the emulator on the world's
    vehicle model), stepped unpaced; returns per LOCAL_POSITION_NED received: (t, reported - truth) and the
    world's own vehicle/state error at the nearest sample (what the bus-level simulation would publish)."""
    from sim.devices.mavlink_vehicle import MavlinkVehicleEmulator
    from sim.evaluate import resolve
    from sim.world import World

    peer = Peer()
    world = World(resolve(scenario), 3)
    emu = MavlinkVehicleEmulator(world.vehicle, connect=f"udpout:127.0.0.1:{peer.port}")
    truth: dict[int, tuple[float, float, float]] = {}
    bus_err: dict[int, tuple[float, float, float]] = {}
    got = []
    try:
        emu.service(0.0, events=[])
        for _ in range(int(round(seconds / world.dt_s))):
            out = world.step()
            emu.service(out.t, events=out.events)
            k = int(round(out.t * 100))
            truth[k] = world.vehicle.position_xyz
            if out.state is not None:
                s, tv = out.state, out.truth_vehicle
                bus_err[k] = (s.x_m - tv.x_m, s.y_m - tv.y_m, s.z_m - tv.z_m)
            if world.n % 5 == 0:
                while (m := peer.conn.recv_match(type="LOCAL_POSITION_NED", blocking=False)) is not None:
                    got.append(m)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            m = peer.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
            if m is not None:
                got.append(m)
    finally:
        emu.close()
        peer.close()
    rows = []
    for m in got:
        k = int(round(m.time_boot_ms / 10.0))
        if k not in truth:
            continue
        tx, ty, tz = truth[k]
        kb = min((k, k - 1, k + 1), key=lambda j: (j not in bus_err, abs(j - k)))
        rows.append((k / 100.0, (m.x - tx, m.y - ty, m.z - tz), bus_err.get(kb)))
    return rows


def test_device_level_estimate_drifts_as_the_model_says():
    """`uwbf sim --devices` with a gps-grade scenario (paper-sim-gps): the emulator reports PX4's estimate from
    the same estimate model as the bus-level vehicle, a slow walk of decimetres away from the truth (mm jitter),
    sample by sample what vehicle/state says at bus level; with the mocap grade (paper-sim) millimetres."""
    import numpy as np

    gps = _device_level_errors("paper-sim-gps", seconds=20.0)
    assert len(gps) > 400  # ~30 Hz for 20 s
    e = np.array([r[1] for r in gps])
    rms = np.sqrt((e ** 2).mean(axis=0))
    assert 0.05 < float(np.linalg.norm(rms)) < 1.5 and float(rms[2]) > 0.03  # the walk (model: 0.15 / 0.23 / 0.3 m std)
    assert float(np.abs(np.diff(e, axis=0)).max()) < 0.05  # a random walk, not white noise
    # the device-level error is the bus-level one (same model, same bias; only the mm jitter differs)
    diffs = [max(abs(a - b) for a, b in zip(r[1], r[2])) for r in gps if r[2] is not None]
    assert len(diffs) > 400 and max(diffs) < 0.02
    mocap = _device_level_errors("paper-sim", seconds=10.0)
    em = np.array([r[1] for r in mocap])
    assert len(mocap) > 200 and float(np.abs(em).max()) < 0.01
