"""The fit of the ``px4-sitl`` estimate grade (its values: px4_sitl_grade.py) to real PX4 SITL: the error
statistics of a session, the model replayed on it, and ULog export. ``python -m sim.vehicle.px4_sitl --fit DIR``
prints them for data/px4-sitl/ or data/px4-sih/ (see data/px4-sitl/README). NED, SI.
"""

from __future__ import annotations

import math

from sim.vehicle.px4_sitl_grade import PX4_SITL_VEHICLE

__all__ = ["PX4_SITL_VEHICLE", "error_stats", "export_ulog", "fit_heading", "fit_px4_sih", "ground_profile", "main",
           "profile_classes", "read_run_metrics", "real_model_ratios", "replay_errors", "simulate_heading", "stall_count"]

# ---------------------------------------------------------------------------------------------------------------
# the fit: estimate - truth statistics of a real SITL session (pure functions on arrays; the CLI reads the CSVs)


def error_stats(t_s, err, min_samples: int = 20) -> dict:
    """Mean, std, RMS and correlation time (first 1/e crossing of the autocorrelation, s) of one error trace
    sampled at times ``t_s`` (s, about uniform)."""
    import numpy as np

    t = np.asarray(t_s, float)
    e = np.asarray(err, float)
    if len(e) < min_samples:
        raise ValueError(f"too few samples ({len(e)}) for error statistics")
    x = e - e.mean()
    dt = float(np.median(np.diff(t)))
    ac = np.correlate(x, x, "full")[len(x) - 1:]
    ac = ac / ac[0] if ac[0] > 0 else ac
    below = np.nonzero(ac < math.exp(-1.0))[0]
    tau = float(below[0] * dt) if len(below) else float("nan")
    return {"mean": float(e.mean()), "std": float(e.std()), "rms": float(np.sqrt(np.mean(e**2))), "tau_s": tau, "n": int(len(e))}


def session_errors(est: dict, truth: dict, windows: dict[str, tuple[float, float]]) -> dict:
    """Estimate - truth statistics per window (name -> (start, end) in the estimate's time, s) and axis.
    ``est`` and ``truth``: {"t": s (same clock), "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s": arrays}."""
    import numpy as np

    out: dict = {}
    for name, (a, b) in windows.items():
        sel = (est["t"] >= a) & (est["t"] < b)
        row = {}
        for k in ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"):
            e = est[k][sel] - np.interp(est["t"][sel], truth["t"], truth[k])
            row[k] = error_stats(est["t"][sel], e)
        out[name] = row
    return out


def read_px4_sih(folder) -> tuple[dict, dict, dict]:
    """data/px4-sih: (estimate, truth, marks) on PX4's boot time (s); marks: label -> boot time (s)."""
    import csv
    from pathlib import Path

    import numpy as np

    d = Path(folder)

    def rows(name):
        with open(d / name, newline="") as f:
            return list(csv.DictReader(f))

    lp, tl = rows("local_position.csv"), rows("truth_local_position.csv")
    ren = {"x_m": "x_m", "y_m": "y_m", "z_m": "z_m", "vx_m_s": "vx_mps", "vy_m_s": "vy_mps", "vz_m_s": "vz_mps"}
    est = {"t": np.array([float(r["time_boot_ms"]) / 1e3 for r in lp])}
    truth = {"t": np.array([float(r["time_boot_ms"]) / 1e3 for r in tl])}
    for k, col in ren.items():
        est[k] = np.array([float(r[col]) for r in lp])
        truth[k] = np.array([float(r[col]) for r in tl])
    # the marks are on the script's clock (t_s): map onto boot time with the estimate's (t_s, time_boot_ms) pairs
    ts = np.array([float(r["t_s"]) for r in lp])
    marks = {r["mark"]: float(np.interp(float(r["t_s"]), ts, est["t"])) for r in rows("marks.csv")}
    return est, truth, marks


def fit_px4_sih(folder) -> dict:
    """The statistics PX4_SITL_VEHICLE's estimate values come from (data/px4-sih): on the ground before the arm
    command, and in the air from 10 s after it to the first offboard loss."""
    est, truth, marks = read_px4_sih(folder)
    arm = marks["arm_cmd"]
    return session_errors(est, truth, {"ground": (marks["ready"], arm), "air": (arm + 10.0, marks["stream_off"]),
                                       "hover": (marks["hover_noise_start"], marks["hover_noise_end"])})


def replay_errors(params, session=None, seed: int = 0, dt_s: float = 0.01) -> dict:
    """The data/px4-sih session replayed through the model (its setpoints, OFFBOARD, ARM at their times, as
    sim/vehicle/sih.py does) with the model's estimate recorded too: the same statistics as ``fit_px4_sih``
    (windows on the session's clock), plus the velocity traces (t, true vx, vy) for the response scatter."""
    import numpy as np

    from schemas import VehicleSetpoint
    from sim.vehicle.model import VehicleModel
    from sim.vehicle.sih import load_session

    s = session if session is not None else load_session()
    veh = VehicleModel(params, np.random.default_rng(seed))
    sp = s.setpoints
    times = sp["t_s"]
    sps = [VehicleSetpoint(stamp=float(t), vx_m_s=float(vx), vy_m_s=float(vy), z_m=float(z), yaw_rad=float(yw))
           for t, vx, vy, z, yw in zip(times, sp["vx_mps"], sp["vy_mps"], sp["z_m"], sp["yaw_rad"])]
    t0, t_arm, t_end = 21.0, s.mark("arm_cmd"), s.mark("stream_off")
    veh.command(t0, "offboard")
    k = int(np.searchsorted(times, t0))
    est = {key: [] for key in ("t", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")}
    tru = {key: [] for key in est}
    armed = False
    for i in range(int(round((t_end - t0) / dt_s))):
        t = t0 + i * dt_s
        while k < len(sps) and times[k] <= t + 1e-9:
            veh.apply_setpoint(float(times[k]), sps[k])
            k += 1
        if not armed and t >= t_arm:
            veh.command(t, "arm")
            armed = True
        veh.step(t, dt_s)
        if i % 2 == 0:
            e, tr = veh.state_estimate(t + dt_s), veh.truth(t + dt_s)
            for d, m in ((est, e), (tru, tr)):
                d["t"].append(t + dt_s)
                for key in ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s"):
                    d[key].append(getattr(m, key))
    est = {key: np.array(v) for key, v in est.items()}
    tru = {key: np.array(v) for key, v in tru.items()}
    stats = session_errors(est, tru, {"ground": (s.mark("ready"), t_arm), "air": (t_arm + 10.0, t_end),
                                      "hover": (s.mark("hover_noise_start"), s.mark("hover_noise_end"))})
    stats["_truth"] = tru
    return stats


def export_ulog(ulog_path, out_dir, prefix: str, rate_hz: float = 25.0) -> list:
    """A PX4 flight log's estimate (vehicle_local_position) and SIH ground truth (vehicle_local_position_groundtruth)
    as two small CSVs ``<prefix>_estimate.csv`` / ``<prefix>_truth.csv`` (time_boot_s, x_m .. vz_m_s, heading_rad;
    NED), resampled to ``rate_hz``: what data/px4-sitl/ keeps of a run. Returns the paths written."""
    from pathlib import Path

    import numpy as np

    from sim.vehicle.ulog import read_ulog_positions

    d = read_ulog_positions(ulog_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    # truth_ef: SIH's ground truth in the estimate's frame (about the estimator's origin, as px4-gateway --sim-truth
    # gives it live); "truth" is SIH's own local frame (its origin, which is not the estimator's)
    for key in ("estimate", "truth", "truth_ef"):
        tr = d.get("truth_estimate_frame" if key == "truth_ef" else key)
        if tr is None:
            continue
        t = np.arange(tr["t"][0], tr["t"][-1], 1.0 / rate_hz)
        cols = [np.interp(t, tr["t"], tr["pos"][:, i]) for i in range(3)] + [np.interp(t, tr["t"], tr["vel"][:, i]) for i in range(3)]
        cols.append(np.interp(t, tr["t"], np.unwrap(tr["yaw"])))
        path = out / f"{prefix}_{key}.csv"
        with open(path, "w") as f:
            f.write("time_boot_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,heading_rad\n")
            for row in zip(t, *cols):
                f.write(f"{row[0]:.3f}," + ",".join(f"{v:.4f}" for v in row[1:7]) + f",{(row[7] + math.pi) % (2 * math.pi) - math.pi:.4f}\n")
        written.append(path)
    return written


def read_export(prefix, frame: str = "sih") -> tuple[dict, dict]:
    """An exported run (``<prefix>_estimate.csv``, ``<prefix>_truth.csv``, as ``export_ulog`` writes them); with
    ``frame`` "estimate" the truth in the estimate's frame (``<prefix>_truth_ef.csv``, runs 5 on)."""
    import numpy as np

    out = []
    for key in ("estimate", "truth" if frame == "sih" else "truth_ef"):
        a = np.genfromtxt(f"{prefix}_{key}.csv", delimiter=",", names=True)
        out.append({"t": np.asarray(a["time_boot_s"], float), **{k: np.asarray(a[k], float) for k in ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")}})
    return out[0], out[1]


def fit_export(prefix, frame: str = "sih") -> dict:
    """Estimate - truth of an exported SITL follow: ``ground`` before the take-off (truth above 0.1 m), ``air``
    from 10 s after it to 10 s before the truth comes below 0.3 m again (the landing)."""
    import numpy as np

    est, truth = read_export(prefix, frame)
    _, sih = read_export(prefix, "sih")  # the windows from SIH's own frame (its ground is z = 0; the estimate's is not)
    up = np.nonzero(sih["z_m"] < -0.1)[0]
    if len(up) == 0:
        raise ValueError(f"{prefix}: the vehicle never took off")
    t_up = float(sih["t"][up[0]])
    high = np.nonzero(sih["z_m"] < -0.3)[0]
    t_down = float(sih["t"][high[-1]])
    return session_errors(est, truth, {"ground": (max(float(truth["t"][0]), float(est["t"][0])) + 1.0, t_up - 1.0), "air": (t_up + 10.0, t_down - 10.0)})


# ---------------------------------------------------------------------------------------------------------------
# the heading estimate: its walk and its per-session in-flight offset (gps_yaw_* of PX4_SITL_VEHICLE)

# take-offs known without traces (README): the reference's three follows (2 stalled) and data/px4-sih (none)
UNTRACED_TAKEOFFS = (2, 4)
# a follow that began later than this after the start stalled (unstalled 8.2-11.0 s, stalled 14.4-25.3 s: run-1..15)
STALL_FOLLOW_START_S = 13.0


def heading_trace(prefix) -> dict:
    """An exported run's heading error (estimate - truth, rad, wrapped; frame-independent) on the time since
    lift-off (s; SIH's truth above 0.1 m), with the landing (truth below 0.3 m for the last time) as ``t_down``."""
    import numpy as np

    a = {k: np.genfromtxt(f"{prefix}_{k}.csv", delimiter=",", names=True) for k in ("estimate", "truth")}
    e, s = a["estimate"], a["truth"]
    up = np.nonzero(s["z_m"] < -0.1)[0]
    if len(up) == 0:
        raise ValueError(f"{prefix}: the vehicle never took off")
    t_up = float(s["time_boot_s"][up[0]])
    t_down = float(s["time_boot_s"][np.nonzero(s["z_m"] < -0.3)[0][-1]])
    yaw_true = np.interp(e["time_boot_s"], s["time_boot_s"], np.unwrap(s["heading_rad"]))
    err = (np.unwrap(e["heading_rad"]) - yaw_true + math.pi) % (2 * math.pi) - math.pi
    return {"t": np.asarray(e["time_boot_s"], float) - t_up, "err": err, "t_down": t_down - t_up}


def heading_window_stats(tr: dict, margin_s: float = 10.0) -> dict:
    """``error_stats`` of a heading trace in the air, ``margin_s`` after lift-off to ``margin_s`` before landing."""
    sel = (tr["t"] >= margin_s) & (tr["t"] < tr["t_down"] - margin_s)
    return error_stats(tr["t"][sel], tr["err"][sel])


def fit_offset_tau(traces, taus_s=None, margin_s: float = 10.0) -> tuple[float, list]:
    """The common time constant (s) of the in-flight offset, least squares over the runs of
    err(t) = O_run (1 - exp(-t / tau)) from lift-off to ``margin_s`` before landing (O_run free per run), on a grid
    (1-60 s); returns (tau, the per-run O at it, rad)."""
    import numpy as np

    grid = np.arange(1.0, 60.01, 0.5) if taus_s is None else np.asarray(taus_s, float)
    best = (math.inf, float("nan"), [])
    for tau in grid:
        sse, offs = 0.0, []
        for tr in traces:
            sel = (tr["t"] >= 0.0) & (tr["t"] < tr["t_down"] - margin_s)
            g = -np.expm1(-tr["t"][sel] / tau)
            e = tr["err"][sel]
            o = float(g @ e / (g @ g))
            offs.append(o)
            sse += float(np.sum((e - o * g) ** 2))
        if sse < best[0]:
            best = (sse, float(tau), offs)
    return best[1], best[2]


def simulate_heading(n_runs: int, durations_s, sigma_rad: float, walk_tau_s: float, offset_mean_rad: float,
                     offset_sigma_rad: float, offset_tau_s: float, rate_tau_s: float = 1.0, seed: int = 0,
                     dt_s: float = 0.05) -> list:
    """The model's heading error (sim/vehicle/estimate.py's yaw axis: a leaky integral of a Gauss-Markov rate,
    stationary std ``sigma_rad``, plus the offset approached from lift-off) for ``n_runs`` flights of the given
    durations (cycled), as heading traces (t from lift-off, s). Vectorised over the runs; the walk starts
    stationary 20 s before lift-off."""
    import numpy as np

    rng = np.random.default_rng(seed)
    durs = np.resize(np.asarray(durations_s, float), n_runs)
    tw, tr = float(walk_tau_s), float(rate_tau_s)
    sr = sigma_rad / (tw * math.sqrt(tr / (tw + tr)))
    phi = math.exp(-dt_s / tr)
    q = math.sqrt(1.0 - phi * phi)
    # stationary start: rate ~ N(0, sr), walk ~ N(0, sigma) (their small correlation ignored; 20 s burn-in)
    r = sr * rng.standard_normal(n_runs)
    b = sigma_rad * rng.standard_normal(n_runs)
    target = offset_mean_rad + offset_sigma_rad * rng.standard_normal(n_runs)
    steps = int(round((float(durs.max()) + 20.0) / dt_s))
    t = np.arange(steps) * dt_s - 20.0
    out = np.empty((steps, n_runs))
    for k in range(steps):
        r = r * phi + sr * q * rng.standard_normal(n_runs)
        b = b + (r - b / tw) * dt_s
        out[k] = b
    g = np.where(t > 0.0, -np.expm1(-np.maximum(t, 0.0) / offset_tau_s), 0.0)
    keep = t >= -20.0
    return [{"t": t[keep], "err": out[keep, i] + target[i] * g[keep], "t_down": float(durs[i])} for i in range(n_runs)]


SF_LAGS_S = (2.0, 5.0, 10.0, 20.0, 30.0)


def structure_function(traces, lags_s=SF_LAGS_S, margin_s: float = 10.0) -> list:
    """sqrt(E[(e(t + L) - e(t))^2] / 2) (rad) of heading traces in the air, pooled over the runs, per lag L (s): the
    walk's std at long lags, blind to a constant per-run offset (no window mean is removed)."""
    import numpy as np

    out = []
    for lag in lags_s:
        acc = []
        for tr in traces:
            sel = (tr["t"] >= margin_s) & (tr["t"] < tr["t_down"] - margin_s)
            e = tr["err"][sel]
            k = int(round(lag / float(np.median(np.diff(tr["t"][sel])))))
            if 0 < k < len(e):
                acc.append((e[k:] - e[:-k]) ** 2)
        if not acc:
            raise ValueError(f"no flight is longer than the lag {lag} s")
        out.append(math.sqrt(float(np.mean(np.concatenate(acc))) / 2.0))
    return out


def heading_moments(traces, margin_s: float = 10.0) -> dict:
    """What the heading fit matches (rad, s): the mean and the std (ddof 1) of the per-run in-air means, the
    structure function at SF_LAGS_S, and (for the record) the RMS of all in-air errors and the per-run stats."""
    import numpy as np

    st = [heading_window_stats(tr, margin_s) for tr in traces]
    m = np.array([x["mean"] for x in st])
    return {"mean_of_means": float(m.mean()), "std_of_means": float(m.std(ddof=1)),
            "sf_rad": structure_function(traces, margin_s=margin_s),
            "rms": float(np.sqrt(np.mean([x["rms"] ** 2 for x in st]))), "runs": st}


def fit_heading(traces, n_sim: int = 300, seed: int = 0, margin_s: float = 10.0, walk_taus_s=None) -> dict:
    """The px4-sitl heading values fitted to real heading traces (rad, s):
    1. the offset's time constant by least squares (``fit_offset_tau``);
    2. the walk's correlation time and std from the structure function (``structure_function``, blind to a
       per-run offset): the model's, simulated (``simulate_heading``, the same flight durations and windows) at
       unit std on a grid of times, fitted in log to the real one (the std a common scale);
    3. the offset's mean and std from the per-run in-air means, less what the walk alone spreads them (simulated),
       divided by the mean of (1 - exp(-t / tau)) over the window.
    Returns the values, the real moments and the fitted model's (simulated, seed ``seed``)."""
    import numpy as np

    real = heading_moments(traces, margin_s)
    tau_o, offs = fit_offset_tau(traces, margin_s=margin_s)
    durs = [tr["t_down"] for tr in traces]
    lr = np.log(real["sf_rad"])
    best = (math.inf, 0.0, 0.0)
    for tw in (np.arange(2.0, 60.01, 1.0) if walk_taus_s is None else walk_taus_s):
        unit = np.log(structure_function(simulate_heading(n_sim, durs, 1.0, float(tw), 0.0, 0.0, tau_o, seed=seed), margin_s=margin_s))
        ls = float(np.mean(lr - unit))
        res = float(np.sum((lr - unit - ls) ** 2))
        if res < best[0]:
            best = (res, float(tw), math.exp(ls))
    _, tw, sig = best
    walk_only = heading_moments(simulate_heading(n_sim, durs, sig, tw, 0.0, 0.0, tau_o, seed=seed), margin_s)
    gbar = float(np.mean([np.mean(-np.expm1(-tr["t"][(tr["t"] >= margin_s) & (tr["t"] < tr["t_down"] - margin_s)] / tau_o))
                          for tr in traces]))
    var_o = real["std_of_means"] ** 2 - walk_only["std_of_means"] ** 2
    v = {"sigma_rad": sig, "walk_tau_s": tw, "offset_mean_rad": real["mean_of_means"] / gbar,
         "offset_sigma_rad": math.sqrt(max(var_o, 0.0)) / gbar, "offset_tau_s": tau_o}
    model = heading_moments(simulate_heading(n_sim, durs, v["sigma_rad"], tw, v["offset_mean_rad"], v["offset_sigma_rad"],
                                             tau_o, seed=seed), margin_s)
    return {**v, "offsets_rad": offs, "walk_only_std_of_means_rad": walk_only["std_of_means"], "real": real, "model": model}


def stall_count(metrics_paths, threshold_s: float = STALL_FOLLOW_START_S) -> tuple[int, int, list]:
    """Take-off stalls among runs (their run metrics.json): a follow that began after ``threshold_s``.
    Returns (stalled, runs, per-run follow start s)."""
    import json

    starts = []
    for path in metrics_paths:
        with open(path) as f:
            starts.append(float(json.load(f)["summary"]["follow_start_s"]["mean"]))
    return sum(s > threshold_s for s in starts), len(starts), starts


# the five run metrics issue 19 compares real PX4 SITL and the model on (name, label)
RATIO_METRICS = (("range_err_rms_m", "range error RMS, m"), ("loc_err_rms_m", "localization RMS, m"),
                 ("height_err_rms_m", "height error RMS, m"), ("follow_start_s", "start to follow, s"),
                 ("min_separation_m", "min separation, m"))


def read_run_metrics(path) -> list[dict]:
    """The per-run metrics of a run folder (``uwbf sim`` / ``uwbf evaluate``) or of its metrics.json (a copy such as
    data/px4-sitl/run-N_metrics.json): one dict per run (seed)."""
    import json
    from pathlib import Path

    p = Path(path)
    if p.is_dir():
        p = p / "metrics.json"
    try:
        runs = json.loads(p.read_text())["runs"]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{p}: not a run's metrics.json ({type(exc).__name__}: {exc})") from None
    if not runs:
        raise ValueError(f"{p}: no runs")
    return runs


# boot times (s) at which the ground height estimate is sampled: all before our stack arms (lift-off 10-13 s)
GROUND_PROFILE_TIMES_S = (4.0, 6.0, 8.0, 9.0, 10.0)
# sessions of one realization agree to millimetres; realizations differ by 0.1 m or more somewhere
GROUND_PROFILE_TOL_M = 0.07


def ground_profile(est: dict, times_s=GROUND_PROFILE_TIMES_S) -> list[float]:
    """The height estimate (m up, -z) of a session still on the ground at ``times_s`` (PX4 boot clock), from an
    export's estimate (read_export's first dict). PX4 SITL's simulated sensors draw their noise from libc's one
    rand() stream, seeded alike in every session, so a session is one of a handful of noise realizations (which
    one depends on the order its threads draw in); sessions of one realization agree here within millimetres
    (docs/px4-sitl.md "Measured in session 9")."""
    import numpy as np

    t = est["t"]
    if len(t) == 0 or t[-1] < max(times_s):
        raise ValueError(f"the estimate ends at {t[-1] if len(t) else 0:.1f} s, before the last profile time {max(times_s):g} s")
    return [float(-np.interp(ts, t, est["z_m"])) for ts in times_s]


def profile_classes(profiles: list[list[float]], tol_m: float = GROUND_PROFILE_TOL_M) -> list[list[int]]:
    """Group sessions whose ground profiles agree within ``tol_m`` at every sample time (greedy, in order: a
    session joins the first class whose first member it matches). Returns the members' indices per class,
    the largest class first."""
    classes: list[list[int]] = []
    for i, p in enumerate(profiles):
        for c in classes:
            if all(abs(a - b) <= tol_m for a, b in zip(p, profiles[c[0]])):
                c.append(i)
                break
        else:
            classes.append([i])
    return sorted(classes, key=len, reverse=True)


def _print_ground_profiles(prefixes: list[str], as_json: bool) -> int:
    import json
    import sys
    from pathlib import Path

    try:
        profiles = [ground_profile(read_export(p, "sih")[0]) for p in prefixes]
        metrics = []
        for p in prefixes:
            path = Path(f"{p}_metrics.json")
            run = read_run_metrics(path)[0] if path.exists() else {}
            metrics.append({k: float(run[k]) for k, _ in RATIO_METRICS} if run else {})
    except (OSError, KeyError, IndexError, TypeError, ValueError) as exc:
        print(f"python -m sim.vehicle.px4_sitl --ground-profiles: {exc}", file=sys.stderr)
        return 2
    classes = profile_classes(profiles)
    rows = []
    for c in classes:
        have = [metrics[i] for i in c if metrics[i]]
        rows.append({"runs": [Path(prefixes[i]).name for i in c], "profile_m": profiles[c[0]],
                     "mean": {k: (sum(m[k] for m in have) / len(have)) if have else None for k, _ in RATIO_METRICS}})
    if as_json:
        print(json.dumps({"times_s": list(GROUND_PROFILE_TIMES_S), "classes": rows}, indent=1))
        return 0
    print(f"ground height estimate (m up) at boot {', '.join(f'{t:g}' for t in GROUND_PROFILE_TIMES_S)} s, "
          f"{len(prefixes)} runs in {len(classes)} classes (agreeing within {GROUND_PROFILE_TOL_M:g} m)")
    for r in rows:
        m = r["mean"]
        tail = "" if m["height_err_rms_m"] is None else (
            f" | mean height err {m['height_err_rms_m']:.3f} m, start {m['follow_start_s']:.1f} s, min sep "
            f"{m['min_separation_m']:.3f} m, range {m['range_err_rms_m']:.3f} m, loc {m['loc_err_rms_m']:.3f} m")
        print(f"  {len(r['runs']):2d} runs, profile {' '.join(f'{x:+.2f}' for x in r['profile_m'])}: "
              f"{', '.join(r['runs'])}{tail}")
    return 0


def real_model_ratios(real_runs: list[dict], model_runs: list[dict]) -> list[dict]:
    """Per metric of RATIO_METRICS: the mean over the real runs, the model's mean and seed std, real / model, and
    the difference in standard errors of a mean of that many runs (the model's seed std / sqrt(n real))."""
    import numpy as np

    out = []
    for key, label in RATIO_METRICS:
        r = np.array([float(x[key]) for x in real_runs])
        m = np.array([float(x[key]) for x in model_runs])
        sd = float(m.std(ddof=1)) if len(m) > 1 else float("nan")
        se = sd / math.sqrt(len(r)) if len(r) else float("nan")
        out.append({"metric": key, "label": label, "real_mean": float(r.mean()), "real_runs": r.tolist(),
                    "model_mean": float(m.mean()), "model_std": sd, "ratio": float(r.mean() / m.mean()),
                    "z": float((r.mean() - m.mean()) / se) if se > 0 else float("nan")})
    return out


def _print_ratios(real_paths: list[str], model_path: str | None, as_json: bool) -> int:
    import json
    import sys

    if model_path is None:
        print("python -m sim.vehicle.px4_sitl --ratios: give the model's run folder with --model (uwbf evaluate --scenario "
              "paper-sim-px4 --seeds 200 ...)", file=sys.stderr)
        return 2
    try:
        real = [r for p in real_paths for r in read_run_metrics(p)]
        model = read_run_metrics(model_path)
        rows = real_model_ratios(real, model)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        print(f"python -m sim.vehicle.px4_sitl --ratios: {exc}", file=sys.stderr)
        return 2
    inside = sum(0.9 <= r["ratio"] <= 1.1 for r in rows)
    if as_json:
        print(json.dumps({"real_runs": len(real), "model_runs": len(model), "metrics": rows, "within_10_percent": inside}, indent=1))
        return 0
    print(f"{len(real)} real runs against the model's {len(model)} seeds (real / model; z: in standard errors of a "
          f"{len(real)}-run mean)")
    for r in rows:
        print(f"  {r['label']:22s} real {r['real_mean']:7.3f}  model {r['model_mean']:7.3f} (std {r['model_std']:.3f})  "
              f"ratio {r['ratio']:.2f}  z " + (f"{r['z']:+.1f}" if math.isfinite(r["z"]) else "-"))
    print(f"within 10 %: {inside} of {len(rows)}")
    return 0


def _print_heading_fit(prefixes: list[str], as_json: bool) -> int:
    import json
    import sys
    from pathlib import Path

    try:
        traces = [heading_trace(p) for p in prefixes]
        fit = fit_heading(traces)
        stalls = stall_count([f"{p}_metrics.json" for p in prefixes if Path(f"{p}_metrics.json").exists()])
    except (OSError, KeyError, ValueError) as exc:
        print(f"python -m sim.vehicle.px4_sitl --fit-heading: {exc}", file=sys.stderr)
        return 2
    k, n, starts = stalls
    ku, nu = UNTRACED_TAKEOFFS
    if as_json:
        print(json.dumps({"heading": {k_: v for k_, v in fit.items()}, "runs": prefixes,
                          "stalls": {"traced": [k, n], "untraced": [ku, nu], "follow_start_s": starts,
                                     "prob": (k + ku) / (n + nu)}}, indent=1))
        return 0
    d = math.degrees
    print(f"heading estimate - truth in the air (10 s after lift-off to 10 s before landing), {len(prefixes)} runs")
    for p, st, o in zip(prefixes, fit["real"]["runs"], fit["offsets_rad"]):
        print(f"  {Path(p).name}: mean {d(st['mean']):+5.1f} deg, std {d(st['std']):4.1f} deg, 1/e {st['tau_s']:5.1f} s, "
              f"fitted offset {d(o):+5.1f} deg")
    r, m = fit["real"], fit["model"]
    print("  real / fitted model: mean of the run means {:+.2f} / {:+.2f} deg, their std {:.2f} / {:.2f} deg (the walk "
          "alone {:.2f}), RMS in the air {:.2f} / {:.2f} deg".format(
              d(r["mean_of_means"]), d(m["mean_of_means"]), d(r["std_of_means"]), d(m["std_of_means"]),
              d(fit["walk_only_std_of_means_rad"]), d(r["rms"]), d(m["rms"])))
    print("  structure function sqrt(D/2) at " + ", ".join(f"{x:g}" for x in SF_LAGS_S) + " s: real "
          + " ".join(f"{d(x):.2f}" for x in r["sf_rad"]) + ", model " + " ".join(f"{d(x):.2f}" for x in m["sf_rad"]) + " deg")
    print(f"  fit: gps_yaw_sigma_rad {fit['sigma_rad']:.4f} ({d(fit['sigma_rad']):.2f} deg), gps_yaw_walk_tau_s "
          f"{fit['walk_tau_s']:.1f}, gps_yaw_offset_mean_rad {fit['offset_mean_rad']:+.4f} ({d(fit['offset_mean_rad']):+.2f} deg), "
          f"gps_yaw_offset_sigma_rad {fit['offset_sigma_rad']:.4f} ({d(fit['offset_sigma_rad']):.2f} deg), "
          f"gps_yaw_offset_tau_s {fit['offset_tau_s']:.1f}")
    print(f"take-off stalls (follow start > {STALL_FOLLOW_START_S:.0f} s): {k} of {n} traced runs; with the {nu} untraced "
          f"take-offs ({ku} stalled): {k + ku} of {n + nu}, takeoff_stall_prob {(k + ku) / (n + nu):.3f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m sim.vehicle.px4_sitl --fit DIR`: the estimate-error statistics of a real SITL session."""
    import argparse
    import json
    import sys
    from pathlib import Path

    ap = argparse.ArgumentParser(prog="python -m sim.vehicle.px4_sitl", description=main.__doc__.split(": ", 1)[1])
    ap.add_argument("--fit", metavar="DIR", default="data/px4-sih", help="a session folder laid out as data/px4-sih (default), or an exported run's prefix (data/px4-sitl/run-1)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--frame", choices=["sih", "estimate"], default="sih",
                    help="an exported run's truth: sih (SIH's local frame, default) or estimate (the estimate's frame, <prefix>_truth_ef.csv)")
    ap.add_argument("--export", metavar="ULOG", default=None, help="instead: write a flight log's estimate and ground truth as CSV (25 Hz) into --out")
    ap.add_argument("--out", default="data/px4-sitl", help="--export: the folder (default data/px4-sitl)")
    ap.add_argument("--prefix", default=None, help="--export: file name prefix (default: the log's name)")
    ap.add_argument("--fit-heading", metavar="PREFIX", nargs="+", default=None,
                    help="instead: fit the heading-estimate walk and in-flight offset (gps_yaw_*) and count the take-off "
                         "stalls over exported runs (data/px4-sitl/run-10 ... run-27)")
    ap.add_argument("--ground-profiles", metavar="PREFIX", nargs="+", default=None,
                    help="instead: group exported runs by their ground height-estimate profile before arming (SIH's "
                         "noise realizations) and print each class's mean run metrics")
    ap.add_argument("--ratios", metavar="RUN", nargs="+", default=None,
                    help="instead: real / model of the five issue-19 metrics, real PX4 SITL run folders (or their "
                         "metrics.json) against the model's run folder given with --model")
    ap.add_argument("--model", metavar="RUN", default=None, help="--ratios: the model's run folder (uwbf evaluate --scenario paper-sim-px4)")
    a = ap.parse_args(argv)
    if a.model is not None and a.ratios is None:
        ap.error("--model is for --ratios: give the real runs with --ratios RUN ...")
    if a.ratios is not None:
        return _print_ratios(a.ratios, a.model, a.json)
    if a.ground_profiles is not None:
        return _print_ground_profiles(a.ground_profiles, a.json)
    if a.fit_heading is not None:
        return _print_heading_fit(a.fit_heading, a.json)
    if a.export is not None:
        from sim.vehicle.ulog import UlogError

        try:
            for path in export_ulog(a.export, a.out, a.prefix or Path(a.export).stem):
                print(path)
        except (UlogError, OSError) as exc:
            print(f"python -m sim.vehicle.px4_sitl --export: {exc}", file=sys.stderr)
            return 2
        return 0
    try:
        stats = fit_export(a.fit, a.frame) if Path(f"{a.fit}_estimate.csv").exists() else fit_px4_sih(a.fit)
    except (OSError, KeyError, ValueError) as exc:
        print(f"python -m sim.vehicle.px4_sitl: {a.fit}: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(stats, indent=1))
        return 0
    print(f"estimate - truth in {a.fit}{' (truth in the estimate frame)' if a.frame == 'estimate' else ''} (mean / std / correlation time)")
    for win, row in stats.items():
        print(f"  {win}: " + "; ".join(f"{k} {v['mean']:+.3f} / {v['std']:.3f} / {v['tau_s']:.1f} s" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
