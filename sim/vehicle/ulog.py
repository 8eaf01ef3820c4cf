"""PX4's flight log (ULog): its estimate and ground truth as arrays, for the px4-sitl estimate grade's fit
(px4_sitl.py) and the truth of an external run (sim/external.py). NED, SI; times in s of PX4 boot time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


class UlogError(Exception):
    """The ULog cannot be used (missing, unreadable, no ground truth): a one-line reason."""


def find_ulog(path: str | Path, newer_than: float | None = None) -> Path:
    """``path`` itself if a file, else the newest ``*.ulg`` under the folder (modified after ``newer_than``, a
    time.time(), when given: the log of this run, not an older one)."""
    p = Path(path)
    if p.is_file():
        return p
    if not p.is_dir():
        raise UlogError(f"{p}: no such file or folder")
    logs = [q for q in p.rglob("*.ulg") if newer_than is None or q.stat().st_mtime >= newer_than]
    if not logs:
        raise UlogError(f"{p}: no .ulg file{' written during this run' if newer_than is not None else ''}")
    return max(logs, key=lambda q: q.stat().st_mtime)


def read_ulog_positions(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """The estimate (vehicle_local_position) and the ground truth (vehicle_local_position_groundtruth, and the
    ground-truth attitude's heading when logged) of a ULog: {"estimate"|"truth": {"t": s of PX4 boot time,
    "pos": (n, 3) NED m, "vel": (n, 3) m/s, "yaw": rad}}."""
    try:
        from pyulog import ULog
    except ImportError:
        raise UlogError("reading a ULog needs pyulog: pip install -e '.[px4]'") from None
    try:
        ulog = ULog(str(path), ["vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth",
                                "vehicle_global_position_groundtruth"])
    except Exception as exc:  # pyulog raises plain exceptions on a truncated or foreign file
        raise UlogError(f"{path}: not a readable ULog ({exc})") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    out = {}
    for key, name in (("estimate", "vehicle_local_position"), ("truth", "vehicle_local_position_groundtruth")):
        d = topics.get(name)
        if d is None or len(d["timestamp"]) == 0:
            raise UlogError(f"{path}: no {name} in the log (SIH logs it; set SDLOG_PROFILE to include it)")
        yaw = d["heading"] if "heading" in d else np.zeros(len(d["timestamp"]))
        out[key] = {"t": d["timestamp"] * 1e-6, "pos": np.column_stack([d["x"], d["y"], d["z"]]),
                    "vel": np.column_stack([d["vx"], d["vy"], d["vz"]]), "yaw": np.asarray(yaw, float)}
    ef = _truth_in_estimate_frame(topics)
    if ef is not None:
        out["truth_estimate_frame"] = ef
    att = topics.get("vehicle_attitude_groundtruth")
    if att is not None and len(att["timestamp"]):
        w, x, y, z = (att[f"q[{i}]"] for i in range(4))
        yaw_t = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        tt = att["timestamp"] * 1e-6
        for k in ("truth", "truth_estimate_frame"):
            tr = out.get(k)
            if tr is None:
                continue
            tr["yaw"] = np.interp(tr["t"], tt, np.unwrap(yaw_t))
            tr["yaw"] = (tr["yaw"] + math.pi) % (2 * math.pi) - math.pi
    return out


def _truth_in_estimate_frame(topics: dict) -> dict | None:
    """SIH's global ground truth (vehicle_global_position_groundtruth) in the ESTIMATE's local NED frame: projected
    about the estimator's origin (vehicle_local_position ref_lat / ref_lon / ref_alt, the origin in force at each
    sample) as the gateway's --sim-truth does live (services/px4_gateway/sim_truth.py); velocities from
    vehicle_local_position_groundtruth. None when the log lacks the global truth or the estimate never had an origin."""
    from services.px4_gateway.sim_truth import GlobalOrigin, project_ned

    g, e, lt = topics.get("vehicle_global_position_groundtruth"), topics.get("vehicle_local_position"), topics.get("vehicle_local_position_groundtruth")
    if g is None or e is None or lt is None or "ref_lat" not in e or len(g["timestamp"]) == 0:
        return None
    ok = (e["xy_global"] > 0) & (e["z_global"] > 0) if "xy_global" in e else np.isfinite(e["ref_lat"])
    if not ok.any():
        return None
    et, rlat, rlon, ralt = e["timestamp"][ok], e["ref_lat"][ok], e["ref_lon"][ok], e["ref_alt"][ok]
    gt = g["timestamp"]
    keep = gt >= et[0]
    gt = gt[keep]
    idx = np.searchsorted(et, gt, side="right") - 1  # the origin in force at each truth sample
    pos = np.empty((len(gt), 3))
    for j, (i, la, lo, al) in enumerate(zip(idx, g["lat"][keep], g["lon"][keep], g["alt"][keep])):
        pos[j] = project_ned(GlobalOrigin(float(rlat[i]), float(rlon[i]), float(ralt[i])), float(la), float(lo), float(al))
    vt = lt["timestamp"] * 1e-6
    vel = np.column_stack([np.interp(gt * 1e-6, vt, lt[k]) for k in ("vx", "vy", "vz")])
    return {"t": gt * 1e-6, "pos": pos, "vel": vel, "yaw": np.zeros(len(gt))}
