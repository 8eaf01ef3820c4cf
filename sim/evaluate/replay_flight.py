"""`uwbf replay-flight DIR`: replays a real flight's logs through the target tracker, open loop.

Reads a flight in the layout of shared/datasets/paper-flights (one value or one x,y,z row per line, 10 Hz,
row i of every file is the same instant), drops the logger's repeated stale rows, runs the tracker on the
UWB, yaw and PX4 position logs, and compares the target estimate with the mocap truth over rows 15..1200,
beside the paper's raw method on the same rows. Rows where the mocap truth itself is wrong (the robot's tag off
its set-up height by more than 0.1 m: flight.truth_glitch_rows) are left out of every method's metrics and of the
other-flight fits; the JSON's ``all_rows`` keeps the numbers over every row. Frames: PX4 local NED for the drone;
the mocap lab frame (z down) for the truth; the estimate is moved to the lab frame with the mocap drone position
at row 15, exactly as the paper's plotting script did.

Calibration of the reported flight comes from the characterization data (CH5 static placements) or from
the OTHER flight (its measured-vs-mocap AoA and range), never from the flight itself. With the other flight,
the form of the AoA bias model, the tracker's AoA sigma / process noise and whether to correct the angle by its
own jitter (TrackerParams.aoa_jitter_*; the calibrated raw method then gets the same correction) are chosen by
time-blocked cross-validation INSIDE the other flight (sim/evaluate/flight_fit.py), then refitted on all of it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from services.follower.tracker import REPLAY_TUNED_PARAMS, TrackerParams
from services.geometry import wrap_pi_array
from sim.evaluate import flight_fit
from sim.evaluate.flight import (
    DRIVER_RANGE_OFFSET_M,
    FIRST_ROW,
    LAST_ROW,
    PAPER_ANTENNA_OFFSET_M,
    TRUTH_GLITCH_TOL_M,
    Flight,
    FlightError,
    calibration_rows,
    load_flight,
    run_tracker,
    setup_geometry,
    true_measurements,
    truth_glitch_rows,
)


def paper_raw_estimate(f: Flight, antenna_offset_m: float = PAPER_ANTENNA_OFFSET_M) -> np.ndarray:
    """The paper's raw method (their plotting script), lab frame x, y (n, 2); NaN where undefined."""
    with np.errstate(invalid="ignore"):
        rho = np.sqrt(f.range**2 - antenna_offset_m**2)
    th = np.deg2rad(f.aoa_deg) + f.yaw
    return np.c_[rho * np.cos(th), rho * np.sin(th)] + f.pos_est[:, :2] + f.pos_mocap[FIRST_ROW, :2]


def paper_raw_calibrated_estimate(f: Flight, calibration, antenna_height_m: float = PAPER_ANTENNA_OFFSET_M,
                                  params: TrackerParams | None = None) -> np.ndarray:
    """The paper's raw method with the tracker's calibration constants: each fresh sample's range (the driver's
    +0.10 m removed) and AoA go through ``calibration.correct`` (the range bias, the AoA offset), and the slant
    range is projected with the same set-up heights the tracker uses (tag, take-off ground, antenna; PX4's
    height estimate). Lab frame x, y (n, 2); NaN where undefined or the calibration drops the angle.
    ``calibration`` None: only the driver's offset removed and the tracker's geometry (no table). ``params`` with
    an AoA jitter correction (aoa_jitter_gain != 0): the raw method gets the same correction, computed the same
    way from the fresh samples from row 15 on, so the filter is not credited with it either."""
    g = setup_geometry(f, antenna_height_m)
    n = len(f.t)
    jit = None
    if params is not None and params.aoa_jitter_gain != 0.0:
        jit = flight_fit.jitter_series(f, params.aoa_jitter_window)
    out = np.full((n, 2), np.nan)
    tag_z = g.ground_below_takeoff_m - g.tag_height_m
    for i in range(n):
        r = float(f.range[i]) - DRIVER_RANGE_OFFSET_M
        if not (r > 0) or not math.isfinite(float(f.aoa_deg[i])):
            continue
        a: float | None = math.radians(float(f.aoa_deg[i]))
        if calibration is not None:
            r, a = calibration.correct(r, a)
        if a is None:
            continue
        if jit is not None and math.isfinite(jit[i]):
            a += params.aoa_jitter_offset_rad + params.aoa_jitter_gain * float(jit[i])
        dz = tag_z - (float(f.pos_est[i, 2]) - g.antenna_height_m)
        rho = math.sqrt(max(r * r - dz * dz, 0.0))
        th = a + float(f.yaw[i])
        out[i] = (rho * math.cos(th) + f.pos_est[i, 0], rho * math.sin(th) + f.pos_est[i, 1])
    return out + f.pos_mocap[FIRST_ROW, :2]


def error_metrics(est_xy: np.ndarray, f: Flight, rows: slice = slice(FIRST_ROW, LAST_ROW), drop_truth_glitches: bool = True) -> dict:
    """2-D RMS and per-axis max abs error (m) of an estimate against the mocap target over ``rows``; with
    ``drop_truth_glitches`` the rows where the mocap truth itself is wrong (flight.truth_glitch_rows: 14 rows of
    17-13-45, none of 16-30-37) are left out, for every method alike."""
    e = (est_xy - f.target[:, :2])[rows]
    if drop_truth_glitches:
        e = e[~truth_glitch_rows(f)[rows]]
    e = e[np.all(np.isfinite(e), axis=1)]
    if len(e) == 0:
        return {"rms_m": None, "max_x_m": None, "max_y_m": None, "rows": 0}
    return {
        "rms_m": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        "max_x_m": float(np.max(np.abs(e[:, 0]))),
        "max_y_m": float(np.max(np.abs(e[:, 1]))),
        "rows": int(len(e)),
    }


# A flight covers a narrow, confounded patch (1.3-1.9 m, measured -15..+16 deg, while the tag's aspect changes
# with the turns): finer tables fitted on one flight did not transfer to the other (2-D RMS 0.22-0.29 m
# instead of 0.18-0.21 m), so the flight calibration is one constant range bias and one AoA offset.
RANGE_KNOTS_M = (1.5,)
AOA_KNOTS_RAD = (0.0,)


def calibration_from_flight(f: Flight, average_n: int = 10, antenna_height_m: float = PAPER_ANTENNA_OFFSET_M):
    """A Calibration fitted on a calibration flight's measured vs mocap-true range and AoA (fresh rows 15..1200)."""
    from services.uwb_driver.calibration import Calibration

    g = setup_geometry(f, antenna_height_m)
    slant, avg = true_measurements(f, g, average_n)
    rows = np.zeros(len(f.t), dtype=bool)
    rows[FIRST_ROW:LAST_ROW] = True
    rows &= calibration_rows(f, average_n)
    mr = f.range[rows] - DRIVER_RANGE_OFFSET_M
    ma = np.deg2rad(f.aoa_deg[rows])
    return Calibration.fit(ma, avg[rows], mr, slant[rows], RANGE_KNOTS_M, AOA_KNOTS_RAD, channel=5, aoa_valid_rad=math.radians(75.0))


_CHAR_RE = re.compile(r"r=(\d+)__a=([+-]\d+)")


def calibration_from_characterization(root: str | Path, channel: int = 5):
    """A Calibration fitted on the static characterization files (misure_CH<channel>/{Aoas,Ranges}/RANGE_*/)."""
    from services.uwb_driver.calibration import Calibration

    base = Path(root)
    if (base / f"misure_CH{channel}").is_dir():
        base = base / f"misure_CH{channel}"
    ma, ta, mr, tr = [], [], [], []
    for af in sorted((base / "Aoas").glob("RANGE_*/AOA__*.csv")):
        m = _CHAR_RE.search(af.name)
        if not m:
            continue
        r_cm, a_deg = int(m.group(1)), int(m.group(2))
        if abs(a_deg) > 75:
            continue
        rf = base / "Ranges" / af.parent.name / af.name.replace("AOA__", "RANGE__")
        aoa = np.atleast_1d(np.genfromtxt(af, delimiter=",", dtype=float))
        rng = np.atleast_1d(np.genfromtxt(rf, delimiter=",", dtype=float)) if rf.exists() else np.full(len(aoa), np.nan)
        n = min(len(aoa), len(rng))
        ma.append(np.deg2rad(aoa[:n]))
        ta.append(np.full(n, math.radians(a_deg)))
        mr.append(rng[:n] / 100.0)
        tr.append(np.full(n, r_cm / 100.0))
    if not ma:
        raise FlightError(f"{root}: no characterization files (misure_CH{channel}/Aoas/RANGE_*/AOA__*.csv)")
    knots_r = sorted({float(x[0]) for x in tr})
    knots_a = tuple(math.radians(a) for a in (-75, -60, -45, -30, -15, 0, 15, 30, 45, 60, 75))
    return Calibration.fit(
        np.concatenate(ma), np.concatenate(ta), np.concatenate(mr), np.concatenate(tr), knots_r, knots_a, channel=channel
    )


def replay(flight_dir: str | Path, calibration=None, params: TrackerParams = REPLAY_TUNED_PARAMS) -> dict:
    """The three methods on one flight: {"tracker", "paper_raw", "paper_raw_calibrated": metrics, ...}.

    ``paper_raw`` is the paper's own script (uncalibrated); ``paper_raw_calibrated`` the same raw method with
    exactly the calibration (and geometry) the tracker gets, so that the tracker is credited only with what
    the filter adds."""
    f = load_flight(flight_dir)
    raw = paper_raw_estimate(f)
    raw_cal = paper_raw_calibrated_estimate(f, calibration, params.antenna_height_m, params)
    res = run_tracker(f, params, calibration)
    return {
        "flight": f.name,
        "tracker": error_metrics(res["est"], f),
        "paper_raw": error_metrics(raw, f),
        "paper_raw_calibrated": error_metrics(raw_cal, f),
        # the same over every row, the mocap glitches of the truth included (the paper's script kept them)
        "all_rows": {k: error_metrics(e, f, drop_truth_glitches=False) for k, e in
                     (("tracker", res["est"]), ("paper_raw", raw), ("paper_raw_calibrated", raw_cal))},
        "truth_glitch_rows": int(truth_glitch_rows(f)[FIRST_ROW:LAST_ROW].sum()),
        "stale_rows_dropped": res["stale_rows"],
        "tracker_stats": res["stats"],
        "_flight": f,
        "_raw": raw,
        "_raw_cal": raw_cal,
        "_est": res["est"],
        "_cov": res["cov"],
    }


GOAL_RMS_M = 0.15  # issue 16: tracker 2-D RMS at most this ...
GOAL_GAIN_FRAC = 0.20  # ... and at least this much below the calibrated raw method ...


def worst_axis(m: dict) -> float | None:
    """max(max |x|, max |y|) of an error_metrics dict (m)."""
    return None if m.get("max_x_m") is None else max(m["max_x_m"], m["max_y_m"])


def judge(tracker: dict, raw_cal: dict) -> dict:
    """The issue-16 goals for one replay: {goal: {"value", "limit", "met"}} (... and a worst axis no larger
    than the calibrated raw method's)."""
    out = {}
    if tracker.get("rms_m") is None or raw_cal.get("rms_m") is None:
        return out
    out["rms_m"] = {"value": tracker["rms_m"], "limit": GOAL_RMS_M, "met": tracker["rms_m"] <= GOAL_RMS_M}
    lim = (1.0 - GOAL_GAIN_FRAC) * raw_cal["rms_m"]
    out["rms_vs_calibrated_raw"] = {"value": tracker["rms_m"], "limit": lim, "met": tracker["rms_m"] <= lim,
                                    "gain_frac": 1.0 - tracker["rms_m"] / raw_cal["rms_m"]}
    wt, wr = worst_axis(tracker), worst_axis(raw_cal)
    out["worst_axis_m"] = {"value": wt, "limit": wr, "met": wt <= wr}
    return out


# ---------------------------------------------------------------------------------------------- figures
def write_figures(result: dict, out: Path, calibration=None) -> list[Path]:
    """The paper's real-flight figures (Figs. 25-30) for this replay, as PNG files in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f: Flight = result["_flight"]
    raw, est = result["_raw"], result["_est"]
    raw_cal = result.get("_raw_cal")
    s = slice(FIRST_ROW, LAST_ROW)
    t = f.t[s]
    glitch = truth_glitch_rows(f)
    target = f.target.copy()
    target[glitch] = np.nan  # the mocap truth is wrong there (left out of the metrics): not drawn, shaded in Fig. 30
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(target[s, 1], target[s, 0], label="target (mocap)")
    ax.plot(f.pos_mocap[s, 1], f.pos_mocap[s, 0], label="drone (mocap)")
    ax.set_xlabel("y east [m]"), ax.set_ylabel("x north [m]"), ax.axis("equal"), ax.grid(True), ax.legend()
    ax.set_title(f"Fig. 25: trajectories, {f.name}")
    save(fig, "fig25_trajectories.png")

    g = setup_geometry(f)
    slant, avg = true_measurements(f, g, 1)
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, f.aoa_deg[s], label="UWB AoA")
    if f.true_angle_deg is not None:
        ax.plot(t, np.rad2deg(wrap_pi_array(np.deg2rad(f.true_angle_deg[s]))), label="mocap")
    if calibration is not None:
        corr = [calibration.correct(r, math.radians(a))[1] for r, a in zip(f.range[s] - DRIVER_RANGE_OFFSET_M, f.aoa_deg[s])]
        ax.plot(t, [np.nan if c is None else math.degrees(c) for c in corr], label="UWB AoA calibrated", alpha=0.7)
    ax.axhline(0.0, color="r", ls=":")
    ax.set_xlabel("t [s]"), ax.set_ylabel("AoA [deg]"), ax.grid(True), ax.legend(), ax.set_title("Fig. 26: angle of arrival")
    save(fig, "fig26_aoa.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, f.range[s] - DRIVER_RANGE_OFFSET_M, label="UWB slant range (driver offset removed)")
    ax.plot(t, slant[s], label="mocap slant range")
    if f.true_range is not None:
        ax.plot(t, f.true_range[s], label="mocap planar range", alpha=0.6)
    ax.set_xlabel("t [s]"), ax.set_ylabel("range [m]"), ax.grid(True), ax.legend(), ax.set_title("Fig. 27: range")
    save(fig, "fig27_range.png")

    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(t, -f.pos_est[s, 2], label="PX4 estimate")
    ax.plot(t, -(f.pos_mocap[s, 2] - f.pos_mocap[FIRST_ROW, 2]), label="mocap")
    ax.axhline(0.4, color="r", ls=":")
    ax.set_xlabel("t [s]"), ax.set_ylabel("height [m]"), ax.grid(True), ax.legend(), ax.set_title("Fig. 28: flight height")
    save(fig, "fig28_height.png")

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(target[s, 1], target[s, 0], label="target (mocap)")
    ax.plot(raw[s, 1], raw[s, 0], label="paper raw", alpha=0.6)
    if raw_cal is not None:
        ax.plot(raw_cal[s, 1], raw_cal[s, 0], label="paper raw, calibrated", alpha=0.6)
    ax.plot(est[s, 1], est[s, 0], label="tracker")
    ax.set_xlabel("y east [m]"), ax.set_ylabel("x north [m]"), ax.axis("equal"), ax.grid(True), ax.legend()
    ax.set_title("Fig. 29: true and estimated target")
    save(fig, "fig29_target_estimate.png")

    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    g_rows = np.flatnonzero(glitch[s])
    runs = np.split(g_rows, np.flatnonzero(np.diff(g_rows) > 1) + 1) if len(g_rows) else []
    for k, name in enumerate("xy"):
        axs[k].plot(t, raw[s, k] - target[s, k], label="paper raw", alpha=0.6)
        if raw_cal is not None:
            axs[k].plot(t, raw_cal[s, k] - target[s, k], label="paper raw, calibrated", alpha=0.6)
        axs[k].plot(t, est[s, k] - target[s, k], label="tracker")
        for j, r in enumerate(runs):
            axs[k].axvspan(t[r[0]] - 0.05, t[r[-1]] + 0.05, color="0.8", label="mocap truth lost" if j == 0 else None)
        axs[k].set_ylabel(f"{name} error [m]"), axs[k].grid(True), axs[k].legend()
    axs[1].set_xlabel("t [s]")
    axs[0].set_title("Fig. 30: target localization error")
    save(fig, "fig30_errors.png")
    return paths


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def write_report(results: dict, out: Path, figures: list[Path]) -> Path:
    """A markdown report of every calibration variant's metrics (and the figures)."""
    lines = [f"# replay-flight {results['flight']}", "", "Rows 15..1200 (t = 1.5 .. 120 s), error against the mocap target, lab frame.", ""]
    lines += [f"Stale rows dropped: {results['stale_rows_dropped']}. Rows where the mocap truth is wrong (the tag's height "
              f"off its set-up height by > {TRUTH_GLITCH_TOL_M} m: the markers lost), left out of every metric below: "
              f"{results.get('truth_glitch_rows', 0)}.", ""]
    lines += ["| method | calibration | 2-D RMS m | max abs x m | max abs y m |", "| --- | --- | --- | --- | --- |"]
    m = results["paper_raw"]
    lines.append(f"| paper raw | none (the paper's script) | {_fmt(m['rms_m'])} | {_fmt(m['max_x_m'])} | {_fmt(m['max_y_m'])} |")
    for name, v in results["variants"].items():
        m = v["paper_raw_calibrated"]
        label = "none (the driver's +0.10 m removed, the tracker's heights)" if name == "none" else name
        lines.append(f"| paper raw | {label} | {_fmt(m['rms_m'])} | {_fmt(m['max_x_m'])} | {_fmt(m['max_y_m'])} |")
        m = v["tracker"]
        lines.append(f"| tracker | {name} | {_fmt(m['rms_m'])} | {_fmt(m['max_x_m'])} | {_fmt(m['max_y_m'])} |")
    lines += ["", f"Reported (the `tracker` and `paper_raw_calibrated` keys of --json): calibration `{results['reported']}`. "
              "'paper raw' with a calibration is the paper's raw method given exactly the tracker's calibration "
              "and geometry, so the tracker is credited only with what the filter adds.", ""]
    goals = results.get("goals") or {}
    if goals:
        lines += ["| goal (issue 16) | value | limit | verdict |", "| --- | --- | --- | --- |"]
        names = {"rms_m": "tracker 2-D RMS, m", "rms_vs_calibrated_raw": "tracker RMS <= 80 % of calibrated raw's, m",
                 "worst_axis_m": "tracker worst axis <= calibrated raw's, m"}
        for k, g in goals.items():
            lines.append(f"| {names.get(k, k)} | {_fmt(g['value'])} | {_fmt(g['limit'])} | {'met' if g['met'] else 'missed'} |")
        lines.append("")
    allr = results.get("all_rows")
    if allr and results.get("truth_glitch_rows"):
        lines += ["Over every row, the truth's glitches included (reported calibration): "
                  + "; ".join(f"{k} {_fmt(m['rms_m'])} / {_fmt(m['max_x_m'])} / {_fmt(m['max_y_m'])} m" for k, m in allr.items()) + ".", ""]
    sel = results.get("selection")
    if sel:
        lines += [
            f"Other-flight calibration chosen by cross-validation inside {sel['fitted_on']} only: AoA bias degree "
            f"{sel['aoa_degree']} in angle, {sel['range_degree']} in range; tracker AoA sigma {sel['aoa_sigma_deg']} deg, "
            f"accel psd {sel['accel_psd_m2_s3']} m^2/s^3; AoA jitter correction "
            + (f"gain {sel['aoa_jitter_gain']:.2f}, offset {math.degrees(sel['aoa_jitter_offset_rad']):.2f} deg (the calibrated raw "
               "method gets the same)" if sel.get("aoa_jitter") else "off")
            + f" (held-out 2-D RMS there {sel['cv_rms_m']:.3f} m).",
            "",
        ]
    for p in figures:
        lines.append(f"![{p.stem}]({p.name})")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------------------------------- CLI
def _other_flight(d: Path) -> Path | None:
    sibs = sorted(p for p in d.parent.iterdir() if p.is_dir() and p != d and (p / "Uwb_range.csv").exists())
    return sibs[0] if sibs else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="uwbf replay-flight", description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="flight directory (paper-flights layout)")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--calibration", help="calibration file (uwbf uwb characterize output)")
    src.add_argument("--calibrate-from", metavar="OTHER_DIR", help="fit the calibration on this other flight")
    src.add_argument("--characterization", metavar="DIR", help="fit the calibration on the static CH5 characterization data")
    src.add_argument("--no-calibration", action="store_true", help="the tracker without any calibration")
    ap.add_argument("--out", help="run folder for the figures (PNG) and report.md (default runs/replay-<flight>-<UTC time>/)")
    ap.add_argument("--no-figures", action="store_true", help="write no run folder (no figures, no report.md)")
    ap.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    ap.add_argument("--accel-psd", type=float, default=REPLAY_TUNED_PARAMS.accel_psd_m2_s3, help="tracker process noise, m^2/s^3")
    ap.add_argument("--average-n", type=int, default=REPLAY_TUNED_PARAMS.average_n, help="firmware PAVRG the tracker models")
    ap.add_argument("--aoa-bias-sigma-deg", type=float, default=0.0,
                    help="opt-in: the AoA error as a Gauss-Markov tracker state of this stationary std, deg (0: off; "
                         "tried in issue 16, it does not help on these flights: python -m sim.evaluate.replay_study)")
    ap.add_argument("--aoa-bias-tau-s", type=float, default=REPLAY_TUNED_PARAMS.aoa_bias_tau_s, help="... and its time constant, s")
    ap.add_argument("--no-select", action="store_true",
                    help="other-flight calibration: a constant AoA/range offset and the fixed tracker settings "
                         "(--accel-psd, 6 deg), instead of choosing the model form and settings by cross-validation "
                         "inside the other flight")
    args = ap.parse_args(argv)

    from services.uwb_driver.calibration import Calibration, CalibrationError

    d = Path(args.dir)
    for flag, value, ok, want in (("--accel-psd", args.accel_psd, args.accel_psd > 0, "> 0"),
                                  ("--average-n", args.average_n, args.average_n >= 1, ">= 1"),
                                  ("--aoa-bias-sigma-deg", args.aoa_bias_sigma_deg, args.aoa_bias_sigma_deg >= 0, ">= 0"),
                                  ("--aoa-bias-tau-s", args.aoa_bias_tau_s, args.aoa_bias_tau_s > 0, "> 0")):
        if not (ok and math.isfinite(value)):
            print(f"uwbf replay-flight: {flag} {value}: must be {want}", file=sys.stderr)
            return 2
    try:
        params = replace(REPLAY_TUNED_PARAMS, accel_psd_m2_s3=args.accel_psd, average_n=args.average_n,
                         aoa_bias_sigma_rad=math.radians(args.aoa_bias_sigma_deg), aoa_bias_tau_s=args.aoa_bias_tau_s)
        params.validate()
    except ValueError as exc:
        print(f"uwbf replay-flight: {exc}", file=sys.stderr)
        return 2
    try:
        flight = load_flight(d)
        variants: dict[str, tuple[object, TrackerParams]] = {}
        selection: dict | None = None
        reported = "none"

        def from_other(other_dir: Path) -> tuple[object, TrackerParams]:
            nonlocal selection
            other = load_flight(other_dir)
            try:
                flight_fit.check_other_flight(flight, other)
            except ValueError as exc:
                raise FlightError(f"--calibrate-from must be another flight, never the reported one: {exc}") from None
            if args.no_select:
                return calibration_from_flight(other, params.average_n), params
            model, p, best, scores = flight_fit.select_flight_calibration(other, base=params)
            selection = {
                "fitted_on": other.name,
                "aoa_degree": best.aoa_degree,
                "range_degree": best.range_degree,
                "ridge": best.ridge,
                "aoa_sigma_deg": best.aoa_sigma_deg,
                "accel_psd_m2_s3": best.accel_psd_m2_s3,
                "cv_rms_m": scores[0][1],
                "aoa_coef_rad": list(model.coef_rad),
                "range_bias_m": model.range_bias_m,
                "aoa_jitter": best.jitter,
                "aoa_jitter_gain": p.aoa_jitter_gain,
                "aoa_jitter_offset_rad": p.aoa_jitter_offset_rad,
            }
            return model, p

        if args.calibration:
            variants["file"] = (Calibration.load(args.calibration), params)
            reported = "file"
        elif args.calibrate_from:
            variants["other-flight"] = from_other(Path(args.calibrate_from))
            reported = "other-flight"
        elif args.characterization:
            variants["characterization"] = (calibration_from_characterization(args.characterization), params)
            reported = "characterization"
        elif not args.no_calibration:
            # default: report both calibration sources when they can be found beside the flight
            other = _other_flight(d)
            if other is not None:
                variants["other-flight"] = from_other(other)
                reported = "other-flight"
            char = d.parent.parent / "uwb-characterization"
            if char.is_dir():
                variants["characterization"] = (calibration_from_characterization(char), params)
                if reported == "none":
                    reported = "characterization"
        variants["none"] = (None, params)
    except (FlightError, CalibrationError, OSError) as exc:
        print(f"uwbf replay-flight: {exc}", file=sys.stderr)
        return 2

    results: dict = {"flight": flight.name, "variants": {}}
    base = None
    for name, (cal, p) in variants.items():
        r = replay(d, cal, p)
        results["variants"][name] = {"tracker": r["tracker"], "paper_raw_calibrated": r["paper_raw_calibrated"], "tracker_stats": r["tracker_stats"]}
        if name == reported:
            base = r
    results["reported"] = reported
    results["tracker"] = base["tracker"]
    results["paper_raw"] = base["paper_raw"]
    results["paper_raw_calibrated"] = base["paper_raw_calibrated"]
    results["stale_rows_dropped"] = base["stale_rows_dropped"]
    results["truth_glitch_rows"] = base["truth_glitch_rows"]
    results["all_rows"] = base["all_rows"]
    results["selection"] = selection
    results["goals"] = judge(base["tracker"], base["paper_raw_calibrated"]) if reported != "none" else {}

    run_dir = None
    if not args.no_figures:
        from sim.evaluate.run_folder import default_run_dir

        out = Path(args.out) if args.out else default_run_dir(f"replay-{flight.name}")
        try:
            figs = write_figures(base, out, variants[reported][0])
            write_report(results, out, figs)
        except OSError as exc:
            print(f"uwbf replay-flight: cannot write the run folder {out}: {exc}", file=sys.stderr)
            return 2
        run_dir = str(out)
    if args.json:
        doc = {k: results[k] for k in ("tracker", "paper_raw", "paper_raw_calibrated", "flight", "reported", "stale_rows_dropped",
                                       "truth_glitch_rows", "all_rows", "selection", "goals")}
        doc["variants"] = {k: v["tracker"] for k, v in results["variants"].items()}
        doc["variants_paper_raw_calibrated"] = {k: v["paper_raw_calibrated"] for k, v in results["variants"].items()}
        doc["run_dir"] = run_dir
        print(json.dumps(doc))
    else:
        for name, v in results["variants"].items():
            for label, m in (("tracker", v["tracker"]), ("paper raw", v["paper_raw_calibrated"])):
                print(f"{label:9s} [{name:16s}] rms {_fmt(m['rms_m'])} m  max x {_fmt(m['max_x_m'])} m  max y {_fmt(m['max_y_m'])} m")
        m = results["paper_raw"]
        print(f"paper raw [paper's script  ] rms {_fmt(m['rms_m'])} m  max x {_fmt(m['max_x_m'])} m  max y {_fmt(m['max_y_m'])} m")
        for k, g in results["goals"].items():
            print(f"goal {k}: {_fmt(g['value'])} vs {_fmt(g['limit'])}: {'met' if g['met'] else 'missed'}")
        if run_dir:
            print(f"run folder: {run_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
