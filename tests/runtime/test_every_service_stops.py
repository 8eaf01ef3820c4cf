"""Every service, started as its own process without hardware, stops on SIGTERM or SIGINT with status 0 in 2 s.

Each one runs its real body: the UWB driver retrying a port that does not exist, the gateway listening on a
UDP port nobody talks to, the bridge retrying a QTM that is not there, the world stepping paper-sim.
"""

import signal
import time

import pytest

from tests.conftest import free_port, wait_for


def _services(tmp_path):
    return {
        "follower": ["follower"],
        "sim-world": ["sim-world", "--scenario", "paper-sim"],
        "uwb-driver": ["uwb-driver", "--port", str(tmp_path / "no-such-tty")],
        "px4-gateway": ["px4-gateway", "--mavlink", f"udpin:127.0.0.1:{free_port()}"],
        "mocap-bridge": ["mocap-bridge", "--qtm", "127.0.0.1", "--qtm-port", str(free_port())],
        "viewer": ["viewer", "--save", str(tmp_path / "v.rrd")],
        "record": ["record", str(tmp_path / "r.mcap")],
    }


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("name", ["follower", "sim-world", "uwb-driver", "px4-gateway", "mocap-bridge", "viewer", "record"])
def test_service_stops_cleanly(procs, router, tmp_path, name, sig):
    argv = _services(tmp_path)[name] + ["--connect", router]
    p = procs.uwbf(*argv)
    # "started" is logged once the session is open and the body runs
    lines = []

    def started():
        if p.poll() is not None:
            raise AssertionError(f"{name} exited early with {p.returncode}: {p.stderr.read()}")
        line = p.stderr.readline()
        lines.append(line)
        return "started" in line

    wait_for(started, timeout_s=30, interval_s=0.0, what=f"{name} started")
    time.sleep(0.5)
    t0 = time.monotonic()
    p.send_signal(sig)
    rc = p.wait(10)
    elapsed = time.monotonic() - t0
    assert rc == 0, "".join(lines) + p.stderr.read()
    assert elapsed < 2.0, f"{name} took {elapsed:.2f} s to stop"
