"""The CLI and service life cycle over real processes and a real router: echo, pub, status, control, signals."""

import json
import signal
import subprocess
import time

import pytest

from tests.conftest import read_json_lines, uwbf_cmd, wait_for

DEMO = ["-m", "tests.runtime.demo_service"]


def _demo(procs, router, *extra):
    import sys

    return procs.start([sys.executable, *DEMO, "--connect", router, *extra])


def _status(router) -> dict:
    out = subprocess.run(uwbf_cmd("status", "--connect", router, "--json", "--window", "0.5"), capture_output=True, text=True, timeout=20)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_pub_appears_decoded_in_echo(procs, router):
    echo = procs.uwbf("echo", "uwbf/**", "--connect", router, "--count", "2")
    time.sleep(1.0)  # let the subscriber reach the router
    r = subprocess.run(uwbf_cmd("pub", "uwbf/uav1/vehicle/setpoint", '{"vx_m_s": 1.0, "vy_m_s": 0.0, "z_m": -2.0}', "--connect", router), capture_output=True, text=True, timeout=20)
    assert r.returncode == 0, r.stderr
    # delivery confirmed: what went where, and that a subscriber (the echo) was listening
    assert "published VehicleSetpoint on uwbf/uav1/vehicle/setpoint" in r.stderr and "a subscriber is listening" in r.stderr, r.stderr
    r = subprocess.run(uwbf_cmd("control", "land", "--no-wait", "--connect", router), capture_output=True, text=True, timeout=20)  # no follower: nothing would confirm
    assert r.returncode == 0, r.stderr
    out, err = echo.communicate(timeout=20)
    lines = read_json_lines(out)
    assert [l["key"] for l in lines] == ["uwbf/uav1/vehicle/setpoint", "uwbf/uav1/follower/control"]
    sp = lines[0]["sample"]
    assert sp["vx_m_s"] == 1.0 and sp["x_m"] is None and sp["yaw_rad"] is None
    assert sp["stamp"] > 1.7e9  # filled from the wall clock
    assert lines[1]["type"] == "FollowerControl" and lines[1]["sample"]["action"] == "land"


def test_pub_refuses_an_invalid_sample(router):
    r = subprocess.run(uwbf_cmd("pub", "uwbf/uav1/uwb/measurement", '{"block": -1}', "--connect", router), capture_output=True, text=True, timeout=20)
    assert r.returncode == 2 and "block" in r.stderr
    r = subprocess.run(uwbf_cmd("pub", "not/a/key", "{}", "--connect", router), capture_output=True, text=True, timeout=20)
    assert r.returncode == 2


def test_status_lists_live_services_and_drops_a_killed_one(procs, router):
    demo = _demo(procs, router)
    st = wait_for(lambda: (s := _status(router)) and "demo" in s["vehicles"].get("uav1", {}).get("services", []) and s, timeout_s=20, what="demo in status")
    assert any(k.endswith("/follower/status") for k in st["keys"])
    assert "uwbf/uav1/health/demo" in st["health"]
    demo.kill()
    demo.wait(5)
    t0 = time.monotonic()
    wait_for(lambda: "demo" not in _status(router)["vehicles"].get("uav1", {}).get("services", []), timeout_s=10, what="demo gone")
    # each status call itself listens 0.5 s; the token is gone right after the kill
    assert time.monotonic() - t0 < 4.0


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_a_service_with_status_0_within_2_s(procs, router, sig):
    demo = _demo(procs, router)
    wait_for(lambda: "demo" in _status(router)["vehicles"].get("uav1", {}).get("services", []), timeout_s=20, what="demo up")
    t0 = time.monotonic()
    demo.send_signal(sig)
    rc = demo.wait(5)
    assert rc == 0
    assert time.monotonic() - t0 < 2.0


def test_router_stops_on_sigterm(procs):
    from tests.conftest import free_port, wait_port

    port = free_port()
    p = procs.uwbf("router", "--listen", f"tcp/127.0.0.1:{port}")
    wait_port(port, 30)  # up (not still importing) before it is asked to stop
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(10) == 0 and time.monotonic() - t0 < 5.0


def test_second_instance_for_the_same_vehicle_refuses_to_start(procs, router):
    _demo(procs, router)
    wait_for(lambda: "demo" in _status(router)["vehicles"].get("uav1", {}).get("services", []), timeout_s=20, what="demo up")
    second = _demo(procs, router)
    rc = second.wait(15)
    err = second.stderr.read()
    assert rc != 0
    assert "already running" in err and "uav1" in err
    # another vehicle is fine
    other = _demo(procs, router, "--vehicle", "uav2")
    wait_for(lambda: "demo" in _status(router)["vehicles"].get("uav2", {}).get("services", []), timeout_s=20, what="uav2 demo up")
    assert other.poll() is None


def test_bad_setting_exits_2_naming_it(router):
    import sys

    r = subprocess.run([sys.executable, *DEMO, "--rate-hz", "often", "--connect", router], capture_output=True, text=True, timeout=20)
    assert r.returncode == 2 and "rate_hz" in r.stderr


def test_hz_reports_rates(procs, router):
    _demo(procs, router)
    r = subprocess.run(uwbf_cmd("hz", "uwbf/**", "--connect", router, "--json", "--count", "3", "--window", "0.7"), capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert 12 <= last["rates_hz"]["uwbf/uav1/follower/status"] <= 28  # the demo publishes at 20 Hz


def test_uwbf_help_lists_every_command():
    r = subprocess.run(uwbf_cmd("--help"), capture_output=True, text=True, timeout=20)
    for c in ("router", "follower", "sim-world", "uwb-driver", "px4-gateway", "mocap-bridge", "viewer", "echo", "status", "bench"):
        assert c in r.stdout
    r = subprocess.run(uwbf_cmd("no-such-command"), capture_output=True, text=True, timeout=20)
    assert r.returncode == 2


def test_a_service_started_before_its_router_waits_for_it(procs, endpoint):
    """Start order does not matter: the service retries until the router is up, and SIGTERM still stops it."""
    import sys

    from tests.conftest import wait_port

    demo = procs.start([sys.executable, *DEMO, "--connect", endpoint])
    time.sleep(1.5)
    assert demo.poll() is None, demo.stderr.read()
    procs.uwbf("router", "--listen", endpoint)
    wait_port(int(endpoint.rsplit(":", 1)[1]))
    wait_for(lambda: "demo" in _status(endpoint)["vehicles"].get("uav1", {}).get("services", []), timeout_s=20, what="demo connected")
    demo.send_signal(signal.SIGTERM)
    assert demo.wait(5) == 0


def test_a_service_stopped_while_waiting_for_its_router_exits_0(procs, endpoint):
    import sys

    demo = procs.start([sys.executable, *DEMO, "--connect", endpoint])
    time.sleep(1.0)
    t0 = time.monotonic()
    demo.send_signal(signal.SIGTERM)
    assert demo.wait(5) == 0 and time.monotonic() - t0 < 2.0
    assert "no Zenoh router reachable" in demo.stderr.read()
