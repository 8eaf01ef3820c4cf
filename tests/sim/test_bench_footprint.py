"""`uwbf bench footprint`: a short run of the drone's set (router, uwb-driver on the Qorvo emulator's pty,
px4-gateway on the MAVLink emulator, follower) and the viewer prints each process's CPU and RSS and the sums
against the goals. No timing assertions."""

from __future__ import annotations

import json
import subprocess
import sys

from services.runtime.procs import ProcMeter, proc_cpu_s, proc_rss_mb
from sim.bench_footprint import print_table
from tests.conftest import REPO, uwbf_cmd


def test_footprint_bench_measures_every_process_of_the_drone_set(capsys):
    r = subprocess.run(uwbf_cmd("bench", "footprint", "--duration", "3", "--json"), cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["follower_mode"] == "follow"  # measured under the real load: taken off and following
    assert out["ended_early"] == []
    for name in ("router", "uwb-driver", "px4-gateway", "follower", "sim-world"):
        row = out["processes"][name]
        assert row["alive"] and row["cpu_pct"] is not None and row["cpu_pct"] >= 0 and row["rss_max_mb"] > 1, name
    assert out["drone_set"] == ["router", "uwb-driver", "px4-gateway", "follower"]
    assert abs(out["drone_cpu_pct"] - sum(out["processes"][n]["cpu_pct"] for n in out["drone_set"])) < 0.1
    assert out["drone_rss_mb"] > 0 and out["goals"]["drone_rss_mb"] == 300.0
    assert out["drone_pss_mb"] > 0
    if "viewer" in out["processes"]:
        assert out["viewer_cpu_pct"] is not None
    print_table(out)  # the text report: a row per process and the sums against the goals
    text = capsys.readouterr().out
    for name in ("router", "uwb-driver", "px4-gateway", "follower"):
        assert f"  {name} " in text
    assert "drone set" in text and "goal <= 10" in text and "goal <= 300" in text


def test_proc_meter_reads_cpu_and_rss_of_a_spinning_process():
    p = subprocess.Popen([sys.executable, "-c", "x = bytearray(50_000_000)\nwhile 1: pass"])
    try:
        assert proc_cpu_s(p.pid) is not None
        meter = ProcMeter({"spin": p.pid}, period_s=0.1).start()
        deadline_cpu = proc_cpu_s(p.pid) + 0.3
        import time

        t_end = time.monotonic() + 60
        while proc_cpu_s(p.pid) < deadline_cpu and time.monotonic() < t_end:  # it has burnt some CPU (a busy host is slow)
            time.sleep(0.05)
        while (proc_rss_mb(p.pid) or 0) < 50 and time.monotonic() < t_end:
            time.sleep(0.05)
        row = meter.stop()["spin"]
        assert row["cpu_pct"] > 0 and row["rss_max_mb"] >= 50
    finally:
        p.kill()
        p.wait()
    assert proc_cpu_s(p.pid) is None and proc_rss_mb(p.pid) is None


def test_footprint_bench_bad_input_is_a_clear_error():
    r = subprocess.run(uwbf_cmd("bench", "footprint", "--duration", "0"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = subprocess.run(uwbf_cmd("bench", "footprint", "--scenario", "no-such-scenario"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "scenario" in r.stderr and "Traceback" not in r.stderr
