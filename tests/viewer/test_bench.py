"""`uwbf bench viewer` runs the viewer's decimation and the real SceneLogger on its scripted stream (a smoke
check, not a timed test)."""

import json
import subprocess

from tests.conftest import uwbf_cmd


def test_bench_viewer_reports_its_cost():
    r = subprocess.run(uwbf_cmd("bench", "viewer", "--seconds", "2", "--json"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["samples"] == 2 * (50 + 50 + 10 + 10)
    # state and truth at 10 Hz of their 50 (plus each one's last sample), UWB and status whole
    assert out["logged"] == 2 * (10 + 10 + 10 + 10) + 2
    assert out["us_per_sample"] > 0 and out["cpu_us_per_sample"] > 0 and out["keeps_up_to_speed_x"] > 0


def test_bench_viewer_every_sample_and_bad_input():
    r = subprocess.run(uwbf_cmd("bench", "viewer", "--seconds", "1", "--display-hz", "0", "--plot-batch-s", "0", "--json"),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["logged"] == out["samples"] == 120
    r = subprocess.run(uwbf_cmd("bench", "viewer", "--display-hz", "-1"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--display-hz" in r.stderr
