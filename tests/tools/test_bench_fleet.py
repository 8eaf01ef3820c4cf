"""`uwbf bench fleet`: a short run on one router and on two (drone and ground) prints the figures it promises:
the real follower's UWB-to-setpoint latency, router CPU and RSS, and drops counted against what was sent.
No timing assertions (speed goals live in the benchmark's output, not in tests)."""

from __future__ import annotations

import json
import subprocess

import pytest

from services.tools.bench_fleet import print_report
from tests.conftest import REPO, uwbf_cmd


def _bench(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run(uwbf_cmd("bench", "fleet", *args), cwd=REPO, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.parametrize("routers", [1, 2])
def test_fleet_bench_times_the_real_follower_and_counts_every_sample(routers, capsys):
    r = _bench("--vehicles", "2", "--duration", "3", "--routers", str(routers), "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["vehicles"] == 2 and out["routers"] == routers
    lat = out["latency_ms"]
    assert lat["n"] > 0 and lat["p50_ms"] > 0 and lat["p99_ms"] >= lat["p50_ms"] and lat["max_ms"] >= lat["p99_ms"]
    assert out["latency_legs_ms"]["in_p50_ms"] is not None and out["latency_legs_ms"]["out_p50_ms"] is not None
    names = {1: {"router"}, 2: {"drone-router", "ground-router"}}[routers]
    assert set(out["router"]) == names
    for row in out["router"].values():
        assert row["cpu_pct"] is not None and row["cpu_pct"] >= 0 and row["rss_max_mb"] > 1
    # what was sent was counted, topic by topic, and the sink saw samples of every kind
    for topic in ("uwb/measurement", "vehicle/state", "vehicle/setpoint", "follower/status"):
        d = out["drops"][topic]
        assert d["sent"] > 0 and d["received"] > 0 and d["dropped"] == max(d["sent"] - d["received"], 0)
    assert out["drops"]["vehicle/state"]["sent"] > 2 * out["drops"]["uwb/measurement"]["sent"]  # 50 Hz against 10 Hz
    assert len(out["dropped_per_s"]) == out["drops_window_s"]
    assert out["invalid_at_sink"] == 0
    assert out["follower_outputs_at_sink"]["vehicle/setpoint"] > 0  # the real follower's setpoints crossed to the sink
    assert out["helpers_failed"] == []
    # the text report names every figure
    print_report(out)
    text = capsys.readouterr().out
    assert "UWB sample -> setpoint" in text and "p99" in text and "drops:" in text
    for name in names:
        assert f"{name}: CPU" in text


@pytest.mark.parametrize("args", [["--vehicles", "0"], ["--routers", "3"], ["--duration", "-1"], ["--publishers", "5"]])
def test_fleet_bench_bad_input_is_a_clear_error(args):
    r = _bench(*args, timeout_s=60.0)
    assert r.returncode == 2
    assert "uwbf bench fleet:" in r.stderr and "Traceback" not in r.stderr
