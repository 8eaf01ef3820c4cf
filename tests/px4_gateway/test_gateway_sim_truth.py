"""`px4-gateway --sim-truth`: the simulator's ground truth (HIL_STATE_QUATERNION, asked for with
SET_MESSAGE_INTERVAL) published on vehicle/sim_truth in the estimate's local NED frame (about GPS_GLOBAL_ORIGIN).

Over real UDP against the MAVLink emulator (its own, independent PX4-projection code in sim/devices/px4_wire.py)
and real Zenoh; opt-in: without the setting the gateway asks for nothing and publishes nothing."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

from services.px4_gateway.sim_truth import GlobalOrigin, SimTruthAssembler, project_ned, truth_from_hil_state
from sim.devices import px4_wire as W
from sim.devices.mavlink_vehicle import DEFAULT_HOME
from tests.conftest import wait_for
from tests.px4_gateway.mavpeer import make_vehicle
from tests.px4_gateway.rig import health

ML = __import__("pymavlink.mavutil", fromlist=["mavlink"]).mavlink
HIL = ML.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def test_projection_agrees_with_the_emulators_inverse_and_with_px4s_radius():
    o = GlobalOrigin(*DEFAULT_HOME)
    for x, y, z in ((0.0, 0.0, 0.0), (12.0, -7.0, -2.0), (-250.0, 480.0, 3.5), (1500.0, 1500.0, -40.0)):
        lat, lon, alt = W.reproject(DEFAULT_HOME, x, y, z)
        back = project_ned(o, lat, lon, alt)
        assert back == pytest.approx((x, y, z), abs=1e-6)
    # 1e-5 deg of latitude is 1.112 m on PX4's 6371 km sphere (it would be 1.113 m on WGS-84's equatorial radius)
    x, y, _ = project_ned(o, DEFAULT_HOME[0] + 1e-5, DEFAULT_HOME[1], DEFAULT_HOME[2])
    assert x == pytest.approx(math.radians(1e-5) * 6_371_000.0, abs=1e-6) and abs(y) < 1e-9


def _hil(lat_deg, lon_deg, alt_m, q=(1.0, 0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)):
    return SimpleNamespace(get_type=lambda: "HIL_STATE_QUATERNION", lat=round(lat_deg * 1e7), lon=round(lon_deg * 1e7),
                           alt=round(alt_m * 1000), attitude_quaternion=list(q), vx=round(v[0] * 100), vy=round(v[1] * 100), vz=round(v[2] * 100))


def test_assembler_waits_for_the_origin_and_converts_units():
    a = SimTruthAssembler()
    lat, lon, alt = W.reproject(DEFAULT_HOME, 3.0, 4.0, -2.0)
    assert a.on_message(_hil(lat, lon, alt), 1.0) is None and a.without_origin == 1  # no origin yet: nothing
    org = SimpleNamespace(get_type=lambda: "GPS_GLOBAL_ORIGIN", latitude=round(DEFAULT_HOME[0] * 1e7),
                          longitude=round(DEFAULT_HOME[1] * 1e7), altitude=round(DEFAULT_HOME[2] * 1000))
    a.on_message(org, 1.1)
    half = math.sqrt(0.5)
    tp = a.on_message(_hil(lat, lon, alt, q=(half, 0.0, 0.0, half), v=(1.5, -0.25, 0.1)), 1.2)
    assert (tp.x_m, tp.y_m, tp.z_m) == pytest.approx((3.0, 4.0, -2.0), abs=0.012)  # degE7 is 1.1 cm
    assert tp.yaw_rad == pytest.approx(math.pi / 2) and (tp.vx_m_s, tp.vy_m_s, tp.vz_m_s) == pytest.approx((1.5, -0.25, 0.1))
    assert tp.stamp == 1.2 and tp.body == "px4-groundtruth"
    # PX4 sends zeros before SIH has a global position; a zero quaternion is not an attitude
    assert truth_from_hil_state(_hil(0.0, 0.0, 0.0), a.origin, 1.3) is None
    assert truth_from_hil_state(_hil(lat, lon, alt, q=(0.0, 0.0, 0.0, 0.0)), a.origin, 1.3) is None


def test_gateway_asks_for_the_truth_only_when_told(rig_factory, bus):
    """Off by default (a real vehicle has no ground truth): no interval request for HIL_STATE_QUATERNION, no sample."""
    got = bus.queue("vehicle/sim_truth")
    rig = rig_factory()
    rig.wait_state(lambda s: s.link_ok, 15, "first state")
    wait_for(lambda: any(c == ML.MAV_CMD_SET_MESSAGE_INTERVAL for _, c, _ in rig.emu.emu.commands), 5, what="the usual interval requests")
    time.sleep(0.5)  # the requests go out together at connect
    assert rig.emu.emu.intervals[HIL] == 0.0 and rig.emu.emu.received.get("HIL_STATE_QUATERNION", 0) == 0
    assert len(got.drain()) == 0


def test_gateway_publishes_the_true_pose_in_the_estimates_frame(rig_factory, bus, zsession):
    # the vehicle stands 12 m north, 7 m west of the origin (the projection is exercised), and its estimate reads
    # 0.5 m high (a GPS-grade estimate with a fixed offset and a small walk): the truth must be the model's, not the estimate
    vehicle = make_vehicle(initial_position_ned_m=(12.0, -7.0, 0.0), initial_yaw_rad=1.0, estimate="gps",
                           gps_offset_ned_m=(0.0, 0.0, -0.5), gps_position_sigma_m=(0.02, 0.02, 0.02))
    got = bus.queue("vehicle/sim_truth", maxlen=10_000)
    rig = rig_factory("--sim-truth", vehicle=vehicle)
    rig.wait_state(lambda s: s.link_ok, 15, "first state")
    samples: list = []

    def enough():
        samples.extend(r.msg for r in got.drain())
        return len(samples) >= 60
    wait_for(enough, 15, what="60 sim_truth samples")
    assert rig.emu.emu.intervals[HIL] == pytest.approx(0.02)  # asked at the state rate (50 Hz) ...
    t0, n0 = time.monotonic(), len(samples)
    wait_for(lambda: enough() and time.monotonic() - t0 >= 1.0, 5, what="a second of samples")
    rate = (len(samples) - n0) / (time.monotonic() - t0)
    assert 35 <= rate <= 65, rate  # ... and it comes at it
    with rig.emu.lock:
        tr = vehicle.truth(0.0)
    last = samples[-1]
    assert (last.x_m, last.y_m, last.z_m) == pytest.approx((tr.x_m, tr.y_m, tr.z_m), abs=0.015)
    assert last.yaw_rad == pytest.approx(1.0, abs=1e-3) and last.body == "px4-groundtruth"
    st = rig.state()
    assert st.z_m - last.z_m == pytest.approx(-0.5, abs=0.1)  # the estimate is not the truth (it reads 0.5 m high)
    h = wait_for(lambda: (x := health(zsession)) and x.get("sim_truth") and x, 5, what="health with sim_truth")
    assert h["sim_truth"]["origin"] == pytest.approx(list(DEFAULT_HOME), abs=1e-6) and h["sim_truth"]["published"] >= 60
