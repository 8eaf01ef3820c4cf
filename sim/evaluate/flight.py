"""A real flight's logs (the layout of shared/datasets/paper-flights: one value or one x,y,z row per line,
10 Hz, row i of every file the same instant), its set-up heights and the measurements an ideal device would
have made (from the mocap), and the target tracker replayed open loop on it: what `uwbf replay-flight`
(replay_flight.py) and the other-flight calibration (flight_fit.py) both need.

Frames: PX4 local NED for the drone; the mocap lab frame (z down) for the truth; the estimate is moved to the
lab frame with the mocap drone position at row 15, as the paper's plotting script did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from services.follower.tracker import REPLAY_TUNED_PARAMS, TargetTracker, TrackerParams
from services.geometry import wrap_pi_array

FIRST_ROW = 15  # the logger's start-up zeros end here
LAST_ROW = 1200  # the paper's plots end at t = 120 s (exclusive, as their script's slice)
DRIVER_RANGE_OFFSET_M = 0.10  # the paper's driver added this to the device's range
PAPER_ANTENNA_OFFSET_M = 0.24  # the paper's h_d, also what its plotting script used for the projection
FILES = {
    "t": "time_vec.csv",
    "range": "Uwb_range.csv",
    "aoa_deg": "Uwb_aoa.csv",
    "yaw": "yaw_estim.csv",
    "pos_est": "drone_xy_pos_estim.csv",
    "pos_mocap": "drone_xy_pos.csv",
    "target": "target_xy_pos.csv",
    "true_range": "ranges.csv",
    "true_angle_deg": "angles.csv",
}


class FlightError(ValueError):
    """A flight directory that cannot be replayed (the message names the file)."""


@dataclass(frozen=True)
class Flight:
    """One flight's logs as arrays (rows = 10 Hz instants). Units: s, m, rad (aoa_deg / true_angle_deg: deg)."""

    name: str
    t: np.ndarray
    range: np.ndarray  # slant, m, as logged (with the driver's +0.10 m)
    aoa_deg: np.ndarray
    yaw: np.ndarray  # PX4 yaw estimate, rad, NED
    pos_est: np.ndarray  # (n, 3) PX4 local NED
    pos_mocap: np.ndarray  # (n, 3) lab frame, z down
    target: np.ndarray  # (n, 3) lab frame, z down
    true_range: np.ndarray | None = None  # planar, m (mocap)
    true_angle_deg: np.ndarray | None = None  # AoA truth from mocap, deg


def load_flight(path: str | Path) -> Flight:
    """Reads the CSV files of one flight directory; raises FlightError naming a missing or bad file."""
    d = Path(path)
    if not d.is_dir():
        raise FlightError(f"{d}: not a directory")
    arrays = {}
    for key, fname in FILES.items():
        f = d / fname
        if not f.exists():
            if key in ("true_range", "true_angle_deg"):
                arrays[key] = None
                continue
            raise FlightError(f"{f}: missing")
        try:
            a = np.genfromtxt(f, delimiter=",", dtype=float)
        except ValueError as exc:
            raise FlightError(f"{f}: unreadable: {exc}") from None
        arrays[key] = a
    n = len(arrays["t"])
    for key, a in arrays.items():
        if a is None:
            continue
        want = (n, 3) if key in ("pos_est", "pos_mocap", "target") else (n,)
        if a.shape != want:
            raise FlightError(f"{d / FILES[key]}: shape {a.shape}, expected {want}")
    return Flight(name=d.name, **arrays)


def stale_rows(f: Flight) -> np.ndarray:
    """True where a row repeats the previous row's range AND AoA (the driver republished old values),
    and on the logger's start-up zeros (range 0)."""
    stale = np.zeros(len(f.t), dtype=bool)
    stale[1:] = (f.range[1:] == f.range[:-1]) & (f.aoa_deg[1:] == f.aoa_deg[:-1])
    stale |= ~(f.range > 0)
    return stale


TRUTH_GLITCH_TOL_M = 0.10  # the robot drives on a flat floor: its tag's mocap height stays within this of set-up


def truth_glitch_rows(f: Flight, tol_m: float = TRUTH_GLITCH_TOL_M, spread_rows: int = 0) -> np.ndarray:
    """True where the mocap TRUTH of the target is wrong: its height differs from the set-up height (row 15) by more
    than ``tol_m``. The robot drives on a flat floor, so its tag's height is fixed; a jump of half a metre (17-13-45
    rows 479-482 and 528-537: the tag 0.07 m below the lab origin, its x, y 0.3-0.5 m off and back) is the mocap's
    rigid-body fit losing the markers, not the robot. ``spread_rows``: also the rows that many after a glitch (a
    quantity averaged over the last spread_rows + 1 rows of truth, e.g. the true averaged angle, carries it).
    Rows before 15 are never flagged."""
    z = np.asarray(f.target[:, 2], dtype=float)
    bad = ~(np.abs(z - z[FIRST_ROW]) <= tol_m)
    bad[:FIRST_ROW] = False  # the logger's start-up zeros, not the truth (no row before 15 is ever used)
    if spread_rows > 0:
        out = bad.copy()
        for k in range(1, spread_rows + 1):
            out[k:] |= bad[:-k]
        bad = out
    return bad


def calibration_rows(f: Flight, average_n: int) -> np.ndarray:
    """True where a row can calibrate against the mocap truth: a fresh UWB sample whose averaged true angle (over
    the last ``average_n`` rows of truth) carries no mocap glitch (stale_rows, truth_glitch_rows)."""
    return ~stale_rows(f) & ~truth_glitch_rows(f, spread_rows=average_n - 1)


@dataclass(frozen=True)
class Geometry:
    """Heights of the replay, m: tag above the lab floor, the drone's reference point above the floor at
    take-off (so ground_z = + that in local NED), antenna above the drone's reference point."""

    tag_height_m: float
    ground_below_takeoff_m: float
    antenna_height_m: float = PAPER_ANTENNA_OFFSET_M


def setup_geometry(f: Flight, antenna_height_m: float = PAPER_ANTENNA_OFFSET_M) -> Geometry:
    """Heights measured once at set-up (row 15, before take-off, as the paper took its origin there)."""
    return Geometry(float(-f.target[FIRST_ROW, 2]), float(-f.pos_mocap[FIRST_ROW, 2]), antenna_height_m)


def true_measurements(f: Flight, g: Geometry, average_n: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """What an ideal device would have reported, from the mocap: (slant range m, averaged array angle rad).

    The angle is the two-antenna reading asin(cos(el) sin(az)) (az: mocap AoA truth), averaged over the
    firmware's ``average_n`` frames like the device's output, so a calibration fitted on it carries bias only.
    """
    d = f.target - f.pos_mocap
    d[:, 2] += g.antenna_height_m  # antenna above the drone's reference point (z down)
    planar = np.hypot(d[:, 0], d[:, 1])
    slant = np.sqrt(planar**2 + d[:, 2] ** 2)
    if f.true_angle_deg is not None:
        az = wrap_pi_array(np.deg2rad(f.true_angle_deg))
    else:
        az = wrap_pi_array(np.arctan2(d[:, 1], d[:, 0]) - f.yaw)
    el = np.arctan2(np.abs(d[:, 2]), planar)
    arr = np.arcsin(np.cos(el) * np.sin(az))
    if average_n > 1:
        k = np.ones(average_n) / average_n
        avg = np.convolve(arr, k, mode="full")[: len(arr)]
        avg[: average_n - 1] = arr[: average_n - 1]
    else:
        avg = arr
    return slant, avg


def run_tracker(f: Flight, params: TrackerParams = REPLAY_TUNED_PARAMS, calibration=None, rows: slice = slice(FIRST_ROW, LAST_ROW)) -> dict:
    """Runs the tracker open loop over ``rows``; returns lab-frame estimates (n, 2), their position
    covariance (n, 2, 2) and the tracker's innovation statistics. Rows before the first update are NaN."""
    g = setup_geometry(f, params.antenna_height_m)
    params = replace(params, tag_height_m=g.tag_height_m, ground_z_m=g.ground_below_takeoff_m)
    tr = TargetTracker(params, calibration)
    stale = stale_rows(f)
    n = len(f.t)
    est = np.full((n, 2), np.nan)
    cov = np.full((n, 2, 2), np.nan)
    offset = f.pos_mocap[FIRST_ROW, :2]
    for i in range(rows.start, min(rows.stop, n)):
        t = float(f.t[i])
        pose = f.pos_est[i]
        if stale[i]:
            tr.skip_frame(t, pose, float(f.yaw[i]))
        else:
            tr.update(t, float(f.range[i]) - DRIVER_RANGE_OFFSET_M, math.radians(float(f.aoa_deg[i])), pose, float(f.yaw[i]))
        e = tr.estimate(t)
        if e is not None:
            est[i] = e[0] + offset
            cov[i] = e[2][:2, :2]
    return {"est": est, "cov": cov, "stats": tr.info(), "stale_rows": int(stale[rows].sum())}


