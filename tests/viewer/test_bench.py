"""`uwbf bench viewer` runs the real SceneLogger on its scripted stream (a smoke check, not a timed test)."""

import json
import subprocess

from tests.conftest import uwbf_cmd


def test_bench_viewer_reports_its_cost():
    r = subprocess.run(uwbf_cmd("bench", "viewer", "--seconds", "2", "--json"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["samples"] == 2 * (50 + 50 + 10 + 10)
    assert out["us_per_sample"] > 0 and out["keeps_up_to_speed_x"] > 0
