"""Pure gateway helpers: mode decoding (every PX4 main and sub mode), type masks, limits, acks, parameters."""

from __future__ import annotations

import math
import struct

import pytest

from schemas.vehicle import VehicleSetpoint
from services.px4_gateway import commands as C
from services.px4_gateway.modes import (
    AUTO_SUB_MODES, MAIN_MODES, custom_mode_of, decode_custom_mode, decode_mode, make_custom_mode, split_custom_mode,
)
from services.px4_gateway.params import check_params, decode_param_value, encode_param_value, pack_int, unpack_int
from services.px4_gateway.setpoints import SetpointLimits, check_setpoint, position_target_args, type_mask
from services.px4_gateway.telemetry import LANDED_STATES, StatusTextAssembler

# ---------------------------------------------------------------- modes (px4_custom_mode.h)
EXPECTED_MAIN = {1: "MANUAL", 2: "ALTCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
EXPECTED_AUTO = {1: "AUTO.READY", 2: "AUTO.TAKEOFF", 3: "AUTO.LOITER", 4: "AUTO.MISSION", 5: "AUTO.RTL", 6: "AUTO.LAND",
                 7: "AUTO.RESERVED7", 8: "AUTO.FOLLOW_TARGET", 9: "AUTO.PRECLAND", 10: "AUTO.VTOL_TAKEOFF",
                 **{10 + i: f"AUTO.EXTERNAL{i}" for i in range(1, 9)}}
EXPECTED_POSCTL = {0: "POSCTL", 1: "POSCTL.ORBIT", 2: "POSCTL.SLOW"}


@pytest.mark.parametrize("main,name", sorted(EXPECTED_MAIN.items()))
def test_every_main_mode(main, name):
    assert decode_custom_mode(main << 16) == name
    assert custom_mode_of(name) == main << 16


@pytest.mark.parametrize("sub,name", sorted(EXPECTED_AUTO.items()))
def test_every_auto_sub_mode(sub, name):
    cm = (4 << 16) | (sub << 24)
    assert decode_custom_mode(cm) == name
    assert custom_mode_of(name) == cm


@pytest.mark.parametrize("sub,name", sorted(EXPECTED_POSCTL.items()))
def test_every_posctl_sub_mode(sub, name):
    assert decode_custom_mode((3 << 16) | (sub << 24)) == name


def test_reference_values_and_low_bits_ignored():
    assert decode_custom_mode(0x00060000) == "OFFBOARD"
    assert decode_custom_mode(0x03040000) == "AUTO.LOITER"
    assert decode_custom_mode(0x06040000) == "AUTO.LAND"
    assert decode_custom_mode(0x02040000) == "AUTO.TAKEOFF"
    assert decode_custom_mode(0x00030000) == "POSCTL"
    assert decode_custom_mode(50593792) == "AUTO.LOITER"  # heartbeat.csv
    assert decode_custom_mode(100925440) == "AUTO.LAND"
    assert decode_custom_mode(0x0006FFFF) == "OFFBOARD"  # the low 16 bits carry nothing


@pytest.mark.parametrize("main,sub", [(0, 0), (11, 0), (255, 0), (4, 0), (4, 19), (4, 255), (3, 3), (6, 1), (1, 7)])
def test_unknown_modes_never_crash(main, sub):
    assert decode_mode(main, sub) == f"UNKNOWN({main},{sub})"
    assert decode_custom_mode(make_custom_mode(main, sub)) == f"UNKNOWN({main},{sub})"


def test_split_and_garbage():
    assert split_custom_mode(0x06040000) == (4, 6)
    assert decode_custom_mode("junk") == "UNKNOWN(?,?)"  # type: ignore[arg-type]
    assert len(MAIN_MODES) == 10 and len(AUTO_SUB_MODES) == 18


# ---------------------------------------------------------------- type masks
SHAPES = [
    # fields set -> expected mask (1 x, 2 y, 4 z, 8 vx, 16 vy, 32 vz, 448 accel, 1024 yaw, 2048 yaw rate)
    (dict(vx_m_s=1.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0), 2531),  # the paper's shape, 0x9E3
    (dict(x_m=1.0, y_m=2.0, z_m=-2.0, yaw_rad=0.5), 8 + 16 + 32 + 448 + 2048),
    (dict(x_m=1.0, y_m=2.0, z_m=-2.0, vx_m_s=0.1, vy_m_s=0.2, yaw_rad=0.0), 32 + 448 + 2048),
    (dict(vx_m_s=1.0, vy_m_s=0.0, vz_m_s=0.2, yaw_rate_rad_s=0.1), 1 + 2 + 4 + 448 + 1024),
    (dict(vx_m_s=1.0, vy_m_s=0.0, z_m=-2.0, yaw_rate_rad_s=0.3), 1 + 2 + 32 + 448 + 1024),
    (dict(z_m=-2.0), 1 + 2 + 8 + 16 + 32 + 448 + 1024 + 2048),
    (dict(z_m=-2.0, yaw_rad=1.0), 1 + 2 + 8 + 16 + 32 + 448 + 2048),
    (dict(yaw_rad=1.0), 0xFFF & ~1024 & ~512),
    (dict(x_m=0.0, y_m=0.0, z_m=-1.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.0, yaw_rate_rad_s=0.0), 448),
]


@pytest.mark.parametrize("fields,mask", SHAPES)
def test_type_mask_each_shape(fields, mask):
    sp = VehicleSetpoint(stamp=1.0, **fields)
    assert type_mask(sp) == mask
    args = position_target_args(sp)
    assert args[0] == 1 and args[1] == mask  # MAV_FRAME_LOCAL_NED


def test_paper_mask_is_0x9e3():
    assert type_mask(VehicleSetpoint(stamp=0.0, vx_m_s=0.0, vy_m_s=0.0, z_m=-2.0, yaw_rad=0.0)) == 0x9E3


# ---------------------------------------------------------------- limits
LIM = SetpointLimits(max_horizontal_speed_m_s=2.0, max_vertical_speed_m_s=1.0, max_distance_m=20.0,
                     min_altitude_m=0.0, max_altitude_m=5.0, max_yaw_rate_rad_s=1.0)


@pytest.mark.parametrize("fields,word", [
    (dict(vx_m_s=2.0, vy_m_s=1.0, z_m=-2.0), "horizontal speed"),
    (dict(vz_m_s=1.5), "vertical speed"),
    (dict(vz_m_s=-1.5), "vertical speed"),
    (dict(x_m=15.0, y_m=15.0, z_m=-2.0), "from the origin"),
    (dict(x_m=0.0, y_m=0.0, z_m=0.5), "altitude"),
    (dict(z_m=-6.0), "altitude"),
    (dict(yaw_rate_rad_s=-2.0), "yaw rate"),
])
def test_out_of_limit_refused(fields, word):
    reason = check_setpoint(VehicleSetpoint(stamp=0.0, **fields), LIM)
    assert reason is not None and word in reason


@pytest.mark.parametrize("fields", [
    dict(vx_m_s=1.9, vy_m_s=0.0, z_m=-2.0, yaw_rad=3.0),
    dict(x_m=10.0, y_m=-10.0, z_m=-4.9),
    dict(z_m=0.0),
    dict(vz_m_s=0.9, yaw_rate_rad_s=0.9),
])
def test_within_limits_passes(fields):
    assert check_setpoint(VehicleSetpoint(stamp=0.0, **fields), LIM) is None


# ---------------------------------------------------------------- commands and acks
def test_command_params():
    assert C.command_for_action("arm") == (400, (1.0, 0, 0, 0, 0, 0, 0))
    assert C.command_for_action("disarm")[1][0] == 0.0
    assert C.command_for_action("offboard") == (176, (1.0, 6.0, 0, 0, 0, 0, 0))
    assert C.command_for_action("hold") == (176, (1.0, 4.0, 3.0, 0, 0, 0, 0))
    cmd, p = C.command_for_action("land")
    assert cmd == 21 and all(math.isnan(v) for v in p)
    with pytest.raises(KeyError):
        C.command_for_action("flip")


def test_single_ack_accepted_after_settle():
    tr = C.CommandTracker(retry_s=1.0, attempts=3, settle_s=0.15)
    tr.submit(0.0, "arm", command_id=7)
    assert tr.on_ack(0.01, 400, 0)
    tr.on_status_text(0.011, "Armed by external command")
    assert tr.poll(0.1) == ([], [])
    _, done = tr.poll(0.2)
    assert [(o.command_id, o.result, o.text, o.attempts) for o in done] == [(7, "accepted", "Armed by external command", 1)]
    assert not tr.pending


def test_double_ack_last_wins():
    tr = C.CommandTracker(settle_s=0.15)
    tr.submit(0.0, "offboard", command_id=1)
    tr.on_ack(0.003, 176, 0)
    tr.on_ack(0.0031, 176, 1)
    _, done = tr.poll(0.2)
    assert done[0].result == "temporarily_rejected" and done[0].acks == (0, 1)


def test_denied_with_reason():
    tr = C.CommandTracker()
    tr.submit(0.0, "arm", command_id=3)
    tr.on_ack(0.006, 400, 1)
    tr.on_status_text(0.0061, "Arming denied: Resolve system health failures first")
    _, done = tr.poll(1.0)
    assert done[0].result == "temporarily_rejected" and "Arming denied" in done[0].text


def test_only_the_commands_own_texts_go_into_its_result():
    """PX4 says more than the answer while a command is pending: the logger's line after arming, the land
    detector, a failsafe. Only the command's own text is its reason; the rest are status_text events only."""
    tr = C.CommandTracker(settle_s=0.15)
    tr.submit(0.0, "arm", command_id=5)
    assert not tr.on_status_text(0.001, "[logger] ./log/2026-12-13/02_11_57.ulg")
    tr.on_ack(0.01, 400, 0)
    assert tr.on_status_text(0.011, "Armed by external command")
    assert not tr.on_status_text(0.05, "[logger] ./log/2026-12-13/02_11_57.ulg")
    assert not tr.on_status_text(0.06, "Takeoff detected")
    _, done = tr.poll(0.2)
    assert done[0].text == "Armed by external command"
    # a text of another command, or one after the window, is not this command's
    tr.submit(1.0, "offboard", command_id=6)
    tr.submit(1.0, "land", command_id=7)
    assert tr.on_status_text(1.01, "Arming denied: Resolve system health failures first") is False
    assert tr.on_status_text(1.02, "Switching to Offboard is currently not possible")
    tr.on_ack(1.03, 176, 1)
    tr.on_ack(1.03, 21, 0)
    assert not tr.on_status_text(1.5, "Switching to Land is currently not possible")  # both windows over
    _, done = tr.poll(1.6)
    by_id = {o.command_id: o.text for o in done}
    assert by_id == {6: "Switching to Offboard is currently not possible", 7: ""}


@pytest.mark.parametrize("action,text,belongs", [
    ("arm", "Armed by external command", True),
    ("arm", "Arming denied: Resolve system health failures first", True),
    ("arm", "Preflight Fail: Accel Sensor 0 missing", True),
    ("arm", "Disarmed by external command", False),
    ("disarm", "Disarmed by external command", True),
    ("disarm", "Disarming denied: not landed", True),
    ("disarm", "Disarmed by landing", True),
    ("hold", "Switching to Hold is currently not possible", True),
    ("land", "Landing detected", False),
    ("offboard", "Failsafe activated", False),
    ("arm", "[logger] ./log/sess001/log001.ulg", False),
])
def test_text_belongs(action, text, belongs):
    assert C.text_belongs(action, text) is belongs


def test_retry_then_timeout():
    tr = C.CommandTracker(retry_s=1.0, attempts=3)
    tr.submit(0.0, "land", command_id=9)
    assert tr.poll(0.5) == ([], [])
    resend, _ = tr.poll(1.0)
    assert [p.confirmation for p in resend] == [1]
    resend, _ = tr.poll(2.0)
    assert [p.confirmation for p in resend] == [2]
    resend, done = tr.poll(3.0)
    assert resend == [] and done[0].result == "timeout" and done[0].attempts == 3


def test_ack_after_retry_stops_retry():
    tr = C.CommandTracker(retry_s=1.0, attempts=3)
    tr.submit(0.0, "arm", command_id=1)
    tr.poll(1.0)
    tr.on_ack(1.1, 400, 0)
    resend, done = tr.poll(5.0)
    assert resend == [] and done[0].result == "accepted" and done[0].attempts == 2


def test_in_progress_waits_then_final():
    tr = C.CommandTracker(retry_s=1.0, attempts=2, in_progress_timeout_s=5.0)
    tr.submit(0.0, "land", command_id=2)
    tr.on_ack(0.1, 21, 5)
    assert tr.poll(3.0) == ([], [])  # no resend while in progress
    tr.on_ack(3.5, 21, 0)
    _, done = tr.poll(4.0)
    assert done[0].result == "accepted"


def test_supersede_and_unrelated_ack():
    tr = C.CommandTracker()
    tr.submit(0.0, "offboard", command_id=1)
    _, superseded = tr.submit(0.1, "hold", command_id=2)
    assert superseded[0].command_id == 1 and superseded[0].result == "cancelled"
    assert not tr.on_ack(0.2, 400, 0)  # nothing pending for 400
    assert C.result_name(99) == "failed"


def test_mav_result_names_are_the_spec_s_codes():
    assert C.MAV_RESULT_NAMES == {0: "accepted", 1: "temporarily_rejected", 2: "denied", 3: "unsupported", 4: "failed",
                                  5: "in_progress", 6: "cancelled"}
    assert [C.result_name(code) for code in (7, 8)] == ["failed", "failed"]  # COMMAND_LONG_ONLY / _INT_ONLY: not ours


# ---------------------------------------------------------------- parameters
def test_byte_packed_ints():
    assert pack_int(4) == struct.unpack("<f", struct.pack("<i", 4))[0]
    assert pack_int(4) == pytest.approx(5.605193857299268e-45)  # events.csv
    for v in (0, 1, 4, 15, -1, 2**31 - 1):
        assert unpack_int(pack_int(v)) == v
    assert decode_param_value(pack_int(15), 6) == 15
    assert decode_param_value(1.0, 9) == 1.0
    assert encode_param_value(3) == (pack_int(3), 6)
    assert encode_param_value(0.5) == (0.5, 9)


def _warned(ws):
    return {p for p, _ in ws}


def test_param_checks_indoor():
    good = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4, "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3}
    assert check_params(good, "indoor", True) == []
    assert _warned(check_params({**good, "COM_OBL_RC_ACT": 0}, "indoor", True)) == {"COM_OBL_RC_ACT"}
    assert _warned(check_params({**good, "COM_OBL_RC_ACT": 5}, "indoor", True)) == {"COM_OBL_RC_ACT"}
    assert _warned(check_params({**good, "EKF2_EV_CTRL": 8}, "indoor", True)) == {"EKF2_EV_CTRL"}
    assert _warned(check_params({**good, "EKF2_HGT_REF": 1}, "indoor", True)) == {"EKF2_HGT_REF"}
    assert _warned(check_params({**good, "COM_OF_LOSS_T": 5.0}, "indoor", True)) == {"COM_OF_LOSS_T"}
    assert _warned(check_params({**good, "EKF2_EV_CTRL": None}, "indoor", True)) == {"EKF2_EV_CTRL"}


def test_param_checks_outdoor():
    px4_defaults = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "EKF2_EV_CTRL": 0, "EKF2_HGT_REF": 1}
    assert check_params(px4_defaults, "outdoor", False) == []
    assert _warned(check_params({**px4_defaults, "COM_OBL_RC_ACT": 7}, "outdoor", False)) == {"COM_OBL_RC_ACT"}
    assert _warned(check_params(px4_defaults, "outdoor", True)) == {"EKF2_EV_CTRL", "EKF2_HGT_REF"}


# ---------------------------------------------------------------- telemetry helpers
def test_status_text_chunks():
    st = StatusTextAssembler()
    assert st.add(0.0, 2, "Arming denied: Resolve system health failures firs", 7) is None
    assert st.add(0.0, 2, "t", 7) == (2, "Arming denied: Resolve system health failures first")
    assert st.add(0.0, 6, "Takeoff detected", 0) == (6, "Takeoff detected")
    assert st.add(0.0, 4, "x" * 50, 9) is None
    assert st.flush(0.1) == [] and st.flush(1.0) == [(4, "x" * 50)]


def test_landed_states_are_pymavlink_s_names():
    assert LANDED_STATES == {0: "undefined", 1: "on_ground", 2: "in_air", 3: "takeoff", 4: "landing"}
