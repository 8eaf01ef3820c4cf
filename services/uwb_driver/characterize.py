"""Characterization: calibration fit, honest leave-one-range-out validation, and the paper's figures.

``analyse(placements, channel)`` is pure (arrays in, numbers out). ``write_report(root, out_dir, chans)``
reads a directory in the layout of shared/datasets/uwb-characterization and writes, per channel,
``calibration_ch<N>.json`` plus ``report.md`` and PNG figures (matplotlib, Agg) after the paper's
Figs. 9-17: PDoA offset against distance, per-angle clouds at each range, AoA and range distributions,
angle at several tag heights, in front of vs behind the antenna; and the calibration's own surfaces.

Validation: for every range of a channel the calibration is fitted WITHOUT that range and evaluated on it,
on the placements inside +-60 deg (true angle); AoA and range errors (measured - true) before and after.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.uwb_driver.calibration import Calibration
from services.uwb_driver.dataset import OffsetRecording, Placement, channels, load_channel, load_offsets

FIT_MAX_DEG = 75.0  # placements used for the fit (beyond, the kit is chaotic)
EVAL_MAX_DEG = 60.0  # the validation region
AOA_KNOTS_DEG = tuple(range(-90, 91, 15))
AOA_VALID_DEG = 75.0
MAX_SPREAD_DEG = 6.0  # a placement whose robust AoA spread exceeds this is chaotic: not fitted
FADE_M = 1.0  # beyond the calibrated ranges the correction fades to zero over this distance


def placement_ok(p: Placement) -> bool:
    """A usable placement for the fit: a tight AoA cloud (robust sigma <= MAX_SPREAD_DEG)."""
    if len(p.aoa_deg) < 10:
        return False
    med = np.median(p.aoa_deg)
    return bool(1.4826 * np.median(np.abs(p.aoa_deg - med)) <= MAX_SPREAD_DEG)


def grid(placements: list[Placement], max_deg: float, ranges: set[float] | None = None) -> list[Placement]:
    return [p for p in placements if p.kind == "grid" and abs(p.angle_deg) <= max_deg and (ranges is None or p.range_cm in ranges)]


def sample_arrays(placements: list[Placement]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(measured aoa rad, true aoa rad, measured range m, true range m), one entry per sample."""
    if not placements:
        e = np.zeros(0)
        return e, e, e, e
    ma = np.concatenate([np.radians(p.aoa_deg) for p in placements])
    ta = np.concatenate([np.full(len(p.aoa_deg), math.radians(p.angle_deg)) for p in placements])
    mr = np.concatenate([p.meas_range_cm / 100.0 for p in placements])
    tr = np.concatenate([np.full(len(p.aoa_deg), p.range_cm / 100.0) for p in placements])
    return ma, ta, mr, tr


def fit_channel(placements: list[Placement], channel: int, ranges: set[float] | None = None, fade_m: float | None = FADE_M) -> Calibration:
    """Fits on the tight front grid placements inside +-FIT_MAX_DEG (optionally only the given ranges, cm)."""
    train = [p for p in grid(placements, FIT_MAX_DEG, ranges) if placement_ok(p)]
    if not train:
        raise ValueError(f"channel {channel}: no grid placements to fit")
    ma, ta, mr, tr = sample_arrays(train)
    knots_m = tuple(sorted({p.range_cm / 100.0 for p in train}))
    return Calibration.fit(
        ma, ta, mr, tr, knots_m, tuple(math.radians(a) for a in AOA_KNOTS_DEG), channel=channel, aoa_valid_rad=math.radians(AOA_VALID_DEG), fade_m=fade_m
    )


@dataclass(frozen=True)
class Errors:
    """AoA errors in deg, range errors in cm (measured - true), before and after the correction."""

    n: int
    n_untrusted: int  # samples whose corrected angle is None (beyond aoa_valid_rad): left out of "after"
    aoa_rms_before: float  # every sample
    aoa_mean_before: float
    aoa_rms_before_trusted: float  # the samples "after" is computed on
    aoa_mean_before_trusted: float
    aoa_rms_after: float
    aoa_mean_after: float
    range_rms_before: float
    range_mean_before: float
    range_rms_after: float
    range_mean_after: float


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if len(x) else float("nan")


def evaluate(cal: Calibration, placements: list[Placement]) -> Errors:
    ma, ta, mr, tr = sample_arrays(placements)
    corr_r = np.empty(len(mr))
    corr_a = np.full(len(ma), np.nan)
    for i in range(len(ma)):
        r, a = cal.correct(float(mr[i]), float(ma[i]))
        corr_r[i] = r
        if a is not None:
            corr_a[i] = a
    ok = np.isfinite(corr_a)
    ea_b = np.degrees(ma - ta)
    ea_a = np.degrees(corr_a[ok] - ta[ok])
    er_b = (mr - tr) * 100.0
    er_a = (corr_r - tr) * 100.0
    return Errors(
        len(ma),
        int((~ok).sum()),
        _rms(ea_b),
        _mean(ea_b),
        _rms(ea_b[ok]),
        _mean(ea_b[ok]),
        _rms(ea_a),
        _mean(ea_a),
        _rms(er_b),
        _mean(er_b),
        _rms(er_a),
        _mean(er_a),
    )


@dataclass(frozen=True)
class HeldOut:
    channel: int
    range_cm: float
    errors: Errors


def leave_one_range_out(placements: list[Placement], channel: int, fade_m: float | None = FADE_M) -> list[HeldOut]:
    """For each grid range: fit without it, evaluate on it (true angle within +-EVAL_MAX_DEG)."""
    ranges = sorted({p.range_cm for p in grid(placements, FIT_MAX_DEG)})
    out = []
    for r in ranges:
        others = set(ranges) - {r}
        if not others:
            continue
        cal = fit_channel(placements, channel, others, fade_m)
        out.append(HeldOut(channel, r, evaluate(cal, grid(placements, EVAL_MAX_DEG, {r}))))
    return out


def offset_estimate(pdoa_deg: np.ndarray) -> dict:
    """The PDoA offset from samples with the tag at 0 deg: the median (robust), rounded for PDOAOFF."""
    x = np.asarray(pdoa_deg, dtype=float)
    x = x[np.isfinite(x)]
    if not len(x):
        raise ValueError("no PDoA samples")
    med = float(np.median(x))
    return {"n": int(len(x)), "median_deg": med, "mean_deg": float(np.mean(x)), "std_deg": float(np.std(x)), "pdoaoff_deg": int(round(med))}


# --- the report -------------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    """Writes a figure as a PNG (110 dpi) and frees it."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def _xy(range_cm, angle_deg):
    """Plan view in cm: x to the right (positive angle), y ahead of the antenna face."""
    a = np.radians(angle_deg)
    return np.asarray(range_cm) * np.sin(a), np.asarray(range_cm) * np.cos(a)


def fig_offsets(offsets: list[OffsetRecording], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    d = [o.distance_cm for o in offsets]
    ax.boxplot([o.pdoa_deg for o in offsets], positions=d, widths=8, showfliers=False)
    ax.plot(d, [np.median(o.pdoa_deg) for o in offsets], "o-", label="median")
    ax.plot(d, [o.chosen_offset_deg for o in offsets], "x", ms=9, label="PDOAOFF chosen (file name)")
    ax.set_xlabel("distance (cm)")
    ax.set_ylabel("PDoA with the tag at 0 deg (deg)")
    ax.set_title("PDoA offset against distance (paper Fig. 9)")
    ax.legend()
    _save(fig, path)


def fig_clouds(placements: list[Placement], channel: int, path: Path, cal: Calibration | None = None) -> None:
    plt = _plt()
    g = grid(placements, 90.0)
    ncols = 2 if cal is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(7 * ncols, 6), squeeze=False)
    for k, ax in enumerate(axes[0]):
        for p in g:
            a = p.aoa_deg
            r = p.meas_range_cm
            if k == 1:
                rr, aa = [], []
                for ri, ai in zip(r, a):
                    cr, ca = cal.correct(ri / 100.0, math.radians(ai))
                    if ca is not None:
                        rr.append(cr * 100.0)
                        aa.append(math.degrees(ca))
                r, a = np.array(rr), np.array(aa)
            x, y = _xy(r, a)
            ax.plot(x, y, ".", ms=1.5, alpha=0.4)
            tx, ty = _xy(p.range_cm, p.angle_deg)
            ax.plot(tx, ty, "k+", ms=10)
        ax.plot([0], [0], "rs")
        ax.set_aspect("equal")
        ax.set_xlabel("x (cm, + = clockwise side)")
        ax.set_ylabel("y (cm, ahead)")
        ax.grid(alpha=0.3)
        ax.set_title(f"channel {channel}: {'raw' if k == 0 else 'calibrated (leave-none-out fit)'}; + = true position")
    fig.suptitle(f"Location test, channel {channel} (paper Fig. {10 if channel == 9 else 13})")
    _save(fig, path)


def fig_distribution(p: Placement, path: Path) -> dict:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    stats = {}
    for ax, data, truth, unit, name in ((axes[0], p.aoa_deg, p.angle_deg, "deg", "AoA"), (axes[1], p.meas_range_cm, p.range_cm, "cm", "range")):
        mu, sd = float(np.mean(data)), float(np.std(data))
        ax.hist(data, bins=40, density=True, alpha=0.6)
        xs = np.linspace(data.min(), data.max(), 200)
        if sd > 0:
            ax.plot(xs, np.exp(-0.5 * ((xs - mu) / sd) ** 2) / (sd * math.sqrt(2 * math.pi)), "r-")
        ax.axvline(truth, color="k", ls="--", label="true")
        ax.set_title(f"{name}: mean error {mu - truth:+.2f} {unit}, sigma {sd:.2f} {unit}")
        ax.set_xlabel(f"measured {name} ({unit})")
        ax.legend()
        stats[name] = (mu - truth, sd)
    fig.suptitle(f"channel {p.channel}, {p.range_cm:.0f} cm, {p.angle_deg:+.0f} deg (paper Figs. 11-12 / 14-15)")
    _save(fig, path)
    return stats


def fig_heights(placements: list[Placement], path: Path) -> None:
    plt = _plt()
    hs = sorted({p.height_cm for p in placements if p.kind == "height"})
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, h in enumerate(hs):
        ps = sorted((p for p in placements if p.kind == "height" and p.height_cm == h), key=lambda p: p.angle_deg)
        ax.errorbar([p.angle_deg + (i - 1) * 1.5 for p in ps], [np.mean(p.aoa_deg) for p in ps], yerr=[np.std(p.aoa_deg) for p in ps], fmt="o", capsize=3, label=f"tag at {h:.0f} cm")
    ax.plot([-80, 5], [-80, 5], "k--", lw=0.8, label="ideal")
    ax.set_xlabel("true angle (deg)")
    ax.set_ylabel("measured angle (deg), mean +- std")
    ax.set_title("Angle at several tag heights, 200 cm planar (paper Fig. 16)")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def fig_behind(placements: list[Placement], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7))
    front = [p for p in placements if p.kind == "grid" and p.range_cm == 100.0]
    behind = [p for p in placements if p.kind == "behind"]
    for ps, colour, label, sign in ((front, "tab:blue", "in front", 1), (behind, "tab:red", "behind", -1)):
        for j, p in enumerate(ps):
            x, y = _xy(p.meas_range_cm, p.aoa_deg)
            ax.plot(x, y, ".", ms=1.5, color=colour, alpha=0.4, label=label if j == 0 else None)
            tx, ty = _xy(p.range_cm, p.angle_deg)
            ax.plot(tx, sign * ty, "k+", ms=10)
    ax.plot([0], [0], "ks")
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm, ahead; behind is negative)")
    ax.set_title("In front of vs behind the antenna at 100 cm, channel 9 (paper Fig. 17)")
    ax.legend(markerscale=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def fig_calibration(cal: Calibration, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    ak = np.degrees(cal.aoa_knots_rad)
    for i, r in enumerate(cal.range_knots_m):
        axes[0].plot(ak, np.degrees(cal.aoa_correction_rad[i]), "o-", label=f"{r:.2f} m")
        axes[1].plot(ak, np.array(cal.range_bias_m[i]) * 100.0, "o-", label=f"{r:.2f} m")
    axes[0].set_ylabel("AoA correction, true - measured (deg)")
    axes[1].set_ylabel("range bias, measured - true (cm)")
    for ax in axes:
        ax.set_xlabel("measured AoA (deg)")
        ax.axvspan(-90, -math.degrees(cal.aoa_valid_rad), color="0.9")
        ax.axvspan(math.degrees(cal.aoa_valid_rad), 90, color="0.9")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"Calibration tables, channel {cal.channel} (grey: not trusted)")
    _save(fig, path)


def _row(label: str, e: Errors) -> str:
    return (
        f"| {label} | {e.n} | {e.aoa_rms_before:.2f} / {e.aoa_mean_before:+.2f} | {e.aoa_rms_before_trusted:.2f} / {e.aoa_mean_before_trusted:+.2f} | "
        f"{e.aoa_rms_after:.2f} / {e.aoa_mean_after:+.2f} | "
        f"{e.range_rms_before:.2f} / {e.range_mean_before:+.2f} | {e.range_rms_after:.2f} / {e.range_mean_after:+.2f} | {e.n_untrusted} |"
    )


def write_report(root: str | Path, out_dir: str | Path, chans: list[int] | None = None, figures: bool = True) -> dict:
    """Fits, validates and writes calibration files, report.md and figures; returns the numbers."""
    root, out = Path(root), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    chans = chans or channels(root)
    if not chans:
        raise FileNotFoundError(f"{root}: no misure_CH<N> folder")
    md = ["# UWB characterization and calibration", "", f"Data: `{root}`. Angles: 0 ahead, + clockwise. Errors are measured - true.", ""]
    result: dict = {"channels": {}}
    offsets = load_offsets(root)
    if offsets:
        md += ["## PDoA offset against distance (Fig. 9)", "", "| distance (cm) | samples | median (deg) | std (deg) | PDOAOFF (median, rounded) | chosen in the file name |", "| --- | --- | --- | --- | --- | --- |"]
        for o in offsets:
            est = offset_estimate(o.pdoa_deg)
            md.append(f"| {o.distance_cm:.0f} | {est['n']} | {est['median_deg']:.2f} | {est['std_deg']:.2f} | {est['pdoaoff_deg']} | {o.chosen_offset_deg:.0f} |")
        md.append("")
        if figures:
            fig_offsets(offsets, out / "fig09_pdoaoff.png")
            md += ["![PDoA offset](fig09_pdoaoff.png)", ""]
    for ch in chans:
        placements = load_channel(root, ch)
        cal = fit_channel(placements, ch)
        cal_path = out / f"calibration_ch{ch}.json"
        cal.save(cal_path)
        held = leave_one_range_out(placements, ch)
        held_clamped = leave_one_range_out(placements, ch, None)
        inside = grid(placements, EVAL_MAX_DEG)
        in_sample = evaluate(cal, inside)
        in_sample_45 = evaluate(cal, grid(placements, 45.0))
        result["channels"][ch] = {"calibration": str(cal_path), "held_out": held, "held_out_clamped": held_clamped, "in_sample": in_sample}
        header = [
            "| held-out range | samples | AoA before (all) | AoA before (trusted) | AoA after (trusted) | range before | range after | untrusted after |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        md += [
            f"## Channel {ch}",
            "",
            f"Calibration file: `{cal_path.name}` (range knots {', '.join(f'{r:.2f}' for r in cal.range_knots_m)} m; measured-AoA knots every 15 deg; "
            f"fitted on the tight front placements inside +-{FIT_MAX_DEG:.0f} deg (robust AoA sigma <= {MAX_SPREAD_DEG:.0f} deg); measured |AoA| beyond "
            f"{AOA_VALID_DEG:.0f} deg not trusted (corrected angle None); the correction fades to zero over {FADE_M:.1f} m beyond the calibrated ranges).",
            "",
            f"Leave-one-range-out validation, true angle inside +-{EVAL_MAX_DEG:.0f} deg (fitted without the range, evaluated on it). "
            "AoA in deg, range in cm, RMS / mean. 'trusted': the samples whose corrected angle is not None (the same set before and after).",
            "",
            *header,
        ]
        md += [_row(f"{h.range_cm:.0f} cm", h.errors) for h in held]
        md += [
            "",
            "The same without the fade (the table clamped at its edge range), for comparison: the range dependence of the PDoA offset "
            "(Fig. 9) does not transfer from one range to another, so an extrapolated correction can hurt.",
            "",
            *header,
        ]
        md += [_row(f"{h.range_cm:.0f} cm (clamped)", h.errors) for h in held_clamped]
        md += ["", "In-sample (fitted on every range, evaluated on the same data: not a validation):", "", *header]
        md += [_row(f"all ranges, +-{EVAL_MAX_DEG:.0f} deg", in_sample), _row("all ranges, +-45 deg", in_sample_45), ""]
        if figures:
            fig_clouds(placements, ch, out / f"fig_clouds_ch{ch}.png", cal)
            fig_calibration(cal, out / f"fig_calibration_ch{ch}.png")
            md += [f"![clouds](fig_clouds_ch{ch}.png)", "", f"![calibration](fig_calibration_ch{ch}.png)", ""]
            want = (200.0, -15.0) if ch == 9 else (150.0, 15.0)
            pick = [p for p in placements if p.kind == "grid" and (p.range_cm, p.angle_deg) == want]
            if pick:
                st = fig_distribution(pick[0], out / f"fig_distribution_ch{ch}.png")
                md += [
                    f"Distribution at {want[0]:.0f} cm, {want[1]:+.0f} deg: AoA mean error {st['AoA'][0]:+.2f} deg, sigma {st['AoA'][1]:.2f} deg; "
                    f"range mean error {st['range'][0]:+.2f} cm, sigma {st['range'][1]:.2f} cm.",
                    "",
                    f"![distribution](fig_distribution_ch{ch}.png)",
                    "",
                ]
            if any(p.kind == "height" for p in placements):
                fig_heights(placements, out / f"fig16_heights_ch{ch}.png")
                md += [f"![heights](fig16_heights_ch{ch}.png)", ""]
            if any(p.kind == "behind" for p in placements):
                fig_behind(placements, out / f"fig17_behind_ch{ch}.png")
                md += [f"![behind](fig17_behind_ch{ch}.png)", ""]
    (out / "report.md").write_text("\n".join(md) + "\n")
    result["report"] = str(out / "report.md")
    return result
