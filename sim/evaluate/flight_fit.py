"""Flight calibration for `uwbf replay-flight`: an AoA bias model fitted on a calibration flight's mocap truth,
and the choice of its form and of the replay's tracker settings by cross-validation inside that same flight.

Pure: no I/O; every function takes arrays or a ``Flight`` and returns values. Frames: AoA in the antenna
frame (0 straight ahead, positive clockwise seen from above, rad); ranges are slant ranges antenna-tag (m)
with the driver's +0.10 m already removed.

The rule these functions enforce: the calibration (and every setting chosen with it) comes from a flight
other than the reported one. ``select_flight_calibration`` only ever sees the calibration flight; its
candidates are scored by fitting on one time block of that flight and replaying the tracker on the other
block (2-fold, blocked in time so the slowly varying AoA bias of one block does not leak into the other).
``check_other_flight`` refuses a calibration flight that is the reported flight (same name or same logs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from services.follower.tracker import REPLAY_TUNED_PARAMS, AoaJitter, TrackerParams
from services.geometry import wrap_pi_array
from sim.evaluate import flight as fl

RANGE_REF_M = 1.5  # the working distance of the flights (1.2 m planar following distance + heights)
AOA_SCALE_RAD = math.radians(10.0)  # feature scale of the measured angle for the ridge penalty
RANGE_SCALE_M = 0.2  # feature scale of the range for the ridge penalty
DEFAULT_AOA_VALID_RAD = math.radians(75.0)


@dataclass(frozen=True)
class AoaBiasModel:
    """AoA correction (true - measured, rad) as a low-order polynomial in the measured AoA and measured slant
    range, and a constant range bias (measured - true, m). Antenna frame.

    correction(aoa, r) = sum_{i<=aoa_degree, j<=range_degree} coef_rad[k] * (aoa/AOA_SCALE)^i * ((r-ref)/RANGE_SCALE)^j
    with the inputs clamped to the box seen in the fit (no extrapolation of a polynomial).
    Implements the tracker's CalibrationLike protocol (``correct``).
    """

    aoa_degree: int
    range_degree: int
    coef_rad: tuple[float, ...]
    range_bias_m: float
    aoa_support_rad: tuple[float, float]
    range_support_m: tuple[float, float]
    aoa_valid_rad: float = DEFAULT_AOA_VALID_RAD

    def aoa_correction_rad(self, range_m: np.ndarray | float, aoa_rad: np.ndarray | float) -> np.ndarray:
        """true - measured AoA (rad) at measured (range m, aoa rad); vectorised."""
        a = np.clip(np.asarray(aoa_rad, dtype=float), *self.aoa_support_rad)
        r = np.clip(np.asarray(range_m, dtype=float), *self.range_support_m)
        X = design_matrix(np.atleast_1d(a), np.atleast_1d(r), self.aoa_degree, self.range_degree)
        out = X @ np.asarray(self.coef_rad)
        return out if np.ndim(aoa_rad) or np.ndim(range_m) else out[0]

    def correct(self, range_m: float, aoa_rad: float | None) -> tuple[float, float | None]:
        """(corrected slant range m, corrected AoA rad or None); None for no angle, a non-finite one, or one
        beyond ``aoa_valid_rad``."""
        r = range_m - self.range_bias_m
        if aoa_rad is None or not math.isfinite(aoa_rad) or abs(aoa_rad) > self.aoa_valid_rad:
            return r, None
        return r, aoa_rad + float(self.aoa_correction_rad(range_m, aoa_rad))


def design_matrix(aoa_rad: np.ndarray, range_m: np.ndarray, aoa_degree: int, range_degree: int) -> np.ndarray:
    """Columns (aoa/AOA_SCALE)^i * ((range-RANGE_REF)/RANGE_SCALE)^j, i <= aoa_degree, j <= range_degree, i+j <= max
    of the two degrees (no high cross terms); the first column is the constant."""
    u = np.asarray(aoa_rad, dtype=float) / AOA_SCALE_RAD
    v = (np.asarray(range_m, dtype=float) - RANGE_REF_M) / RANGE_SCALE_M
    top = max(aoa_degree, range_degree)
    cols = [u**i * v**j for i in range(aoa_degree + 1) for j in range(range_degree + 1) if i + j <= top]
    return np.stack(cols, axis=1)


def fit_aoa_bias(
    measured_aoa_rad: np.ndarray,
    true_aoa_rad: np.ndarray,
    measured_range_m: np.ndarray,
    true_range_m: np.ndarray,
    aoa_degree: int = 0,
    range_degree: int = 0,
    ridge: float = 1.0,
    aoa_valid_rad: float = DEFAULT_AOA_VALID_RAD,
    huber_k: float = 1.5,
) -> AoaBiasModel:
    """Robust ridge fit of an AoaBiasModel to samples (measured / true AoA rad, measured / true slant range m).

    Huber IRLS (threshold ``huber_k`` robust sigmas, from the MAD) on true - measured AoA; ``ridge`` penalises
    every coefficient but the constant (features are scaled by AOA_SCALE_RAD / RANGE_SCALE_M, the penalty is
    ridge * n_samples / 100, i.e. ``ridge`` = 1 costs as much as 1 % of the samples at one unit of feature).
    Range bias: the median of measured - true. Samples with a non-finite value, or a measured |AoA| beyond
    ``aoa_valid_rad``, are ignored. Raises ValueError when fewer than 20 samples remain or degrees are bad.
    """
    if aoa_degree < 0 or range_degree < 0 or aoa_degree > 3 or range_degree > 3:
        raise ValueError(f"polynomial degrees must be 0..3, got aoa {aoa_degree}, range {range_degree}")
    if ridge < 0 or not math.isfinite(ridge):
        raise ValueError(f"ridge must be a finite number >= 0, got {ridge}")
    ma, ta, mr, tr = (np.asarray(x, dtype=float).ravel() for x in (measured_aoa_rad, true_aoa_rad, measured_range_m, true_range_m))
    if not (len(ma) == len(ta) == len(mr) == len(tr)):
        raise ValueError(f"sample arrays differ in length: {len(ma)}, {len(ta)}, {len(mr)}, {len(tr)}")
    ok = np.isfinite(ma) & np.isfinite(ta) & np.isfinite(mr) & np.isfinite(tr) & (np.abs(ma) <= aoa_valid_rad)
    if ok.sum() < 20:
        raise ValueError(f"only {int(ok.sum())} usable samples (need 20) to fit the AoA bias")
    ma, ta, mr, tr = ma[ok], ta[ok], mr[ok], tr[ok]
    y = wrap_pi_array(ta - ma)
    X = design_matrix(ma, mr, aoa_degree, range_degree)
    pen = np.full(X.shape[1], ridge * len(y) / 100.0)
    pen[0] = 0.0
    w = np.ones(len(y))
    coef = np.zeros(X.shape[1])
    for _ in range(20):
        Xw = X * w[:, None]
        new = np.linalg.solve(X.T @ Xw + np.diag(pen), Xw.T @ y)
        r = y - X @ new
        s = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-9
        w = np.minimum(1.0, huber_k * s / np.maximum(np.abs(r), 1e-12))
        done = np.max(np.abs(new - coef)) < 1e-9
        coef = new
        if done:
            break
    return AoaBiasModel(
        aoa_degree,
        range_degree,
        tuple(float(c) for c in coef),
        float(np.median(mr - tr)),
        (float(ma.min()), float(ma.max())),
        (float(mr.min()), float(mr.max())),
        float(aoa_valid_rad),
    )


# ------------------------------------------------------------------------------ flights and the selection
def flight_samples(f, rows: np.ndarray, average_n: int = 10, antenna_height_m: float | None = None) -> tuple[np.ndarray, ...]:
    """(measured aoa rad, true averaged array angle rad, measured slant range m, true slant range m) of a
    calibration flight on the fresh rows of the boolean mask ``rows`` (stale rows dropped, and the rows whose
    averaged true angle carries a mocap glitch: flight.truth_glitch_rows)."""
    g = fl.setup_geometry(f, fl.PAPER_ANTENNA_OFFSET_M if antenna_height_m is None else antenna_height_m)
    slant, avg = fl.true_measurements(f, g, average_n)
    m = np.asarray(rows, dtype=bool) & fl.calibration_rows(f, average_n)
    return np.deg2rad(f.aoa_deg[m]), avg[m], f.range[m] - fl.DRIVER_RANGE_OFFSET_M, slant[m]


@dataclass(frozen=True)
class Candidate:
    """One setting the selection scores: the AoA bias model's form and the replay's tracker settings."""

    aoa_degree: int = 0
    range_degree: int = 0
    ridge: float = 1.0
    aoa_sigma_deg: float = 6.0
    accel_psd_m2_s3: float = 0.02
    jitter: bool = False  # the tracker's AoA jitter correction, fitted on the same rows as the bias model

    def params(self, base: TrackerParams) -> TrackerParams:
        return replace(base, aoa_sigma_rad=math.radians(self.aoa_sigma_deg), accel_psd_m2_s3=self.accel_psd_m2_s3)


# A small grid, fixed before looking at any result: constant / linear in range / linear in angle / both,
# and two values of the two tracker settings that matter most for a slowly varying AoA bias.
CANDIDATES: tuple[Candidate, ...] = tuple(
    Candidate(ad, rd, 1.0, sig, psd)
    for ad, rd in ((0, 0), (0, 1), (1, 0), (1, 1))
    for sig in (4.0, 6.0)
    for psd in (0.005, 0.02)
)
# ... and each of them with the AoA jitter correction (issue 16: the one online input found to follow the slow
# AoA error on both flights), so that the cross-validation inside the calibration flight decides whether it helps.
CANDIDATES_WITH_JITTER: tuple[Candidate, ...] = CANDIDATES + tuple(replace(c, jitter=True) for c in CANDIDATES)


def jitter_series(f, window: int = REPLAY_TUNED_PARAMS.aoa_jitter_window, start_row: int = fl.FIRST_ROW) -> np.ndarray:
    """The tracker's AoA jitter figure (rad) at each row, as the tracker computes it online from the fresh
    samples from ``start_row`` on (a stale row repeats the last value; NaN before ``start_row``)."""
    stale = fl.stale_rows(f)
    out = np.full(len(f.t), np.nan)
    jit = AoaJitter(window)
    j = 0.0
    for i in range(start_row, len(f.t)):
        if not stale[i] and math.isfinite(float(f.aoa_deg[i])):
            j = jit.push(math.radians(float(f.aoa_deg[i])))
        out[i] = j
    return out


def fit_jitter_model(f, rows: np.ndarray, model: AoaBiasModel, window: int = REPLAY_TUNED_PARAMS.aoa_jitter_window,
                     average_n: int = 10) -> tuple[float, float]:
    """(gain, offset rad) of the AoA jitter correction on calibration flight ``f``'s fresh rows ``rows`` (bool
    mask; stale rows and mocap glitches dropped): least squares of what is left of the true - measured angle after
    ``model``'s correction against the jitter figure. Raises ValueError with fewer than 20 usable rows."""
    g = fl.setup_geometry(f)
    _, avg = fl.true_measurements(f, g, average_n)
    m = np.asarray(rows, dtype=bool) & fl.calibration_rows(f, average_n)
    jit = jitter_series(f, window)
    ma = np.deg2rad(f.aoa_deg)
    mr = f.range - fl.DRIVER_RANGE_OFFSET_M
    left = wrap_pi_array(avg - ma) - model.aoa_correction_rad(mr, ma)
    m &= np.isfinite(left) & np.isfinite(jit) & (np.abs(ma) <= model.aoa_valid_rad)
    if m.sum() < 20:
        raise ValueError(f"only {int(m.sum())} usable rows (need 20) to fit the AoA jitter correction")
    X = np.column_stack([np.ones(int(m.sum())), jit[m]])
    offset, gain = np.linalg.lstsq(X, left[m], rcond=None)[0]
    return float(gain), float(offset)


def candidate_params(f, rows: np.ndarray, c: Candidate, base: TrackerParams, model: AoaBiasModel) -> TrackerParams:
    """The tracker settings of candidate ``c``, its jitter correction (if any) fitted on the same rows."""
    p = c.params(base)
    if c.jitter:
        gain, offset = fit_jitter_model(f, rows, model, p.aoa_jitter_window, p.average_n)
        p = replace(p, aoa_jitter_gain=gain, aoa_jitter_offset_rad=offset)
    return p


def fit_flight_calibration(f, rows: np.ndarray, c: Candidate, average_n: int = 10) -> AoaBiasModel:
    """The candidate's AoaBiasModel fitted on the fresh rows ``rows`` (bool mask) of calibration flight ``f``."""
    ma, ta, mr, tr = flight_samples(f, rows, average_n)
    return fit_aoa_bias(ma, ta, mr, tr, c.aoa_degree, c.range_degree, c.ridge)


def block_folds(first_row: int, last_row: int, n_rows: int, folds: int = 2) -> list[tuple[np.ndarray, slice]]:
    """Time-blocked folds over rows first..last: [(fit mask over n_rows, evaluation slice)] per fold."""
    edges = np.linspace(first_row, last_row, folds + 1).round().astype(int)
    out = []
    for k in range(folds):
        ev = slice(int(edges[k]), int(edges[k + 1]))
        fit = np.zeros(n_rows, dtype=bool)
        fit[first_row:last_row] = True
        fit[ev] = False
        out.append((fit, ev))
    return out


def cross_validate(f, candidates=CANDIDATES_WITH_JITTER, base: TrackerParams | None = None, folds: int = 2) -> list[tuple[Candidate, float]]:
    """Scores each candidate INSIDE calibration flight ``f``: fit on the other blocks, replay the tracker on
    the held-out block (started fresh there), pooled 2-D RMS of the lab-frame target error (m; rows with a mocap
    glitch of the truth left out: flight.truth_glitch_rows). Sorted, best first."""
    base = REPLAY_TUNED_PARAMS if base is None else base
    scores = []
    glitch = fl.truth_glitch_rows(f)
    for c in candidates:
        sq = []
        for fit_rows, ev in block_folds(fl.FIRST_ROW, fl.LAST_ROW, len(f.t), folds):
            cal = fit_flight_calibration(f, fit_rows, c, base.average_n)
            p = candidate_params(f, fit_rows, c, base, cal)
            est = fl.run_tracker(f, p, cal, rows=ev)["est"]
            e = (est - f.target[:, :2])[ev][~glitch[ev]]
            e = e[np.all(np.isfinite(e), axis=1)]
            sq.append(np.sum(e**2, axis=1))
        scores.append((c, float(np.sqrt(np.mean(np.concatenate(sq))))))
    return sorted(scores, key=lambda s: s[1])


def check_other_flight(reported, calibration) -> None:
    """Raises ValueError if the calibration flight is the reported flight (same name or the same UWB logs)."""
    same_logs = (
        reported.range.shape == calibration.range.shape
        and np.array_equal(reported.range, calibration.range, equal_nan=True)
        and np.array_equal(reported.aoa_deg, calibration.aoa_deg, equal_nan=True)
    )
    if reported.name == calibration.name or same_logs:
        raise ValueError(f"calibration flight {calibration.name} is the reported flight {reported.name}: it must be another flight")


def select_flight_calibration(calibration_flight, candidates=CANDIDATES_WITH_JITTER, base: TrackerParams | None = None):
    """Chooses a candidate by cross-validation inside ``calibration_flight`` and refits it on that whole flight.

    Returns (AoaBiasModel, TrackerParams, Candidate, cv scores). Nothing here sees the reported flight.
    """
    base = REPLAY_TUNED_PARAMS if base is None else base
    scores = cross_validate(calibration_flight, candidates, base)
    best = scores[0][0]
    rows = np.zeros(len(calibration_flight.t), dtype=bool)
    rows[fl.FIRST_ROW : fl.LAST_ROW] = True
    model = fit_flight_calibration(calibration_flight, rows, best, base.average_n)
    return model, candidate_params(calibration_flight, rows, best, base, model), best, scores
