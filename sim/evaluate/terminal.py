"""What a run shows on the terminal (pure text; no I/O but reading a log's tail).

``progress_line``: one line of a running `uwbf sim` (percent, ETA, mode, range and localization error,
process health); ``summary_table``: the final table (units in the labels, pass / FAIL against the paper's
checks of report.py); ``tail``: the last lines of a child's log, to echo when it fails.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

from sim.evaluate.report import check_result, reference_rows


def _num(v: float | None, fmt: str, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:{fmt}}{unit}"


def _clock(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds) or seconds < 0:
        return "--:--"
    s = int(round(seconds))
    return f"{s // 60:d}:{s % 60:02d}"


def progress_line(sim_t_s: float, duration_s: float, wall_s: float, mode: str | None, range_err_m: float | None,
                  loc_err_m: float | None, health: Mapping[str, bool]) -> str:
    """E.g. ``42% t 40.1/95 s ETA 0:11  mode follow    range err +0.12 m  loc err 0.08 m  procs 4/4 up``.

    ETA from the simulation's own pace so far (sim time per wall second); ``health``: child name -> alive,
    the dead ones named.
    """
    frac = min(max(sim_t_s / duration_s, 0.0), 1.0) if duration_s > 0 else 0.0
    pace = sim_t_s / wall_s if wall_s > 0 and sim_t_s > 0 else None
    eta = (duration_s - sim_t_s) / pace if pace else None
    up = sum(1 for ok in health.values() if ok)
    dead = [n for n, ok in health.items() if not ok]
    procs = (f"procs {up}/{len(health)} up" + (f" ({', '.join(dead)} down)" if dead else "")) if health else ""
    return (f"{frac * 100:3.0f}% t {sim_t_s:5.1f}/{duration_s:.0f} s ETA {_clock(eta)}  mode {mode or '-':<8} "
            f"range err {_num(range_err_m, '+.2f', ' m'):<9} loc err {_num(loc_err_m, '.2f', ' m'):<7} {procs}").rstrip()


def _value(v: Any, count: bool = False) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.1f}".rstrip("0").rstrip(".") if count else f"{v:.3f}"
    return str(v)


def summary_table(scenario_name: str, summary: Mapping[str, Any]) -> str:
    """The paper's checks for this scenario: metric (with unit), mean, worst seed, check; and a verdict line."""
    rows = [("metric", "mean", "worst", "check")]
    failed = 0
    checked = 0
    for key, label, _paper, crit in reference_rows(scenario_name):
        s = summary.get(key) or {}
        check = check_result(s.get("worst"), crit)
        if crit is not None:
            checked += 1
            failed += not check.startswith("pass")
        count = key.endswith("_events")  # counts read as counts: 0, not 0.000
        rows.append((label, _value(s.get("mean"), count), _value(s.get("worst"), count), check or "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = []
    for k, r in enumerate(rows):
        lines.append("  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) if i < 3 else c for i, c in enumerate(r)).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    verdict = f"paper's checks: {checked - failed}/{checked} pass" + ("" if not failed else f", {failed} FAIL")
    return "\n".join(lines + [verdict])


def tail(path: str | Path, n: int = 8) -> list[str]:
    """The last ``n`` non-empty lines of a text file ([] if it cannot be read)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return []
    return [ln for ln in text.splitlines() if ln.strip()][-n:]
