"""Recordings that Foxglove opens: channel schemas in the JSON Schema subset Foxglove reads, checked on a real run."""

from __future__ import annotations

import json
import signal
import threading
import time

import msgspec
import pytest
import zenoh

pytest.importorskip("mcap")
from mcap.reader import make_reader  # noqa: E402

from schemas import ALL_MESSAGES, FollowerControl, FollowerStatus, VehicleCommand, VehicleSetpoint, VehicleState, VehicleVision  # noqa: E402
from schemas.codec import encode, encoding_for  # noqa: E402
from schemas.export import json_schemas  # noqa: E402
from schemas.keys import SIM_CLOCK  # noqa: E402
from services.recorder.foxglove import foxglove_problems, foxglove_schema, message_problems, schema_record_problems  # noqa: E402
from services.recorder.mcap_format import RAW_ENCODING, schema_for, to_stored  # noqa: E402
from services.recorder.store import foxglove_check  # noqa: E402
from tests.conftest import uwbf_cmd, wait_for  # noqa: E402


def _walk(node):
    yield node
    if isinstance(node, dict):
        for v in node.values():
            yield from _walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v)


def test_every_message_schema_is_an_object_schema_in_foxglove_s_subset():
    for m in ALL_MESSAGES:
        channel = json.loads(schema_for(m.schema_id()))
        assert foxglove_problems(channel) == [], m.schema_id()
        assert channel["type"] == "object" and "$ref" not in channel
        assert list(channel["properties"]) == list(m.__struct_fields__)  # declared order, every field
        assert set(channel["required"]) <= set(channel["properties"])
        keys = {k for n in _walk(channel) if isinstance(n, dict) for k in n}
        assert not keys & {"anyOf", "prefixItems", "$ref"}, m.schema_id()
    # the msgspec export (the wire reference, unchanged) is what Foxglove refused: a $ref root, then anyOf,
    # enum-only fields and tuples
    raw = json_schemas()["uwbf.UwbMeasurement/1"]
    assert any("root" in p for p in foxglove_problems(raw))
    body = json.loads(json.dumps(raw["$defs"]["UwbMeasurement"]))
    assert any(p.startswith("root.range_m: `anyOf`") for p in foxglove_problems(body))
    state = json_schemas()["uwbf.VehicleState/1"]["$defs"]["VehicleState"]
    assert {p.split(":")[0] for p in foxglove_problems(state)} >= {"root.q", "root.landed_state", "root.battery_voltage_v"}


def test_nullable_fields_carry_their_value_s_type_and_say_null():
    s = json.loads(schema_for("uwbf.UwbMeasurement/1"))["properties"]
    assert s["aoa_rad"]["type"] == "number" and "null" in s["aoa_rad"]["description"]
    assert s["fom"]["type"] == "integer" and "null" in s["fom"]["description"]
    assert "default" not in s["aoa_rad"] and s["lost_blocks"]["default"] == 0
    v = json.loads(schema_for("uwbf.VehicleState/1"))["properties"]
    assert v["q"] == {**v["q"], "type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4}
    assert v["landed_state"]["type"] == "string" and "on_ground" in v["landed_state"]["enum"]
    e = json.loads(schema_for("uwbf.VehicleEvent/1"))["properties"]
    assert e["result"]["type"] == "string" and "accepted" in e["result"]["enum"]  # a nullable enumeration
    f = json.loads(schema_for(FollowerStatus.schema_id()))["properties"]
    assert f["target_cov_m2"]["type"] == "array" and f["target_cov_m2"]["items"] == {"type": "number"}


def test_our_decoding_stays_strict():
    """The channel schema is looser on null (Foxglove has no nullable number); the recorder's decode is not."""
    enc = encoding_for(VehicleState)
    good = json.loads(encode(VehicleState(stamp=1.0, x_m=1.0, y_m=2.0, z_m=-1.0, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0)))
    assert to_stored("uwbf/uav1/vehicle/state", enc, json.dumps(good).encode()).schema_name == "uwbf.VehicleState/1"
    for bad in ({**good, "x_m": None}, {**good, "x_m": "1.0"}, {**good, "q": [1.0, 0.0, 0.0]}, {**good, "landed_state": "flying"}):
        assert to_stored("uwbf/uav1/vehicle/state", enc, json.dumps(bad).encode()).message_encoding == RAW_ENCODING, bad


class _Point(msgspec.Struct):
    x_m: float
    label: str | None = None


class _Node(msgspec.Struct):
    name: str
    children: list[_Node] = []


class _Nested(msgspec.Struct):
    stamp: float
    where: _Point
    track: list[_Point] = []
    blob: bytes = b""
    maybe: _Point | None = None
    mode: int | None = None


def test_the_transform_inlines_nested_types_and_keeps_recursive_ones_as_internal_refs():
    s = foxglove_schema(msgspec.json.schema(_Nested))
    assert foxglove_problems(s) == []
    props = s["properties"]
    assert props["where"]["type"] == "object" and props["where"]["properties"]["label"]["type"] == "string"
    assert props["track"]["items"]["type"] == "object" and props["blob"] == {**props["blob"], "type": "string", "contentEncoding": "base64"}
    assert props["maybe"]["type"] == "object" and "null" in props["maybe"]["description"]
    tree = foxglove_schema(msgspec.json.schema(_Node))
    assert foxglove_problems(tree) == []
    assert tree["properties"]["children"]["items"] == {"$ref": "#/$defs/_Node"} and tree["$defs"]["_Node"]["type"] == "object"


def test_the_check_names_what_foxglove_does_not_read():
    def problems(field):
        return foxglove_problems({"type": "object", "properties": {"f": field}, "required": []})

    for ok in ({"type": "number"}, {"type": "integer"}, {"type": "boolean"}, {"type": "string", "contentEncoding": "base64"},
               {"type": "array", "items": {"type": "string"}}, {"type": "object", "properties": {"a": {"type": "number"}}},
               {"oneOf": [{"title": "A", "const": 0}, {"title": "B", "const": 1}]}):
        assert problems(ok) == [], ok
    for bad, why in (
        ({"anyOf": [{"type": "number"}, {"type": "null"}]}, "anyOf"),
        ({"type": ["number", "null"]}, "type` list"),
        ({"type": "null"}, "unsupported type"),
        ({"enum": ["a", "b"]}, "no `type`"),
        ({"type": "string", "contentEncoding": "hex"}, "contentEncoding"),
        ({"type": "array", "prefixItems": [{"type": "number"}], "items": False}, "tuple"),
        ({"type": "array", "items": {"type": "array", "items": {"type": "number"}}}, "array item type"),
        ({"type": "array", "items": {"type": "string", "contentEncoding": "base64"}}, "contentEncoding"),
        ({"type": "object", "additionalProperties": {"type": "number"}}, "without `properties`"),
        ({"oneOf": [{"const": "a"}]}, "oneOf"),
        ({"$ref": "http://example.com/x.json"}, "not internal"),
        ({"$ref": "#/$defs/Missing"}, "does not resolve"),
    ):
        found = problems(bad)
        assert found and why in found[0], (bad, found)
    internal = {"type": "object", "properties": {"p": {"$ref": "#/$defs/P"}}, "$defs": {"P": {"type": "object", "properties": {"x": {"type": "number"}}}}}
    assert foxglove_problems(internal) == []
    assert foxglove_problems({"type": "object", "properties": {}, "required": ["x"]})[0].startswith("root: `required`")
    assert schema_record_problems("jsonschema", b"{nope")[0].startswith("schema data is not JSON")
    assert schema_record_problems("protobuf", b"") == ["schema encoding 'protobuf', not 'jsonschema'"]
    schema = json.loads(schema_for("uwbf.SimClock/1"))
    assert message_problems(schema, {"stamp": 1.0, "speed": None, "running": True}) == []
    assert message_problems(schema, [1]) == ["the message is not a JSON object"]
    assert message_problems(schema, {"stamp": "1", "extra": 2}) == ["stamp: str value for a number field", "extra: not in the schema"]


def _alive(session, keyexpr):
    return any(r.ok is not None for r in session.liveliness().get(keyexpr, timeout=0.3))


def _recorded(session) -> int:
    """The recorder's own count of recorded samples (its health report)."""
    for reply in session.get("uwbf/uav1/health/recorder", timeout=2.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())["recorded"]
    return -1


def test_a_recorded_sim_run_has_every_channel_in_foxglove_s_subset(procs, router, zsession, bus, tmp_path):
    """Router, `uwbf sim-world`, `uwbf record` (real processes) and the other services' messages from a bus client;
    then every channel of the file: its schema record in the subset, every message a JSON object it describes."""
    path = tmp_path / "run.mcap"
    seen = {"n": 0, "event": 0}
    lock = threading.Lock()

    def count(sample):
        with lock:
            seen["n"] += 1
            seen["event"] += str(sample.key_expr).endswith("/vehicle/event")

    subs = [zsession.declare_subscriber(k, count) for k in ("uwbf/**", SIM_CLOCK)]
    recorder = procs.start(uwbf_cmd("record", str(path), "--connect", router))
    wait_for(lambda: _alive(zsession, "uwbf/*/alive/recorder"), timeout_s=20, what="the recorder")
    def publish_the_others():
        # what the follower, the mocap bridge and an operator publish (msgpack for one). Sent before the world runs
        # and again after it: a one-off sample lost on a loaded machine (seen once in a fresh-clone CI run: the
        # operator's) must not decide the test, which is about what the recorder writes of each type it gets
        bus.publisher("vehicle/setpoint").put(VehicleSetpoint(stamp=0.1, vx_m_s=0.5, vy_m_s=0.0, z_m=-1.5))
        bus.publisher("vehicle/vision").put(VehicleVision(stamp=0.1, x_m=0.0, y_m=0.0, z_m=-1.0, q=(1.0, 0.0, 0.0, 0.0)))
        bus.publisher("follower/status").put(FollowerStatus(stamp=0.1, mode="follow", planar_range_m=2.0, target_cov_m2=(0.1, 0.0, 0.1)))
        zsession.put("uwbf/uav1/follower/control", encode(FollowerControl(stamp=0.1, action="hold"), "msgpack"),
                     encoding=zenoh.Encoding(encoding_for(FollowerControl, "msgpack")),
                     congestion_control=zenoh.CongestionControl.BLOCK)

    publish_the_others()
    clock_seen = threading.Event()
    clock_sub = zsession.declare_subscriber(SIM_CLOCK, lambda s: clock_seen.set())
    world = procs.start(uwbf_cmd("sim-world", "--connect", router, "--scenario", "paper-sim", "--duration-s", "3", "--speed", "1", "--wait-follower-s", "0"))
    assert clock_seen.wait(30), "no sim clock"
    clock_sub.undeclare()
    bus.publisher("vehicle/command").put(VehicleCommand(stamp=0.1, id=1, action="offboard"))  # the world answers: vehicle/event
    assert world.wait(60) == 0, world.stderr.read()
    wait_for(lambda: seen["event"] >= 1, timeout_s=30, what="the world's answer to the command")
    publish_the_others()
    # The world publishes with congestion control DROP (a live stream), so under load the router may drop a few
    # samples to the slower recorder process that it still delivers to this fast in-process subscriber: wait until
    # the recorder has them all, or has settled (no new sample in 1 s) with at least 90 % of them.
    last = {"n": -1, "t": time.monotonic()}

    def recorder_done() -> bool:
        n, now = _recorded(zsession), time.monotonic()
        if n >= seen["n"]:
            return True
        if n != last["n"]:
            last.update(n=n, t=now)
            return False
        return now - last["t"] >= 1.0 and n >= 0.9 * seen["n"]

    wait_for(recorder_done, timeout_s=60, interval_s=0.2, what=f"the recorder to have the {seen['n']} samples the test saw")
    for sub in subs:
        sub.undeclare()
    recorder.send_signal(signal.SIGTERM)
    assert recorder.wait(15) == 0, recorder.stderr.read()

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        fh.seek(0)
        checks = foxglove_check(fh, max_messages_per_channel=10**9)
    names = {s.name for s in summary.schemas.values()}
    assert names == {m.schema_id() for m in ALL_MESSAGES}, names  # every message type was recorded
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    for s in summary.schemas.values():
        assert foxglove_problems(json.loads(s.data)) == [], s.name
    assert len(checks) == len(summary.channels) and sum(c.messages for c in checks) == summary.statistics.message_count
    for c in checks:
        assert c.ok, (c.topic, c.problems)
    topics = {c.topic for c in checks}
    assert {"uwbf/@sim/clock", "uwbf/uav1/uwb/measurement", "uwbf/uav1/vehicle/state", "uwbf/uav1/truth/target",
            "uwbf/uav1/vehicle/event", "uwbf/uav1/follower/control"} <= topics
    # the command-line form says the same
    p = procs.start(uwbf_cmd("record", "--check", str(path)))
    assert p.wait(60) == 0
    out = p.stdout.read()
    assert f"{len(checks)} of {len(checks)} channels read" in out and "NOT READ" not in out


def test_the_check_reports_a_raw_channel_and_a_bad_file(procs, tmp_path):
    from services.recorder.store import SampleWriter

    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = SampleWriter(fh)
        w.add(to_stored("uwbf/uav1/vehicle/command", encoding_for(VehicleCommand), encode(VehicleCommand(stamp=1.0, id=1, action="land"))), 1)
        w.add(to_stored("uwbf/uav1/vehicle/command", "application/json", b"{garbage"), 2)
        w.close()
    with open(path, "rb") as fh:
        checks = {c.message_encoding: c for c in foxglove_check(fh)}
    assert checks["json"].ok and checks[RAW_ENCODING].problems is None and not checks[RAW_ENCODING].ok
    p = procs.start(uwbf_cmd("record", "--check", str(path)))
    assert p.wait(60) == 0 and "raw (undecodable" in p.stdout.read()
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    p = procs.start(uwbf_cmd("record", "--check", str(bad)))
    assert p.wait(60) == 2 and "not an MCAP file" in p.stderr.read()
