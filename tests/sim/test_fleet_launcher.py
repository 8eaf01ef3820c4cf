"""`uwbf sim --vehicles N`: several followers (real processes) on one world and one clock, each vehicle judged on
its own, the fleet's drone-to-drone minimum from truth, and bad counts refused before anything starts."""

from __future__ import annotations

import json
import subprocess

import pytest

from tests.conftest import REPO, uwbf_cmd


def test_two_vehicles_both_follow_with_their_own_metrics(procs, tmp_path):
    import importlib.util

    out = tmp_path / "run"
    viewer = importlib.util.find_spec("rerun") is not None  # the viewer extra: then the view records both vehicles
    p = procs.uwbf("sim", "--vehicles", "2", "--scenario", "paper-sim", "--duration-s", "30", "--speed", "5", "--seed", "3",
                   "--viewer", "record" if viewer else "none", "--out", str(out), "--json", "--quiet", "--no-figures")
    stdout, stderr = p.communicate(timeout=240)
    assert p.returncode == 0, stderr[-3000:]
    lines = [ln for ln in stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    doc = json.loads(lines[0])
    assert doc["completed"] and doc["sim_end_s"] == 30.0 and doc["vehicles"] == ["uav1", "uav2"]
    assert [r["vehicle"] for r in doc["rows"]] == ["uav1", "uav2"]
    for row in doc["rows"]:
        assert row["followed"], row
        assert row["mode_sequence"] == ["idle", "arming", "takeoff", "follow"], row
        assert row["range_err_rms_m"] < 0.6 and row["loc_err_rms_m"] < 0.2, row
    sep = doc["separation"]
    assert sep["min_drone_separation_m"] > 1.0 and sep["min_drone_separation_3d_m"] > 1.0, sep
    assert sep["min_drone_separation_pair"] == ["uav1", "uav2"]
    # every vehicle has its own run folder, with metrics of its own follow
    for k, name in enumerate(("uav1", "uav2")):
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["summary"]["vehicle"] == name and m["runs"][0]["mode_sequence"][-1] == "follow"
        assert (out / name / "report.md").is_file() and (out / "logs" / f"follower-{name}.log").is_file()
        assert m["runs"][0]["status_samples"] > 250  # about 10 Hz of status over 30 s: its own follower's, not both
    fleet = json.loads((out / "fleet.json").read_text())
    assert fleet["followed"] == 2
    # the world ended by itself, every other process (the viewer's recording included) stopped cleanly
    assert {name: c["exit"] for name, c in fleet["children"].items()} == {name: 0 for name in fleet["children"]}
    report = (out / "report.md").read_text()
    assert "fleet of 2" in report and "[uav2](uav2/report.md)" in report and "drone-to-drone minimum" in report
    assert not (out / "metrics.json").exists()  # a fleet's top level holds the fleet, each vehicle its own folder
    # both followers ran, each on its own vehicle, with the drone-to-drone guard
    for name in ("uav1", "uav2"):
        log = (out / "logs" / f"follower-{name}.log").read_text()
        assert f"started (vehicle {name}" in log and "peers True" in log, log[-2000:]
    if viewer:
        assert "showing vehicle(s) uav1, uav2" in (out / "logs" / "viewer.log").read_text()
        assert (out / "recording.rrd").stat().st_size > 0


@pytest.mark.parametrize("count, words", [("0", ("--vehicles", "0", "1 to 10")), ("abc", ("--vehicles", "'abc'")), ("11", ("--vehicles", "11"))])
def test_bad_vehicle_counts_exit_2_with_one_line(tmp_path, count, words):
    out = tmp_path / "run"
    r = subprocess.run(uwbf_cmd("sim", "--vehicles", count, "--viewer", "none", "--out", str(out)), capture_output=True, text=True,
                       timeout=60, cwd=REPO)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists()


def test_a_fleet_is_bus_level_only_and_print_args_gives_the_fleet(tmp_path):
    r = subprocess.run(uwbf_cmd("sim", "--vehicles", "2", "--devices", "--viewer", "none", "--out", str(tmp_path / "run")),
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "bus level only" in r.stderr, r.stderr
    world = subprocess.run(uwbf_cmd("sim", "--vehicles", "3", "--vehicle-spacing-m", "4", "--print-args", "sim-world"),
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    assert world.returncode == 0 and world.stdout.split()[-4:] == ["--vehicles", "3", "--vehicle-spacing-m", "4"], world.stdout
    fol = subprocess.run(uwbf_cmd("sim", "--vehicles", "3", "--print-args", "follower"), capture_output=True, text=True, timeout=60, cwd=REPO)
    assert fol.returncode == 0 and fol.stdout.split()[-1] == "--peers", fol.stdout
    one = subprocess.run(uwbf_cmd("sim", "--print-args", "follower"), capture_output=True, text=True, timeout=60, cwd=REPO)
    assert "--peers" not in one.stdout and "--vehicles" not in one.stdout


def test_attach_judges_a_fleet_started_as_docker_compose_does(procs, router, tmp_path):
    """The compose route of several vehicles without Docker: sim-world and one follower per vehicle started with
    the arguments `uwbf sim --vehicles 2 --print-args` gives, the second follower named by UWBF_VEHICLE as its
    container is; `uwbf sim --attach --vehicles 2` records and judges both."""
    import shlex

    import zenoh

    from tests.sim.test_launcher import _client
    from tests.conftest import wait_for

    base = ("--scenario", "paper-sim", "--speed", "5", "--duration-s", "30", "--vehicles", "2")

    def print_args(service: str) -> list[str]:
        r = subprocess.run(uwbf_cmd("sim", *base, "--print-args", service), capture_output=True, text=True, timeout=60, cwd=REPO)
        assert r.returncode == 0, r.stderr
        return shlex.split(r.stdout)

    out = tmp_path / "run"
    judge = procs.uwbf("sim", "--attach", router, *base, "--out", str(out), "--no-figures", "--json", "--quiet")
    with zenoh.open(_client(router)) as z:
        wait_for(lambda: any(r.ok is not None for r in z.liveliness().get("uwbf/uav1/alive/launcher", timeout=0.5)), 60, interval_s=0.5,
                 what="uwbf sim --attach to be up")
    fol = print_args("follower")
    procs.uwbf("follower", "--connect", router, *fol)
    procs.uwbf("follower", "--connect", router, *fol, env={"UWBF_VEHICLE": "uav2"})
    procs.uwbf("sim-world", "--connect", router, *print_args("sim-world"))
    stdout, stderr = judge.communicate(timeout=300)
    assert judge.returncode == 0, stderr[-3000:]
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["completed"] and [r["followed"] for r in doc["rows"]] == [True, True], doc["rows"]
    assert doc["separation"]["min_drone_separation_m"] > 1.0
    assert (out / "uav1" / "metrics.json").is_file() and (out / "uav2" / "metrics.json").is_file()
