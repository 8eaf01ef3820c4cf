"""`uwbf bench evaluate`'s step breakdown: the parts nest and add up, and the timed methods are put back."""

from services.follower.core import FollowerCore
from services.follower.tracker import TargetTracker
from sim.bench import _PARTS, main, step_breakdown
from sim.evaluate import resolve
from sim.world import World


def test_breakdown_parts_nest_within_the_total_and_methods_are_restored():
    originals = (World.step, FollowerCore.on_uwb, TargetTracker.update)
    sc = resolve("paper-sim").with_overrides(duration_s=6.0)
    parts = step_breakdown(sc, 1, runs=1)
    assert (World.step, FollowerCore.on_uwb, TargetTracker.update) == originals
    assert set(parts) == {label for label, _ in _PARTS} | {"total", "rest"}
    assert parts["world step"] > parts["  vehicle dynamics (100 Hz)"] > 0.0
    assert parts["follower on_uwb (10 Hz)"] > parts["  tracker update"] > 0.0
    top = sum(v for k, v in parts.items() if k not in ("total", "rest") and not k.startswith(" "))
    assert top <= parts["total"] and parts["rest"] >= 0.0


def test_bad_jobs_exit_2_with_one_line(capsys):
    assert main(["--jobs", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--jobs" in err[0]
