"""The viewer's decimation rule: stamps in, the samples logged out (pure)."""

import random

import pytest

from services.viewer.decimate import Decimator, display_period_s, logged_indices

STATE = "vehicle/state"


def test_50_hz_state_at_10_hz_logs_every_fifth_sample_and_the_last():
    stamps = [k * 0.02 for k in range(501)]  # 10 s at 50 Hz, 0.0 .. 10.0
    assert logged_indices(stamps, STATE, 10.0) == list(range(0, 501, 5))
    stamps = stamps[:-3]  # ends at 9.94 s, mid-slot: the last sample is logged too
    assert logged_indices(stamps, STATE, 10.0) == list(range(0, 498, 5)) + [497]


def test_the_choice_depends_on_the_stamps_only():
    rng = random.Random(7)
    stamps, t = [], 100.0
    for _ in range(2000):  # a jittery 50 Hz clock
        t += 0.02 + rng.uniform(-0.006, 0.006)
        stamps.append(t)
    first = logged_indices(stamps, STATE, 10.0)
    assert first == logged_indices(list(stamps), STATE, 10.0)  # same samples however fast they arrive
    # one sample per 0.1 s slot that has samples (the first of it), plus the last sample
    slots = {int(s * 10 + 1e-3) for s in stamps}
    assert len(first) == len(slots) + 1
    assert all(int(stamps[i] * 10 + 1e-3) > int(stamps[j] * 10 + 1e-3) for j, i in zip(first, first[1:-1]))


def test_streams_at_or_below_the_display_rate_events_and_zero_are_logged_whole():
    stamps = [k * 0.1 for k in range(100)]
    assert logged_indices(stamps, "uwb/measurement", 10.0) == list(range(100))
    assert logged_indices(stamps, "follower/status", 10.0) == list(range(100))
    assert logged_indices([1.0] * 5, "vehicle/event", 10.0) == list(range(5))
    fast = [k * 0.01 for k in range(300)]
    assert logged_indices(fast, "truth/target", 0.0) == list(range(300))
    assert logged_indices(fast, "truth/target", 20.0) == list(range(0, 300, 5)) + [299]
    assert display_period_s(STATE, 20.0) == pytest.approx(0.05) and display_period_s(STATE, 0.0) == 0.0


def test_a_restart_starts_the_slots_again_and_stale_samples_are_not_logged():
    d: Decimator[int] = Decimator(10.0)
    key = "uwbf/uav1/vehicle/state"
    assert d.offer(key, STATE, 50.0, 0)
    assert not d.offer(key, STATE, 49.5, 1)  # half a second back: stale, not logged, not kept as the last
    assert d.pending == {}
    assert not d.offer(key, STATE, 50.04, 2)
    assert d.offer(key, STATE, 0.0, 3)  # a replay from the start
    assert d.offer(key, STATE, 0.1, 4) and not d.offer(key, STATE, 0.12, 5)
    assert d.take_all_pending() == [5] and d.take_all_pending() == []


def test_pending_is_the_newest_sample_not_logged_and_counts_as_logged_once_taken():
    d: Decimator[str] = Decimator(10.0)
    key = "uwbf/uav1/truth/target"
    assert d.offer(key, "truth/target", 1.0, "a")
    assert not d.offer(key, "truth/target", 1.02, "b") and not d.offer(key, "truth/target", 1.04, "c")
    assert d.take_pending(key) == "c" and d.take_pending(key) is None
    assert not d.offer(key, "truth/target", 1.06, "d")  # same slot: still not logged
    assert d.offer(key, "truth/target", 1.1, "e")
    assert d.decimated == 3


def test_a_negative_display_rate_is_refused():
    with pytest.raises(ValueError, match="display rate"):
        Decimator(-1.0)
