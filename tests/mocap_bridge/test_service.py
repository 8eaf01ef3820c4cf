"""`uwbf mocap-bridge` as a process: the real qtm-rt client against the fake QTM server, real Zenoh."""

from __future__ import annotations

import math
import time

import pytest

from sim.devices.qtm_server import FakeQtmServer
from tests.conftest import free_port, uwbf_cmd, wait_for


def yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def latest_where(queue, pred, timeout_s=15.0, what="a sample"):
    """Drains ``queue`` until a message satisfying ``pred`` arrives; returns it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec = queue.get(timeout=0.2)
        if rec is not None and pred(rec.msg):
            return rec.msg
    raise AssertionError(f"timed out waiting for {what}")


def start_bridge(procs, router, port, *extra):
    return procs.uwbf("mocap-bridge", "--connect", router, "--qtm", "127.0.0.1", "--qtm-port", str(port),
                      "--reconnect-min-s", "0.2", "--reconnect-max-s", "0.5", *extra)


@pytest.mark.parametrize("lab_frame", ["zup", "zdown"])
def test_bridge_publishes_vision_and_truth(procs, router, bus, lab_frame):
    # the lab's origin is away from the drone's start: the bridge re-originates at the drone's first pose
    with FakeQtmServer(bodies=["drone", "target"], lab_frame=lab_frame, origin_lab_m=(3.0, -2.0, 0.1)) as srv:
        srv.update("drone", (0.0, 0.0, 0.0), yaw_quat(math.radians(60)))
        srv.update("target", (1.2, 0.5, -0.45), yaw_quat(math.radians(-120)))
        vehicle = bus.queue("truth/vehicle")
        target = bus.queue("truth/target")
        vision = bus.queue("vehicle/vision")
        start_bridge(procs, router, srv.port, "--lab-frame", lab_frame)
        v = latest_where(vehicle, lambda m: True, what="truth/vehicle")
        assert (v.x_m, v.y_m, v.z_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-4)
        assert math.degrees(v.yaw_rad) == pytest.approx(60.0, abs=1e-3)
        assert v.body == "drone"
        t = latest_where(target, lambda m: True, what="truth/target")
        assert (t.x_m, t.y_m, t.z_m) == pytest.approx((1.2, 0.5, -0.45), abs=1e-4)
        assert math.degrees(t.yaw_rad) == pytest.approx(-120.0, abs=1e-3)
        vis = latest_where(vision, lambda m: True, what="vehicle/vision")
        assert vis.q == pytest.approx(yaw_quat(math.radians(60)), abs=1e-5)
        # the drone moves: samples follow in world NED, relative to its first pose
        srv.update("drone", (0.8, -0.3, -1.0), yaw_quat(math.radians(-30)))
        v = latest_where(vehicle, lambda m: abs(m.x_m - 0.8) < 1e-3, what="the moved drone")
        assert (v.y_m, v.z_m) == pytest.approx((-0.3, -1.0), abs=1e-4)
        assert math.degrees(v.yaw_rad) == pytest.approx(-30.0, abs=1e-3)
        vis = latest_where(vision, lambda m: abs(m.x_m - 0.8) < 1e-3, what="the moved drone's vision")
        assert (vis.y_m, vis.z_m) == pytest.approx((-0.3, -1.0), abs=1e-4)
        # vision is rate-limited (50 Hz) below the mocap rate (100 Hz)
        vehicle.drain(), vision.drain()
        time.sleep(1.0)
        n_truth, n_vis = len(vehicle.drain()), len(vision.drain())
        assert n_truth > 20
        assert n_vis <= 0.65 * n_truth


def test_untracked_body_stops_its_samples(procs, router, bus):
    with FakeQtmServer(bodies=["drone", "target"], lab_frame="zup") as srv:
        srv.update("drone", (0.0, 0.0, 0.0), yaw_quat(0.0))
        srv.update("target", (2.0, 0.0, -0.4), yaw_quat(0.0))
        vehicle = bus.queue("truth/vehicle")
        target = bus.queue("truth/target")
        start_bridge(procs, router, srv.port)
        latest_where(target, lambda m: True, what="truth/target")
        srv.untrack("target")
        time.sleep(0.3)
        target.drain(), vehicle.drain()
        time.sleep(0.5)
        assert len(target.drain()) == 0  # untracked: no sample, never a wrong one
        assert len(vehicle.drain()) > 10  # the drone still is
        srv.update("target", (2.5, 0.1, -0.4), yaw_quat(0.0))
        t = latest_where(target, lambda m: True, what="truth/target again")
        assert (t.x_m, t.y_m) == pytest.approx((2.5, 0.1), abs=1e-4)


def test_bridge_reconnects_when_qtm_comes_back(procs, router, bus):
    port = free_port()
    vehicle = bus.queue("truth/vehicle")
    # the bridge starts first: QTM is not there yet
    start_bridge(procs, router, port, "--lab-frame", "zdown")
    time.sleep(1.0)
    srv = FakeQtmServer(port=port, bodies=["drone"], lab_frame="zdown").start()
    try:
        srv.update("drone", (1.0, 1.0, -0.2), yaw_quat(0.0))
        v = latest_where(vehicle, lambda m: True, what="the first sample")
        assert (v.x_m, v.y_m, v.z_m) == pytest.approx((0.0, 0.0, 0.0), abs=1e-4)  # first pose is the origin
        # QTM drops the connection: the bridge comes back by itself, keeping its origin
        srv.drop_clients()
        srv.update("drone", (1.5, 1.0, -0.2), yaw_quat(0.0))
        v = latest_where(vehicle, lambda m: abs(m.x_m - 0.5) < 1e-3, what="a sample after the drop")
        assert srv.connections >= 2
        # QTM goes away completely and comes back on the same port
        srv.close()
        time.sleep(0.8)
        vehicle.drain()
        srv = FakeQtmServer(port=port, bodies=["drone"], lab_frame="zdown").start()
        srv.update("drone", (2.0, 1.0, -0.2), yaw_quat(0.0))
        v = latest_where(vehicle, lambda m: abs(m.x_m - 1.0) < 1e-3, what="a sample after the restart")
        assert v.y_m == pytest.approx(0.0, abs=1e-4)
    finally:
        srv.close()


def test_bad_setting_exits_2_naming_it(procs):
    p = procs.start(uwbf_cmd("mocap-bridge", "--lab-frame", "yup"))
    _, err = p.communicate(timeout=30)
    assert p.returncode == 2
    assert "lab_frame" in err
    p = procs.start(uwbf_cmd("mocap-bridge", "--qtm-port", "70000"))
    _, err = p.communicate(timeout=30)
    assert p.returncode == 2 and "qtm_port" in err


def test_silent_qtm_and_missing_body_do_not_hang_the_bridge(procs, router, bus):
    """A QTM that accepts but never answers, then one without the drone body: no sample, retries, clean stop."""
    import signal
    import socket

    vehicle = bus.queue("truth/vehicle")
    with socket.socket() as mute:
        mute.bind(("127.0.0.1", 0))
        mute.listen(4)
        p = start_bridge(procs, router, mute.getsockname()[1], "--connect-timeout-s", "0.5")
        time.sleep(2.5)
        assert p.poll() is None  # still alive, retrying
    with FakeQtmServer(bodies=["box"], lab_frame="zup") as srv:
        p2 = start_bridge(procs, router, srv.port, "--vehicle", "uav2")
        wait_for(lambda: srv.connections >= 2, timeout_s=15, what="the bridge retrying a QTM without its body")
        assert len(vehicle.drain()) == 0
        for proc in (p, p2):
            proc.send_signal(signal.SIGTERM)
        errs = []
        for proc in (p, p2):
            _, err = proc.communicate(timeout=15)
            assert proc.returncode == 0, err
            errs.append(err)
        assert "no 6D body 'drone'" in errs[1]  # says why it gets nothing
