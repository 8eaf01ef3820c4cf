"""UWB calibration: range bias and AoA correction as bilinear functions of (measured range, measured AoA).

Pure (no clock; only ``save``/``load`` touch a file). Units: metres and radians; AoA in the antenna frame
(0 straight ahead, positive clockwise seen from above). Written by ``uwbf uwb characterize``, loaded by the
follower and the tracker (``calibration_file``)::

    cal = Calibration.load("cal_ch5.json")
    range_m, aoa_rad = cal.correct(measured_range_m, measured_aoa_rad)   # aoa None -> None

Tables are indexed ``[range knot][aoa knot]``; between knots the value is bilinear, outside them it is
clamped to the edge (with ``fade_m`` set, the correction fades to zero over that distance beyond the
first/last range knot: a correction is trusted less far from where it was measured). ``aoa_correction_rad`` is true - measured (added), ``range_bias_m`` is measured - true
(subtracted). A measured |AoA| beyond ``aoa_valid_rad`` is not trusted: ``correct`` returns None for it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

FORMAT = "uwbf.calibration/1"
DEFAULT_AOA_VALID_RAD = math.radians(75.0)


class CalibrationError(ValueError):
    """A calibration file or table that cannot be used (the message says which file and why)."""


def _bracket(knots: tuple[float, ...], x: float) -> tuple[int, int, float]:
    """(i0, i1, w) with x ~ (1-w) knots[i0] + w knots[i1], clamped to the ends."""
    n = len(knots)
    if n == 1 or x <= knots[0]:
        return 0, 0, 0.0
    if x >= knots[-1]:
        return n - 1, n - 1, 0.0
    # few knots: a linear scan is faster than bisect on tuples of this size and just as clear
    i = 0
    while knots[i + 1] < x:
        i += 1
    span = knots[i + 1] - knots[i]
    return i, i + 1, (x - knots[i]) / span


@dataclass(frozen=True)
class Calibration:
    """Range bias and AoA correction tables over measured range (m) and measured AoA (rad)."""

    channel: int | None
    range_knots_m: tuple[float, ...]  # increasing
    aoa_knots_rad: tuple[float, ...]  # increasing, MEASURED angle
    aoa_correction_rad: tuple[tuple[float, ...], ...]  # [range][aoa]: true - measured
    range_bias_m: tuple[tuple[float, ...], ...]  # [range][aoa]: measured - true
    aoa_valid_rad: float = DEFAULT_AOA_VALID_RAD  # |measured aoa| beyond this is not trusted
    # beyond the range knots the corrections fade to zero over this distance, m (None: clamped at the edge)
    fade_m: float | None = None

    def __post_init__(self) -> None:
        problem = _check_tables(self)
        if problem:
            raise CalibrationError(problem)

    # --- applying ---------------------------------------------------------------------------------------
    def _table(self, table: tuple[tuple[float, ...], ...], range_m: float, aoa_rad: float) -> float:
        r0, r1, wr = _bracket(self.range_knots_m, range_m)
        a0, a1, wa = _bracket(self.aoa_knots_rad, aoa_rad)
        low = (1.0 - wa) * table[r0][a0] + wa * table[r0][a1]
        high = (1.0 - wa) * table[r1][a0] + wa * table[r1][a1]
        value = (1.0 - wr) * low + wr * high
        if self.fade_m is not None:
            outside = max(self.range_knots_m[0] - range_m, range_m - self.range_knots_m[-1], 0.0)
            if outside > 0.0:
                value *= max(0.0, 1.0 - outside / self.fade_m)
        return value

    def correct(self, range_m: float, aoa_rad: float | None) -> tuple[float, float | None]:
        """(corrected slant range m, corrected AoA rad or None). Bilinear, clamped at the table's edges.

        With no angle the range bias is taken at 0 rad; an angle beyond ``aoa_valid_rad`` yields None
        (its range is still corrected at the clamped angle). A non-finite input angle yields None.
        """
        if aoa_rad is None or not math.isfinite(aoa_rad):
            return range_m - self._table(self.range_bias_m, range_m, 0.0), None
        corrected_range = range_m - self._table(self.range_bias_m, range_m, aoa_rad)
        if abs(aoa_rad) > self.aoa_valid_rad:
            return corrected_range, None
        return corrected_range, aoa_rad + self._table(self.aoa_correction_rad, range_m, aoa_rad)

    def trusted(self, aoa_rad: float | None) -> bool:
        """True if a measured angle lies inside the trusted region (|aoa| <= aoa_valid_rad)."""
        return aoa_rad is not None and math.isfinite(aoa_rad) and abs(aoa_rad) <= self.aoa_valid_rad

    @classmethod
    def identity(cls, channel: int | None = None) -> "Calibration":
        """No correction at all (one knot, zero tables)."""
        return cls(channel, (0.0,), (0.0,), ((0.0,),), ((0.0,),), math.pi)

    # --- fitting ----------------------------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        measured_aoa_rad: Sequence[float],
        true_aoa_rad: Sequence[float],
        measured_range_m: Sequence[float],
        true_range_m: Sequence[float],
        range_knots_m: Sequence[float],
        aoa_knots_rad: Sequence[float],
        channel: int | None = None,
        aoa_valid_rad: float = DEFAULT_AOA_VALID_RAD,
        smoothing: float = 0.1,
        max_aoa_error_rad: float = math.radians(45.0),
        fade_m: float | None = None,
    ) -> "Calibration":
        """Fits both tables to samples (one entry per sample in each array; scattered or on a grid).

        Robust: samples are first grouped by their true (range, angle) cell (5 cm x 2 deg: a static
        placement, or a patch of a flight) and reduced to robust means (median +- 3.5 MAD) of measured
        range, measured angle and error; the piecewise-bilinear surface over (measured range, measured
        angle) is then fitted to these centroids by weighted least squares with a difference penalty
        (``smoothing``: second differences along the angle damp zig-zags, weak first differences fill
        empty cells from their neighbours: interpolation between data, the nearest row in range, a linear
        continuation in angle). Non-finite samples are ignored.
        A sample with a NaN angle (no angle) still serves the range bias, at 0 rad. Cells whose AoA error
        exceeds ``max_aoa_error_rad`` (a sign flip near +-90 deg, which no smooth table can undo) are left
        out of the AoA table.
        """
        rk = tuple(float(k) for k in range_knots_m)
        ak = tuple(float(k) for k in aoa_knots_rad)
        for name, k in (("range_knots_m", rk), ("aoa_knots_rad", ak)):
            if not k or any(not math.isfinite(v) for v in k) or any(b <= a for a, b in zip(k, k[1:])):
                raise CalibrationError(f"{name} must be finite and strictly increasing, got {k}")
        ma = np.asarray(measured_aoa_rad, dtype=float).ravel()
        ta = np.asarray(true_aoa_rad, dtype=float).ravel()
        mr = np.asarray(measured_range_m, dtype=float).ravel()
        tr = np.asarray(true_range_m, dtype=float).ravel()
        if not (len(ma) == len(ta) == len(mr) == len(tr)):
            raise CalibrationError(f"sample arrays differ in length: {len(ma)}, {len(ta)}, {len(mr)}, {len(tr)}")
        range_ok = np.isfinite(mr) & np.isfinite(tr)
        aoa_ok = range_ok & np.isfinite(ma) & np.isfinite(ta)
        # the AoA table: robust centroids of (measured range, measured aoa, true - measured) per true cell
        cr, ca, cy, cw = _centroids(tr[aoa_ok], ta[aoa_ok], mr[aoa_ok], ma[aoa_ok], (ta - ma)[aoa_ok])
        sane = np.abs(cy) <= max_aoa_error_rad
        corr = _fit_surface(rk, ak, cr[sane], ca[sane], cy[sane], cw[sane], smoothing)
        # the range table: every sample with a range; no angle counts as 0 rad
        ta0 = np.where(np.isfinite(ta), ta, 0.0)
        ma0 = np.where(np.isfinite(ma), ma, 0.0)
        cr, ca, cy, cw = _centroids(tr[range_ok], ta0[range_ok], mr[range_ok], ma0[range_ok], (mr - tr)[range_ok])
        bias = _fit_surface(rk, ak, cr, ca, cy, cw, smoothing)
        to_t = lambda a: tuple(tuple(float(v) for v in row) for row in a)  # noqa: E731
        return cls(channel, rk, ak, to_t(corr), to_t(bias), float(aoa_valid_rad), fade_m)

    # --- files ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "channel": self.channel,
            "range_knots_m": list(self.range_knots_m),
            "aoa_knots_rad": list(self.aoa_knots_rad),
            "aoa_correction_rad": [list(r) for r in self.aoa_correction_rad],
            "range_bias_m": [list(r) for r in self.range_bias_m],
            "aoa_valid_rad": self.aoa_valid_rad,
            "fade_m": self.fade_m,
        }

    @classmethod
    def from_dict(cls, doc: object) -> "Calibration":
        if not isinstance(doc, dict):
            raise CalibrationError("not a JSON object")
        if doc.get("format") != FORMAT:
            raise CalibrationError(f"format is {doc.get('format')!r}, expected {FORMAT!r}")
        try:
            channel = doc.get("channel")
            if channel is not None and (isinstance(channel, bool) or not isinstance(channel, int)):
                raise CalibrationError(f"channel must be an integer or null, got {channel!r}")
            rk = tuple(float(v) for v in doc["range_knots_m"])
            ak = tuple(float(v) for v in doc["aoa_knots_rad"])
            corr = tuple(tuple(float(v) for v in row) for row in doc["aoa_correction_rad"])
            bias = tuple(tuple(float(v) for v in row) for row in doc["range_bias_m"])
            valid = float(doc.get("aoa_valid_rad", DEFAULT_AOA_VALID_RAD))
            fade = doc.get("fade_m")
            fade = None if fade is None else float(fade)
        except KeyError as exc:
            raise CalibrationError(f"missing field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, CalibrationError):
                raise
            raise CalibrationError(f"a table holds a non-number: {exc}") from None
        return cls(channel, rk, ak, corr, bias, valid, fade)

    def save(self, path: str | Path) -> None:
        """Writes the calibration as JSON (format ``uwbf.calibration/1``)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        """Reads a file written by ``save``; raises CalibrationError naming the file and the problem."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise CalibrationError(f"calibration file {path}: cannot read: {exc.strerror or exc}") from None
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise CalibrationError(f"calibration file {path}: not valid JSON: {exc}") from None
        try:
            return cls.from_dict(doc)
        except CalibrationError as exc:
            raise CalibrationError(f"calibration file {path}: {exc}") from None


def _check_tables(cal: Calibration) -> str:
    """'' if the tables are consistent, else what is wrong."""
    for name in ("range_knots_m", "aoa_knots_rad"):
        k = getattr(cal, name)
        if not isinstance(k, tuple) or not k:
            return f"{name} must be a non-empty tuple"
        if any(not math.isfinite(v) for v in k):
            return f"{name} holds a non-finite value"
        if any(b <= a for a, b in zip(k, k[1:])):
            return f"{name} must be strictly increasing, got {k}"
    nr, na = len(cal.range_knots_m), len(cal.aoa_knots_rad)
    for name in ("aoa_correction_rad", "range_bias_m"):
        t = getattr(cal, name)
        if len(t) != nr or any(len(row) != na for row in t):
            return f"{name} must be {nr} x {na} ([range][aoa])"
        if any(not math.isfinite(v) for row in t for v in row):
            return f"{name} holds a non-finite value"
    if not math.isfinite(cal.aoa_valid_rad) or cal.aoa_valid_rad <= 0:
        return f"aoa_valid_rad must be a positive number, got {cal.aoa_valid_rad}"
    if cal.fade_m is not None and not (math.isfinite(cal.fade_m) and cal.fade_m > 0):
        return f"fade_m must be a positive number or None, got {cal.fade_m}"
    return ""


def _hat_weights(knots: tuple[float, ...], x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised _bracket: index arrays i0, i1 and weight w of the upper knot."""
    k = np.asarray(knots)
    n = len(k)
    if n == 1:
        z = np.zeros(len(x), dtype=int)
        return z, z, np.zeros(len(x))
    xc = np.clip(x, k[0], k[-1])
    i0 = np.clip(np.searchsorted(k, xc, side="right") - 1, 0, n - 2)
    w = (xc - k[i0]) / (k[i0 + 1] - k[i0])
    return i0, i0 + 1, w


def _robust_mean(x: np.ndarray) -> float:
    """Mean of the values within 3.5 robust sigmas (MAD) of the median."""
    med = float(np.median(x))
    mad = 1.4826 * float(np.median(np.abs(x - med)))
    if mad <= 0:
        return med
    return float(np.mean(x[np.abs(x - med) <= 3.5 * mad]))


def _centroids(true_r, true_a, meas_r, meas_a, y, cell_m: float = 0.05, cell_rad: float = math.radians(2.0)):
    """Groups samples by their TRUE (range, angle) cell (a static placement, or a small patch of a flight)
    and returns per cell the robust means of measured range, measured angle and y, and the sample count.

    Averaging per true cell first keeps the measurement noise out of the regressor (a cloud of static
    samples regressed on its own noisy measured angle would show a spurious slope of -1)."""
    if len(y) == 0:
        e = np.zeros(0)
        return e, e, e, e
    ri = np.round(true_r / cell_m).astype(np.int64)
    ai = np.round(true_a / cell_rad).astype(np.int64)
    cell = (ri - ri.min()) * (int(ai.max() - ai.min()) + 1) + (ai - ai.min())
    order = np.argsort(cell, kind="stable")
    cell_sorted = cell[order]
    bounds = np.nonzero(np.diff(cell_sorted))[0] + 1
    out_r, out_a, out_y, out_w = [], [], [], []
    for idx in np.split(order, bounds):
        out_r.append(_robust_mean(meas_r[idx]))
        out_a.append(_robust_mean(meas_a[idx]))
        out_y.append(_robust_mean(y[idx]))
        out_w.append(float(len(idx)))
    return np.array(out_r), np.array(out_a), np.array(out_y), np.array(out_w)


def _difference_penalty(nr: int, na: int, first_r: float, first_a: float, second_a: float) -> np.ndarray:
    """Quadratic penalty on the table: first differences along range and angle, second along angle."""
    npar = nr * na
    rows: list[tuple[float, list[tuple[int, float]]]] = []
    for i in range(nr):
        for j in range(na):
            p = i * na + j
            if i + 1 < nr:
                rows.append((first_r, [(p, -1.0), ((i + 1) * na + j, 1.0)]))
            if j + 1 < na:
                rows.append((first_a, [(p, -1.0), (p + 1, 1.0)]))
            if j + 2 < na:
                rows.append((second_a, [(p, 1.0), (p + 1, -2.0), (p + 2, 1.0)]))
    pen = np.zeros((npar, npar))
    for weight, terms in rows:
        for pi, ci in terms:
            for qi, cq in terms:
                pen[pi, qi] += weight * ci * cq
    return pen


def _fit_surface(rk, ak, r: np.ndarray, a: np.ndarray, y: np.ndarray, w: np.ndarray, smoothing: float) -> np.ndarray:
    """Weighted least-squares piecewise-bilinear surface through (r, a) -> y.

    The penalty (each term weighs like ``smoothing`` times an average cell of data) damps the zig-zag an
    exact interpolation produces when the cells' measured angles sit unevenly between knots (second
    differences along the angle), and fills empty parts from their neighbours (first differences).
    """
    nr, na = len(rk), len(ak)
    npar = nr * na
    if len(y) == 0:
        return np.zeros((nr, na))
    r0, r1, wr = _hat_weights(rk, r)
    a0, a1, wa = _hat_weights(ak, a)
    ata = np.zeros((npar, npar))
    aty = np.zeros(npar)
    cols = [(r0 * na + a0, (1 - wr) * (1 - wa)), (r0 * na + a1, (1 - wr) * wa), (r1 * na + a0, wr * (1 - wa)), (r1 * na + a1, wr * wa)]
    for ci, wi in cols:
        np.add.at(aty, ci, w * wi * y)
        for cj, wj in cols:
            np.add.at(ata, (ci, cj), w * wi * wj)
    scale = smoothing * float(np.mean(w))
    pen = _difference_penalty(nr, na, first_r=0.01, first_a=0.01, second_a=1.0)
    m = ata + scale * pen + 1e-12 * np.eye(npar)
    sol = np.linalg.lstsq(m, aty, rcond=None)[0]
    return sol.reshape(nr, na)
