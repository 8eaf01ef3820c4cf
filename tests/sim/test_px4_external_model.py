"""The `px4-sitl` estimate grade (sim/vehicle/px4_sitl.py) against the real PX4 SITL session of data/px4-sih
and the fit runs of data/px4-sitl: the model, driven by the session's own setpoints, shows the estimate errors
the real PX4 showed (the height walk, the horizontal walk, the velocity-estimate error), and its take-off stall
delays the follow as it did."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim.evaluate import resolve, run_scenario
from sim.vehicle.params import VehicleParams
from sim.vehicle.px4_sitl import PX4_SITL_VEHICLE, fit_px4_sih, replay_errors
from sim.vehicle.sih import default_dataset_dir, load_session

DATA = default_dataset_dir()
pytestmark = pytest.mark.skipif(not (DATA / "setpoints.csv").exists(), reason=f"no PX4 SIH session at {DATA}")


@pytest.fixture(scope="module")
def stats():
    session = load_session(DATA)
    params = VehicleParams.from_cfg({"estimate": "px4-sitl", "takeoff_stall_prob": 0.0})
    return fit_px4_sih(DATA), [replay_errors(params, session, seed=s) for s in range(3)]


def _mean(runs, win, axis, what):
    return float(np.mean([r[win][axis][what] for r in runs]))


def test_the_height_estimate_walks_as_on_real_px4_in_the_estimates_frame(stats):
    from pathlib import Path

    from sim.vehicle.px4_sitl import fit_export

    real, runs = stats
    # in the estimate's own frame (SIH's truth about the estimator's origin: data/px4-sitl run-5, run-6) PX4's
    # height estimate has no session offset to speak of (-0.02 / -0.04 m in the air); the model's neither
    data = Path(__file__).resolve().parents[2] / "data" / "px4-sitl"
    ef = [fit_export(data / f"run-{n}", "estimate") for n in (5, 6)]
    real_mean = float(np.mean([e["air"]["z_m"]["mean"] for e in ef]))
    assert abs(real_mean) < 0.1
    for r in runs:
        assert r["air"]["z_m"]["mean"] == pytest.approx(real_mean, abs=0.15)
    # in the air it wanders more than the estimate does (std is frame-independent: 0.33 m in data/px4-sih, 0.26 /
    # 0.33 in run-5 / run-6): the model's walk is an EFFECTIVE 0.49 m (px4_sitl_grade.py: it stands for the true
    # height's wander, 0.46 m RMS over run-10..21, which the estimate sees only in part), so larger but not twice
    # as large; as slowly (4-7 s)
    assert 1.1 < _mean(runs, "air", "z_m", "std") / real["air"]["z_m"]["std"] < 1.8
    assert 1.1 < _mean(runs, "air", "z_m", "std") / float(np.mean([e["air"]["z_m"]["std"] for e in ef])) < 1.8
    assert 2.0 < _mean(runs, "air", "z_m", "tau_s") < 10.0


def test_the_horizontal_walk_and_the_velocity_error_match_the_session(stats):
    real, runs = stats

    def horiz(get):
        return float(np.hypot(get("x"), get("y")))

    # horizontal: the std over both axes, within 40 % (the session's mean is SIH's origin offset in its frame)
    real_pos = horiz(lambda a: real["air"][f"{a}_m"]["std"])
    model_pos = horiz(lambda a: _mean(runs, "air", f"{a}_m", "rms"))
    assert 0.6 < model_pos / real_pos < 1.4, (model_pos, real_pos)
    # ... and the RMS in the estimate's frame of the fit runs (data/px4-sitl run-5, run-6), within 40 %
    from pathlib import Path

    from sim.vehicle.px4_sitl import fit_export

    data = Path(__file__).resolve().parents[2] / "data" / "px4-sitl"
    ef = [fit_export(data / f"run-{n}", "estimate") for n in (5, 6)]
    real_ef = float(np.mean([horiz(lambda a: e["air"][f"{a}_m"]["rms"]) for e in ef]))
    assert 0.6 < model_pos / real_ef < 1.4, (model_pos, real_ef)
    real_vel = horiz(lambda a: real["air"][f"v{a}_m_s"]["std"])
    model_vel = horiz(lambda a: _mean(runs, "air", f"v{a}_m_s", "std"))
    assert 0.7 < model_vel / real_vel < 1.3, (model_vel, real_vel)
    # ... and on the ground PX4's velocity estimate is still: the model's velocity error starts in the air
    assert _mean(runs, "ground", "vx_m_s", "std") < 0.1


def test_the_velocity_response_scatter_grows_with_the_px4_sitl_estimate():
    """The true velocity's departure from the noise-free (mocap-grade) response to the same setpoints: the
    real session's truth and the px4-sitl model both scatter about it by more than the gps grade does."""
    session = load_session(DATA)
    from sim.vehicle.sih import real_trace, replay_session

    ref = replay_session(VehicleParams.from_cfg({"estimate": "mocap"}), session, seed=0)
    t0, t1 = session.mark("vx_0_to_1"), session.mark("stream_off")

    def scatter(tr):
        sel = (ref.t >= t0) & (ref.t < t1)
        vx = np.interp(ref.t[sel], tr.t, tr.vx) - ref.vx[sel]
        vy = np.interp(ref.t[sel], tr.t, tr.vy) - ref.vy[sel]
        return float(np.sqrt(np.mean(vx**2 + vy**2)))

    real = scatter(real_trace(session))
    px4 = np.mean([scatter(replay_session(VehicleParams.from_cfg({"estimate": "px4-sitl", "takeoff_stall_prob": 0.0}), session, seed=s)) for s in range(3)])
    gps = np.mean([scatter(replay_session(VehicleParams.from_cfg({"estimate": "gps"}), session, seed=s)) for s in range(3)])
    assert gps < px4
    assert 0.6 < px4 / real < 1.5, (px4, real, gps)


def test_the_take_off_stall_delays_the_follow_by_about_ten_seconds():
    sc = resolve("paper-sim-px4")
    assert sc.vehicle["estimate"] == "px4-sitl"

    def start(prob: float) -> float:
        # the offset's sign fixed (high, as in data/px4-sih): the stall is about the climb, not the sign
        s = dataclasses.replace(sc, vehicle={**sc.vehicle, "takeoff_stall_prob": prob, "gps_offset_random_sign": False})
        return run_scenario(s, 1, duration_s=30.0).metrics["follow_start_s"]

    plain, stalled = start(0.0), start(1.0)
    assert 6.0 < plain < 12.0
    assert 9.0 < stalled - plain < 17.0  # real PX4 run-10..27: 9.6 s mean without, 23.4-25.3 s with the stall
    # about half the real take-offs stalled (9 of 18 in run-10..27; data/px4-sitl/README.md counts them); the
    # model's p is effective: not every model stall delays the follow past 13 s
    assert 0.5 <= PX4_SITL_VEHICLE["takeoff_stall_prob"] <= 0.95


def test_px4_sitl_values_can_be_overridden_and_are_checked():
    p = VehicleParams.from_cfg({"estimate": "px4-sitl", "gps_offset_ned_m": [0.0, 0.0, -0.2]})
    assert p.gps_offset_ned_m == (0.0, 0.0, -0.2) and p.takeoff_stall_prob == PX4_SITL_VEHICLE["takeoff_stall_prob"]
    with pytest.raises(ValueError, match="takeoff_stall_prob"):
        VehicleParams.from_cfg({"estimate": "px4-sitl", "takeoff_stall_prob": 1.5})
    with pytest.raises(ValueError, match="gps_velocity_sigma_m_s"):
        VehicleParams.from_cfg({"gps_velocity_sigma_m_s": [0.1, 0.1, 0.1]})


def _write_ulog(path, topics) -> None:
    """A minimal ULog file (header, flag bits, formats, subscriptions, data; the format PX4 writes and pyulog
    reads): ``topics`` = {name: (fields [(c type, name)], rows [tuples, timestamp in us first])}."""
    import struct

    code = {"uint64_t": "Q", "float": "f", "double": "d", "bool": "?"}
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))

    def msg(kind: str, payload: bytes) -> None:
        out.extend(struct.pack("<HB", len(payload), ord(kind)) + payload)

    msg("B", bytes(40))
    for name, (fields, _rows) in topics.items():
        msg("F", (name + ":" + "".join(f"{ty} {fn};" for ty, fn in fields)).encode())
    data = []
    for i, (name, (fields, rows)) in enumerate(topics.items()):
        msg("A", struct.pack("<BH", 0, i) + name.encode())
        f = "<" + "".join(code[ty] for ty, _ in fields)
        data += [(r[0], struct.pack("<H", i) + struct.pack(f, *r)) for r in rows]
    for _t, payload in sorted(data, key=lambda x: x[0]):
        msg("D", payload)
    path.write_bytes(bytes(out))


def test_px4_ulog_truth_replaces_the_estimate_on_the_run_timeline(tmp_path):
    """--px4-ulog's path: a flight log on PX4's boot clock (here written from a px4-sitl model run: its estimate
    as vehicle_local_position, its truth as the ground truth, 500.25 s later) is placed on the run's timeline by
    matching the estimates, and the metrics against it are those of the model's own truth."""
    from sim.evaluate.metrics import compute_metrics
    from sim.external import UlogError, truth_traces_from_ulog

    res = run_scenario("paper-sim-px4", 3, duration_s=40.0)
    tr = res.traces
    boot = 500.25
    fields = [("uint64_t", "timestamp")] + [("float", k) for k in ("x", "y", "z", "vx", "vy", "vz", "heading")]

    def rows(t, pos, yaw):
        return [(int(round((ti + boot) * 1e6)), *map(float, p), 0.0, 0.0, 0.0, float(y)) for ti, p, y in zip(t, pos, yaw)]

    log = tmp_path / "run.ulg"
    _write_ulog(log, {"vehicle_local_position": (fields, rows(tr.vs_t, tr.vs_pos, tr.vs_yaw)),
                      "vehicle_local_position_groundtruth": (fields, rows(tr.tv_t, tr.tv_pos, tr.tv_yaw))})
    # what an external run records: the estimate as truth/vehicle
    as_run = dataclasses.replace(tr, tv_t=tr.vs_t, tv_pos=tr.vs_pos, tv_yaw=tr.vs_yaw)
    est_metrics = compute_metrics(as_run, res.spec)
    new, info = truth_traces_from_ulog(as_run, log)
    assert info["time_offset_s"] == pytest.approx(-boot, abs=0.01) and info["match_rms_m"] < 0.01
    m = compute_metrics(new, res.spec)
    for k in ("height_err_rms_m", "range_err_rms_m", "min_separation_m"):
        assert m[k] == pytest.approx(res.metrics[k], rel=0.02, abs=0.01), k
    # the estimate walks (0.3 m std): against it the height error looks far smaller than it is
    assert est_metrics["height_err_rms_m"] < 0.5 * m["height_err_rms_m"]
    # PX4's lockstep clock at 0.98x the wall clock (as SITL ran): found, and the truth lands where it belongs
    def rows_slow(t, pos, yaw):
        return [(int(round((ti / 0.98 + boot) * 1e6)), *map(float, p), 0.0, 0.0, 0.0, float(y)) for ti, p, y in zip(t, pos, yaw)]

    slow = tmp_path / "slow.ulg"
    _write_ulog(slow, {"vehicle_local_position": (fields, rows_slow(tr.vs_t, tr.vs_pos, tr.vs_yaw)),
                       "vehicle_local_position_groundtruth": (fields, rows_slow(tr.tv_t, tr.tv_pos, tr.tv_yaw))})
    new2, info2 = truth_traces_from_ulog(as_run, slow)
    assert info2["clock_rate"] == pytest.approx(0.98, abs=0.002) and info2["match_rms_m"] < 0.05, info2
    assert compute_metrics(new2, res.spec)["height_err_rms_m"] == pytest.approx(res.metrics["height_err_rms_m"], rel=0.03)
    # another flight's log is refused with the reason
    other = tmp_path / "other.ulg"
    shifted = tr.vs_pos + np.array([3.0, -2.0, 0.0])
    _write_ulog(other, {"vehicle_local_position": (fields, rows(tr.vs_t, shifted, tr.vs_yaw)),
                        "vehicle_local_position_groundtruth": (fields, rows(tr.tv_t, tr.tv_pos, tr.tv_yaw))})
    with pytest.raises(UlogError, match="does not match"):
        truth_traces_from_ulog(as_run, other)
    (tmp_path / "junk.ulg").write_bytes(b"not a log")
    with pytest.raises(UlogError, match="not a readable ULog|no vehicle_local_position"):
        truth_traces_from_ulog(as_run, tmp_path / "junk.ulg")


def test_ulog_truth_in_the_estimates_frame_is_sihs_truth_about_the_estimators_origin(tmp_path):
    """The offline form of px4-gateway --sim-truth: SIH's global ground truth projected about the estimator's
    origin (vehicle_local_position ref_lat / ref_lon / ref_alt) is SIH's local truth moved by the offset between
    the two origins (what PX4 SITL showed: -0.105, +0.133, -0.513 m, constant)."""
    from sim.devices.px4_wire import reproject
    from sim.vehicle.ulog import read_ulog_positions

    sih_origin = (47.397742, 8.545594, 488.0)
    offset = (-0.105, 0.133, -0.513)  # SIH's origin in the estimator's frame
    ekf_origin = reproject(sih_origin, -offset[0], -offset[1], -offset[2])
    t = np.arange(0.0, 20.0, 0.02)
    p = np.column_stack([3.0 * np.sin(0.3 * t), 20.0 * t / 20.0, -2.0 + 0.2 * np.cos(t)])
    us = [int(round((ti + 100.0) * 1e6)) for ti in t]
    lf = [("uint64_t", "timestamp")] + [("float", k) for k in ("x", "y", "z", "vx", "vy", "vz", "heading")]
    ef = lf + [("double", "ref_lat"), ("double", "ref_lon"), ("float", "ref_alt"), ("bool", "xy_global"), ("bool", "z_global")]
    gf = [("uint64_t", "timestamp"), ("double", "lat"), ("double", "lon"), ("float", "alt")]
    est = [(u, *(float(v) for v in pi + offset), 0.0, 0.0, 0.0, 0.0, *ekf_origin, True, True) for u, pi in zip(us, p)]
    loc = [(u, *map(float, pi), 0.0, 0.0, 0.0, 0.0) for u, pi in zip(us, p)]
    glob = [(u, *reproject(sih_origin, *map(float, pi))) for u, pi in zip(us, p)]
    log = tmp_path / "ef.ulg"
    _write_ulog(log, {"vehicle_local_position": (ef, est), "vehicle_local_position_groundtruth": (lf, loc),
                      "vehicle_global_position_groundtruth": (gf, glob)})
    d = read_ulog_positions(log)
    got = d["truth_estimate_frame"]
    assert len(got["t"]) == len(t)
    # the estimate here is exact in its own frame: the converted truth equals it (float32 altitude: < 0.1 mm)
    assert np.abs(got["pos"] - (p + np.array(offset))).max() < 2e-3
    assert np.abs(d["truth"]["pos"] - p).max() < 1e-4  # SIH's own frame is untouched
