"""`uwbf bench viewer`: the viewer's logging cost per sample (decoded sample -> Rerun entities in a .rrd file).

A scripted follow (state, truth, UWB, status at their real rates) goes through the viewer's decimation to the
display rate and the real SceneLogger into a file sink; the cost per sample arriving decides how much faster
than real time a simulation can run with the viewer keeping up.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from schemas import FollowerStatus, TruthPose, UwbMeasurement, VehicleState
from schemas.keys import parse_key
from services.viewer.decimate import DEFAULT_DISPLAY_HZ, Decimator


def scripted_follow(seconds: float) -> list[tuple[str, object]]:
    """A drone 1.5 m behind a target walking +x at 1.4 m/s: 50 Hz state and truth, 10 Hz UWB and status."""
    out: list[tuple[str, object]] = []
    for k in range(int(seconds * 50)):
        t = k * 0.02
        tx = 2.3 + 1.4 * t
        out.append(("uwbf/uav1/vehicle/state", VehicleState(stamp=t, x_m=tx - 1.5, y_m=0.0, z_m=-2.0, vx_m_s=1.4, vy_m_s=0.0, vz_m_s=0.0, armed=True, flight_mode="OFFBOARD")))
        out.append(("uwbf/uav1/truth/target", TruthPose(stamp=t, x_m=tx, y_m=0.0, z_m=-2.0, body="target")))
        if k % 5 == 0:
            block = k // 5
            out.append(("uwbf/uav1/uwb/measurement", UwbMeasurement(stamp=t, block=block, range_m=1.5 + 0.01 * math.sin(t), aoa_rad=0.02, fom=100)))
            out.append(("uwbf/uav1/follower/status", FollowerStatus(stamp=t, mode="follow", planar_range_m=1.5, range_error_m=0.0, aoa_rad=0.02, theta_rad=0.02, target_x_m=tx + 0.02, target_y_m=0.01, z_cmd_m=-2.0)))
    return out


def run(seconds: float, display_hz: float = DEFAULT_DISPLAY_HZ, plot_batch_s: float | None = None) -> dict:
    """Times the stream through the decimation and the SceneLogger (plot_batch_s None: the viewer's default)."""
    import rerun as rr

    from services.viewer.scene import DEFAULT_PLOT_BATCH_S, SceneLogger

    stream = [(key, parse_key(key).topic, msg) for key, msg in scripted_follow(seconds)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        rec = rr.RecordingStream("uwb-follow-bench", recording_id="bench")
        rec.set_sinks(rr.FileSink(str(path)))
        logger = SceneLogger(rec, plot_batch_s=DEFAULT_PLOT_BATCH_S if plot_batch_s is None else plot_batch_s)
        decimator: Decimator[tuple[str, object]] = Decimator(display_hz)
        logged = 0
        t0, cpu0 = time.perf_counter(), time.process_time()
        for k, (key, topic, msg) in enumerate(stream):
            if decimator.offer(key, topic, msg.stamp, (key, msg)):
                logger.log(key, msg, wall_s=1.8e9 + k * 0.005)
                logged += 1
        for key, msg in decimator.take_all_pending():  # the last sample of each stream, as at a stop
            logger.log(key, msg, wall_s=1.8e9 + len(stream) * 0.005)
            logged += 1
        logger.flush_plots()
        rec.flush()
        dt, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    per_us = dt / len(stream) * 1e6
    rate = len(stream) / seconds  # samples per simulated second of this stream
    return {"samples": len(stream), "logged": logged, "display_hz": display_hz, "us_per_sample": round(per_us, 1), "cpu_us_per_sample": round(cpu / len(stream) * 1e6, 1), "samples_per_s": round(len(stream) / dt), "keeps_up_to_speed_x": round((len(stream) / dt) / rate, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf bench viewer", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of scripted stream")
    parser.add_argument("--display-hz", type=float, default=DEFAULT_DISPLAY_HZ, help="the viewer's display rate, Hz (0: every sample)")
    parser.add_argument("--plot-batch-s", type=float, default=None, help="receive time over which plot values are sent as one column, s (0: each at once; default the viewer's)")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    if not ns.seconds > 0 or not ns.display_hz >= 0 or (ns.plot_batch_s is not None and not ns.plot_batch_s >= 0):
        parser.error("--seconds must be > 0, --display-hz and --plot-batch-s >= 0")
    r = run(ns.seconds, ns.display_hz, ns.plot_batch_s)
    if ns.json:
        print(json.dumps(r))
    else:
        print(f"viewer logging at display rate {r['display_hz']:g} Hz: {r['logged']} of {r['samples']} samples logged; "
              f"{r['us_per_sample']} us per sample arriving ({r['cpu_us_per_sample']} us of CPU, every thread; {r['samples_per_s']} samples/s); "
              f"keeps up with a simulation at up to {r['keeps_up_to_speed_x']}x real time")
    return 0
