"""`uwbf sim --px4 URL`: an external PX4 behind our px4-gateway, the world in external-vehicle mode.

PX4 itself cannot be built in CI, so our MAVLink emulator (python -m sim.devices.mavlink_vehicle, the simulated
PX4 on real UDP) stands in for it: the gateway, the follower and the world run as real processes on a real
Zenoh router. Shortened to 36 s (take-off, the standstill and the first 8 s of the walk): it runs at 1x.
The manual check against a real PX4 SITL is in docs/px4-sitl.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest

from services.runtime.ports import free_udp_port

DURATION_S = 36.0


def _emulator(procs, port: int, scenario: str = "paper-sim-px4"):
    # the vehicle of paper-sim-px4: PX4 SITL's estimate error (its height off by ~0.45 m for the session), so the
    # truth the emulator sends (HIL_STATE_QUATERNION, as SIH does) is not the estimate (vehicle/state)
    return procs.start([sys.executable, "-m", "sim.devices.mavlink_vehicle", "--connect", f"udpout:127.0.0.1:{port}",
                        "--scenario", scenario, "--seed", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_px4_run_against_the_emulator_follows_to_the_end_and_lands(procs, tmp_path):
    port = free_udp_port()
    emu = _emulator(procs, port)
    out = tmp_path / "run"
    p = procs.uwbf("sim", "--scenario", "paper-sim", "--px4", f"udpin:127.0.0.1:{port}", "--duration", str(DURATION_S),
                   "--viewer", "none", "--out", str(out), "--json", "--quiet")
    stdout, stderr = p.communicate(timeout=240)
    assert p.returncode == 0, stderr[-3000:]
    assert emu.poll() is None  # the stand-in PX4 was not disturbed
    run = json.loads(stdout.strip().splitlines()[-1])
    doc = json.loads((out / "metrics.json").read_text())
    # the run folder is complete: the same as every other launcher's
    assert set(doc["children"]) == {"router", "sim-world", "px4-gateway", "follower"}
    for name in ("metrics.json", "report.md", "scenario.toml", "logs/sim-world.log", "logs/px4-gateway.log", "logs/follower.log"):
        assert (out / name).is_file(), name
    assert list(out.glob("*.png")), "no figures"
    assert run["completed"] and abs(run["sim_end_s"] - DURATION_S) < 0.5
    m = doc["runs"][0]
    # the follow reaches its end: take-off, then following to the scenario's end, no hover, no landing
    assert m["mode_sequence"] == ["idle", "arming", "takeoff", "follow"]
    assert m["hover_events"] == 0 and m["land_events"] == 0
    assert m["follow_start_s"] < 25.0  # px4-sitl: the take-off may stall (10 s, as half of PX4 SITL's did)
    assert m["time_in_mode_s"]["follow"] > DURATION_S - 27.0
    # the world synthesised the UWB from the gateway's state (10 Hz, on the scenario's timeline)
    assert m["uwb_samples"] > 0.8 * DURATION_S * 10
    # it really followed the walking target, about 1.5 m behind
    assert m["min_separation_m"] > 0.7 and m["range_err_max_m"] < 1.6
    assert m["loc_err_rms_m"] < 0.6  # against the truth: the estimate's own error enters the target estimate
    # the UWB and truth/vehicle came from the vehicle's TRUE pose (the gateway's --sim-truth, on by default), so
    # the metrics are against the truth: the estimate's error shows (it is not the truth)
    px4 = doc["px4"]
    assert px4["truth_frame"] == "sim_truth" and px4["sim_truth_asked"]
    assert px4["uwb_blocks_from_truth"] > 0.8 * DURATION_S * 10 and px4["uwb_blocks_from_estimate"] <= 5
    assert px4["sim_truth_samples"] > 0.8 * DURATION_S * 50
    err = px4["estimate_error_live"]
    assert err["height_rms_m"] > 0.15, err  # px4-sitl: 0.45 m off for the session (the mocap estimate: mm)
    # and the vehicle was landed and disarmed before the processes stopped (safety first)
    assert doc["px4"]["link"] == f"udpin:127.0.0.1:{port}"
    assert doc["px4"]["end"] == "disarmed"
    world_log = (out / "logs" / "sim-world.log").read_text()
    assert "external vehicle" in world_log and "Traceback" not in world_log


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--px4", "bogus"], "--px4"),
        (["--px4", "udpin:0.0.0.0:99999"], "port"),
        (["--px4-ulog", "x.ulg"], "need --px4"),
        (["--px4-no-sim-truth"], "need --px4"),
        (["--px4", "udpin:0.0.0.0:14540", "--devices"], "--devices"),
        (["--px4", "udpin:0.0.0.0:14540", "--px4-ulog", "/nonexistent/log.ulg"], "no such file"),
    ],
)
def test_bad_px4_flags_are_one_line_and_exit_2(procs, tmp_path, extra, needle):
    p = procs.uwbf("sim", "--scenario", "paper-sim", "--out", str(tmp_path / "r"), *extra)
    _out, err = p.communicate(timeout=60)
    assert p.returncode == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "r").exists()


def test_external_world_measures_from_the_published_state():
    """The core: the UWB geometry is the vehicle state's (antenna above it), the target the scenario's."""
    from schemas import VehicleState
    from sim.evaluate import resolve
    from sim.external import ExternalWorld

    sc = resolve("paper-sim")
    sc = dataclasses.replace(sc, sensor={**sc.sensor, "range_sigma_m": 0.0, "aoa_sigma_deg": 0.0})
    w = ExternalWorld(sc, 1)
    outs = [w.step() for _ in range(10)]
    assert all(o[1] is None and o[4] is None for o in outs)  # no vehicle state yet: no truth, no UWB
    assert outs[-1][2] is not None and abs(outs[-1][2].x_m - 2.3) < 1e-9  # the target stands 2.3 m ahead
    w.on_state(VehicleState(stamp=0.0, x_m=0.5, y_m=-0.5, z_m=-2.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.0))
    for _ in range(10):
        t, tv, tt, due, uwb = w.step()
    assert due and uwb is not None and abs(t - 0.2) < 1e-9
    assert tv.x_m == 0.5 and tv.z_m == -2.0 and tv.body == "vehicle"
    # the tag at 2 m (the scenario's tag_height_m), the antenna at the state's height: planar range = slant range
    assert uwb.range_m == pytest.approx(math.hypot(2.3 - 0.5, 0.5), abs=0.02)
    assert uwb.aoa_rad == pytest.approx(math.atan2(0.5, 1.8), abs=0.01)


def test_external_world_measures_from_the_true_pose_when_it_comes():
    """With vehicle/sim_truth the UWB geometry and truth/vehicle are the TRUE pose, not the estimate; a stale
    truth falls back to the estimate (counted), and the run's frame says which."""
    from schemas import TruthPose, VehicleState
    from sim.evaluate import resolve
    from sim.external import ExternalWorld

    sc = resolve("paper-sim")
    sc = dataclasses.replace(sc, sensor={**sc.sensor, "range_sigma_m": 0.0, "aoa_sigma_deg": 0.0})
    w = ExternalWorld(sc, 1)
    # the estimate says 0.5 m north, the truth is at the origin, 0.4 m east
    w.on_state(VehicleState(stamp=0.0, x_m=0.5, y_m=0.0, z_m=-2.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.0))
    w.on_truth(TruthPose(stamp=0.0, x_m=0.0, y_m=0.4, z_m=-2.0, body="px4-groundtruth"))
    for _ in range(10):
        t, tv, tt, due, uwb = w.step()
    assert due and uwb is not None
    assert (tv.x_m, tv.y_m) == (0.0, 0.4) and tv.body == "px4-groundtruth"
    assert uwb.range_m == pytest.approx(math.hypot(2.3, 0.4), abs=0.02)  # from the truth, not hypot(1.8, 0)
    assert uwb.aoa_rad == pytest.approx(math.atan2(-0.4, 2.3), abs=0.01)
    assert w.frame == "sim_truth" and w.blocks_from_truth == 1
    for _ in range(60):  # the truth stops coming: after 0.5 s the estimate is used
        t, tv, tt, due, uwb = w.step()
    assert tv.x_m == 0.5 and tv.body == "vehicle" and w.blocks_from_estimate >= 1 and w.frame == "mixed"


def test_the_run_frame_is_read_from_the_worlds_last_line(tmp_path):
    from sim.external import world_frame

    log = tmp_path / "sim-world.log"
    log.write_text("x\n00:00:01 I uwbf.sim-world: scenario paper-sim ended at t = 36.00 s (external vehicle: 1800 states, 1790 sim "
                   "truths, 360 UWB blocks: 358 from the true pose, 2 from the estimate, 0 from a stale state; frame mixed)\n")
    f = world_frame(log, asked=True)
    assert f == {"truth_frame": "mixed", "sim_truth_asked": True, "sim_truth_samples": 1790, "uwb_blocks": 360,
                 "uwb_blocks_from_truth": 358, "uwb_blocks_from_estimate": 2}
    assert world_frame(tmp_path / "none.log", asked=False)["truth_frame"] == "unknown"
