"""`uwbf sim --devices`: the world at 1x feeds the Qorvo pty, the MAVLink vehicle and the fake QTM server; the
real uwb-driver, px4-gateway and mocap-bridge publish; the follower follows, and the run agrees with the
bus-level run (and the lockstep evaluation) of the same scenario and seed. Shortened to 36 s (take-off, the
standstill and the first 8 s of the walk, with its range peak) to keep the wall time bounded: the device
level runs at 1x."""

from __future__ import annotations

import json

from sim.evaluate import run_scenario

DURATION_S = 36.0


def _bus_level(procs, out):
    p = procs.uwbf("sim", "--scenario", "paper-sim", "--speed", "5", "--seed", "1", "--duration", str(DURATION_S), "--viewer", "none",
                   "--out", str(out), "--json", "--quiet", "--no-figures")
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())["runs"][0]


def test_device_chain_follows_and_agrees_with_the_bus_level_run(procs, tmp_path):
    bus = _bus_level(procs, tmp_path / "bus")
    out = tmp_path / "run"
    p = procs.uwbf("sim", "--scenario", "paper-sim", "--devices", "--seed", "1", "--duration", str(DURATION_S), "--viewer", "none",
                   "--out", str(out), "--json", "--quiet", "--no-figures")
    stdout, stderr = p.communicate(timeout=150)
    assert p.returncode == 0, stderr[-3000:]
    run = json.loads(stdout.strip().splitlines()[-1])
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["children"]) == {"router", "sim-world", "uwb-driver", "px4-gateway", "mocap-bridge", "follower"}
    assert run["completed"]
    m = doc["runs"][0]
    assert m["uwb_samples"] > 0.8 * DURATION_S * 10  # the driver published the pty's reports
    ref = run_scenario("paper-sim", 1, duration_s=DURATION_S).metrics
    assert run["mode_sequence"] == bus["mode_sequence"] == ref["mode_sequence"] == ["idle", "arming", "takeoff", "follow"]
    for other in (bus, ref):
        assert abs(m["range_err_rms_m"] - other["range_err_rms_m"]) <= 0.20 * other["range_err_rms_m"], (m, other)
        assert abs(m["loc_err_rms_m"] - other["loc_err_rms_m"]) <= 0.03, (m, other)
    assert m["hover_events"] == 0 and m["land_events"] == 0
    # on the scenario's timeline (wall stamps shifted): following began after the take-off, as in the lockstep run
    assert abs(m["follow_start_s"] - ref["follow_start_s"]) < 3.0
    # it really followed: the target walked ~11 m from x = 2.3 m, and the drone kept about 1.5 m behind
    assert m["min_separation_m"] > 0.7 and m["range_err_max_m"] < 1.6
