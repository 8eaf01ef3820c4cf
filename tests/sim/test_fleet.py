"""sim/fleet.py: several vehicles of one scenario in one world NED frame, their random streams, and the
drone-to-drone separation from truth (pure; no processes)."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import VehicleCommand
from sim.evaluate import resolve
from sim.fleet import Fleet, TruthTrack, drone_separation, fleet_rows, fleet_table, followed, vehicle_names, vehicle_offset_ned_m
from sim.world import World


def _fly(world_or_fleet, steps: int):
    outs = []
    for _ in range(steps):
        outs.append(world_or_fleet.step())
    return outs


def test_names_and_offsets():
    assert World(resolve("paper-sim"), 1).uwb_every_steps == 10  # a block every 0.1 s of 0.01 s steps
    assert vehicle_names(3) == ["uav1", "uav2", "uav3"]
    assert vehicle_offset_ned_m(0, 6.0) == (0.0, 0.0, 0.0)
    assert vehicle_offset_ned_m(2, 6.0) == (0.0, 12.0, 0.0)


@pytest.mark.parametrize("n", [0, 11])
def test_fleet_size_out_of_range_is_refused(n):
    with pytest.raises(ValueError, match="vehicles"):
        Fleet(resolve("paper-sim"), n)


def test_first_vehicle_is_the_single_vehicle_world_exactly():
    sc = resolve("paper-sim")
    single = World(sc, 7)
    fleet = Fleet(sc, 3, 7)
    a = _fly(single, 300)
    b = [outs[0] for outs in _fly(fleet, 300)]
    assert [o.uwb for o in a] == [o.uwb for o in b]  # the same random streams, sample for sample
    assert [o.state for o in a] == [o.state for o in b]
    assert [o.truth_target for o in a] == [o.truth_target for o in b]


def test_each_vehicle_and_its_target_are_displaced_east_in_one_frame():
    sc = resolve("paper-sim")
    fleet = Fleet(sc, 3, 1, spacing_m=5.0)
    outs = _fly(fleet, 100)[-1]
    for k, o in enumerate(outs):
        assert o.truth_vehicle.y_m == pytest.approx(5.0 * k, abs=1e-9)  # on the ground at its own start
        assert o.truth_target.y_m == pytest.approx(outs[0].truth_target.y_m + 5.0 * k, abs=1e-12)
        assert o.truth_target.x_m == outs[0].truth_target.x_m
        assert o.state.y_m == pytest.approx(5.0 * k, abs=0.5)  # the estimate in the same frame
    # the same geometry relative to its own target, measured with its own noise
    r = [[o.uwb.range_m for o in (w[k] for w in _fly(fleet, 200)) if o.uwb is not None] for k in range(3)]
    assert r[0] != r[1] != r[2]
    assert abs(np.mean(r[0]) - np.mean(r[1])) < 0.05 and abs(np.mean(r[0]) - np.mean(r[2])) < 0.05


def test_vehicles_obey_their_own_commands():
    sc = resolve("paper-sim")
    fleet = Fleet(sc, 2, 1)
    _fly(fleet, 1)
    ev = fleet.worlds[1].command(VehicleCommand(stamp=0.0, id=1, action="arm"))
    assert ev[0].kind == "command_result" and ev[0].command_id == 1
    _fly(fleet, 50)
    assert fleet.worlds[1].vehicle.armed and not fleet.worlds[0].vehicle.armed


def test_drone_separation_planar_and_3d_when_and_which_pair():
    t = np.arange(0.0, 10.0, 0.02)
    a = TruthTrack(t, np.column_stack([t, np.zeros_like(t), np.full_like(t, -2.0)]))
    # b closes in on a to 1 m planar at t = 5 s (and flies 0.5 m lower), sampled on its own times
    tb = t + 0.01
    y = 1.0 + np.abs(tb - 5.0)
    b = TruthTrack(tb, np.column_stack([tb, y, np.full_like(tb, -1.5)]))
    c = TruthTrack(t, np.column_stack([t, np.full_like(t, 20.0), np.full_like(t, -2.0)]))
    sep = drone_separation({"uav1": a, "uav2": b, "uav3": c})
    assert sep["min_drone_separation_m"] == pytest.approx(1.0, abs=0.02)
    assert sep["min_drone_separation_t_s"] == pytest.approx(5.0, abs=0.03)
    assert sep["min_drone_separation_pair"] == ["uav1", "uav2"]
    assert sep["min_drone_separation_3d_m"] == pytest.approx(np.hypot(1.0, 0.5), abs=0.02)
    assert drone_separation({"uav1": a})["min_drone_separation_m"] is None


def test_followed_and_the_table():
    good = {"mode_sequence": ["idle", "arming", "takeoff", "follow"], "land_events": 0, "range_err_rms_m": 0.2}
    landed = {"mode_sequence": ["idle", "arming", "takeoff", "follow", "land"], "land_events": 1}
    never = {"mode_sequence": ["idle", "arming", "takeoff"], "land_events": 0}
    assert followed(good) and not followed(landed) and not followed(never)
    rows = fleet_rows({"uav10": good, "uav2": never, "uav1": good})
    assert [r["vehicle"] for r in rows] == ["uav1", "uav2", "uav10"]
    table = fleet_table(rows, drone_separation({}))
    lines = table.splitlines()
    assert lines[2].startswith("uav1 ") and " yes " in lines[2] and "0.200" in lines[2]
    assert lines[3].startswith("uav2 ") and " NO " in lines[3]
    assert lines[-1] == "followed: 2/3 vehicles, 1 did NOT follow"
