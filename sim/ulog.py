"""PX4's flight log (ULog, read with pyulog): its estimate and ground truth, and its clock mapped onto a run's.

Used by `uwbf sim --px4 --px4-ulog` (sim/external.py: the metrics against PX4's own ground truth) and by the
PX4 SITL estimate fit (sim/vehicle/px4_sitl.py). Pure apart from reading the file; imports nothing of sim.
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
        ulog = ULog(str(path), ["vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth"])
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
    att = topics.get("vehicle_attitude_groundtruth")
    if att is not None and len(att["timestamp"]):
        w, x, y, z = (att[f"q[{i}]"] for i in range(4))
        yaw_t = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        tt = att["timestamp"] * 1e-6
        tr = out["truth"]
        tr["yaw"] = np.interp(tr["t"], tt, np.unwrap(yaw_t))
        tr["yaw"] = (tr["yaw"] + math.pi) % (2 * math.pi) - math.pi
    return out


def ulog_time_offset(log_t: np.ndarray, log_pos: np.ndarray, bus_t: np.ndarray, bus_pos: np.ndarray,
                     search_s: float | None = None, centre: float | None = None) -> tuple[float, float]:
    """The offset ``d`` (s) with bus time = log time + d that best matches the log's estimate to the estimate
    the gateway published (the same PX4 estimate, on two clocks): a coarse grid, then a fine one. Returns
    (d, RMS of the position difference at d, m). Raises UlogError when the two do not overlap."""
    if len(log_t) < 10 or len(bus_t) < 10:
        raise UlogError("too few samples to match the log with the run")
    # the coarse offset: align the starts (the log starts at PX4's boot or arming), search around it
    base = bus_t[0] - log_t[0] if centre is None else centre
    span = search_s if search_s is not None else max(bus_t[-1] - bus_t[0], log_t[-1] - log_t[0]) + 5.0
    sel = np.linspace(0, len(bus_t) - 1, min(len(bus_t), 600)).astype(int)
    bt, bp = bus_t[sel], bus_pos[sel]

    def cost(d: float) -> float:
        tl = bt - d
        ok = (tl >= log_t[0]) & (tl <= log_t[-1])
        if ok.sum() < max(10, 0.3 * len(bt)):
            return math.inf
        lp = np.column_stack([np.interp(tl[ok], log_t, log_pos[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((lp - bp[ok]) ** 2, axis=1))))

    best = (math.inf, base)
    for step, half in ((0.5, span), (0.02, 1.0), (0.002, 0.05)):
        centre = best[1]
        for d in np.arange(centre - half, centre + half + step / 2, step):
            c = cost(float(d))
            if c < best[0]:
                best = (c, float(d))
    if not math.isfinite(best[0]):
        raise UlogError("the log and the run do not overlap in time (another flight's log?)")
    return best[1], best[0]


def ulog_time_map(log_t: np.ndarray, log_pos: np.ndarray, bus_t: np.ndarray, bus_pos: np.ndarray,
                  max_rate_error: float = 0.05) -> tuple[float, float, float]:
    """bus time = rate * log time + offset: PX4's lockstep clock need not run at the wall clock's rate (SITL ran
    at about 0.98x). From the best offset at rate 1 (``ulog_time_offset``), a search over the rate (pivoting
    about the run's middle, where that offset holds best) and the offset near it. Returns (rate, offset s,
    RMS of the position difference with that map, m)."""
    d0, r0 = ulog_time_offset(log_t, log_pos, bus_t, bus_pos)
    sel = np.linspace(0, len(bus_t) - 1, min(len(bus_t), 600)).astype(int)
    bt, bp = bus_t[sel], bus_pos[sel]

    def cost(rate: float, d: float) -> float:
        tl = (bt - d) / rate
        ok = (tl >= log_t[0]) & (tl <= log_t[-1])
        if ok.sum() < max(10, 0.3 * len(bt)):
            return math.inf
        lp = np.column_stack([np.interp(tl[ok], log_t, log_pos[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((lp - bp[ok]) ** 2, axis=1))))

    tm = 0.5 * (bt[0] + bt[-1])
    best = (r0, 1.0, d0)
    for r_step, d_half, d_step in ((0.002, 0.6, 0.05), (0.0002, 0.06, 0.005)):
        r_c, d_c = best[1], best[2]
        lm = (tm - d_c) / r_c  # the log time matched to the run's middle
        for rate in np.arange(r_c - (max_rate_error if r_step > 0.001 else 0.003), r_c + (max_rate_error if r_step > 0.001 else 0.003) + r_step / 2, r_step):
            d_piv = tm - rate * lm
            for d in np.arange(d_piv - d_half, d_piv + d_half + d_step / 2, d_step):
                c = cost(float(rate), float(d))
                if c < best[0]:
                    best = (c, float(rate), float(d))
    return best[1], best[2], best[0]


def truth_traces_from_ulog(traces, path: str | Path):
    """``traces`` (on the run's timeline) with truth/vehicle replaced by PX4's ground truth from the ULog at
    ``path``; returns (traces, info: the offset, the match residual, the log's name)."""
    import dataclasses

    d = read_ulog_positions(path)
    if len(traces.vs_t) < 10:
        raise UlogError("the run recorded too few vehicle states to place the log on its timeline")
    rate, off, resid = ulog_time_map(d["estimate"]["t"], d["estimate"]["pos"], traces.vs_t, traces.vs_pos)
    if resid > 0.5:
        raise UlogError(f"{path}: its estimate does not match the run's vehicle/state (best {resid:.2f} m RMS): another flight's log?")
    tr = d["truth"]
    new = dataclasses.replace(traces, tv_t=rate * tr["t"] + off, tv_pos=tr["pos"], tv_yaw=tr["yaw"])
    return new, {"ulog": str(path), "time_offset_s": round(off, 4), "clock_rate": round(rate, 5), "match_rms_m": round(resid, 4)}
