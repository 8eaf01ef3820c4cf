"""The real PX4 SIH session (shared/datasets/px4-sih) replayed through the model, and the step figures.

``load_session(dir)`` reads the recorded traces; ``replay_session(params, session)`` drives a VehicleModel with
the session's own setpoints, commands and parameter change at their recorded times and returns its truth at
50 Hz on the session's clock (t_s); the ``*_metrics`` functions measure a step as the reference table does
(shared/reference/px4-sih-response.md), on either trace. Pure apart from ``load_session`` reading files.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from schemas import VehicleSetpoint
from services.geometry import wrap_pi
from sim.vehicle.model import VehicleModel
from sim.vehicle.params import VehicleParams

STEP_LEN_S = 6.5


def default_dataset_dir() -> Path:
    """data/px4-sih in the repository (the session ships there), else shared/datasets/px4-sih ($UWBF_SHARED,
    else the folder next to the repository)."""
    shipped = Path(__file__).resolve().parents[2] / "data" / "px4-sih"
    if (shipped / "setpoints.csv").exists():
        return shipped
    shared = os.environ.get("UWBF_SHARED")
    base = Path(shared) if shared else Path(__file__).resolve().parents[3] / "shared"
    return base / "datasets" / "px4-sih"


def _read(path: Path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(path, delimiter=",", names=True)
    return {n: np.asarray(a[n], float) for n in a.dtype.names}


@dataclass
class Session:
    """The recorded session on the driving script's clock (t_s, s)."""

    setpoints: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]  # with "t_s" mapped from time_boot_ms
    local: dict[str, np.ndarray]
    marks: dict[str, list[float]]  # mark -> times (a mark may repeat)
    events: list[tuple[float, str, str, str]] = field(default_factory=list)

    def mark(self, name: str, index: int = 0) -> float:
        return self.marks[name][index]

    def event_time(self, contains: str, after: float = 0.0) -> float | None:
        for t, _d, msg, detail in self.events:
            if t >= after and (contains in detail or contains in msg):
                return t
        return None


def load_session(directory: str | Path | None = None) -> Session:
    d = Path(directory) if directory is not None else default_dataset_dir()
    sp = _read(d / "setpoints.csv")
    lp = _read(d / "local_position.csv")
    tr = _read(d / "truth_local_position.csv")
    a, b = np.polyfit(lp["time_boot_ms"], lp["t_s"], 1)
    tr["t_s"] = a * tr["time_boot_ms"] + b
    marks: dict[str, list[float]] = {}
    with open(d / "marks.csv", newline="") as f:
        for row in csv.DictReader(f):
            marks.setdefault(row["mark"], []).append(float(row["t_s"]))
    events = []
    with open(d / "events.csv", newline="") as f:
        for row in csv.DictReader(f):
            events.append((float(row["t_s"]), row["direction"], row["message"], row["detail"]))
    return Session(setpoints=sp, truth=tr, local=lp, marks=marks, events=events)


@dataclass
class Trace:
    """A model run sampled at 50 Hz: truth in world NED plus what the commander showed."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    vz: np.ndarray
    yaw: np.ndarray
    modes: list[str]
    events: list  # VehicleEvent
    outcomes: dict[str, object] = field(default_factory=dict)
    roll: np.ndarray | None = None  # rad, FRD
    pitch: np.ndarray | None = None


def replay_session(params: VehicleParams | None = None, session: Session | None = None, dt_s: float = 0.01,
                   t_start: float = 21.0, t_end: float | None = None, seed: int = 0) -> Trace:
    """Drives a model through the session: its setpoints at their times, OFFBOARD at t_start, ARM at the
    arm_cmd mark, COM_OBL_RC_ACT = 4 when the session set it (163.9 s), until t_end (default: the end mark).
    COM_OBL_RC_ACT starts at PX4's default 0, as in the session, whatever ``params`` says."""
    s = session if session is not None else load_session()
    params = params if params is not None else VehicleParams()
    # the session's parameter history: PX4's default COM_OBL_RC_ACT 0 (the model's default is 4) until it set 4;
    # on a copy of the PX4 parameters, so the caller's params are left as they were
    params = replace(params, px4={**params.px4, "COM_OBL_RC_ACT": 0})
    veh = VehicleModel(params, np.random.default_rng(seed))
    sp = s.setpoints
    times = sp["t_s"]
    sps = [VehicleSetpoint(stamp=float(t), vx_m_s=float(vx), vy_m_s=float(vy), z_m=float(z), yaw_rad=float(yw))
           for t, vx, vy, z, yw in zip(times, sp["vx_mps"], sp["vy_mps"], sp["z_m"], sp["yaw_rad"])]
    t_arm = s.mark("arm_cmd")
    t_param = s.event_time("COM_OBL_RC_ACT=4") or 163.9
    t_end = s.mark("end") if t_end is None else t_end
    n = int(round((t_end - t_start) / dt_s))
    out_every = max(1, round(0.02 / dt_s))
    rows = []
    modes = []
    events = []
    outcomes: dict[str, object] = {}
    k = int(np.searchsorted(times, t_start))
    did_arm = did_param = False
    outcomes["offboard"] = veh.command(t_start, "offboard")
    for i in range(n):
        t = t_start + i * dt_s
        while k < len(sps) and times[k] <= t + 1e-9:
            veh.apply_setpoint(float(times[k]), sps[k])
            k += 1
        if not did_arm and t >= t_arm:
            outcomes["arm"] = veh.command(t, "arm")
            did_arm = True
        if not did_param and t >= t_param:
            veh.params["COM_OBL_RC_ACT"] = 4
            did_param = True
        veh.step(t, dt_s)
        events.extend(veh.drain_events())
        if i % out_every == 0:
            rows.append((t + dt_s, *veh.position_ned, *veh.velocity_ned, veh.yaw_rad, *veh.roll_pitch_rad))
            modes.append(veh.mode)
    a = np.array(rows)
    return Trace(t=a[:, 0], x=a[:, 1], y=a[:, 2], z=a[:, 3], vx=a[:, 4], vy=a[:, 5], vz=a[:, 6], yaw=a[:, 7],
                 modes=modes, events=events, outcomes=outcomes, roll=a[:, 8], pitch=a[:, 9])


def real_trace(session: Session) -> Trace:
    """The session's ground truth as a Trace (heading as yaw)."""
    tr = session.truth
    return Trace(t=tr["t_s"], x=tr["x_m"], y=tr["y_m"], z=tr["z_m"], vx=tr["vx_mps"], vy=tr["vy_mps"],
                 vz=tr["vz_mps"], yaw=tr["heading_rad"], modes=[], events=[])


# ---------------------------------------------------------------------------------------------- figures
def _window(t: np.ndarray, v: np.ndarray, t0: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    m = (t >= t0) & (t <= t0 + length)
    return t[m] - t0, v[m]


def _first_cross(tw: np.ndarray, frac: np.ndarray, level: float) -> float:
    idx = np.nonzero(frac >= level)[0]
    if len(idx) == 0:
        return math.nan
    i = idx[0]
    if i == 0:
        return float(tw[0])
    f0, f1 = frac[i - 1], frac[i]
    return float(tw[i - 1] + (level - f0) / (f1 - f0) * (tw[i] - tw[i - 1])) if f1 != f0 else float(tw[i])


def _smooth_rate(tw: np.ndarray, v: np.ndarray, span_s: float = 0.1) -> np.ndarray:
    """Derivative over +-span/2 (central difference on a resampled 100 Hz grid)."""
    if len(tw) < 3:
        return np.zeros_like(v)
    g = np.arange(tw[0], tw[-1], 0.01)
    vg = np.interp(g, tw, v)
    k = max(1, int(round(span_s / 0.02)))
    d = np.zeros_like(vg)
    d[k:-k] = (vg[2 * k:] - vg[:-2 * k]) / (g[2 * k:] - g[:-2 * k])
    return np.interp(tw, g, d)


def step_metrics(t: np.ndarray, v: np.ndarray, t0: float, target: float, length: float = STEP_LEN_S,
                 rate: np.ndarray | None = None) -> dict[str, float]:
    """A step of ``v`` toward ``target`` applied at ``t0``: dead time (to 10 %), t63, t90, peak rate,
    overshoot (fraction of the step), the value after 6 s. The step starts from the value at t0. ``rate``:
    the measured derivative (e.g. vz for a z step) for the peak rate, else the smoothed derivative of v."""
    tw, vw = _window(t, v, t0, length)
    v0 = float(np.interp(t0, t, v))
    dv = target - v0
    frac = (vw - v0) / dv
    rate = _smooth_rate(tw, vw) if rate is None else _window(t, rate, t0, length)[1]
    return {
        "dead_s": _first_cross(tw, frac, 0.1),
        "t63_s": _first_cross(tw, frac, 0.63),
        "t90_s": _first_cross(tw, frac, 0.9),
        "peak_rate": float(np.max(np.abs(rate))) if len(rate) else math.nan,
        "overshoot_frac": float(max(0.0, np.max(frac) - 1.0)),
        "after_6s": float(np.interp(t0 + 6.0, t, v)),
        "v0": v0,
    }


def yaw_metrics(t: np.ndarray, yaw: np.ndarray, t0: float, target: float, length: float = STEP_LEN_S) -> dict[str, float]:
    """A yaw step toward ``target`` (rad) the short way: delay (moved by 2 deg), t63, peak rate (deg/s),
    overshoot (deg), time after which the error stays within 2 deg."""
    tw, yw = _window(t, yaw, t0, length)
    y0 = float(yw[0])
    dy = wrap_pi(target - y0)
    rel = np.unwrap(yw) - y0  # progress from the start
    if abs(abs(dy) - math.pi) < 0.05 and len(rel):  # half a turn: whichever way it went
        dy = math.copysign(abs(dy), float(rel[np.argmax(np.abs(rel))]))
    frac = rel / dy
    moved = np.nonzero(np.abs(rel) > math.radians(2.0))[0]
    rate = _smooth_rate(tw, np.unwrap(yw))
    err_deg = np.degrees(np.abs(np.array([wrap_pi(target - a) for a in yw])))
    outside = np.nonzero(err_deg > 2.0)[0]
    settle = float(tw[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(tw) else (math.nan if len(outside) else 0.0)
    return {
        "delay_s": float(tw[moved[0]]) if len(moved) else math.nan,  # moved by 2 deg
        "t63_s": _first_cross(tw, frac, 0.63),
        "peak_rate_deg_s": float(np.degrees(np.max(np.abs(rate)))),
        "overshoot_deg": float(max(0.0, np.degrees((np.max(frac) - 1.0) * abs(dy)))),
        "settle_2deg_s": settle,
    }


def takeoff_metrics(trace: Trace, t_arm: float, z_sp: float = -2.0) -> dict[str, float]:
    """Take-off from the arm command: take-off detected (event), lift-off (1 cm up), peak climb and its time,
    first time within 0.1 m of the setpoint, overshoot above it (m)."""
    tw, zw = _window(trace.t, trace.z, t_arm, 15.0)
    _, vzw = _window(trace.t, trace.vz, t_arm, 15.0)
    z0 = zw[0]
    up = np.nonzero(zw < z0 - 0.01)[0]
    lift = float(tw[up[0]]) if len(up) else math.nan
    i_peak = int(np.argmin(vzw))
    near = np.nonzero(np.abs(zw - z_sp) <= 0.1)[0]
    det = next((e.stamp - t_arm for e in trace.events if e.kind == "status_text" and e.text == "Takeoff detected"), math.nan)
    return {
        "detected_s": float(det),
        "liftoff_s": lift,
        "peak_climb_m_s": float(-vzw[i_peak]),
        "peak_climb_at_s": float(tw[i_peak]),
        "within_0p1_s": float(tw[near[0]]) if len(near) else math.nan,
        "overshoot_m": float(max(0.0, z_sp - np.min(zw))),
    }
