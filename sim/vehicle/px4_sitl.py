"""The fit of the ``px4-sitl`` estimate grade (its values: px4_sitl_grade.py) to real PX4 SITL: the error
statistics of a session, the model replayed on it, and ULog export. ``python -m sim.vehicle.px4_sitl --fit DIR``
prints them for data/px4-sitl/ or data/px4-sih/ (see data/px4-sitl/README). NED, SI.
"""

from __future__ import annotations

import math

from sim.vehicle.px4_sitl_grade import PX4_SITL_VEHICLE

__all__ = ["PX4_SITL_VEHICLE", "error_stats", "export_ulog", "fit_px4_sih", "main", "replay_errors"]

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
    a = ap.parse_args(argv)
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
