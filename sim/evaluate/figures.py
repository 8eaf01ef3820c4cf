"""The paper's figures (Sec. VII, Figs. 18-24) drawn from one run's Traces, as PNG (matplotlib, Agg).

Figures: trajectories (18, and 24 for a high-noise run), measured AoA with the +-15 deg lines (19), range vs
wanted (20), height vs wanted (21), true vs estimated target (22), x and y localization error (23).
World NED: plots show x north and y east in m.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from services.geometry import wrap_pi_array  # noqa: E402
from sim.evaluate.metrics import MetricSpec, _interp, follow_start  # noqa: E402
from sim.evaluate.traces import Traces  # noqa: E402

FIGURES = {
    "fig18_trajectory.png": "target and drone trajectory (truth)",
    "fig19_aoa.png": "measured AoA with the +-15 deg band",
    "fig20_range.png": "planar range vs wanted",
    "fig21_height.png": "flight height vs wanted",
    "fig22_target_estimate.png": "true and estimated target position",
    "fig23_localization_error.png": "target localization error, x and y",
    "fig24_trajectory_high_noise.png": "target and drone trajectory with high noise (Fig. 24)",
}


def _finish_series(fig, ax, tr, ylabel: str, title: str, path: Path, legend_loc: str) -> Path:
    """The common end of a time-series figure: follow-start line, axes, grid, legend, title; saves it."""
    _follow_line(ax, tr)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend_loc, fontsize=8)
    ax.set_title(title)
    _save(fig, path)
    return path


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _follow_line(ax, tr: Traces) -> None:
    t0 = follow_start(tr)
    if t0 is not None:
        ax.axvline(t0, color="0.6", lw=0.8, ls=":", label="follow starts")


def draw_all(tr: Traces, spec: MetricSpec, out_dir: str | Path, title: str = "") -> list[Path]:
    """Writes every figure into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    suffix = f" - {title}" if title else ""

    # Fig. 18 (and Fig. 24 for a high-noise run): trajectories
    names = ["fig18_trajectory.png"] + (["fig24_trajectory_high_noise.png"] if "high-noise" in title else [])
    for fname in names:
        fig, ax = plt.subplots(figsize=(7, 5))
        if len(tr.tt_pos):
            ax.plot(tr.tt_pos[:, 1], tr.tt_pos[:, 0], color="goldenrod", label="target")
        if len(tr.tv_pos):
            ax.plot(tr.tv_pos[:, 1], tr.tv_pos[:, 0], color="tab:blue", label="drone")
        ax.set_xlabel("y east (m)")
        ax.set_ylabel("x north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend()
        ax.set_title(("Trajectories with high noise" if fname.startswith("fig24") else "Target and drone trajectory") + suffix)
        _save(fig, out / fname)
        written.append(out / fname)

    # Fig. 19: AoA
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(tr.uwb_t):
        ax.plot(tr.uwb_t, np.degrees(tr.uwb_aoa_rad), ".", ms=2, color="tab:blue", label="measured AoA")
    if len(tr.tv_t) and len(tr.tt_t):
        tgt = _interp(tr.tv_t, tr.tt_t, tr.tt_pos)
        d = tgt - tr.tv_pos
        aoa = np.degrees(wrap_pi_array(np.arctan2(d[:, 1], d[:, 0]) - tr.tv_yaw))
        ax.plot(tr.tv_t, aoa, color="k", lw=0.7, alpha=0.7, label="true AoA")
    for s in (-15, 15):
        ax.axhline(s, color="r", ls=":", lw=1)
    ax.set_ylim(-60, 60)
    written.append(_finish_series(fig, ax, tr, "AoA (deg, + clockwise)", "AoA" + suffix, out / "fig19_aoa.png", "upper right"))

    # Fig. 20: range vs wanted
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(tr.st_t):
        ax.plot(tr.st_t, tr.st_planar_range_m, ".", ms=2, color="tab:blue", label="measured planar range (follower)")
    if len(tr.tv_t) and len(tr.tt_t):
        tgt = _interp(tr.tv_t, tr.tt_t, tr.tt_pos)
        ax.plot(tr.tv_t, np.hypot(tgt[:, 0] - tr.tv_pos[:, 0], tgt[:, 1] - tr.tv_pos[:, 1]), color="k", lw=0.7, alpha=0.7, label="true planar range")
    ax.axhline(spec.following_distance_m, color="r", ls=":", lw=1, label="wanted")
    written.append(_finish_series(fig, ax, tr, "range (m)", "Range" + suffix, out / "fig20_range.png", "upper right"))

    # Fig. 21: height vs wanted
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(tr.tv_t):
        ax.plot(tr.tv_t, -tr.tv_pos[:, 2], color="tab:blue", label="height (truth)")
    if len(tr.vs_t):
        ax.plot(tr.vs_t, -tr.vs_pos[:, 2], color="tab:green", lw=0.7, alpha=0.7, label="height (estimate)")
    ax.axhline(spec.flight_height_m, color="r", ls=":", lw=1, label="wanted")
    written.append(_finish_series(fig, ax, tr, "height (m)", "Flight height" + suffix, out / "fig21_height.png", "lower right"))

    # Fig. 22: true vs estimated target
    fig, ax = plt.subplots(figsize=(7, 5))
    if len(tr.tt_pos):
        ax.plot(tr.tt_pos[:, 1], tr.tt_pos[:, 0], color="k", lw=1, label="true target")
    if len(tr.st_t):
        ax.plot(tr.st_target_xy[:, 1], tr.st_target_xy[:, 0], ".", ms=2, color="tab:orange", label="estimated target")
    ax.set_xlabel("y east (m)")
    ax.set_ylabel("x north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("True and estimated target" + suffix)
    _save(fig, out / "fig22_target_estimate.png")
    written.append(out / "fig22_target_estimate.png")

    # Fig. 23: x and y localization error
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    t0 = follow_start(tr)
    if len(tr.st_t) and len(tr.tt_t):
        age = np.where(np.isfinite(tr.st_meas_age_s), tr.st_meas_age_s, 0.0)
        true_xy = _interp(tr.st_t - age, tr.tt_t, tr.tt_pos)[:, :2]
        err = tr.st_target_xy - true_xy
        sel = tr.st_t >= (t0 if t0 is not None else math.inf)
        for k, (ax, lab) in enumerate(zip(axes, ("x", "y"))):
            ax.plot(tr.st_t[sel], err[sel, k], color="tab:blue", lw=0.8)
            for s in (-0.3, 0.3):
                ax.axhline(s, color="r", ls=":", lw=1)
            ax.set_ylabel(f"{lab} error (m)")
            ax.grid(True, alpha=0.3)
    axes[0].set_title("Target localization error (paper's bound +-0.3 m)" + suffix)
    axes[1].set_xlabel("t (s)")
    _save(fig, out / "fig23_localization_error.png")
    written.append(out / "fig23_localization_error.png")
    return written
