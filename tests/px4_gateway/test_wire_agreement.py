"""The gateway (services/px4_gateway) and the simulated PX4 (sim/devices/px4_wire) encode PX4's custom modes,
parameter values and setpoint type masks each with their own code: here the two sides must agree."""

from __future__ import annotations

import math
import os
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from schemas.vehicle import VehicleSetpoint  # noqa: E402
from services.px4_gateway.modes import MODE_NAMES, custom_mode_of, decode_custom_mode, encode_mode, split_custom_mode  # noqa: E402
from services.px4_gateway.params import decode_param_value, encode_param_value  # noqa: E402
from services.px4_gateway.setpoints import SetpointLimits, check_setpoint, position_target_args, type_mask  # noqa: E402
from sim.devices import px4_wire as W  # noqa: E402

FIELDS = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "yaw_rad", "yaw_rate_rad_s")


# ---------------------------------------------------------------- custom modes
@pytest.mark.parametrize("main", range(0, 21))
def test_every_main_and_sub_mode_decodes_alike(main):
    for sub in range(0, 21):
        emulated = W.mode_name(main, sub)
        assert decode_custom_mode(W.custom_mode(main, sub)) == (emulated or f"UNKNOWN({main},{sub})")


def test_both_sides_know_the_same_mode_names():
    assert set(MODE_NAMES) == set(W.PX4_MODES.values())
    for (main, sub), name in W.PX4_MODES.items():
        assert custom_mode_of(name) == W.custom_mode(main, sub)
        assert split_custom_mode(W.custom_mode(main, sub)) == (main, sub)


@pytest.mark.parametrize("name,value", [("OFFBOARD", 0x00060000), ("AUTO.LOITER", 0x03040000), ("AUTO.LAND", 0x06040000),
                                        ("AUTO.TAKEOFF", 0x02040000), ("POSCTL", 0x00030000)])
def test_reference_custom_modes(name, value):
    """shared/reference/px4-mavlink.md's values, read from a real PX4 SIH session."""
    assert custom_mode_of(name) == value
    assert W.custom_mode(*next(k for k, v in W.PX4_MODES.items() if v == name)) == value


def test_pymavlink_s_px4_mode_numbers_agree_with_both():
    """A third source: the PX4 custom-mode numbers pymavlink's mavutil carries."""
    m = mavutil
    auto = m.PX4_CUSTOM_MAIN_MODE_AUTO
    cases = [("MANUAL", m.PX4_CUSTOM_MAIN_MODE_MANUAL, 0), ("ALTCTL", m.PX4_CUSTOM_MAIN_MODE_ALTCTL, 0),
             ("POSCTL", m.PX4_CUSTOM_MAIN_MODE_POSCTL, 0), ("ACRO", m.PX4_CUSTOM_MAIN_MODE_ACRO, 0),
             ("OFFBOARD", m.PX4_CUSTOM_MAIN_MODE_OFFBOARD, 0), ("STABILIZED", m.PX4_CUSTOM_MAIN_MODE_STABILIZED, 0),
             ("RATTITUDE", m.PX4_CUSTOM_MAIN_MODE_RATTITUDE, 0), ("AUTO.READY", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_READY),
             ("AUTO.TAKEOFF", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF), ("AUTO.LOITER", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_LOITER),
             ("AUTO.MISSION", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_MISSION), ("AUTO.RTL", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_RTL),
             ("AUTO.LAND", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_LAND), ("AUTO.FOLLOW_TARGET", auto, m.PX4_CUSTOM_SUB_MODE_AUTO_FOLLOW_TARGET)]
    for name, main, sub in cases:
        assert W.mode_name(main, sub) == name
        assert encode_mode(name) == (main, sub)
    assert (W.MAIN_AUTO, W.SUB_TAKEOFF, W.SUB_LOITER, W.SUB_LAND, W.MAIN_OFFBOARD) == (
        auto, m.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF, m.PX4_CUSTOM_SUB_MODE_AUTO_LOITER, m.PX4_CUSTOM_SUB_MODE_AUTO_LAND,
        m.PX4_CUSTOM_MAIN_MODE_OFFBOARD)


# ---------------------------------------------------------------- parameter values
def _bits(wire: float) -> bytes:
    return struct.pack("<f", wire)


VALUES = [0, 1, -1, 4, 15, 10040, 2**31 - 1, -2**31, True, 0.0, 0.5, 2.5, -3.25, 1e-3, 488.0]


@pytest.mark.parametrize("value", VALUES)
def test_parameter_values_cross_both_ways(value):
    wire, ptype = W.param_to_wire(value)
    gateway_wire, gateway_ptype = encode_param_value(value)
    assert (_bits(wire), ptype) == (_bits(gateway_wire), gateway_ptype)  # the same 4 bytes (-1 is a NaN pattern)
    assert decode_param_value(wire, ptype) == value  # emulator -> gateway
    wire, ptype = encode_param_value(value)
    back = W.int_from_wire(wire) if ptype in W.INT_PARAM_TYPES else wire
    assert back == value  # gateway -> emulator


def test_int_params_are_byte_packed_not_converted():
    wire, ptype = W.param_to_wire(4)
    assert wire == pytest.approx(5.605193857299268e-45) and ptype == 6  # MAV_PARAM_TYPE_INT32


# ---------------------------------------------------------------- setpoint type masks
SHAPES = [
    dict(vx_m_s=0.3, vy_m_s=-0.2, z_m=-2.0, yaw_rad=0.5),  # the paper's law: mask 0x9E3
    dict(x_m=1.0, y_m=2.0, z_m=-1.5, yaw_rad=-1.0),
    dict(x_m=1.0, y_m=2.0, z_m=-1.5, vx_m_s=0.1, vy_m_s=0.2, vz_m_s=0.0, yaw_rad=0.0, yaw_rate_rad_s=0.0),
    dict(vx_m_s=1.0, vy_m_s=0.0, vz_m_s=-0.5, yaw_rate_rad_s=0.3),
    dict(z_m=-2.0),
    dict(yaw_rad=1.0),
]


def _emulated(sp: VehicleSetpoint) -> VehicleSetpoint | None:
    """What the simulated PX4 reads from the gateway's SET_POSITION_TARGET_LOCAL_NED arguments."""
    frame, mask, x, y, z, vx, vy, vz, _, _, _, yaw, yaw_rate = position_target_args(sp)
    assert frame == W.ML.MAV_FRAME_LOCAL_NED
    return W.setpoint_from_target(mask, x, y, z, vx, vy, vz, yaw, yaw_rate, stamp=sp.stamp)


@pytest.mark.parametrize("fields", SHAPES)
def test_each_setpoint_shape_arrives_as_sent(fields):
    sp = VehicleSetpoint(stamp=1.0, **fields)
    back = _emulated(sp)
    assert back is not None
    assert {k: getattr(back, k) for k in FIELDS} == {k: getattr(sp, k) for k in FIELDS}


def test_paper_law_mask():
    sp = VehicleSetpoint(stamp=0.0, **SHAPES[0])
    assert type_mask(sp) == 0x9E3  # shared/reference/px4-mavlink.md: 1+2+32+64+128+256+2048


def test_the_emulator_rejects_what_px4_rejects():
    assert W.setpoint_from_target(0xFFF, 0, 0, 0, 0, 0, 0, 0, 0, stamp=0.0) is None  # nothing controlled
    assert W.setpoint_from_target(0xFFF & ~1, 1, 0, 0, 0, 0, 0, 0, 0, stamp=0.0) is None  # x without y
    assert W.setpoint_from_target(0x9E3, 0, 0, math.nan, 1, 0, 0, 0, 0, stamp=0.0) is None  # NaN in a used field
    # the gateway never sends a setpoint that controls no axis (its refusal) ...
    assert check_setpoint(VehicleSetpoint(stamp=0.0), SetpointLimits()) == "the setpoint controls no axis"


_val = st.one_of(st.none(), st.floats(-20, 20, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(xy=_val, z=_val, vxy=_val, vz=_val, yaw=_val, yaw_rate=_val)
def test_any_shape_arrives_as_sent(xy, z, vxy, vz, yaw, yaw_rate):
    fields = dict(x_m=xy, y_m=None if xy is None else -xy, z_m=z, vx_m_s=vxy, vy_m_s=None if vxy is None else vxy / 2,
                  vz_m_s=vz, yaw_rad=yaw, yaw_rate_rad_s=yaw_rate)
    if all(v is None for v in fields.values()):
        return
    sp = VehicleSetpoint(stamp=0.0, **fields)
    mask = type_mask(sp)
    assert mask & 448 == 448  # accelerations always ignored
    back = _emulated(sp)
    assert back is not None
    assert {k: getattr(back, k) for k in FIELDS} == fields
