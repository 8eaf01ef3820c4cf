"""Recording and replay: MCAP layout (schemas, channels), and record -> replay over real Zenoh."""

from __future__ import annotations

import io
import json
import signal
import threading
import time

import pytest
import zenoh

pytest.importorskip("mcap")
from mcap.reader import make_reader  # noqa: E402

from schemas import SimClock, UwbMeasurement, VehicleCommand, VehicleState  # noqa: E402
from schemas.codec import decode, encode, encoding_for  # noqa: E402
from services.recorder.mcap_format import RAW_ENCODING, from_stored, to_stored  # noqa: E402
from services.recorder.replay import due_offset_s  # noqa: E402
from services.recorder.store import SampleWriter, read_samples  # noqa: E402
from tests.conftest import uwbf_cmd, wait_for  # noqa: E402

STATE = VehicleState(stamp=12.5, x_m=1.0, y_m=2.0, z_m=-1.5, vx_m_s=0.1, vy_m_s=0.0, vz_m_s=0.0, yaw_rad=0.3)


def test_stored_forms_round_trip():
    enc = encoding_for(VehicleState, "json")
    s = to_stored("uwbf/uav1/vehicle/state", enc, encode(STATE))
    assert s.message_encoding == "json" and s.schema_name == "uwbf.VehicleState/1" and s.stamp_ns == 12_500_000_000
    assert from_stored(s.key, s.message_encoding, {"zenoh_encoding": s.zenoh_encoding}, s.data) == ("uwbf/uav1/vehicle/state", enc, encode(STATE))
    # msgpack is stored as JSON (Foxglove reads it) and comes back as the same msgpack bytes
    menc = encoding_for(VehicleState, "msgpack")
    m = to_stored("uwbf/uav1/vehicle/state", menc, encode(STATE, "msgpack"))
    assert json.loads(m.data)["x_m"] == 1.0
    assert from_stored(m.key, m.message_encoding, {"zenoh_encoding": menc}, m.data) == ("uwbf/uav1/vehicle/state", menc, encode(STATE, "msgpack"))
    # garbage is kept verbatim, without schema
    g = to_stored("uwbf/uav1/vehicle/state", "application/json", b"{nope")
    assert g.message_encoding == RAW_ENCODING and g.schema_name is None and g.stamp_ns is None
    assert from_stored(g.key, g.message_encoding, {"zenoh_encoding": "application/json"}, g.data)[2] == b"{nope"


def test_writer_file_opens_with_mcap_reader_and_keeps_order():
    buf = io.BytesIO()
    w = SampleWriter(buf)
    enc = encoding_for(VehicleState)
    for i in range(5):
        w.add(to_stored("uwbf/uav1/vehicle/state", enc, encode(STATE)), 1000)  # equal receive times
        w.add(to_stored("uwbf/uav1/uwb/measurement", encoding_for(UwbMeasurement), encode(UwbMeasurement(stamp=1.0, block=i, range_m=2.0))), 1000)
    w.close()
    buf.seek(0)
    summary = make_reader(buf).get_summary()
    assert {s.name: s.encoding for s in summary.schemas.values()} == {"uwbf.VehicleState/1": "jsonschema", "uwbf.UwbMeasurement/1": "jsonschema"}
    schema = json.loads(next(s for s in summary.schemas.values() if s.name == "uwbf.VehicleState/1").data)
    assert "x_m" in json.dumps(schema)
    assert summary.statistics.message_count == 10
    buf.seek(0)
    keys = [r.key.rsplit("/", 1)[-1] for r in read_samples(buf)]
    assert keys == ["state", "measurement"] * 5  # arrival order survives equal receive times


def test_due_offsets_follow_speed():
    assert due_offset_s(3_000_000_000, 1_000_000_000, 1.0) == pytest.approx(2.0)
    assert due_offset_s(3_000_000_000, 1_000_000_000, 4.0) == pytest.approx(0.5)
    assert due_offset_s(500, 1000, 1.0) == 0.0


def _alive(session, keyexpr):
    return any(r.ok is not None for r in session.liveliness().get(keyexpr, timeout=0.3))


def same_stream(got, sent) -> bool:
    """Equal per subscription: the uwbf/** samples in the same order, the sim clock in the same order.

    Zenoh runs each subscriber's callbacks on its own thread, so the interleaving of two subscriptions
    (uwbf/** and the verbatim uwbf/@sim/clock) is not defined, neither when recording nor when receiving.
    """
    def split(xs):
        return [x for x in xs if x[0] != "uwbf/@sim/clock"], [x for x in xs if x[0] == "uwbf/@sim/clock"]

    return split(got) == split(sent)


def _script(zsession):
    """Publishes a mixed stream (JSON, msgpack, garbage, the sim clock); returns what was sent, in order."""
    sent = []
    pubs = {}

    def put(key, payload, encoding):
        pub = pubs.get((key, encoding))
        if pub is None:
            pub = pubs[(key, encoding)] = zsession.declare_publisher(key, encoding=zenoh.Encoding(encoding), congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(payload)
        sent.append((key, encoding, payload))

    for i in range(20):
        t = 100.0 + 0.05 * i
        put("uwbf/@sim/clock", encode(SimClock(stamp=t)), encoding_for(SimClock))
        put("uwbf/uav1/vehicle/state", encode(STATE), encoding_for(VehicleState))
        put("uwbf/uav2/uwb/measurement", encode(UwbMeasurement(stamp=t, block=i, range_m=1.5, aoa_rad=0.1), "msgpack"), encoding_for(UwbMeasurement, "msgpack"))
        if i == 7:
            put("uwbf/uav1/vehicle/state", b"{garbage", "application/json")
        time.sleep(0.01)
    put("uwbf/uav1/vehicle/command", encode(VehicleCommand(stamp=101.0, id=3, action="land")), encoding_for(VehicleCommand))
    return sent


def test_record_then_replay_over_zenoh(procs, router, zsession, tmp_path):
    path = tmp_path / "run.mcap"
    recorder = procs.start(uwbf_cmd("record", str(path), "--connect", router))
    wait_for(lambda: _alive(zsession, "uwbf/*/alive/recorder"), timeout_s=20, what="the recorder")
    t0 = time.monotonic()
    sent = _script(zsession)
    span_s = time.monotonic() - t0
    time.sleep(0.5)
    recorder.send_signal(signal.SIGTERM)
    assert recorder.wait(15) == 0, recorder.stderr.read()

    # the file: complete summary, a JSON Schema per message type, JSON channels named by the full keys
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(sent)
        names = {s.name for s in summary.schemas.values()}
        assert names == {"uwbf.SimClock/1", "uwbf.VehicleState/1", "uwbf.UwbMeasurement/1", "uwbf.VehicleCommand/1"}
        topics = {(c.topic, c.message_encoding) for c in summary.channels.values()}
        assert ("uwbf/@sim/clock", "json") in topics and ("uwbf/uav2/uwb/measurement", "json") in topics
        assert ("uwbf/uav1/vehicle/state", RAW_ENCODING) in topics
        stamps = [m.publish_time for _, c, m in reader.iter_messages(topics=["uwbf/@sim/clock"])]
        assert stamps[0] == 100_000_000_000 and len(stamps) == 20

    # replay into a fresh subscriber: same keys, encodings, payloads, order
    got = []
    done = threading.Event()

    def on_sample(s):
        got.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes()))
        if len(got) == len(sent):
            done.set()

    subs = [zsession.declare_subscriber(k, on_sample) for k in ("uwbf/**", "uwbf/@sim/clock")]
    replayer = procs.start(uwbf_cmd("replay", str(path), "--connect", router, "--as-fast"))
    assert done.wait(30), f"received {len(got)} of {len(sent)}"
    assert replayer.wait(20) == 0
    for s in subs:
        s.undeclare()
    assert same_stream(got, sent)
    # msgpack samples decode as what was sent
    first_uwb = next(g for g in got if g[0] == "uwbf/uav2/uwb/measurement")
    assert first_uwb[1].startswith("application/msgpack") and decode(first_uwb[2], first_uwb[1], key=first_uwb[0]).block == 0

    # at the recorded pace the replay takes at least about as long as the recording did
    got.clear()
    done.clear()
    subs = [zsession.declare_subscriber(k, on_sample) for k in ("uwbf/**", "uwbf/@sim/clock")]
    replayer = procs.start(uwbf_cmd("replay", str(path), "--connect", router, "--speed", "1", "--start-delay-s", "0.3"))
    first_at = []
    wait_for(lambda: got and (first_at or first_at.append(time.monotonic())), timeout_s=20, what="the first replayed sample")
    assert done.wait(30)
    paced_s = time.monotonic() - first_at[0]
    assert replayer.wait(20) == 0
    for s in subs:
        s.undeclare()
    assert paced_s >= 0.8 * span_s - 0.05, (paced_s, span_s)
    assert same_stream(got, sent)


def test_replay_rejects_a_non_mcap_file(procs, tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"hello")
    p = procs.start(uwbf_cmd("replay", str(bad)))
    assert p.wait(30) == 2
    assert "not an MCAP file" in p.stderr.read()


def test_a_recording_cut_short_still_replays_up_to_its_last_chunk(tmp_path):
    """A recorder killed without writing the summary (power loss on the drone) leaves a readable file."""
    path = tmp_path / "cut.mcap"
    with open(path, "wb") as fh:
        w = SampleWriter(fh, chunk_size=2000)
        for i in range(200):
            w.add(to_stored("uwbf/@sim/clock", encoding_for(SimClock), encode(SimClock(stamp=float(i)))), 1000 + i)
        fh.flush()  # no w.close(): no summary, last chunk incomplete
    with open(path, "rb") as fh:
        stamps = [json.loads(r.data)["stamp"] for r in read_samples(fh)]
    assert 150 <= len(stamps) < 200
    assert stamps == [float(i) for i in range(len(stamps))]


def test_the_viewer_shows_a_replayed_recording(procs, router, zsession, tmp_path):
    """record -> replay --as-fast -> `uwbf viewer --save`: the viewer just subscribes, so it shows the replay."""
    pytest.importorskip("rerun")
    from tests.viewer.test_viewer import live_rows, read_rows

    path = tmp_path / "run.mcap"
    recorder = procs.start(uwbf_cmd("record", str(path), "--connect", router))
    wait_for(lambda: _alive(zsession, "uwbf/*/alive/recorder"), timeout_s=20, what="the recorder")
    _script(zsession)
    time.sleep(0.3)
    recorder.send_signal(signal.SIGTERM)
    assert recorder.wait(15) == 0
    rrd = tmp_path / "replayed.rrd"
    # --display-hz all: every replayed sample is logged (the script's 20 states share one stamp, which the default
    # 10 Hz display rate would log once)
    viewer = procs.start(uwbf_cmd("viewer", "--connect", router, "--save", str(rrd), "--flush-period-s", "0.2", "--display-hz", "all"))
    wait_for(lambda: _alive(zsession, "uwbf/*/alive/viewer"), timeout_s=20, what="the viewer")
    replayer = procs.start(uwbf_cmd("replay", str(path), "--connect", router, "--as-fast"))
    assert replayer.wait(30) == 0
    wait_for(lambda: live_rows(rrd).get("world/uav1/drone", 0) == 20, timeout_s=20, what="the replayed states in the viewer")
    viewer.send_signal(signal.SIGTERM)
    assert viewer.wait(15) == 0
    rows = read_rows(rrd)[0]
    assert rows["world/uav1/drone"] == 20  # the garbage sample was dropped by the viewer's decoder
    assert rows["plots/uav2/range/measured_slant_m"] == 20  # msgpack samples replayed as msgpack, decoded
    assert rows["log/uav1/commands"] == 1
