"""The viewer: per-message logging on a scripted stream, and the service as a process over real Zenoh."""

from __future__ import annotations

import collections
import math
import signal
import time
import warnings

import pytest

rr = pytest.importorskip("rerun")

from schemas import FollowerStatus, TruthPose, UwbMeasurement, VehicleCommand, VehicleEvent, VehicleSetpoint, VehicleState  # noqa: E402
import zenoh  # noqa: E402

from schemas.codec import encode, encoding_for  # noqa: E402
from services.viewer.paths import VehiclePaths  # noqa: E402
from services.viewer.scene import SceneLogger  # noqa: E402
from tests.conftest import uwbf_cmd, wait_for  # noqa: E402


def read_rows(path) -> tuple[dict[str, int], dict[str, set[str]], list]:
    """{entity: temporal rows}, {entity: timelines}, recordings of an .rrd file."""
    rows: collections.Counter = collections.Counter()
    timelines: dict[str, set[str]] = collections.defaultdict(set)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an .rrd without footer (still being written) is fine
        reader = rr.chunk.RrdReader(str(path))
        recordings = reader.recordings()
        for chunk in reader.stream().to_chunks():
            entity = chunk.entity_path.lstrip("/")
            if chunk.timeline_names:  # static rows (styles, view coordinates) have no timeline
                rows[entity] += chunk.num_rows
                timelines[entity].update(chunk.timeline_names)
            else:
                rows.setdefault(entity, 0)
    return dict(rows), dict(timelines), recordings


def live_rows(path) -> dict[str, int]:
    """{entity: temporal rows} of an .rrd the viewer is still writing; {} while none can be read yet.

    The writer may be mid-frame when we read, and rerun then refuses the whole file ("Failed to decode frame":
    payload exceeds file size, or file too small), or it has written only the header ("No recording store"); a
    polling read treats these as "not yet". The read after the viewer has stopped stays strict.
    """
    if not path.exists():
        return {}
    try:
        return read_rows(path)[0]
    except (RuntimeError, ValueError) as exc:
        if "Failed to decode frame" in str(exc) or "No recording store" in str(exc):
            return {}
        raise


def alive(session, keyexpr: str) -> bool:
    return any(r.ok is not None for r in session.liveliness().get(keyexpr, timeout=0.3))


def scripted_stream(vehicle: str = "uav1", n: int = 40):
    """(key, message) pairs like a short simulated flight: state, truth, UWB, follower status, events."""
    out = []
    for i in range(n):
        t = 10.0 + 0.1 * i
        out.append((f"uwbf/{vehicle}/vehicle/state", VehicleState(stamp=t, x_m=0.1 * i, y_m=0.0, z_m=-2.0, vx_m_s=1.0, vy_m_s=0.0, vz_m_s=0.0,
                                                                  yaw_rad=0.0, armed=True, flight_mode="OFFBOARD" if i >= 5 else "POSCTL")))
        out.append((f"uwbf/{vehicle}/truth/target", TruthPose(stamp=t, x_m=0.1 * i + 1.5, y_m=0.2, z_m=-0.45)))
        out.append((f"uwbf/{vehicle}/uwb/measurement", UwbMeasurement(stamp=t, block=i, range_m=2.0, aoa_rad=math.radians(5.0))))
        out.append((f"uwbf/{vehicle}/follower/status", FollowerStatus(stamp=t, mode="follow" if i >= 10 else "takeoff", planar_range_m=1.6, control_range_m=1.7,
                                                                      range_error_m=0.2, target_x_m=0.1 * i + 1.4, target_y_m=0.25, z_cmd_m=-2.0)))
    out.append((f"uwbf/{vehicle}/vehicle/command", VehicleCommand(stamp=10.0, id=1, action="arm")))
    out.append((f"uwbf/{vehicle}/vehicle/event", VehicleEvent(stamp=10.05, kind="command_result", command_id=1, action="arm", result="accepted")))
    out.append((f"uwbf/{vehicle}/vehicle/event", VehicleEvent(stamp=10.2, kind="status_text", severity=4, text="Preflight Fail: baro")))
    return out


def test_scene_logger_entities_rows_and_values(tmp_path):
    path = tmp_path / "scene.rrd"
    rec = rr.RecordingStream("uwb-follow-test", recording_id="scene")
    rec.set_sinks(rr.FileSink(str(path)))
    logger = SceneLogger(rec, trail_period_s=0.5)
    stream = scripted_stream(n=40)
    for k, (key, msg) in enumerate(stream):
        assert logger.log(key, msg, wall_s=1.8e9 + k * 0.01)
    assert not logger.log("uwbf/uav1/vehicle/setpoint", VehicleSetpoint(stamp=1.0, vx_m_s=0.1, vy_m_s=0.0), 1.8e9)  # not shown, counted
    rec.flush()
    rows, timelines, _ = read_rows(path)
    p = VehiclePaths("uav1")
    assert rows[p.drone] == 40
    assert rows[p.height_actual] == 40
    assert rows[p.target_truth] == 40
    assert rows[p.range_measured] == 40 and rows[p.aoa_measured] == 40
    assert rows[p.aoa_plus15] == 40 and rows[p.aoa_minus15] == 40
    assert rows[p.range_planar] == 40 and rows[p.range_wanted] == 40 and rows[p.height_wanted] == 40
    assert rows[p.error_x] == 40 and rows[p.error_y] == 40
    assert rows[p.uwb_ray] == 40 and rows[p.target_estimate] == 40
    # trails at most every 0.5 s of sample time: 4 s of samples -> about 8, never one per sample
    assert 5 <= rows[p.drone_trail] <= 9
    # text log: one follower mode change after the first (takeoff at start, then follow), command, 2 events,
    # one flight mode change (POSCTL -> OFFBOARD)
    assert rows[p.log_follower] == 2
    assert rows[p.log_commands] == 1
    assert rows[p.log_events] == 2
    assert rows[p.log_vehicle] == 1
    assert {"sim_time", "wall"} <= timelines[p.drone]
    assert logger.stats.skipped["vehicle/setpoint"] == 1

    # values: the x error (estimate - truth) is -0.1 m, the wanted range is planar - error = 1.5 m
    def column(entity):
        vals = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
                if chunk.entity_path.lstrip("/") == entity and chunk.timeline_names:
                    batch = chunk.to_record_batch()
                    col = next(c for c in batch.schema.names if c.endswith("scalars"))
                    vals += [v[0] for v in batch.column(col).to_pylist()]
        return vals

    err_x, wanted, height = column(p.error_x), column(p.range_wanted), column(p.height_actual)
    assert len(err_x) == len(wanted) == len(height) == 40
    assert all(abs(v + 0.1) < 1e-6 for v in err_x)
    assert all(abs(v - 1.5) < 1e-6 for v in wanted)
    assert all(abs(v - 2.0) < 1e-6 for v in height)


def test_scene_logger_two_vehicles_and_bad_keys(tmp_path):
    path = tmp_path / "two.rrd"
    rec = rr.RecordingStream("uwb-follow-test", recording_id="two")
    rec.set_sinks(rr.FileSink(str(path)))
    logger = SceneLogger(rec)
    for key, msg in scripted_stream("uav1", 5) + scripted_stream("uav2", 7):
        logger.log(key, msg, 1.8e9)
    assert not logger.log("not/a/uwbf/key", FollowerStatus(stamp=1.0, mode="x"), 1.8e9)
    rec.flush()
    rows, _, _ = read_rows(path)
    assert rows[VehiclePaths("uav1").drone] == 5
    assert rows[VehiclePaths("uav2").drone] == 7
    assert sorted(logger.vehicles) == ["uav1", "uav2"]


def test_viewer_process_saves_rrd_from_zenoh_stream(procs, router, bus, tmp_path):
    """`uwbf viewer --save` on a scripted stream over a real router; SIGTERM; read the .rrd back."""
    path = tmp_path / "live.rrd"
    viewer = procs.start(uwbf_cmd("viewer", "--connect", router, "--save", str(path), "--recording-id", "live-test", "--flush-period-s", "0.2"))
    # the viewer is up when its liveliness token appears
    wait_for(lambda: alive(bus.session, "uwbf/*/alive/viewer"), timeout_s=20, what="the viewer's liveliness token")
    pubs = {}
    n = 30
    stream = scripted_stream("uav1", n) + [(k, m) for k, m in scripted_stream("uav2", 10) if "vehicle/state" in k]
    for key, msg in stream:
        # BLOCK, not the services' DROP for telemetry: on a loaded host no sample may be lost on the way in
        pub = pubs.get(key) or pubs.setdefault(key, bus.session.declare_publisher(
            key, encoding=zenoh.Encoding(encoding_for(type(msg))), congestion_control=zenoh.CongestionControl.BLOCK))
        pub.put(encode(msg))
        time.sleep(0.002)
    # a garbage sample must not stop the viewer
    bus.session.put("uwbf/uav1/vehicle/state", b"{not json")
    p1 = VehiclePaths("uav1")
    wait_for(lambda: live_rows(path).get(p1.drone, 0) == n, timeout_s=20, what="all states in the .rrd")
    viewer.send_signal(signal.SIGTERM)
    assert viewer.wait(15) == 0, viewer.stderr.read()
    rows, timelines, recordings = read_rows(path)
    assert [r.recording_id for r in recordings] == ["live-test"]
    assert rows[p1.drone] == n
    assert rows[p1.range_measured] == n and rows[p1.aoa_measured] == n
    assert rows[p1.range_planar] == n and rows[p1.error_x] == n
    assert rows[p1.log_commands] == 1 and rows[p1.log_events] == 2
    assert rows[VehiclePaths("uav2").drone] == 10
    assert "sim_time" in timelines[p1.drone]
    for pub in pubs.values():
        pub.undeclare()


def test_viewer_without_sink_exits_2(procs):
    p = procs.start(uwbf_cmd("viewer", "--connect", "tcp/127.0.0.1:9"))
    assert p.wait(30) == 2
    assert "no sink" in p.stderr.read()


def test_viewer_bad_setting_exits_2_naming_it(procs):
    p = procs.start(uwbf_cmd("viewer", "--save", "/tmp/x.rrd", "--aoa-sign", "3"))
    assert p.wait(30) == 2
    assert "aoa_sign" in p.stderr.read()


def test_viewer_bad_display_rate_says_a_number_or_all(procs):
    p = procs.start(uwbf_cmd("viewer", "--save", "/tmp/x.rrd", "--display-hz", "abc"))
    assert p.wait(30) == 2
    err = p.stderr.read()
    assert "display_hz" in err and "choose one of a number, all" in err and "Traceback" not in err


def test_viewer_serves_the_web_viewer_and_stops_on_sigterm(procs, router, tmp_path):
    import urllib.request

    from tests.conftest import free_port, wait_port

    web, grpc = free_port(), free_port()
    p = procs.start(uwbf_cmd("viewer", "--connect", router, "--serve-web", str(web), "--grpc-port", str(grpc), "--link-host", "drone.local"))
    # the link on stdout opens the web viewer connected to this viewer's stream (?url=, percent-encoded)
    assert p.stdout.readline().strip() == f"live view: http://drone.local:{web}/?url=rerun%2Bhttp%3A%2F%2Fdrone.local%3A{grpc}%2Fproxy"
    wait_port(web, 30)
    wait_port(grpc, 30)
    with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as r:
        body = r.read()
    assert r.status == 200 and b"<html" in body.lower()
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    assert p.wait(15) == 0
    assert time.monotonic() - t0 < 5.0  # docker compose down / systemctl stop must not have to kill it


def test_a_sigterm_right_after_the_link_stops_the_viewer_cleanly(procs, router):
    """The link is printed once the web server is up, before the bus loop starts: a SIGTERM in that window (a
    `docker stop` right after the start) ends the viewer with status 0, as one during the loop does (CI once
    caught the default handler killing it there: -15)."""
    from tests.conftest import free_port

    web, grpc = free_port(), free_port()
    p = procs.start(uwbf_cmd("viewer", "--connect", router, "--serve-web", str(web), "--grpc-port", str(grpc)))
    assert p.stdout.readline().startswith("live view: http://")
    p.send_signal(signal.SIGTERM)
    assert p.wait(30) == 0


def test_viewer_logs_a_flood_at_the_expected_rate_not_whole(procs, router, bus, tmp_path):
    """Issue 15.5: 5000 copies of one stale UWB sample amid 30 real ones reach the viewer; its recording keeps the
    real ones and about the expected rate of the rest (the flood once filled it with 31,392 samples)."""
    path = tmp_path / "flood.rrd"
    viewer = procs.start(uwbf_cmd("viewer", "--connect", router, "--save", str(path), "--flush-period-s", "0.2"))
    wait_for(lambda: alive(bus.session, "uwbf/*/alive/viewer"), timeout_s=20, what="the viewer's liveliness token")
    key = "uwbf/uav1/uwb/measurement"
    pub = bus.session.declare_publisher(key, encoding=zenoh.Encoding(encoding_for(UwbMeasurement)), congestion_control=zenoh.CongestionControl.BLOCK)
    stale = encode(UwbMeasurement(stamp=1.0, block=1, range_m=9.0, aoa_rad=0.0))
    t0 = time.monotonic()
    for i in range(30):
        pub.put(encode(UwbMeasurement(stamp=10.0 + 0.1 * i, block=100 + i, range_m=2.0, aoa_rad=0.0)))
        for _ in range(5000 // 30):
            pub.put(stale)
    sent_s = time.monotonic() - t0
    p = VehiclePaths("uav1")
    wait_for(lambda: live_rows(path).get(p.range_measured, 0) >= 30, timeout_s=20, what="the real samples in the .rrd")
    viewer.send_signal(signal.SIGTERM)
    assert viewer.wait(15) == 0
    rows = read_rows(path)[0][p.range_measured]
    # every real sample, plus the slack for samples that do not move on: 2 x 10 Hz per wall second, one second's
    # worth to start with
    assert 30 <= rows <= 30 + 20 + 20 * (sent_s + 1.0), (rows, sent_s)
    pub.undeclare()


def test_viewer_records_50_hz_state_at_the_display_rate_and_the_last_sample(procs, router, bus, tmp_path):
    """4 s of 50 Hz vehicle state, sent as fast as the bus takes it: the recording holds one state per 0.1 s of
    sample time (display_hz 10) and, after SIGTERM, the last state too (the recording ends where the flight did)."""
    path = tmp_path / "decimated.rrd"
    viewer = procs.start(uwbf_cmd("viewer", "--connect", router, "--save", str(path), "--flush-period-s", "0.2"))
    wait_for(lambda: alive(bus.session, "uwbf/*/alive/viewer"), timeout_s=20, what="the viewer's liveliness token")
    key = "uwbf/uav1/vehicle/state"
    pub = bus.session.declare_publisher(key, encoding=zenoh.Encoding(encoding_for(VehicleState)), congestion_control=zenoh.CongestionControl.BLOCK)
    stamps = [20.0 + 0.02 * k for k in range(199)]  # 20.00 .. 23.96 s
    for t in stamps:
        pub.put(encode(VehicleState(stamp=t, x_m=t - 20.0, y_m=0.0, z_m=-2.0, vx_m_s=1.0, vy_m_s=0.0, vz_m_s=0.0, armed=True, flight_mode="OFFBOARD")))
        time.sleep(0.001)
    p = VehiclePaths("uav1")
    wait_for(lambda: live_rows(path).get(p.drone, 0) >= 40, timeout_s=20, what="the decimated states in the .rrd")
    viewer.send_signal(signal.SIGTERM)
    assert viewer.wait(15) == 0, viewer.stderr.read()
    pub.undeclare()
    times = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
            if chunk.entity_path.lstrip("/") == p.drone and chunk.timeline_names:
                col = chunk.to_record_batch().column("sim_time").to_pylist()
                times += [v.total_seconds() if hasattr(v, "total_seconds") else v / 1e9 for v in col]
    times.sort()
    # slots 20.0, 20.1, .. 23.9 s: 40 states, the first of each slot; then the last one, 23.96 s
    assert len(times) == 41, times
    assert times[:40] == pytest.approx([20.0 + 0.1 * k for k in range(40)], abs=1e-6)
    assert times[-1] == pytest.approx(23.96, abs=1e-6)
    assert read_rows(path)[0][p.height_actual] == 41  # the height plot, sent in columns, has every logged state
