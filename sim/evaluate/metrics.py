"""Metrics of one run over the following phase, and their summary over seeds. Pure functions over Traces.

The following phase runs from the first follower/status in mode ``follow`` to the end of the run. Frames:
world NED; angles + clockwise. Localization error is computed as the paper did (Sec. VII, its plotting
script): the follower's own target estimate (status target_x/y, world) minus the true target at the same
instant; the relative error does the same with both positions taken relative to the drone (estimate vs truth).
"The same instant" is the instant of the UWB sample the estimate was made from (status stamp minus its
measurement_age_s): the status is published on the follower's tick, up to 0.1 s after the sample, and
judging a 0.1 s old estimate against the target's newer position would add the tick phase (which differs
between the lockstep and the process runs) to the error: up to 0.14 m at walking speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from services.geometry import wrap_pi_array
from sim.evaluate.separation import SEPARATION_SUMMARY_KEYS, guard_at, guard_time_s, separation_metrics
from sim.evaluate.settled import SETTLED_SUMMARY_KEYS, settled_metrics
from sim.evaluate.traces import Traces

AOA_BAND_RAD = math.radians(15.0)

# key -> which way is worse: "max" (larger is worse) or "min" (smaller is worse)
SUMMARY_KEYS: dict[str, str] = {
    "loc_err_max_x_m": "max",
    "loc_err_max_y_m": "max",
    "loc_err_max_axis_m": "max",
    "loc_err_rms_m": "max",
    "rel_err_rms_m": "max",
    "rel_err_max_m": "max",
    "rel_body_err_rms_m": "max",
    "range_err_rms_m": "max",
    "range_err_max_m": "max",
    "range_err_mean_m": "max_abs",
    "aoa_within_15deg_frac": "min",
    "aoa_within_15deg_frac_outside_turn": "min",
    "height_err_rms_m": "max",
    "min_separation_m": "min",
    "settling_time_s": "max",
    "hover_events": "max",
    "land_events": "max",
    "follow_start_s": "max",
    **SETTLED_SUMMARY_KEYS,
    **SEPARATION_SUMMARY_KEYS,
}


@dataclass(frozen=True)
class MetricSpec:
    """What the run wanted, and how to judge it. Distances in m, times in s."""

    following_distance_m: float
    flight_height_m: float
    settle_band_m: float = 0.1  # |true planar range error| within this ...
    settle_hold_s: float = 2.0  # ... for this long counts as settled
    aoa_exclude_s: tuple[tuple[float, float], ...] = ()  # windows (t0, t1) left out of the 'outside turn' share
    min_distance_m: float = 0.5  # the follower's bubble: time inside it is counted (sim.evaluate.separation)

    @classmethod
    def from_tables(cls, following_distance_m: float, flight_height_m: float, evaluate: dict[str, Any], min_distance_m: float = 0.5) -> "MetricSpec":
        win = tuple((float(a), float(b)) for a, b in evaluate.get("aoa_exclude_s", ()))
        return cls(
            following_distance_m=float(following_distance_m),
            flight_height_m=float(flight_height_m),
            settle_band_m=float(evaluate.get("settle_band_m", 0.1)),
            settle_hold_s=float(evaluate.get("settle_hold_s", 2.0)),
            aoa_exclude_s=win,
            min_distance_m=float(min_distance_m),
        )


def _interp(t_query: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (n, k) at ``t_query``; NaN outside [t0, t1]."""
    values = values.reshape(len(t), -1)
    out = np.full((len(t_query), values.shape[1]), np.nan)
    if len(t) == 0:
        return out
    inside = (t_query >= t[0] - 1e-9) & (t_query <= t[-1] + 1e-9)
    for k in range(values.shape[1]):
        out[inside, k] = np.interp(t_query[inside], t, values[:, k])
    return out


def _to_heading(v_ne: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """(n, 2) north/east vectors rotated into the frame of heading ``yaw_rad`` (forward, right)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.stack([c * v_ne[:, 0] + s * v_ne[:, 1], -s * v_ne[:, 0] + c * v_ne[:, 1]], axis=1)


def _interp_angle(t_query: np.ndarray, t: np.ndarray, ang: np.ndarray) -> np.ndarray:
    un = np.unwrap(ang) if len(ang) else ang
    return wrap_pi_array(_interp(t_query, t, un)[:, 0])


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def _max_abs(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if len(x) else None


def follow_start(tr: Traces) -> float | None:
    """Stamp of the first status in mode ``follow`` (None: never followed)."""
    for t, m in zip(tr.st_t, tr.st_mode):
        if m == "follow":
            return float(t)
    return None


def time_in_modes(tr: Traces) -> dict[str, float]:
    """Seconds spent in each follower mode (each status counts until the next one)."""
    out: dict[str, float] = {}
    for i in range(len(tr.st_t) - 1):
        out[tr.st_mode[i]] = out.get(tr.st_mode[i], 0.0) + float(tr.st_t[i + 1] - tr.st_t[i])
    return {k: round(v, 3) for k, v in out.items()}


def mode_entries(tr: Traces, mode: str, after_s: float) -> int:
    """How many times the follower entered ``mode`` at or after ``after_s``."""
    n = 0
    prev = None
    for t, m in zip(tr.st_t, tr.st_mode):
        if m == mode and prev != mode and t >= after_s:
            n += 1
        prev = m
    return n


def settling_time(t: np.ndarray, err: np.ndarray, t0: float, band_m: float, hold_s: float) -> float | None:
    """Time after ``t0`` until |err| stays within ``band_m`` for ``hold_s`` (None: never)."""
    inside = np.abs(err) <= band_m
    start = None
    for ti, ok in zip(t, inside):
        if ti < t0:
            continue
        if ok:
            if start is None:
                start = ti
            if ti - start >= hold_s:
                return float(start - t0)
        else:
            start = None
    return None


def compute_metrics(tr: Traces, spec: MetricSpec) -> dict[str, Any]:
    """Every metric of one run (None where the run gives no data, e.g. it never followed)."""
    t0 = follow_start(tr)
    m: dict[str, Any] = {k: None for k in SUMMARY_KEYS}
    m["follow_start_s"] = t0
    m["time_in_mode_s"] = time_in_modes(tr)
    m["mode_sequence"] = tr.mode_sequence()
    m["status_samples"] = len(tr.st_t)
    m["uwb_samples"] = len(tr.uwb_t)
    m["uwb_ok_frac"] = float(np.mean(tr.uwb_ok)) if len(tr.uwb_ok) else None
    if t0 is None:
        m["hover_events"] = 0
        m["land_events"] = 0
        return m
    m["hover_events"] = mode_entries(tr, "hover", t0)
    m["land_events"] = mode_entries(tr, "landing", t0)

    # --- the follower's estimate against the truth (status samples in the following phase) ------------
    sel = tr.st_t >= t0
    age = tr.st_meas_age_s[sel]
    ts = tr.st_t[sel] - np.where(np.isfinite(age) & (age >= 0), age, 0.0)
    est = tr.st_target_xy[sel]
    true_t = _interp(ts, tr.tt_t, tr.tt_pos)[:, :2]
    err = est - true_t
    ok = np.all(np.isfinite(err), axis=1)
    if ok.any():
        e = err[ok]
        m["loc_err_max_x_m"] = float(np.max(np.abs(e[:, 0])))
        m["loc_err_max_y_m"] = float(np.max(np.abs(e[:, 1])))
        m["loc_err_max_axis_m"] = max(m["loc_err_max_x_m"], m["loc_err_max_y_m"])  # the worst axis
        m["loc_err_mean_x_m"] = float(np.mean(e[:, 0]))
        m["loc_err_mean_y_m"] = float(np.mean(e[:, 1]))
        m["loc_err_rms_m"] = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
        drone_est = _interp(ts, tr.vs_t, tr.vs_pos)[:, :2]
        drone_true = _interp(ts, tr.tv_t, tr.tv_pos)[:, :2]
        rel = (est - drone_est) - (true_t - drone_true)
        rok = np.all(np.isfinite(rel), axis=1)
        if rok.any():
            r = np.hypot(rel[rok, 0], rel[rok, 1])
            m["rel_err_rms_m"] = float(np.sqrt(np.mean(r**2)))
            m["rel_err_max_m"] = float(np.max(r))
        # the same relative error in each drone's own heading frame (estimated vs true yaw): what a UWB
        # filter can be asked for, since the vehicle's own yaw-estimate error rotates the NE axes
        ye = _interp_angle(ts, tr.vs_t, tr.vs_yaw)
        yt = _interp_angle(ts, tr.tv_t, tr.tv_yaw)
        relb = _to_heading(est - drone_est, ye) - _to_heading(true_t - drone_true, yt)
        bok = np.all(np.isfinite(relb), axis=1)
        if bok.any():
            m["rel_body_err_rms_m"] = float(np.sqrt(np.mean(np.sum(relb[bok] ** 2, axis=1))))
    m["estimate_samples"] = int(ok.sum())

    # --- truth geometry over the following phase (truth/vehicle timeline) ------------------------------
    selv = tr.tv_t >= t0
    tv = tr.tv_t[selv]
    if len(tv):
        drone = tr.tv_pos[selv]
        tgt = _interp(tv, tr.tt_t, tr.tt_pos)
        good = np.all(np.isfinite(tgt), axis=1)
        tv, drone, tgt, yaw = tv[good], drone[good], tgt[good], tr.tv_yaw[selv][good]
        d = tgt - drone
        planar = np.hypot(d[:, 0], d[:, 1])
        rerr = planar - spec.following_distance_m
        m["range_err_rms_m"] = _rms(rerr)
        m["range_err_max_m"] = _max_abs(rerr)
        m["range_err_mean_m"] = float(np.mean(rerr)) if len(rerr) else None
        aoa = wrap_pi_array(np.arctan2(d[:, 1], d[:, 0]) - yaw)
        within = np.abs(aoa) <= AOA_BAND_RAD
        m["aoa_within_15deg_frac"] = float(np.mean(within)) if len(within) else None
        keep = np.ones(len(tv), bool)
        for a, b in spec.aoa_exclude_s:
            keep &= ~((tv >= a) & (tv <= b))
        m["aoa_within_15deg_frac_outside_turn"] = float(np.mean(within[keep])) if keep.any() else None
        m["aoa_true_max_abs_deg"] = float(np.degrees(np.max(np.abs(aoa)))) if len(aoa) else None
        herr = -drone[:, 2] - spec.flight_height_m
        m["height_err_rms_m"] = _rms(herr)
        m.update(separation_metrics(tv, drone, tgt, spec.min_distance_m))
        m["closest_approach_guard"] = guard_at(tr.st_t, tr.st_guard, m["closest_approach_t_s"])
        m["guard_time_s"] = guard_time_s(tr.st_t, tr.st_guard, t0)
        m["settling_time_s"] = settling_time(tv, rerr, t0, spec.settle_band_m, spec.settle_hold_s)
        m.update(settled_metrics(tv, rerr, t0, m["settling_time_s"]))
    return m


def summarize_metrics(per_seed: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """{key: {"mean", "worst"}} over seeds for every SUMMARY_KEYS entry (worst: largest error, smallest
    fraction or separation; None if any seed has no value, i.e. a failed run)."""
    runs = list(per_seed)
    out: dict[str, Any] = {}
    for key, how in SUMMARY_KEYS.items():
        vals = [r.get(key) for r in runs]
        good = [float(v) for v in vals if v is not None]
        mean = float(np.mean(good)) if good else None
        if not good or len(good) < len(vals):
            worst = None if key not in ("hover_events", "land_events") else (max(good) if good else None)
        elif how == "max":
            worst = max(good)
        elif how == "min":
            worst = min(good)
        else:
            worst = max(good, key=abs)
        out[key] = {"mean": mean, "worst": worst}
    return out
