"""`uwbf bench bus`: the Bus and plain Zenoh timed on the same router and payload, and their ratio. No timing
assertions (speed goals live in the benchmark's own output)."""

from __future__ import annotations

import json
import subprocess

from tests.conftest import REPO, uwbf_cmd


def test_bus_bench_times_the_bus_against_plain_zenoh_in_one_run():
    r = subprocess.run(uwbf_cmd("bench", "bus", "--samples", "40", "--burst", "200", "--json"), cwd=REPO,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    bus, plain = out["round_trip_us"], out["plain_zenoh_round_trip_us"]
    assert bus["n"] >= 35 and plain["n"] >= 35  # a lost sample or two on a loaded host is allowed
    assert 0 < bus["p50"] <= bus["p99"] and 0 < plain["p50"] <= plain["p99"]
    assert abs(out["ratio_p50"] - bus["p50"] / plain["p50"]) < 0.01
    costs = out["layer_costs_us"]
    assert costs["validate"] > 0 and costs["encode (validate + JSON)"] > 0  # timings: no order asserted (a loaded host)
    echo = out["echo_cpu_us_per_sample"]
    assert echo["bus"] > 0 and echo["plain"] > 0
    assert out["payload_bytes"] > 100 and out["throughput"]["echoed"] > 0


def test_bus_bench_bad_input_is_a_clear_error():
    r = subprocess.run(uwbf_cmd("bench", "bus", "--samples", "0"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--samples" in r.stderr and "Traceback" not in r.stderr
