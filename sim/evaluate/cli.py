"""`uwbf evaluate --scenario NAME [--seeds N] [--seed S] [--controller C] [--config P] [--sensor S] [--versus C[:P]] [--jobs N|auto] [--out DIR] [--json]`.

Runs the scenario in lockstep for N seeds (S, S+1, ...; default the scenario's seed), in this process or spread
over ``--jobs`` worker processes (same results, same order; sim.evaluate.parallel), writes
the run folder (metrics.json, report.md, the paper's figures for the first seed) and prints a summary on
stderr; with ``--json`` prints ONE JSON object on stdout (the summary: each metric {"mean", "worst"}) and
nothing else there. A bad scenario or setting exits 2 naming it.

``--versus paper`` (or ``uwbf:uwbf-sim-tuned``: controller and preset) also runs that controller on the same seeds
(the scenario's preset unless one is named; ``--set`` applies to the evaluated controller only): the report gets
the two side by side with the goals of sim.evaluate.versus, and the JSON summary a "versus" object and "goals".
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from sim.evaluate.run_folder import default_run_dir, json_safe, write_run_folder
from sim.scenarios import ScenarioError, add_run_arguments


class OutDirError(ValueError):
    """The run folder (--out) cannot be created or written."""


def check_out_dir(out: str | Path) -> None:
    """Creates the run folder ``out`` and checks it takes a file; OutDirError naming --out otherwise."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutDirError(f"setting `out` (--out): {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".uwbf-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutDirError(f"setting `out` (--out): cannot write the run folder {out}: {exc.strerror or exc}") from None


def build_parser(prog: str = "uwbf evaluate") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Run a scenario in-process (lockstep) over seeds; metrics, figures, report.")
    add_run_arguments(p)
    p.add_argument("--seeds", type=int, default=1, help="number of seeds (default 1)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="follower config override (repeatable)")
    p.add_argument("--no-write", action="store_true", help="write no run folder")
    p.add_argument("--versus", default=None, metavar="CONTROLLER[:CONFIG]", help="also run this controller (and preset) on the same seeds: side-by-side table and goals")
    p.add_argument("--jobs", default="1", metavar="N|auto", help="worker processes the seeds are spread over (default 1; auto: one per CPU); same results as 1")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from sim.evaluate import resolve, summarize

    from sim.evaluate.parallel import parse_jobs

    if args.seeds < 1:
        print("uwbf evaluate: setting `seeds` (--seeds) must be >= 1", file=sys.stderr)
        return 2
    try:
        jobs = parse_jobs(args.jobs)
    except ValueError as exc:
        print(f"uwbf evaluate: {exc}", file=sys.stderr)
        return 2
    overrides = {}
    for item in args.set:
        k, sep, v = item.partition("=")
        if not sep or not k:
            print(f"uwbf evaluate: setting `set` (--set): expected FIELD=VALUE, got {item!r}", file=sys.stderr)
            return 2
        overrides[k.strip()] = v.strip()
    try:
        sc = resolve(args.scenario, controller=args.controller, config=args.config, sensor=args.sensor)
        if args.duration is not None:
            sc = sc.with_overrides(duration_s=args.duration)
        from sim.world import follower_config

        fcfg = follower_config(sc)
        if overrides:
            fcfg.with_overrides(overrides)
        vsc = None
        if args.versus:
            from services.follower.controllers import CONTROLLERS

            vctrl, _, vcfg = args.versus.partition(":")
            if vctrl not in CONTROLLERS:
                raise ValueError(f"setting `versus` (--versus): controller must be one of {', '.join(sorted(CONTROLLERS))}, got {vctrl!r}")
            vsc = resolve(args.scenario, controller=vctrl, config=vcfg or None, sensor=args.sensor)
            if args.duration is not None:
                vsc = vsc.with_overrides(duration_s=args.duration)
            follower_config(vsc)
    except (ScenarioError, ValueError) as exc:
        print(f"uwbf evaluate: {exc}", file=sys.stderr)
        return 2
    out = None
    if not args.no_write:
        out = args.out or default_run_dir(sc.name)
        try:
            check_out_dir(out)  # before the seeds run, not after
        except OutDirError as exc:
            print(f"uwbf evaluate: {exc}", file=sys.stderr)
            return 2
    first = sc.seed if args.seed is None else args.seed
    t_wall = time.perf_counter()
    try:
        results = _run_seeds(sc, first, args.seeds, overrides or None, jobs=jobs)
        vresults = _run_seeds(vsc, first, args.seeds, None, label=f"{args.versus}: ", jobs=jobs) if vsc is not None else None
    except ValueError as exc:  # a bad target / sensor / vehicle table
        print(f"uwbf evaluate: {exc}", file=sys.stderr)
        return 2
    summary = summarize(results)
    summary["scenario"] = sc.name
    summary["controller"] = sc.controller
    appendix, extra = "", None
    if vresults is not None:
        from sim.evaluate.versus import render_versus, verdicts

        vsum = summarize(vresults)
        vsum["controller"] = vsc.controller
        vsum["config"] = vsc.config
        label, vlabel = f"{sc.controller} ({sc.config})", f"{vsc.controller} ({vsc.config})"
        summary["versus"] = vsum
        summary["goals"] = verdicts(sc.name, summary, vsum)
        appendix = render_versus(sc.name, label, summary, vlabel, vsum)
        extra = {"versus_runs": [r.metrics for r in vresults]}
    summary["wall_s"] = round(time.perf_counter() - t_wall, 3)
    if out is not None:
        write_run_folder(out, sc.to_dict(), summary, [r.metrics for r in results], results[0].traces, results[0].spec,
                         source="uwbf evaluate (lockstep, in-process)", figures=not args.no_figures, extra=extra, appendix=appendix)
        summary["run_dir"] = str(out)
        print(f"run folder: {out}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps(json_safe(summary)) + "\n")
    else:
        from sim.evaluate.terminal import summary_table

        print(f"\n{sc.name}, controller {sc.controller} ({sc.config}), {args.seeds} seed(s) from {first}:", file=sys.stderr)
        print(summary_table(sc.name, summary), file=sys.stderr)
    return 0


def _run_seeds(sc, first: int, n: int, overrides, label: str = "", jobs: int = 1) -> list:
    """n seeded lockstep runs of ``sc`` from ``first`` on ``jobs`` processes; one progress line per seed on stderr."""
    from sim.evaluate.parallel import run_seeds

    results = []
    for r, dt, _cpu in run_seeds(sc, [first + k for k in range(n)], overrides, jobs):
        seed = r.seed
        m = r.metrics
        print(
            f"{label}seed {seed}: loc max x {_f(m['loc_err_max_x_m'])} y {_f(m['loc_err_max_y_m'])} rms {_f(m['loc_err_rms_m'])} m, "
            f"range rms {_f(m['range_err_rms_m'])} m, min sep {_f(m['min_separation_m'])} m, hover {m['hover_events']} land {m['land_events']} "
            f"({sc.duration_s / dt:.0f}x real time)",
            file=sys.stderr,
        )
        results.append(r)
    return results


def _f(v) -> str:
    return "n/a" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))
