"""The markdown report of a run folder: summary over seeds, the paper's numbers beside ours, figures."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim.evaluate.figures import FIGURES
from sim.evaluate.separation import render_section

# the summary table's label of each metric
LABELS = {
    "loc_err_max_x_m": "max abs(x) target localization error (m)",
    "loc_err_max_y_m": "max abs(y) target localization error (m)",
    "loc_err_rms_m": "2-D RMS localization error (m)",
    "rel_err_rms_m": "drone-relative position error RMS (m)",
    "range_err_mean_m": "mean planar range error (m)",
    "range_err_rms_m": "planar range error RMS (m)",
    "range_err_max_m": "max abs(planar range error) (m)",
    "aoa_within_15deg_frac": "share of time true AoA within +-15 deg",
    "aoa_within_15deg_frac_outside_turn": "same, outside the sharp turn",
    "height_err_rms_m": "height error RMS (m)",
    "min_separation_m": "minimum planar separation (m)",
    "settling_time_s": "settling time after follow starts (s)",
    "hover_events": "hover events while following",
    "land_events": "land events while following",
}


@dataclass(frozen=True)
class Reference:
    """One scenario family's summary table: its metrics in order, the paper's words on some ("-" for the
    others) and our pass criteria, (op, value), on some."""

    metrics: tuple[str, ...]
    paper: dict[str, str]
    checks: dict[str, tuple[str, float]]

    def rows(self) -> list[tuple[str, str, str, tuple[str, float] | None]]:
        """(metric, label, paper's words, criterion or None) per row."""
        return [(m, LABELS[m], self.paper.get(m, "-"), self.checks.get(m)) for m in self.metrics]


PAPER_SIM = Reference(
    metrics=tuple(LABELS),
    paper={
        "loc_err_max_x_m": "never above 0.3 (Fig. 23a)",
        "loc_err_max_y_m": "never above 0.3 (Fig. 23b)",
        "loc_err_rms_m": "low, about 0 mean on the straight",
        "range_err_mean_m": "on average at the wanted 1.5 m (Fig. 20)",
        "range_err_rms_m": "peaks at the start and at the turn",
        "range_err_max_m": "peaks at the start and at the turn",
        "aoa_within_15deg_frac": "almost always (Fig. 19)",
        "aoa_within_15deg_frac_outside_turn": "always except at the sharp turn",
        "height_err_rms_m": "well held (Fig. 21)",
        "hover_events": "none",
        "land_events": "none",
    },
    checks={
        "loc_err_max_x_m": ("<", 0.3),
        "loc_err_max_y_m": ("<", 0.3),
        "aoa_within_15deg_frac_outside_turn": (">", 0.95),
        "height_err_rms_m": ("<", 0.1),
        "min_separation_m": (">", 0.7),
        "hover_events": ("==", 0),
        "land_events": ("==", 0),
    },
)
PAPER_REAL = Reference(
    metrics=tuple(m for m in LABELS if m not in ("aoa_within_15deg_frac_outside_turn", "settling_time_s")),
    paper={
        "loc_err_max_x_m": "within 0.4 (Fig. 30); raw logs: 0.40",
        "loc_err_max_y_m": "within 0.4 (Fig. 30); raw logs: 0.87",
        "loc_err_rms_m": "raw logs: 0.28",
        "range_err_mean_m": "biased (Fig. 27)",
        "height_err_rms_m": "similar to the simulation (Fig. 28)",
        "land_events": "none",
    },
    checks={"min_separation_m": (">", 0.5), "land_events": ("==", 0)},
)
PAPER_HIGH_NOISE = Reference(
    metrics=(
        "loc_err_max_x_m", "loc_err_max_y_m", "loc_err_rms_m", "range_err_rms_m", "range_err_max_m",
        "aoa_within_15deg_frac", "height_err_rms_m", "min_separation_m", "land_events",
    ),
    paper={"land_events": "still follows, roughly (Fig. 24)"},
    checks={"min_separation_m": (">", 0.5), "land_events": ("==", 0)},
)


def reference_rows(scenario_name: str) -> list[tuple[str, str, str, tuple[str, float] | None]]:
    """The summary table's rows for a scenario (by its name: paper-real*, *high-noise*, else the simulation)."""
    if scenario_name.startswith("paper-real"):
        return PAPER_REAL.rows()
    if "high-noise" in scenario_name:
        return PAPER_HIGH_NOISE.rows()
    return PAPER_SIM.rows()


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def check_result(worst: Any, crit: tuple[str, float] | None) -> str:
    """The check column: "pass (< 0.3)" / "FAIL (< 0.3)" for the worst seed's value, "" without a criterion."""
    if crit is None:
        return ""
    if worst is None:
        return "FAIL (no data)"
    op, val = crit
    ok = {"<": worst < val, ">": worst > val, "==": worst == val}[op]
    return ("pass" if ok else "FAIL") + f" ({op} {val})"


def render_report(scenario: dict, summary: dict, per_seed: list[dict], figures: list[str], source: str, appendix: str = "") -> str:
    """The report as markdown. ``summary``: summarize() output; ``per_seed``: each run's metrics; ``appendix``:
    markdown placed after the summary (the side-by-side table of `--versus`)."""
    name = scenario.get("name", "?")
    lines = [
        f"# {name}: {source}",
        "",
        scenario.get("description", ""),
        "",
        f"- controller `{scenario.get('follower', {}).get('controller', 'paper')}`, follower config "
        f"`{scenario.get('follower', {}).get('config', '')}`, sensor `{scenario.get('sensor', {})}`, "
        f"vehicle estimate `{scenario.get('vehicle', {}).get('estimate', 'mocap')}`",
        f"- duration {scenario.get('duration_s')} s, seeds {summary.get('seeds')}",
        f"- mode sequence: {' -> '.join(summary.get('mode_sequence') or [])}"
        + ("" if summary.get("modes_agree", True) else " (NOT the same for every seed)"),
        "",
        f"## Summary over {len(per_seed)} seed(s), following phase, and the paper's numbers",
        "",
        "| metric | mean | worst seed | paper | check (worst) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for key, label, paper, crit in reference_rows(name):
        s = summary.get(key, {})
        lines.append(f"| {label} | {_fmt(s.get('mean'))} | {_fmt(s.get('worst'))} | {paper} | {check_result(s.get('worst'), crit)} |")
    lines += ["", render_section(summary, per_seed).rstrip("\n")]
    if appendix:
        lines += ["", appendix.rstrip("\n")]
    lines += ["", "## Per seed", "", "| seed | loc max x | loc max y | loc RMS | range RMS | range max | AoA in 15 | height RMS | min sep | hover | land |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in per_seed:
        lines.append(
            "| " + " | ".join(
                _fmt(r.get(k)) for k in ("seed", "loc_err_max_x_m", "loc_err_max_y_m", "loc_err_rms_m", "range_err_rms_m", "range_err_max_m", "aoa_within_15deg_frac", "height_err_rms_m", "min_separation_m", "hover_events", "land_events")
            ) + " |"
        )
    if per_seed:
        tim = per_seed[0].get("time_in_mode_s", {})
        lines += ["", "Time in each mode (first seed, s): " + ", ".join(f"{k} {v:.1f}" for k, v in tim.items())]
    if figures:
        lines += ["", "## Figures (first seed)", ""]
        for f in figures:
            fname = Path(f).name
            lines += [f"### {FIGURES.get(fname, fname)}", "", f"![{fname}]({fname})", ""]
    lines += ["", "Definitions: following phase = from the first follower status in mode `follow` to the end. "
              "Localization error = the follower's target estimate (status target_x/y, world NED) minus the true "
              "target at the same stamp, as the paper computed it. Range error = true planar range minus the "
              "following distance. AoA share uses the true AoA (truth geometry and true yaw). Worst = largest "
              "error, smallest share or separation over seeds."]
    return "\n".join(lines) + "\n"
