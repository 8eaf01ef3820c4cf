"""`python -m sim.evaluate.replay_study FLIGHT_A FLIGHT_B`: what the tracker could and could not gain on the real
flights (issue 16), each idea fitted on one flight and judged on the other (each calibrated from the other,
exactly as `uwbf replay-flight --calibrate-from`).

Rows are labelled by what they may use:

* ``online``: only what the drone has in flight (its PX4 pose and yaw, the UWB samples, the tracker's state);
  any table is fitted on the OTHER flight with the same online input computed there;
* ``oracle``: uses the motion capture of the judged flight (the robot's true heading or speed, the true angle
  error): not usable online; it bounds what a perfect estimate of that quantity would give;
* ``bound``: an optimistic bound of another kind (settings tuned on the judged flight itself, a future sample).

Each row gives the tracker's 2-D RMS and worst axis, the calibrated raw method's with the same AoA correction
(where a row corrects the angle; the selected AoA jitter correction too, which a row's own angle correction
replaces), and the AoA error RMS left on the judged flight (true averaged array angle minus the corrected
measurement, fresh rows 15..1200, the constant offset removed by the other flight's calibration). Errors leave out
the rows where the mocap truth is wrong (flight.truth_glitch_rows). Frames and rows as in flight.py. Pure helpers
at the top; ``study`` runs one direction.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from services.follower.tracker import TargetTracker, TrackerParams
from sim.evaluate import flight as fl
from sim.evaluate import flight_fit as ff
from sim.evaluate.replay_flight import error_metrics, paper_raw_calibrated_estimate, worst_axis

TABLE_BIN_DEG = 10.0  # bins of the tag-orientation table (relative heading), deg
TABLE_MIN_COUNT = 15  # fewest fresh rows a bin needs to get a value


# ---------------------------------------------------------------------------------------------- pure helpers
def causal_mean(a: np.ndarray, n: int) -> np.ndarray:
    """Mean of a[i-n+1 .. i] (fewer at the start): what an online filter has at row i."""
    a = np.asarray(a, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(a)])
    i = np.arange(len(a))
    j = np.maximum(0, i - n + 1)
    return (c[i + 1] - c[j]) / (i + 1 - j)


def centred_mean(a: np.ndarray, n: int) -> np.ndarray:
    """Mean over n rows centred on each row (edges padded): uses the future, for oracles only."""
    a = np.asarray(a, dtype=float)
    return np.convolve(np.pad(a, (n // 2, n - 1 - n // 2), mode="edge"), np.ones(n) / n, mode="valid")


def fill_gaps(xy: np.ndarray) -> np.ndarray:
    """Rows with a NaN take the last finite row before them (the first finite row for those before it)."""
    out = np.array(xy, dtype=float)
    ok = np.all(np.isfinite(out), axis=1)
    if not ok.any():
        raise ValueError("no finite row to fill from")
    idx = np.where(ok, np.arange(len(out)), 0)
    idx = np.maximum.accumulate(idx)
    idx[: int(np.argmax(ok))] = int(np.argmax(ok))
    return out[idx]


def slow_fast_split(est_xy: np.ndarray, f: fl.Flight, window_rows: int = 20) -> dict:
    """2-D RMS (m) of an estimate's lab-frame error against the mocap target, split into its slow part (centred
    ``window_rows`` mean of the error) and the rest (fast), over rows 15..1200 less half a window at each end and
    the truth's glitches (with a window's spread). Gaps in the estimate are filled (fill_gaps) first."""
    e = fill_gaps(est_xy) - f.target[:, :2]
    slow = np.column_stack([centred_mean(e[:, 0], window_rows), centred_mean(e[:, 1], window_rows)])
    h = window_rows // 2
    m = np.zeros(len(e), dtype=bool)
    m[fl.FIRST_ROW + h : fl.LAST_ROW - h] = True
    g = fl.truth_glitch_rows(f)
    near = g.copy()  # a glitch and the half window either side of it (the centred mean carries it there)
    for k in range(1, h + 1):
        near[k:] |= g[:-k]
        near[:-k] |= g[k:]
    m &= ~near
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x[m] ** 2, axis=1))))  # noqa: E731
    return {"total_m": rms(e), "slow_m": rms(slow), "fast_m": rms(e - slow), "window_rows": window_rows}


def fresh_mask(f: fl.Flight) -> np.ndarray:
    """Rows 15..1200 that carry a fresh UWB sample."""
    m = np.zeros(len(f.t), dtype=bool)
    m[fl.FIRST_ROW : fl.LAST_ROW] = True
    return m & ~fl.stale_rows(f)


def aoa_error_rad(f: fl.Flight, average_n: int = 10) -> np.ndarray:
    """True averaged array angle (mocap) minus the measured AoA, rad, per row (the correction a perfect table gives)."""
    _, avg = fl.true_measurements(f, fl.setup_geometry(f), average_n)
    return avg - np.deg2rad(f.aoa_deg)


def with_aoa_correction(f: fl.Flight, corr_rad: np.ndarray) -> fl.Flight:
    """A copy of the flight whose fresh rows' AoA carry ``corr_rad``; a stale row repeats the previous row's
    corrected angle, so that stale_rows finds the same rows."""
    stale = fl.stale_rows(f)
    a = np.array(f.aoa_deg, dtype=float)
    c = np.rad2deg(np.asarray(corr_rad, dtype=float))
    for i in range(1, len(a)):
        a[i] = a[i - 1] if stale[i] else f.aoa_deg[i] + c[i]
    return replace(f, aoa_deg=a)


def heading_from_track(xy: np.ndarray, window_rows: int, min_speed_m_s: float = 0.05, dt_s: float = 0.1) -> np.ndarray:
    """Causal heading (rad) of a planar track: the direction of xy[i] - xy[i - window], held while the chord's
    speed is below ``min_speed_m_s`` (or above 1 m/s: a glitch); 0 before the first motion."""
    xy = np.asarray(xy, dtype=float)
    v = np.zeros_like(xy)
    v[window_rows:] = (xy[window_rows:] - xy[:-window_rows]) / (window_rows * dt_s)
    sp = np.hypot(v[:, 0], v[:, 1])
    h = np.arctan2(v[:, 1], v[:, 0])
    out = np.zeros(len(xy))
    last = 0.0
    for i in range(len(xy)):
        if min_speed_m_s < sp[i] < 1.0:
            last = h[i]
        out[i] = last
    return out


def heading_from_path(xy: np.ndarray, length_m: float, max_rows: int = 600) -> np.ndarray:
    """Causal path-tangent heading (rad): the direction from the latest earlier point at least ``length_m`` away
    to the current one (over at most ``max_rows``), held when there is none; NaN before the first."""
    xy = np.asarray(xy, dtype=float)
    ok = np.all(np.isfinite(xy), axis=1)
    out = np.full(len(xy), np.nan)
    last = math.nan
    for i in range(len(xy)):
        if ok[i]:
            lo = max(0, i - max_rows)
            d = xy[lo:i] - xy[i]
            far = np.flatnonzero(np.all(np.isfinite(d), axis=1) & (np.hypot(d[:, 0], d[:, 1]) >= length_m))
            if len(far):
                e = xy[i] - xy[lo + far[-1]]
                last = math.atan2(e[1], e[0])
        out[i] = last
    return out


def kinematic_heading(f: fl.Flight, window_rows: int, aoa_offset_rad: float = 0.0) -> np.ndarray:
    """Online heading of the target relative to the line of sight (rad) from the drone's kinematics: the target's
    velocity along the line of sight is the range rate plus the drone's radial velocity, across it the range
    times the yaw rate (the follower keeps the target ahead) plus the drone's lateral velocity; causal means
    over ``window_rows``. PX4 yaw and position, the measured range and AoA only."""
    yaw = np.unwrap(f.yaw)
    yaw_rate = causal_mean(np.gradient(yaw) * 10.0, window_rows)
    vx = causal_mean(np.gradient(f.pos_est[:, 0]) * 10.0, window_rows)
    vy = causal_mean(np.gradient(f.pos_est[:, 1]) * 10.0, window_rows)
    los = f.yaw + np.deg2rad(f.aoa_deg) + aoa_offset_rad
    v_par = vx * np.cos(los) + vy * np.sin(los)
    v_perp = -vx * np.sin(los) + vy * np.cos(los)
    r = f.range - fl.DRIVER_RANGE_OFFSET_M
    r_dot = causal_mean(np.gradient(r) * 10.0, window_rows)
    return np.arctan2(r * yaw_rate + v_perp, r_dot + v_par)


def radial_heading(f: fl.Flight, window_rows: int, aoa_offset_rad: float = 0.0, speed_window_rows: int = 300) -> np.ndarray:
    """Online heading of the target relative to the line of sight (rad) from its RADIAL speed: cos(phi) = the
    range rate plus the drone's radial velocity (causal mean over ``window_rows``), over the robot's speed taken
    as the 90th percentile of that radial speed over the last ``speed_window_rows`` (at least 0.05 m/s); the
    side from the lateral kinematics (range x yaw rate + the drone's lateral velocity); 0 while it stands."""
    vx, vy = np.gradient(f.pos_est[:, 0]) * 10.0, np.gradient(f.pos_est[:, 1]) * 10.0
    los = f.yaw + np.deg2rad(f.aoa_deg) + aoa_offset_rad
    r = f.range - fl.DRIVER_RANGE_OFFSET_M
    v_rad = causal_mean(np.gradient(r) * 10.0 + vx * np.cos(los) + vy * np.sin(los), window_rows)
    speed = np.array([max(float(np.percentile(v_rad[max(0, i - speed_window_rows) : i + 1], 90)), 0.05) for i in range(len(r))])
    yaw_rate = causal_mean(np.gradient(np.unwrap(f.yaw)) * 10.0, window_rows)
    lateral = r * yaw_rate + causal_mean(-vx * np.sin(los) + vy * np.cos(los), window_rows)
    phi = np.arccos(np.clip(v_rad / speed, -1.0, 1.0)) * np.sign(lateral)
    return np.where(speed < 0.06, 0.0, phi)


def online_features(f: fl.Flight, window_rows: int = 10) -> dict[str, np.ndarray]:
    """Per-row online inputs the slow AoA error might follow (causal means over ``window_rows``): the yaw rate
    (rad/s; the firmware's average delays the angle while the drone yaws), the body-frame horizontal
    acceleration from PX4 positions (m/s^2; the tilt), the measured slant range (m), the drone's height (m)."""
    yaw_rate = causal_mean(np.gradient(np.unwrap(f.yaw)) * 10.0, window_rows)
    acc = np.gradient(np.gradient(f.pos_est[:, :2], axis=0), axis=0) * 100.0
    c, s = np.cos(f.yaw), np.sin(f.yaw)
    return {
        "yaw_rate": yaw_rate,
        "acc_fwd": causal_mean(c * acc[:, 0] + s * acc[:, 1], window_rows),
        "acc_right": causal_mean(-s * acc[:, 0] + c * acc[:, 1], window_rows),
        "range": f.range - fl.DRIVER_RANGE_OFFSET_M,
        "height": -f.pos_est[:, 2],
    }


def linear_correction(feats_fit: dict, y_fit: np.ndarray, mask_fit: np.ndarray, feats_use: dict, keys: tuple[str, ...]) -> np.ndarray:
    """Least squares y ~ 1 + features[keys] on the fit rows, evaluated on ``feats_use`` (the constant included)."""
    X = np.column_stack([np.ones(int(mask_fit.sum()))] + [feats_fit[k][mask_fit] for k in keys])
    coef = np.linalg.lstsq(X, y_fit[mask_fit], rcond=None)[0]
    n = len(next(iter(feats_use.values())))
    return np.column_stack([np.ones(n)] + [feats_use[k] for k in keys]) @ coef


def relative_heading(heading_rad: np.ndarray, los_rad: np.ndarray) -> np.ndarray:
    """The robot's heading minus the line of sight drone -> robot, wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * (np.asarray(heading_rad) - np.asarray(los_rad))))


def bin_table(x: np.ndarray, y: np.ndarray, mask: np.ndarray, bin_deg: float = TABLE_BIN_DEG, min_count: int = TABLE_MIN_COUNT):
    """(bin centres rad, median y per bin) over the rows of ``mask`` with a finite x; bins with fewer than
    ``min_count`` rows are left out. Raises ValueError if no bin is left."""
    edges = np.deg2rad(np.arange(-180.0, 180.0 + bin_deg / 2, bin_deg))
    m = np.asarray(mask, dtype=bool) & np.isfinite(x)
    centres, vals = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        s = m & (x >= lo) & (x < hi)
        if s.sum() >= min_count:
            centres.append(0.5 * (lo + hi))
            vals.append(float(np.median(y[s])))
    if not centres:
        raise ValueError("no bin of the table has enough rows")
    return np.array(centres), np.array(vals)


def table_value(x: np.ndarray, centres: np.ndarray, vals: np.ndarray, default: float) -> np.ndarray:
    """The table linearly interpolated at x (held flat beyond its ends); ``default`` where x is not finite."""
    x = np.asarray(x, dtype=float)
    return np.where(np.isfinite(x), np.interp(np.nan_to_num(x), centres, vals), default)


def mocap_line_of_sight(f: fl.Flight) -> np.ndarray:
    d = f.target - f.pos_mocap
    return np.arctan2(d[:, 1], d[:, 0])


# ---------------------------------------------------------------------------------------------- UWB latency
def uwb_shifted(f: fl.Flight, k: int) -> fl.Flight:
    """A copy whose row i carries the UWB sample (range, AoA) of row i + k (the last one repeated at the end):
    the sample paired with the pose k rows before it."""
    if k == 0:
        return f
    sh = lambda a: np.concatenate([a[k:], np.repeat(a[-1:], k)])  # noqa: E731
    return replace(f, range=sh(f.range), aoa_deg=sh(f.aoa_deg))


def run_tracker_with_latency(f: fl.Flight, params: TrackerParams, cal, k: int) -> np.ndarray:
    """Online latency compensation of k rows: the UWB sample logged at row i is taken as measured at row i - k
    (fed with that row's pose and stamp; the tracker keeps the poses), and the estimate given at row i is the
    state predicted to row i's time. Lab frame (n, 2), what the drone would have at each row."""
    g = uwb_shifted(f, k)
    geo = fl.setup_geometry(g, params.antenna_height_m)
    tr = TargetTracker(replace(params, tag_height_m=geo.tag_height_m, ground_z_m=geo.ground_below_takeoff_m), cal)
    stale = fl.stale_rows(g)
    est = np.full((len(f.t), 2), np.nan)
    for j in range(fl.FIRST_ROW, min(fl.LAST_ROW, len(f.t) - k)):
        t = float(g.t[j])
        if stale[j]:
            tr.skip_frame(t, g.pos_est[j], float(g.yaw[j]))
        else:
            tr.update(t, float(g.range[j]) - fl.DRIVER_RANGE_OFFSET_M, math.radians(float(g.aoa_deg[j])), g.pos_est[j], float(g.yaw[j]))
        e = tr.estimate(float(f.t[j + k]))
        if e is not None:
            est[j + k] = e[0] + f.pos_mocap[fl.FIRST_ROW, :2]
    return est


def raw_with_latency(f: fl.Flight, model, params: TrackerParams, k: int) -> np.ndarray:
    """The calibrated raw method with the same latency: the sample of row i with the pose of row i - k (it has no
    velocity to predict with: the position then is its estimate now). Lab frame (n, 2)."""
    r = paper_raw_calibrated_estimate(uwb_shifted(f, k), model, params.antenna_height_m, params)
    if k == 0:
        return r
    out = np.full_like(r, np.nan)
    out[k:] = r[:-k]
    return out


# ---------------------------------------------------------------------------------------------- oracle tracker
class _SpeedOracleTracker(TargetTracker):
    """The tracker plus a pseudo-measurement of the target's TRUE speed (mocap) after each accepted sample:
    an oracle of the 'a ground robot keeps its speed' constraint. Uses the tracker's update step (_apply)."""

    speed_of_t = None  # callable t -> true speed m/s or None (standing)
    sigma_m_s = 0.02

    def update(self, t, range_m, aoa_rad, drone_pos_ned, yaw_rad, roll_rad=0.0, pitch_rad=0.0):
        res = super().update(t, range_m, aoa_rad, drone_pos_ned, yaw_rad, roll_rad, pitch_rad)
        s = self.speed_of_t(t) if self.speed_of_t is not None else None
        if s is not None and self.x is not None and res.kind in ("joint", "range"):
            vx, vy = float(self.x[2]), float(self.x[3])
            h = math.hypot(vx, vy)
            if h > 0.02:
                H = np.zeros((1, self._dim))
                H[0, 2], H[0, 3] = vx / h, vy / h
                self._adapting = False  # not the range channel: leave the range noise adaptation alone
                self._apply(np.array([s]), np.array([h]), H, np.array([[self.sigma_m_s**2]]), 1e9)
                self._adapting = True
        return res


def _true_speed_fn(f: fl.Flight):
    xy = f.target[:, :2]
    w = 11
    v = np.zeros_like(xy)
    v[w // 2 : len(xy) - w // 2] = (xy[w - 1 :] - xy[: len(xy) - w + 1]) / ((w - 1) * 0.1)
    sp = np.hypot(v[:, 0], v[:, 1])
    t0 = float(f.t[0])

    def fn(t: float):
        i = min(max(int(round((t - t0) / 0.1)), 0), len(sp) - 1)
        return float(sp[i]) if 0.05 < sp[i] < 0.5 else None

    return fn


def _run_speed_oracle(f: fl.Flight, params: TrackerParams, cal, sigma_m_s: float) -> np.ndarray:
    """run_tracker's loop with the speed-oracle tracker (the same rows, stale handling and lab frame)."""
    g = fl.setup_geometry(f, params.antenna_height_m)
    p = replace(params, tag_height_m=g.tag_height_m, ground_z_m=g.ground_below_takeoff_m)
    tr = _SpeedOracleTracker(p, cal)
    tr.speed_of_t = _true_speed_fn(f)
    tr.sigma_m_s = sigma_m_s
    stale = fl.stale_rows(f)
    est = np.full((len(f.t), 2), np.nan)
    for i in range(fl.FIRST_ROW, min(fl.LAST_ROW, len(f.t))):
        t = float(f.t[i])
        if stale[i]:
            tr.skip_frame(t, f.pos_est[i], float(f.yaw[i]))
        else:
            tr.update(t, float(f.range[i]) - fl.DRIVER_RANGE_OFFSET_M, math.radians(float(f.aoa_deg[i])), f.pos_est[i], float(f.yaw[i]))
        e = tr.estimate(t)
        if e is not None:
            est[i] = e[0] + f.pos_mocap[fl.FIRST_ROW, :2]
    return est


# ---------------------------------------------------------------------------------------------- the study
def _short(m: dict) -> dict:
    return {"rms_m": m["rms_m"], "worst_axis_m": worst_axis(m)}


def study(f: fl.Flight, other: fl.Flight, quick: bool = False) -> dict:
    """Every row of the study for flight ``f`` calibrated (and every table fitted) on ``other``."""
    ff.check_other_flight(f, other)
    model, params, best, _ = ff.select_flight_calibration(other)
    offset = float(model.coef_rad[0]) if model.aoa_degree == 0 and model.range_degree == 0 else 0.0
    err_f, err_o = aoa_error_rad(f, params.average_n), aoa_error_rad(other, params.average_n)
    mf, mo = fresh_mask(f), fresh_mask(other)
    base_err = err_f - offset  # what is left after the constant calibration
    rows: list[dict] = []

    # a row that corrects the angle itself (corr) replaces the selected AoA jitter correction (its model of the
    # same error, fitted without it), so it runs with the jitter correction off; the others keep the selection's
    no_jitter = replace(params, aoa_jitter_gain=0.0, aoa_jitter_offset_rad=0.0)

    def add(name: str, kind: str, est=None, corr=None, p: TrackerParams | None = None, note: str = "", raw=None):
        ff_ = f if corr is None else with_aoa_correction(f, corr)
        p = p or (params if corr is None else no_jitter)
        if est is None:
            est = fl.run_tracker(ff_, p, model)["est"]
        row = {"name": name, "kind": kind, "tracker": _short(error_metrics(est, f)), "note": note}
        if raw is None:  # the calibrated raw method with the same AoA corrections (the jitter's too, when on)
            raw = paper_raw_calibrated_estimate(ff_, model, p.antenna_height_m, p)
        row["raw_calibrated"] = _short(error_metrics(raw, f))
        left = base_err - (0.0 if corr is None else corr)
        if corr is None and p.aoa_jitter_gain != 0.0:  # the jitter correction is what the tracker's angle gets
            left = left - (p.aoa_jitter_offset_rad + p.aoa_jitter_gain * ff.jitter_series(f, p.aoa_jitter_window))
        row["aoa_err_rms_deg"] = float(np.degrees(np.sqrt(np.mean(left[mf] ** 2))))
        rows.append(row)

    add("tracker as replay-flight reports it", "online",
        note=f"selected inside {other.name}: aoa sigma {best.aoa_sigma_deg} deg, accel {best.accel_psd_m2_s3}, "
             f"jitter correction {'gain %.2f' % params.aoa_jitter_gain if best.jitter else 'off'}")
    if best.jitter:
        add("... without the AoA jitter correction (nor for the calibrated raw method)", "online", p=no_jitter)

    # 1. the AoA error as a Gauss-Markov state (bounded variance), the fast part's sigma below the total
    gm = ((5.0, 1.0, 2.0), (5.0, 3.0, 2.0), (8.0, 3.0, 2.0), (5.0, 3.0, 4.0)) if not quick else ((5.0, 3.0, 2.0),)
    for sig, tau, fast in gm:
        p = replace(params, aoa_bias_sigma_rad=math.radians(sig), aoa_bias_tau_s=tau, aoa_sigma_rad=math.radians(fast))
        add(f"Gauss-Markov AoA bias: sigma {sig:g} deg, tau {tau:g} s, fast part {fast:g} deg", "online", p=p)

    # 2. a linear model of the slow error in online inputs (fitted on the other flight, its constant included)
    fo, fw = online_features(other), online_features(f)
    for keys in (("yaw_rate",), ("yaw_rate", "acc_fwd", "acc_right", "range", "height")):
        add("linear in " + ", ".join(keys) + " (1-s means), fitted on the other flight", "online",
            corr=linear_correction(fo, err_o - offset, mo, fw, keys))

    # 3. the tag-orientation table (robot heading minus line of sight), with online headings
    def cross_table(name, kind, x_f, x_o, note=""):
        c, v = bin_table(x_o, err_o - offset, mo)
        add(name, kind, corr=table_value(x_f, c, v, 0.0), note=note)

    est_o = fl.run_tracker(other, params, fl_calibration_self(other, params))["est"]  # the other flight's own online track
    est_f = fl.run_tracker(f, params, model)["est"]
    pos_o = other.pos_est[:, :2] + other.pos_mocap[fl.FIRST_ROW, :2]
    pos_f = f.pos_est[:, :2] + f.pos_mocap[fl.FIRST_ROW, :2]
    los_o = np.arctan2(*(est_o - pos_o)[:, ::-1].T)
    los_f = np.arctan2(*(est_f - pos_f)[:, ::-1].T)
    for length in ((1.0, 1.5) if not quick else (1.5,)):
        cross_table(f"table, heading from the tracked path over {length:g} m", "online",
                    relative_heading(heading_from_path(est_f, length), los_f), relative_heading(heading_from_path(est_o, length), los_o),
                    note="table fitted on the other flight's own tracked path")
    cross_table("table, kinematic heading (yaw rate, PX4 velocity, range rate; 5 s)", "online",
                kinematic_heading(f, 50, offset), kinematic_heading(other, 50, offset))
    cross_table("table, heading from the radial speed (cos = radial / robot speed; 2 s)", "online",
                radial_heading(f, 20, offset), radial_heading(other, 20, offset))
    for w in (21, 51):
        cross_table(f"table, MOCAP robot heading ({(w - 1) / 10:g}-s causal chord)", "oracle",
                    relative_heading(heading_from_track(f.target[:, :2], w), mocap_line_of_sight(f)),
                    relative_heading(heading_from_track(other.target[:, :2], w), mocap_line_of_sight(other)))

    centred = lambda g: np.concatenate([heading_from_track(g.target[:, :2], 21)[10:], np.full(10, np.nan)])  # noqa: E731
    cross_table("table, MOCAP robot heading (centred 2-s chord: what its odometry would give)", "oracle",
                relative_heading(centred(f), mocap_line_of_sight(f)), relative_heading(centred(other), mocap_line_of_sight(other)))

    # 4. the robot's true speed as a pseudo-measurement, with the bias state free to move
    p = replace(params, aoa_bias_sigma_rad=math.radians(5.0), aoa_bias_tau_s=5.0, aoa_sigma_rad=math.radians(2.0))
    add("TRUE robot speed (0.03 m/s) + Gauss-Markov bias 5 deg / 5 s", "oracle", est=_run_speed_oracle(f, p, model, 0.03), p=p)

    # 5. bounds
    if not quick:
        grid = [(s, q) for s in (2.0, 4.0, 6.0, 10.0) for q in (0.001, 0.005, 0.02, 0.1)]
        scored = []
        for s, q in grid:
            pg = replace(params, aoa_sigma_rad=math.radians(s), accel_psd_m2_s3=q)
            scored.append((error_metrics(fl.run_tracker(f, pg, model)["est"], f)["rms_m"], s, q))
        _, s, q = min(scored)
        add("tracker settings tuned on this flight (the best of 16: AoA sigma 2-10 deg x accel 0.001-0.1)", "bound",
            p=replace(params, aoa_sigma_rad=math.radians(s), accel_psd_m2_s3=q), note=f"aoa sigma {s:g} deg, accel {q:g}")
        # ... and the turn-aware IMM on top (low noise on the straights, the manoeuvre mode in the turns)
        scored = []
        for q in (0.001, 0.002, 0.005, 0.02):
            for hf in (10.0, 30.0, 100.0):
                for pe, pl in ((0.002, 0.3), (0.02, 0.2)):
                    pg = replace(params, accel_psd_m2_s3=q, imm_high_factor=hf, imm_p_enter=pe, imm_p_leave=pl)
                    scored.append((error_metrics(fl.run_tracker(f, pg, model)["est"], f)["rms_m"], q, hf, pe, pl))
        _, q, hf, pe, pl = min(scored)
        add("the IMM (CV + manoeuvre mode) tuned on this flight (the best of 24: accel 0.001-0.02 x factor 10-100 x "
            "switching)", "bound", p=replace(params, accel_psd_m2_s3=q, imm_high_factor=hf, imm_p_enter=pe, imm_p_leave=pl),
            note=f"accel {q:g}, factor {hf:g}, p_enter {pe:g}, p_leave {pl:g}")
    shift = 3
    shifted = replace(f, aoa_deg=np.concatenate([f.aoa_deg[shift:], np.full(shift, f.aoa_deg[-1])]))
    add(f"each AoA sample used {shift} rows earlier (uses the future: a latency undone for free)", "bound",
        est=fl.run_tracker(shifted, params, model)["est"],
        raw=paper_raw_calibrated_estimate(shifted, model, params.antenna_height_m, params))
    # the same latency undone online: chosen on the other flight (its own constant calibration), both methods
    cal_o = fl_calibration_self(other, params)
    ks = (0, 1, 2, 3, 4) if not quick else (0, 2)
    k_best = min(ks, key=lambda k: error_metrics(run_tracker_with_latency(other, params, cal_o, k), other)["rms_m"])
    k_show = k_best if k_best else 2
    add(f"UWB latency of {k_show} rows undone online (pose then, estimate predicted to now)", "online",
        est=run_tracker_with_latency(f, params, model, k_show), raw=raw_with_latency(f, model, params, k_show),
        note=f"chosen on the other flight among {ks}: {k_best} rows" + ("" if k_best else " (shown: 2)"))
    # how slow the calibrated raw method's error is: a centred moving average of its estimate (it uses the future,
    # the window chosen on this flight) is the best any smoother of those positions does, a causal filter does worse
    raw_cal = paper_raw_calibrated_estimate(f, model, params.antenna_height_m, params)
    filled = fill_gaps(raw_cal)
    smooth = []
    for n in (3, 5, 10, 20, 40, 80):
        sm = np.column_stack([centred_mean(filled[:, 0], n), centred_mean(filled[:, 1], n)])
        smooth.append((error_metrics(sm, f)["rms_m"], n, sm))
    _, n_best, sm_best = min(smooth, key=lambda x: x[0])
    add("calibrated raw estimate, centred moving average (uses the future; best window 3-80 rows on this flight)", "bound",
        est=sm_best, raw=raw_cal, note=f"window {n_best} rows")
    add("slow AoA error removed (true error, centred 1-s mean)", "oracle", corr=centred_mean(err_f, 10) - offset)
    add("true AoA error removed (true angle, measured range)", "oracle", corr=err_f - offset)
    split = {"tracker": slow_fast_split(fl.run_tracker(f, params, model)["est"], f), "raw_calibrated": slow_fast_split(raw_cal, f)}
    return {"flight": f.name, "calibrated_from": other.name, "rows": rows, "place_repeatability": place_repeatability(f, other),
            "error_split": split}


def place_repeatability(f: fl.Flight, other: fl.Flight, radius_m: float = 0.3) -> dict:
    """Does the slow AoA error repeat by place (lab multipath)? Each fresh row of ``f`` matched to the row of
    ``other`` nearest in (drone x, y, robot x, y) (mocap, lab frame); over the matches within ``radius_m``: the
    correlation of the two errors and the share of rows matched."""
    ea, eb = aoa_error_rad(f), aoa_error_rad(other)
    ma, mb = fresh_mask(f), fresh_mask(other)
    xa = np.c_[f.pos_mocap[:, :2], f.target[:, :2]][ma]
    xb = np.c_[other.pos_mocap[:, :2], other.target[:, :2]][mb]
    d2 = ((xa[:, None, :] - xb[None, :, :]) ** 2).sum(-1)
    j, near = d2.argmin(1), np.sqrt(d2.min(1)) < radius_m
    if near.sum() < 20:
        return {"matched_frac": float(near.mean()), "corr": None}
    return {"matched_frac": float(near.mean()), "corr": float(np.corrcoef(ea[ma][near], eb[mb][j][near])[0, 1])}


def fl_calibration_self(f: fl.Flight, params: TrackerParams):
    """The calibration flight's own constant calibration (its own mocap), to run the tracker on it as a
    follower would have; it never touches the judged flight."""
    rows = np.zeros(len(f.t), dtype=bool)
    rows[fl.FIRST_ROW : fl.LAST_ROW] = True
    return ff.fit_flight_calibration(f, rows, ff.Candidate(0, 0, 1.0), params.average_n)


def _fmt(m: dict) -> str:
    return f"{m['rms_m']:.3f} / {m['worst_axis_m']:.3f}"


def markdown(results: list[dict]) -> str:
    names = [r["flight"] for r in results]
    head = "| idea | kind | " + " | ".join(f"{n}: tracker RMS / worst axis, m | raw cal. | AoA err deg" for n in names) + " |"
    lines = [head, "|" + "---|" * (2 + 3 * len(names))]
    for k, row in enumerate(results[0]["rows"]):
        cells = [row["name"], row["kind"]]
        for r in results:
            x = r["rows"][k]
            cells += [_fmt(x["tracker"]), _fmt(x["raw_calibrated"]), f"{x['aoa_err_rms_deg']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.evaluate.replay_study", description=__doc__.splitlines()[0])
    ap.add_argument("flight_a")
    ap.add_argument("flight_b")
    ap.add_argument("--json", action="store_true", help="the rows as JSON instead of a markdown table")
    ap.add_argument("--quick", action="store_true", help="fewer rows (no tuning bound, one setting per idea)")
    args = ap.parse_args(argv)
    try:
        a, b = fl.load_flight(Path(args.flight_a)), fl.load_flight(Path(args.flight_b))
        results = [study(a, b, args.quick), study(b, a, args.quick)]
    except (fl.FlightError, ValueError, OSError) as exc:
        print(f"replay_study: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results))
    else:
        print(markdown(results))
        for r in results:
            pr = r["place_repeatability"]
            corr = "-" if pr["corr"] is None else f"{pr['corr']:.2f}"
            print(f"\n{r['flight']}: AoA error vs the other flight's at the nearest drone+robot place (within 0.3 m, "
                  f"{pr['matched_frac']:.0%} of rows matched): correlation {corr}")
            sp = r["error_split"]
            print(f"{r['flight']}: error split at {sp['tracker']['window_rows'] / 10:g} s (centred mean = slow, the rest = fast), "
                  + "; ".join(f"{k} total {v['total_m']:.3f} slow {v['slow_m']:.3f} fast {v['fast_m']:.3f} m" for k, v in sp.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
