"""The wire contract: round trips, null for 'not set', validation, encodings, keys, the generated reference."""

import math
from pathlib import Path

import msgspec
import pytest
import zenoh

from schemas import ALL_MESSAGES, FollowerControl, UwbMeasurement, VehicleSetpoint, VehicleState
from schemas.codec import DecodeError, decode, encode, encoding_for, parse_encoding
from schemas.export import json_schemas, wire_reference_markdown
from schemas.keys import SIM_CLOCK, VehicleKeys, parse_key, type_for_key, validate_name, vehicle_key

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("fmt", ["json", "msgpack"])
def test_setpoint_with_null_fields_round_trips_as_not_controlled(fmt):
    sp = VehicleSetpoint(stamp=12.5, vx_m_s=0.8, vy_m_s=-0.2, z_m=-2.0, yaw_rad=0.3)
    back = decode(encode(sp, fmt), encoding_for(VehicleSetpoint, fmt))
    assert back == sp
    assert back.x_m is None and back.y_m is None and back.vz_m_s is None and back.yaw_rate_rad_s is None
    if fmt == "json":
        assert b'"x_m":null' in encode(sp, fmt)


def test_nan_never_travels():
    with pytest.raises(ValueError, match="not finite"):
        encode(VehicleSetpoint(stamp=1.0, z_m=math.nan))
    with pytest.raises(DecodeError):
        decode(b'{"stamp": 1.0, "z_m": NaN}', key="uwbf/uav1/vehicle/setpoint")
    # msgpack can carry a NaN float: the decoder's validation refuses it
    raw = msgspec.msgpack.encode({"stamp": 1.0, "block": 1, "range_m": float("nan")})
    with pytest.raises(DecodeError):
        decode(raw, encoding_for(UwbMeasurement, "msgpack"))
    raw = msgspec.msgpack.encode({"stamp": 1.0, "x_m": 0.0, "y_m": 0.0, "z_m": 0.0, "q": [float("nan"), 0.0, 0.0, 0.0]})
    with pytest.raises(DecodeError, match="not finite"):
        decode(raw, "application/msgpack;uwbf.VehicleVision/1")


@pytest.mark.parametrize(
    "payload",
    [
        b'{"stamp": 1.0, "block": "seven"}',  # wrong type
        b'{"stamp": 1.0}',  # missing field
        b'{"stamp": -1.0, "block": 1}',  # out of range
        b'{"stamp": 1.0, "block": 1, "range_m": -0.5}',
        b"\x00\xff garbage",
        b"",
        b'{"stamp": 1.0, "block": 1',  # truncated
    ],
)
def test_invalid_samples_raise_decode_error(payload):
    with pytest.raises(DecodeError):
        decode(payload, encoding_for(UwbMeasurement))


def test_setpoint_shape_rules():
    with pytest.raises(ValueError, match="together"):
        encode(VehicleSetpoint(stamp=0.0, vx_m_s=1.0))
    with pytest.raises(ValueError, match="at least one axis"):
        encode(VehicleSetpoint(stamp=0.0))


def test_encoding_names_format_type_and_version_and_decoders_dispatch_on_it():
    assert encoding_for(UwbMeasurement) == "application/json;uwbf.UwbMeasurement/1"
    assert parse_encoding("application/msgpack;uwbf.VehicleState/1") == ("msgpack", VehicleState, 1)
    m = UwbMeasurement(stamp=3.0, block=7, range_m=1.52, aoa_rad=-0.12)
    for fmt in ("json", "msgpack"):
        assert decode(encode(m, fmt), encoding_for(UwbMeasurement, fmt)) == m
    with pytest.raises(DecodeError, match="version 2"):
        decode(encode(m), "application/json;uwbf.UwbMeasurement/2")
    with pytest.raises(DecodeError, match="expected"):
        decode(encode(m), encoding_for(UwbMeasurement), key="uwbf/uav1/vehicle/state")
    # no schema in the encoding (a tool like z_pub): the key decides
    assert decode(b'{"stamp": 2.0, "action": "land"}', "application/json", key="uwbf/uav1/follower/control") == FollowerControl(stamp=2.0, action="land")


def test_keys_are_built_and_parsed_and_names_validated():
    k = VehicleKeys("uav1")
    assert k.uwb_measurement == "uwbf/uav1/uwb/measurement"
    assert k.alive("follower") == "uwbf/uav1/alive/follower"
    assert vehicle_key("*", "vehicle/state") == "uwbf/*/vehicle/state"
    assert parse_key("uwbf/uav2/follower/status").vehicle == "uav2"
    assert type_for_key("uwbf/x/truth/target").TYPE_NAME == "TruthPose"
    assert type_for_key(SIM_CLOCK).TYPE_NAME == "SimClock"
    for bad in ("UAV1", "a b", "", "@sim", "a/b", "*x"):
        with pytest.raises(ValueError):
            validate_name(bad)
    with pytest.raises(KeyError):
        vehicle_key("uav1", "no/such/topic")


def test_global_keys_are_never_matched_by_wildcards():
    assert not zenoh.KeyExpr("uwbf/**").intersects(zenoh.KeyExpr(SIM_CLOCK))
    assert zenoh.KeyExpr("uwbf/**").intersects(zenoh.KeyExpr("uwbf/uav1/uwb/measurement"))


def test_every_message_has_a_json_schema_with_described_fields():
    schemas = json_schemas()
    assert len(schemas) == len(ALL_MESSAGES)
    for m in ALL_MESSAGES:
        body = schemas[m.schema_id()]["$defs"][m.__name__]
        undocumented = [f for f, spec in body["properties"].items() if "description" not in str(spec)]
        assert not undocumented, f"{m.__name__}: fields without unit/frame description: {undocumented}"


def test_generated_wire_reference_is_up_to_date():
    committed = (REPO / "docs" / "wire-format.md").read_text(encoding="utf-8")
    assert committed == wire_reference_markdown(), "run: uwbf schema --markdown > docs/wire-format.md"


def test_vehicle_keys_have_an_attribute_per_topic_and_the_service_keys():
    from schemas.keys import ALL_ALIVE, ALL_HEALTH, TOPIC_TYPES, health_key

    keys = VehicleKeys("uav3")
    for topic in TOPIC_TYPES:
        assert getattr(keys, topic.replace("/", "_")) == f"uwbf/uav3/{topic}"
    assert keys.health("follower") == "uwbf/uav3/health/follower" and keys.alive("follower") == "uwbf/uav3/alive/follower"
    assert health_key("*", "*") == ALL_HEALTH and ALL_ALIVE == "uwbf/*/alive/*"
    with pytest.raises(ValueError):
        health_key("uav1", "Bad Name")
