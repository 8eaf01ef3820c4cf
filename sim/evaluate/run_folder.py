"""The run folder shared by `uwbf evaluate` and `uwbf sim`: metrics.json, report.md and the paper's PNGs."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from sim.evaluate.figures import draw_all
from sim.evaluate.metrics import MetricSpec
from sim.evaluate.report import render_report
from sim.evaluate.traces import Traces


def default_run_dir(scenario_name: str, root: str | Path = "runs", now: float | None = None) -> Path:
    """``runs/<scenario>-<UTC time>/`` (a suffix is added if it exists)."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(time.time() if now is None else now))
    base = Path(root) / f"{scenario_name}-{stamp}"
    p, k = base, 1
    while p.exists():
        k += 1
        p = Path(f"{base}-{k}")
    return p


def json_safe(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf become null, dict keys strings, tuples lists."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_run_folder(
    out_dir: str | Path,
    scenario: dict,
    summary: dict,
    per_seed: list[dict],
    traces: Traces | None,
    spec: MetricSpec,
    source: str,
    figures: bool = True,
    extra: dict | None = None,
    appendix: str = "",
) -> Path:
    """Writes metrics.json, report.md and (from ``traces``, the first seed) the figures; returns the folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = draw_all(traces, spec, out, title=scenario.get("name", "")) if (figures and traces is not None) else []
    doc = {"source": source, "scenario": scenario, "summary": summary, "runs": per_seed}
    if extra:
        doc.update(extra)
    (out / "metrics.json").write_text(json.dumps(json_safe(doc), indent=2, sort_keys=False) + "\n")
    (out / "report.md").write_text(render_report(scenario, summary, per_seed, [str(p) for p in written], source, appendix))
    return out
