"""Fits the `measured` UWB model to shared/datasets/uwb-characterization, through the firmware path.

Run: ``python -m sim.sensors.fit_measured [--data DIR] [--out DIR]``: writes sim/sensors/measured_ch5.json
and measured_ch9.json (committed, so the model loads without the datasets); ``--check`` prints the
committed model against every recording instead.

For every static recording (channel, range r, angle a: about 1000 consecutive 10 Hz outputs):
- a *reliable* cell (output spread < 3.5 deg and lag-1 autocorrelation > 0.75, i.e. the moving average
  works; the model runs it without the per-frame wrap, whose effects the chaotic cells carry) gets a per-frame PDoA mean P(r, a) (deg, after PDOAOFF) and a per-frame PDoA noise s(r, a) (deg),
  found by simulating the firmware's average-and-asin path and correcting P and s until the simulated
  output's mean and spread match the recording's (a few fixed-point iterations, fixed seed);
- a *chaotic* cell (sign flips, clamping: CH9 beyond about +-60 deg, CH5 at +90 deg, everything behind the
  antenna) keeps the recording's quantiles and lag-1 autocorrelation, drawn later through a Gaussian AR(1)
  copula;
- every cell gets the range bias (mean - r, m) and the range noise (std without the 1 cm quantization).
Channel 5 also gets the distance dependence of the PDoA offset read off the PDOAOFF calibration files (tag at
0 deg, 1.5 .. 3 m): their mean raw PDoA minus the linear interpolation between the fitted ranges. (The files
do not name their channel; their 1.5 m and 2.5 m values match the CH5 recordings' 0 deg readings.)
Behind the antenna only channel 9 was recorded (DIETRO_100); channel 5 borrows those cells.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from sim.sensors.firmware import WRAP_SHIFT_DEG, pdoa_full_scale_deg
from sim.targets.flight import shared_dir

DEG = math.pi / 180
PAVRG = 10
PDOAOFF_CAL_DEG = {5: 7.0, 9: 10.0}  # the offsets the recordings were taken with (paper Sec. VI, PDOAOFF files)
RANGES_CM = {5: (150, 250), 9: (100, 200, 300)}
RELIABLE_STD_DEG = 3.5
RELIABLE_AC1 = 0.75
N_QUANTILES = 201
RANGE_QUANTUM_M = 0.01


def default_data_dir() -> Path:
    return shared_dir() / "datasets" / "uwb-characterization"


def autocorr(x: np.ndarray, lag: int) -> float:
    x = np.asarray(x, dtype=float) - np.mean(x)
    den = float(np.dot(x, x))
    return 0.0 if den == 0 else float(np.dot(x[:-lag], x[lag:]) / den)


def summarize(aoa_deg: np.ndarray, range_cm: np.ndarray | None) -> dict:
    out = {
        "aoa_mean_deg": float(np.mean(aoa_deg)),
        "aoa_std_deg": float(np.std(aoa_deg)),
        "aoa_ac1": autocorr(aoa_deg, 1),
        "aoa_ac5": autocorr(aoa_deg, 5),
        "aoa_ac10": autocorr(aoa_deg, 10),
        "n": int(len(aoa_deg)),
    }
    if range_cm is not None and len(range_cm):
        out["range_mean_m"] = float(np.mean(range_cm)) / 100
        out["range_std_m"] = float(np.std(range_cm)) / 100
    return out


def _angle_of(name: str) -> int:
    m = re.search(r"a=([+-]?\d+)", name)
    if not m:
        raise ValueError(f"no angle in file name {name}")
    return int(m.group(1))


def load_cells(data_dir: Path, channel: int, folder: str) -> list[dict]:
    """Recordings of one folder kind ("RANGE_<cm>" or "DIETRO_100"): [{range_m, angle_deg, aoa_deg, range_cm}]."""
    cells = []
    base = data_dir / f"misure_CH{channel}"
    for aoa_file in sorted((base / "Aoas").glob(f"{folder}/*.csv")):
        r_cm = int(re.search(r"r=(\d+)", aoa_file.name).group(1))
        range_file = base / "Ranges" / aoa_file.parent.name / aoa_file.name.replace("AOA__", "RANGE__")
        aoa = np.genfromtxt(aoa_file, delimiter=",")
        rng_cm = np.genfromtxt(range_file, delimiter=",") if range_file.exists() else None
        aoa = aoa[np.isfinite(aoa)]
        if rng_cm is not None:
            rng_cm = rng_cm[np.isfinite(rng_cm)]
        cells.append({"range_m": r_cm / 100, "angle_deg": _angle_of(aoa_file.name), "aoa_deg": aoa, "range_cm": rng_cm})
    return cells


def simulate_output(p_deg: float, s_deg: float, k_deg: float, shift_deg: float | None, n: int, rng: np.random.Generator) -> np.ndarray:
    """The firmware's output (deg) for frames N(p, s): wrap (unless shift is None), PAVRG average, asin, clamp."""
    frames = p_deg + s_deg * rng.standard_normal(n + PAVRG - 1)
    if shift_deg is not None:
        lo = -180.0 - shift_deg  # as sim.sensors.firmware.wrap_pdoa_deg
        frames = (frames - lo) % 360.0 + lo
    avg = np.convolve(frames, np.ones(PAVRG) / PAVRG, mode="valid")
    return np.degrees(np.arcsin(np.clip(avg / k_deg, -1.0, 1.0)))


def fit_reliable(mean_deg: float, std_deg: float, k_deg: float, shift_deg: float, seed: int) -> tuple[float, float]:
    """(P, s) in deg such that the simulated output has the recorded mean and spread."""
    c = max(0.2, math.cos(mean_deg * DEG))
    p = k_deg * math.sin(mean_deg * DEG)
    s = std_deg * DEG * k_deg * c * math.sqrt(PAVRG)
    rng = np.random.default_rng(seed)
    for _ in range(6):
        out = simulate_output(p, s, k_deg, shift_deg, 20000, rng)
        p += (mean_deg - float(out.mean())) * DEG * k_deg * c
        sd = float(out.std())
        if sd > 0:
            s *= std_deg / sd
    return p, s


def copula_series(quantiles_deg: np.ndarray, rho: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """A series with the given marginal quantiles from a Gaussian AR(1) latent of lag-1 correlation ``rho``."""
    from math import erf, sqrt

    z = np.empty(n)
    zk = 0.0
    e = rng.standard_normal(n)
    for k in range(n):
        zk = rho * zk + sqrt(1 - rho * rho) * e[k]
        z[k] = zk
    u = 0.5 * (1 + np.vectorize(erf)(z / sqrt(2)))
    return np.interp(u, np.linspace(0, 1, len(quantiles_deg)), quantiles_deg)


def chaotic_entry(aoa_deg: np.ndarray, seed: int = 0) -> dict:
    """The recording's quantiles, its lag-1 autocorrelation, and the latent rho that reproduces it."""
    q = np.quantile(aoa_deg, np.linspace(0, 1, N_QUANTILES))
    ac1 = float(min(0.99, max(0.0, autocorr(aoa_deg, 1))))
    rng = np.random.default_rng(seed)
    best = (1e9, ac1)
    for rho in np.linspace(0.0, 0.99, 34):
        got = autocorr(copula_series(q, float(rho), 3000, rng), 1)
        best = min(best, (abs(got - ac1), float(rho)))
    return {"quantiles_deg": [round(float(v), 3) for v in q], "ac1": ac1, "rho": round(best[1], 3)}


def range_entry(range_cm: np.ndarray | None, true_m: float) -> tuple[float, float]:
    if range_cm is None or not len(range_cm):
        return 0.0, 0.02
    mean_m = float(np.mean(range_cm)) / 100
    var = float(np.var(range_cm)) / 1e4 - RANGE_QUANTUM_M**2 / 12
    return mean_m - true_m, math.sqrt(max(var, 1e-6))


def offset_profile(data_dir: Path) -> list[tuple[float, float]]:
    """(distance m, mean raw PDoA deg at 0 deg) of the PDOAOFF calibration files."""
    out = []
    for f in sorted((data_dir / "PDOAOFF").glob("pdoa_taratura__dist=*.csv")):
        d_cm = int(re.search(r"dist=(\d+)", f.name).group(1))
        x = np.genfromtxt(f, delimiter=",")
        out.append((d_cm / 100, float(np.nanmean(x))))
    return sorted(out)


def fit_channel(data_dir: Path, channel: int) -> dict:
    k = pdoa_full_scale_deg(channel)
    shift = WRAP_SHIFT_DEG[channel]
    ranges_m = [r / 100 for r in RANGES_CM[channel]]
    cells = [c for r in RANGES_CM[channel] for c in load_cells(data_dir, channel, f"RANGE_{r}")]
    if not cells:
        raise FileNotFoundError(f"no CH{channel} recordings under {data_dir}")
    angles = sorted({c["angle_deg"] for c in cells})
    by_key = {(c["range_m"], c["angle_deg"]): c for c in cells}
    shape = (len(ranges_m), len(angles))
    pdoa = np.full(shape, np.nan)
    sigma = np.full(shape, np.nan)
    reliable = np.zeros(shape, dtype=bool)
    chaos: list[list[dict | None]] = [[None] * len(angles) for _ in ranges_m]
    rbias = np.zeros(shape)
    rsig = np.zeros(shape)
    source = [[None] * len(angles) for _ in ranges_m]
    data = []
    for i, r in enumerate(ranges_m):
        for j, a in enumerate(angles):
            cell = by_key.get((r, a))
            if cell is None:  # not recorded at this range: borrow the nearest range that has it
                near = sorted((abs(rr - r), rr) for (rr, aa) in by_key if aa == a)
                cell = by_key[(near[0][1], a)]
            source[i][j] = cell["range_m"]
            summ = summarize(cell["aoa_deg"], cell["range_cm"])
            is_rel = summ["aoa_std_deg"] < RELIABLE_STD_DEG and summ["aoa_ac1"] > RELIABLE_AC1
            if is_rel:
                p, s = fit_reliable(summ["aoa_mean_deg"], summ["aoa_std_deg"], k, None, seed=1000 * channel + 10 * i + j)
                pdoa[i, j], sigma[i, j], reliable[i, j] = p, s, True
            else:
                chaos[i][j] = chaotic_entry(cell["aoa_deg"], seed=1000 * channel + 10 * i + j)
            rbias[i, j], rsig[i, j] = range_entry(cell["range_cm"], cell["range_m"])
            if cell["range_m"] == r:
                data.append({"range_m": r, "angle_deg": a, "reliable": bool(is_rel), **summ})
    behind_cells = load_cells(data_dir, 9, "DIETRO_*")
    behind = []
    for c in sorted(behind_cells, key=lambda c: c["angle_deg"]):
        b, s = range_entry(c["range_cm"], c["range_m"])
        behind.append({"angle_deg": c["angle_deg"], "range_bias_m": b, "range_sigma_m": s, **chaotic_entry(c["aoa_deg"], seed=int(c["angle_deg"]) + 500)})
    offset = []
    if channel == 5:
        prof = offset_profile(data_dir)
        if prof:
            ds, offs = np.array([p[0] for p in prof]), np.array([p[1] for p in prof])
            at_grid = np.interp(ranges_m, ds, offs)
            lin = np.interp(ds, ranges_m, at_grid)
            offset = [{"range_m": float(d), "residual_pdoa_deg": round(float(o - l), 3)} for d, o, l in zip(ds, offs, lin)]

    def js(a):
        return [[None if (isinstance(v, float) and math.isnan(v)) else round(float(v), 4) for v in row] for row in a]

    return {
        "model": "measured",
        "channel": channel,
        "source": "shared/datasets/uwb-characterization (Giorgio-P98/Leader-Follower_UWB), fitted by sim/sensors/fit_measured.py",
        "pavrg": PAVRG,
        "pdoaoff_cal_deg": PDOAOFF_CAL_DEG[channel],
        "k_deg": k,
        "wrap_shift_deg": shift,
        "ranges_m": ranges_m,
        "angles_deg": angles,
        "reliable": reliable.tolist(),
        "pdoa_mean_deg": js(pdoa),
        "pdoa_sigma_deg": js(sigma),
        "chaos": chaos,
        "range_bias_m": js(rbias),
        "range_sigma_m": js(rsig),
        "cell_source_range_m": source,
        "offset_residual": offset,
        "behind": behind,
        "behind_source": "CH9 DIETRO_100" + (" (borrowed)" if channel != 9 else ""),
        "data": data,
    }


def check(channel: int, n: int = 1000, seed: int = 1) -> list[dict]:
    """Model vs recording for every recorded cell of ``channel`` (tag in the antenna plane, still)."""
    from sim.sensors import build_uwb_sensor

    params = json.loads((Path(__file__).resolve().parent / f"measured_ch{channel}.json").read_text())
    rows = []
    for k, c in enumerate(params["data"]):
        sensor = build_uwb_sensor({"model": "measured", "channel": channel}, np.random.default_rng(seed + k))
        a = math.radians(c["angle_deg"])
        tgt = [c["range_m"] * math.cos(a), c["range_m"] * math.sin(a), 0.0]
        ms = [sensor.measure(0.1 * i, i, [0, 0, 0], (1.0, 0.0, 0.0, 0.0), tgt) for i in range(n + 10)][10:]
        aoa = np.degrees([m.aoa_rad for m in ms])
        rng_cm = np.array([m.range_m for m in ms]) * 100
        rows.append({"cell": c, "model": summarize(aoa, rng_cm)})
    return rows


def print_check(channel: int) -> None:
    print(f"CH{channel}: recording -> model (AoA mean, std deg; lag 1/5/10 autocorrelation; range mean, std cm)")
    for row in check(channel):
        c, m = row["cell"], row["model"]
        tag = "  " if c["reliable"] else "C "
        print(f"{tag}{c['range_m']:.1f} m {c['angle_deg']:+4d} deg  mean {c['aoa_mean_deg']:7.2f} -> {m['aoa_mean_deg']:7.2f}"
              f"  std {c['aoa_std_deg']:5.2f} -> {m['aoa_std_deg']:5.2f}"
              f"  ac {c['aoa_ac1']:.2f}/{c['aoa_ac5']:.2f}/{c['aoa_ac10']:.2f} -> {m['aoa_ac1']:.2f}/{m['aoa_ac5']:.2f}/{m['aoa_ac10']:.2f}"
              f"  range {100 * c['range_mean_m']:6.1f} -> {100 * m['range_mean_m']:6.1f}, {100 * c['range_std_m']:.1f} -> {100 * m['range_std_m']:.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.sensors.fit_measured", description="fit the measured UWB model")
    ap.add_argument("--data", default=None, help="uwb-characterization folder (default: the shared datasets)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent), help="where to write measured_ch{5,9}.json")
    ap.add_argument("--check", action="store_true", help="do not fit: print the committed model against the recordings (C: chaotic cell)")
    ns = ap.parse_args(argv)
    if ns.check:
        for ch in (5, 9):
            print_check(ch)
        return 0
    data_dir = Path(ns.data) if ns.data else default_data_dir()
    if not data_dir.is_dir():
        print(f"fit_measured: --data: no folder {data_dir}", file=sys.stderr)
        return 2
    for ch in (5, 9):
        params = fit_channel(data_dir, ch)
        path = Path(ns.out) / f"measured_ch{ch}.json"
        path.write_text(json.dumps(params, indent=1) + "\n")
        n_rel = int(np.sum(params["reliable"]))
        print(f"CH{ch}: {n_rel} reliable / {len(params['ranges_m']) * len(params['angles_deg'])} cells -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
