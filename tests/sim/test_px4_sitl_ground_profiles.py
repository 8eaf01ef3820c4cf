"""SIH's noise realizations as the real runs show them (sim/vehicle/px4_sitl.py --ground-profiles): PX4 SITL sessions
of one realization have the same ground height-estimate profile before arming, to millimetres, and the classes
the tool forms from data/px4-sitl are those realizations; and `--ratios`, the real / model comparison of issue 19."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.vehicle.px4_sitl import ground_profile, main, profile_classes, read_export

DATA = Path(__file__).resolve().parents[2] / "data" / "px4-sitl"


def _profile(n: int) -> list[float]:
    return ground_profile(read_export(DATA / f"run-{n}")[0])


def test_sessions_of_one_realization_share_the_ground_profile_and_others_do_not():
    b = [_profile(n) for n in (25, 26, 29)]  # the estimate creeping up 0.3 m in the seconds before arming
    c = [_profile(n) for n in (18, 24)]  # reading about +0.55 m from the start
    for p in b[1:]:
        assert max(abs(x - y) for x, y in zip(p, b[0])) < 0.01
    assert max(abs(x - y) for x, y in zip(c[0], c[1])) < 0.01
    assert b[0][-1] - b[0][0] > 0.2 and min(c[0]) > 0.4
    other = _profile(14)  # reading low, -0.4 m
    assert profile_classes(b + c + [other]) == [[0, 1, 2], [3, 4], [5]]


def test_profile_classes_groups_within_the_tolerance_largest_first():
    assert profile_classes([[0.0, 0.0], [1.0, 1.0], [1.05, 0.98], [0.1, 0.0]], tol_m=0.07) == [[1, 2], [0], [3]]
    assert profile_classes([]) == []


def test_a_session_that_ends_before_the_profile_is_refused():
    est = read_export(DATA / "run-25")[0]
    short = {k: v[:50] for k, v in est.items()}  # the first 2 s
    with pytest.raises(ValueError, match="before the last profile time"):
        ground_profile(short)


def test_the_command_prints_the_classes_with_their_run_metrics(capsys):
    runs = [str(DATA / f"run-{n}") for n in (18, 24, 25, 26)]
    assert main(["--ground-profiles", *runs, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [c["runs"] for c in out["classes"]] == [["run-18", "run-24"], ["run-25", "run-26"]]
    real = [json.loads((DATA / f"run-{n}_metrics.json").read_text())["runs"][0]["height_err_rms_m"] for n in (25, 26)]
    assert out["classes"][1]["mean"]["height_err_rms_m"] == pytest.approx(sum(real) / 2)
    assert main(["--ground-profiles", str(DATA / "run-999")]) == 2
    assert "--ground-profiles" in capsys.readouterr().err


def test_ratios_compare_real_runs_with_the_models_seeds(tmp_path, capsys):
    """`--ratios`: real / model of the five issue-19 metrics, from run folders or their metrics.json."""
    from sim.vehicle.px4_sitl import RATIO_METRICS, real_model_ratios, read_run_metrics

    real = [read_run_metrics(DATA / f"run-{n}_metrics.json")[0] for n in (28, 29, 30)]
    # a stand-in "model" folder whose seeds are the same runs with every metric doubled
    model = tmp_path / "model"
    model.mkdir()
    doubled = [{k: 2.0 * float(r[k]) for k, _ in RATIO_METRICS} for r in real]
    (model / "metrics.json").write_text(json.dumps({"runs": doubled}))
    rows = real_model_ratios(real, read_run_metrics(model))
    assert [r["metric"] for r in rows] == [k for k, _ in RATIO_METRICS]
    assert all(r["ratio"] == pytest.approx(0.5) and r["z"] < 0 for r in rows)
    same = real_model_ratios(real, real)
    assert all(r["ratio"] == pytest.approx(1.0) and r["z"] == pytest.approx(0.0) for r in same)
    height = next(r for r in same if r["metric"] == "height_err_rms_m")
    assert height["real_mean"] == pytest.approx(sum(r["height_err_rms_m"] for r in real) / 3)

    assert main(["--ratios", *[str(DATA / f"run-{n}_metrics.json") for n in (28, 29, 30)], "--model", str(model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["real_runs"] == 3 and out["model_runs"] == 3 and out["within_10_percent"] == 0
    assert main(["--ratios", str(DATA / "run-28_metrics.json")]) == 2  # no --model: a message, not a traceback
    assert "--model" in capsys.readouterr().err
    (tmp_path / "empty.json").write_text(json.dumps({"runs": []}))
    assert main(["--ratios", str(tmp_path / "empty.json"), "--model", str(model)]) == 2
    assert "no runs" in capsys.readouterr().err
