"""`uwbf bench viewer`: the viewer's logging cost per sample (decoded sample -> Rerun entities in a .rrd file).

A scripted follow (state, truth, UWB, status at their real rates) is logged by the real SceneLogger into a file
sink; the cost decides how much faster than real time a simulation can run with the viewer keeping up.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from schemas import FollowerStatus, TruthPose, UwbMeasurement, VehicleState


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


def run(seconds: float) -> dict:
    import rerun as rr

    from services.viewer.scene import SceneLogger

    stream = scripted_follow(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        rec = rr.RecordingStream("uwb-follow-bench", recording_id="bench")
        rec.set_sinks(rr.FileSink(str(path)))
        logger = SceneLogger(rec)
        t0 = time.perf_counter()
        for k, (key, msg) in enumerate(stream):
            logger.log(key, msg, wall_s=1.8e9 + k * 0.005)
        dt = time.perf_counter() - t0
        rec.flush()
    per_us = dt / len(stream) * 1e6
    rate = len(stream) / seconds  # samples per simulated second of this stream
    return {"samples": len(stream), "us_per_sample": round(per_us, 1), "samples_per_s": round(len(stream) / dt), "keeps_up_to_speed_x": round((len(stream) / dt) / rate, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf bench viewer", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of scripted stream")
    parser.add_argument("--json", action="store_true")
    ns = parser.parse_args(argv)
    r = run(ns.seconds)
    if ns.json:
        print(json.dumps(r))
    else:
        print(f"viewer logging: {r['us_per_sample']} us per sample ({r['samples_per_s']} samples/s); "
              f"keeps up with a simulation at up to {r['keeps_up_to_speed_x']}x real time")
    return 0
