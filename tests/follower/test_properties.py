"""Property tests: whatever arrives (absurd values, repeats, denials, operator requests, other vehicles' states in
any order), the core never crashes (no transition outside the mission table), never disarms, never requests offboard
from the pilot on its own, and every output is valid."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.codec import encode
from schemas.follower import FollowerControl
from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleEvent, VehicleState
from services.follower.config import load_preset
from services.follower.core import FollowerCore
from services.follower.mission import MODES

CONFIG = load_preset("paper-sim").with_overrides({"max_speed_m_s": 2.0})
floats = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([float("nan"), float("inf"), 1e6]))

step = st.one_of(
    st.tuples(st.just("tick"), st.floats(0.0, 0.7)),
    st.tuples(st.just("uwb"), st.fixed_dictionaries({
        "range_m": st.one_of(st.none(), st.floats(0.0, 8.0), st.sampled_from([float("nan"), 150.0])),
        "aoa_rad": st.one_of(st.none(), floats),
        "block_step": st.integers(0, 3),
        "tag": st.sampled_from(["0x0001", "0x0001", "0x0001", "0x0002"]),
        "status": st.sampled_from(["ok", "ok", "ok", "err"]),
    })),
    st.tuples(st.just("state"), st.fixed_dictionaries({
        "x_m": floats, "y_m": floats, "z_m": st.floats(-12.0, 0.0), "yaw_rad": floats,
        "armed": st.booleans(), "flight_mode": st.sampled_from(["OFFBOARD", "POSCTL", "AUTO.LAND", "AUTO.LOITER"]),
        "landed_state": st.sampled_from(["on_ground", "in_air", "landing", "takeoff", "undefined"]),
        "battery": st.one_of(st.none(), st.floats(0.0, 1.0)),
        "link_ok": st.booleans(),
    })),
    st.tuples(st.just("event"), st.sampled_from(["accepted", "accepted", "denied", "failed", "in_progress", "timeout"])),
    st.tuples(st.just("control"), st.sampled_from(["start", "hold", "land"])),
    st.tuples(st.just("peer"), st.fixed_dictionaries({
        "vehicle": st.sampled_from(["uav2", "uav3"]), "x_m": floats, "y_m": floats, "vx_m_s": st.floats(-4.0, 4.0),
        "age_s": st.sampled_from([0.0, 0.3, 2.0, -3.0]),
    })),
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(step, min_size=1, max_size=120), st.booleans())
def test_core_survives_anything_and_keeps_its_promises(steps, auto_start):
    core = FollowerCore(CONFIG, "paper", auto_start=auto_start)
    t, block = 50.0, 0
    last_cmd_id = None
    for kind, arg in steps:
        mode_before = core.mode
        if kind == "tick":
            t += arg
            out = core.tick(t)
        elif kind == "uwb":
            block += arg["block_step"]
            msg = UwbMeasurement(stamp=t, block=block, range_m=arg["range_m"], aoa_rad=arg["aoa_rad"], tag=arg["tag"], status=arg["status"])
            out = core.on_uwb(msg, t)
        elif kind == "state":
            msg = VehicleState(stamp=t, x_m=arg["x_m"], y_m=arg["y_m"], z_m=arg["z_m"], vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0,
                               yaw_rad=arg["yaw_rad"], armed=arg["armed"], flight_mode=arg["flight_mode"],
                               landed_state=arg["landed_state"], battery_remaining_frac=arg["battery"], link_ok=arg["link_ok"])
            out = core.on_vehicle_state(msg, t)
        elif kind == "event":
            out = core.on_vehicle_event(VehicleEvent(stamp=t, kind="command_result", command_id=last_cmd_id, result=arg), t)
        elif kind == "peer":
            msg = VehicleState(stamp=t - arg["age_s"], x_m=arg["x_m"], y_m=arg["y_m"], z_m=-2.0, vx_m_s=arg["vx_m_s"], vy_m_s=0.0, vz_m_s=0.0)
            out = core.on_peer_state(arg["vehicle"], msg, t)
        else:
            out = core.on_control(FollowerControl(stamp=t, action=arg), t)
        assert core.mode in MODES
        for cmd in out.commands:
            assert cmd.action != "disarm"
            encode(cmd)
            last_cmd_id = cmd.id
            if mode_before == "pilot" and cmd.action == "offboard":
                raise AssertionError("offboard requested from pilot mode without an operator start")
        if mode_before == "pilot" and core.mode == "pilot":
            assert out.setpoint is None and out.commands == []
        sp = out.setpoint
        if sp is not None:
            encode(sp)  # validates: finite, paired fields, at least one axis
            if sp.vx_m_s is not None:
                assert math.hypot(sp.vx_m_s, sp.vy_m_s) <= CONFIG.max_speed_m_s + 1e-9
            assert -CONFIG.geofence_ceiling_m <= sp.z_m <= 0.0
            assert -math.pi <= sp.yaw_rad <= math.pi
        if out.status is not None:
            encode(out.status)
            assert out.status.rejected_inputs == core.rejected_inputs
