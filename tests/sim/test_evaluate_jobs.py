"""`uwbf evaluate --jobs`: seeds spread over processes give the run folder of one process."""

import json

import pytest

from sim.evaluate.cli import main
from sim.evaluate.parallel import parse_jobs


def _run(tmp_path, jobs: str) -> tuple[str, dict]:
    out = tmp_path / f"jobs{jobs}"
    rc = main(["--scenario", "paper-sim", "--seeds", "3", "--seed", "101", "--duration-s", "4", "--no-figures", "--jobs", jobs, "--out", str(out)])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["summary"].pop("wall_s")
    return (out / "report.md").read_text(), metrics


def test_two_jobs_write_the_run_folder_of_one(tmp_path):
    report1, metrics1 = _run(tmp_path, "1")
    report2, metrics2 = _run(tmp_path, "2")
    assert report2 == report1
    assert metrics2 == metrics1
    assert [r["seed"] for r in metrics2["runs"]] == [101, 102, 103]


@pytest.mark.parametrize("bad", ["0", "-2", "two", ""])
def test_bad_jobs_exit_2_with_one_line(bad, capsys):
    assert main(["--jobs", bad, "--no-write"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--jobs" in err[0]


def test_auto_is_the_cpu_count(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 5)
    assert parse_jobs("auto") == 5
    assert parse_jobs("3") == 3
