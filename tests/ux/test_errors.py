"""Bad input anywhere a user types: a one-line message and exit status 2, never a traceback (issue 14, point 3).

Every case runs the real command; none needs a router (the inputs are checked before any session opens), and
`uwbf sim` is checked to start no process and to leave no run folder behind.
"""

from __future__ import annotations

import subprocess

import pytest

from tests.conftest import REPO, uwbf_cmd


def run(*args: str, timeout: float = 60.0, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(uwbf_cmd(*args), capture_output=True, text=True, timeout=timeout, cwd=kw.pop("cwd", REPO), **kw)


def assert_usage_error(r: subprocess.CompletedProcess, *words: str) -> str:
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in err, (w, err)
    return err


@pytest.mark.parametrize("out, why", [("/proc/nope", "cannot write"), ("README.md", "not a folder")])
def test_sim_out_that_cannot_be_written(out, why):
    assert_usage_error(run("sim", "--out", out, "--viewer", "none"), "--out", why)


def test_evaluate_out_is_a_file_refused_before_any_seed_runs():
    r = run("evaluate", "--out", "README.md", "--duration-s", "5")
    assert_usage_error(r, "--out", "not a folder")
    assert "seed 1" not in r.stderr  # refused before running, not after


def test_schema_check_of_a_missing_file():
    assert_usage_error(run("schema", "--check", "/tmp/uwbf-no-such-file"), "cannot read", "/tmp/uwbf-no-such-file")


@pytest.mark.parametrize("args", [("echo", "uwbf//bad"), ("hz", "uwbf/**/")])
def test_invalid_key_expressions_are_reported_as_such(args):
    assert_usage_error(run(*args, "--connect", "tcp/127.0.0.1:9"), "not a valid key expression", args[1])


def test_record_with_an_invalid_key_expression_writes_no_file(tmp_path):
    path = tmp_path / "x.mcap"
    assert_usage_error(run("record", str(path), "--keyexpr", "a//b", "--connect", "tcp/127.0.0.1:9"), "not a valid key expression", "keyexpr")
    assert not path.exists()


def test_echo_with_a_garbage_endpoint_stops_at_once():
    assert_usage_error(run("echo", "--connect", "garbage", timeout=30), "connect", "not a Zenoh endpoint")


@pytest.mark.parametrize("args, words", [
    (("--controller", "pid"), ("unknown controller", "paper", "uwbf")),
    (("--speed", "0"), ("speed",)),
    (("--duration-s", "-1"), ("duration",)),
])
def test_sim_refuses_bad_input_before_any_process_starts(tmp_path, args, words):
    out = tmp_path / "run"
    assert_usage_error(run("sim", "--out", str(out), "--viewer", "none", *args), *words)
    assert not out.exists()  # no junk run folder, no logs: nothing was started


def test_sim_refuses_an_unknown_target_kind(tmp_path):
    scen = tmp_path / "typo.toml"
    scen.write_text((REPO / "sim" / "scenarios" / "paper-sim.toml").read_text().replace('kind = "paper"', 'kind = "circel"'))
    assert 'kind = "circel"' in scen.read_text()
    out = tmp_path / "run"
    assert_usage_error(run("sim", "--scenario", str(scen), "--out", str(out), "--viewer", "none"), "circel", "circle")
    assert not out.exists()


def test_sim_refuses_a_scenario_whose_datasets_are_missing(tmp_path):
    out = tmp_path / "run"
    env = {"PATH": "/usr/bin:/bin", "UWBF_SHARED": str(tmp_path / "empty"), "HOME": str(tmp_path)}
    assert_usage_error(run("sim", "--scenario", "paper-real", "--out", str(out), "--viewer", "none", env=env), "UWBF_SHARED")
    assert not out.exists()


def test_sim_web_viewer_port_in_use(tmp_path):
    pytest.importorskip("rerun", reason="the viewer extra is not installed")
    import socket

    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        assert_usage_error(run("sim", "--viewer", "web", "--web-port", str(port), "--out", str(tmp_path / "run")), "--web-port", "in use")


@pytest.mark.parametrize("text, words", [
    ('[folower]\nconfig = "paper-sim"\n', ("[folower]", "did you mean 'follower'")),
    ('log_levl = "debug"\n', ("log_levl", "did you mean 'log_level'")),
    ('[follower]\nconfg = "paper-sim"\n', ("confg", "did you mean 'config'")),
])
def test_settings_file_typos_are_refused_with_the_closest_name(tmp_path, text, words):
    f = tmp_path / "uwbf.toml"
    f.write_text(text)
    assert_usage_error(run("follower", "--settings", str(f), "--connect", "tcp/127.0.0.1:9"), *words)


def test_enum_errors_list_the_choices():
    assert_usage_error(run("follower", "--clock", "sometimes", "--connect", "tcp/127.0.0.1:9"), "clock", "choose one of sim, wall")


@pytest.mark.parametrize("sample, words", [
    ('{"block": 1, "range_m": 2.0, "fom_x": 3}', ("no field 'fom_x'",)),
    ('{"block": -1}', ("block",)),
    ('[1, 2]', ("JSON object",)),
])
def test_pub_validates_offline_before_any_connection(sample, words):
    # no router listens on port 9: a check after connecting would wait 10 s and then fail on the connection
    import time

    t0 = time.monotonic()
    assert_usage_error(run("pub", "uwbf/uav1/uwb/measurement", sample, "--connect", "tcp/127.0.0.1:9"), *words)
    assert time.monotonic() - t0 < 8.0


def test_pub_invalid_key_expression():
    assert_usage_error(run("pub", "uwbf//x", "{}", "--connect", "tcp/127.0.0.1:9"), "not a valid key expression")


def test_uwbf_alone_prints_help_and_exits_2():
    r = run()
    assert r.returncode == 2 and "commands:" in r.stderr and "Traceback" not in r.stderr


def test_unknown_command_suggests_the_closest():
    r = run("evalute")
    assert r.returncode == 2 and "did you mean 'evaluate'" in r.stderr
