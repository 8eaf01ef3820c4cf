"""`uwbf tune --scenario NAME --controller paper|uwbf [--config PRESET] [--params kp,kd,ki,...] [--seeds N] [--holdout-seeds M] [--out preset.toml]`.

Searches the controller's gains (kp, kd, ki by default; ``--params`` names any numeric FollowerConfig fields, e.g.
the uwbf law's ff_gain, lead_s, radial_ki, max_accel_m_s2) over seeded lockstep runs (sim.evaluate.run_scenario), checks
the best candidate on seeds it was not tuned on, and writes a follower configuration preset (TOML, flat
FollowerConfig keys). The cost of a run (lower is better, m):

    range_err_rms_m + loc_err_rms_m + 0.5 (1 - aoa_within_15deg_frac) + 2 land_events + 0.5 hover_events

(a run that never follows costs 10). The search: the scenario's own gains, then ``--candidates - 1``
log-uniform samples around them (factor 1/3..3 each, seeded, reproducible). A field that is null in the base
config starts from the law's default (services.follower.controllers.uwbf.LAW_DEFAULTS); a base of 0 from 0.1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

GAINS = ("kp", "kd", "ki")
NEVER_FOLLOWED_COST = 10.0


def run_cost(metrics: dict) -> float:
    """The cost of one run's metrics (see the module docstring), m."""
    if metrics.get("follow_start_s") is None or metrics.get("range_err_rms_m") is None:
        return NEVER_FOLLOWED_COST
    c = float(metrics["range_err_rms_m"])
    c += float(metrics.get("loc_err_rms_m") or 0.0)
    c += 0.5 * (1.0 - float(metrics.get("aoa_within_15deg_frac") or 0.0))
    c += 2.0 * float(metrics.get("land_events") or 0) + 0.5 * float(metrics.get("hover_events") or 0)
    return c if math.isfinite(c) else NEVER_FOLLOWED_COST


def evaluate_gains(scenario, controller: str, gains: dict, seeds: list[int], duration_s: float | None = None) -> dict:
    """Mean and worst cost of ``gains`` over ``seeds`` (scenario: a name or a resolved Scenario), with the
    per-seed metrics that matter."""
    from sim.evaluate import run_scenario

    costs, rows = [], []
    for s in seeds:
        r = run_scenario(scenario, seed=s, controller=controller, config_overrides=dict(gains), duration_s=duration_s)
        costs.append(run_cost(r.metrics))
        rows.append({k: r.metrics.get(k) for k in ("range_err_rms_m", "loc_err_rms_m", "aoa_within_15deg_frac", "land_events", "hover_events")})
    return {"gains": dict(gains), "cost_mean": float(np.mean(costs)), "cost_worst": float(np.max(costs)), "seeds": seeds, "runs": rows}


def field_bounds(name: str) -> tuple[float, float]:
    """The (lowest, highest) value FollowerConfig accepts for a numeric field (its ge/gt, le/lt; open: +-inf)."""
    import msgspec

    from services.follower.config import FollowerConfig

    for f in msgspec.inspect.type_info(FollowerConfig).fields:
        if f.name != name:
            continue
        types = f.type.types if isinstance(f.type, msgspec.inspect.UnionType) else (f.type,)
        for t in types:
            if isinstance(t, msgspec.inspect.Metadata):
                t = t.type
            if isinstance(t, (msgspec.inspect.FloatType, msgspec.inspect.IntType)):
                lo = t.ge if t.ge is not None else (t.gt + 1e-3 if t.gt is not None else -math.inf)
                hi = t.le if t.le is not None else (t.lt - 1e-3 if t.lt is not None else math.inf)
                return float(lo), float(hi)
    return -math.inf, math.inf


def candidates(base: dict, n: int, rng: np.random.Generator, bounds: dict | None = None) -> list[dict]:
    """The base gains, then n - 1 log-uniform perturbations (x 1/3 .. 3 per gain), rounded to 3 digits and
    clipped to ``bounds`` (name -> (lo, hi)) where given, so every candidate is a valid config."""
    out = [dict(base)]
    for _ in range(max(0, n - 1)):
        c = {}
        for g in base:
            b = base[g] if base[g] > 0 else 0.1
            v = round(float(b * math.exp(rng.uniform(math.log(1 / 3), math.log(3)))), 3)
            if bounds and g in bounds:
                v = min(max(v, bounds[g][0]), bounds[g][1])
            c[g] = v
        out.append(c)
    return out


def preset_toml(config, name: str, comment: str) -> str:
    """A FollowerConfig as a flat TOML preset (None fields are left out: the default None applies)."""
    import msgspec

    lines = [f"# {line}" for line in comment.splitlines()]
    data = msgspec.structs.asdict(config)
    data["name"] = name
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, bool):
            lines.append(f"{k} = {'true' if v else 'false'}")
        elif isinstance(v, (int, float)):
            lines.append(f"{k} = {v!r}")
        else:
            lines.append(f"{k} = {json.dumps(str(v))}")
    return "\n".join(lines) + "\n"


def base_values(config, params: tuple[str, ...]) -> dict[str, float]:
    """The starting value of each tuned field: the config's, or the uwbf law's default where it is null."""
    from services.follower.controllers.uwbf import LAW_DEFAULTS

    known = set(config.__struct_fields__)
    out = {}
    for g in params:
        if g not in known:
            raise ValueError(f"setting `params`: unknown config field `{g}`")
        v = getattr(config, g)
        if v is None:
            if g not in LAW_DEFAULTS:
                raise ValueError(f"setting `params`: config field `{g}` is null and has no law default")
            v = LAW_DEFAULTS[g]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"setting `params`: config field `{g}` is not numeric")
        out[g] = float(v)
    return out


def tune(
    scenario: str,
    controller: str,
    seeds: int = 2,
    holdout_seeds: int = 2,
    n_candidates: int = 8,
    search_seed: int = 0,
    duration_s: float | None = None,
    config: str | None = None,
    params: tuple[str, ...] = GAINS,
) -> dict:
    """The whole search; returns the best gains, the tuning and hold-out results and the config to write."""
    from sim.evaluate import resolve
    from sim.world import follower_config

    sc = resolve(scenario, controller=controller, config=config)
    base_cfg = follower_config(sc)
    base = base_values(base_cfg, tuple(params))
    first = int(sc.seed)
    tune_seeds = list(range(first, first + seeds))
    hold_seeds = list(range(first + 1000, first + 1000 + holdout_seeds))
    rng = np.random.default_rng(search_seed)
    results = [evaluate_gains(sc, controller, c, tune_seeds, duration_s) for c in candidates(base, n_candidates, rng, {g: field_bounds(g) for g in base})]
    results.sort(key=lambda r: r["cost_mean"])
    best = results[0]
    holdout = {}
    if holdout_seeds > 0:
        holdout = {
            "best": evaluate_gains(sc, controller, best["gains"], hold_seeds, duration_s),
            "base": evaluate_gains(sc, controller, base, hold_seeds, duration_s),
        }
    cfg = base_cfg.with_overrides(best["gains"])
    return {"scenario": scenario, "controller": controller, "base": base, "best": best, "tried": results, "holdout": holdout, "config": cfg}


def main(argv: list[str] | None = None) -> int:
    from services.follower.controllers import CONTROLLERS

    ap = argparse.ArgumentParser(prog="uwbf tune", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-sim", help="scenario name or .toml path")
    ap.add_argument("--controller", default="uwbf", choices=CONTROLLERS.names(), help="the controller whose gains are searched (default uwbf)")
    ap.add_argument("--config", default=None, help="base follower preset name or TOML path (default: the scenario's)")
    ap.add_argument("--params", default=",".join(GAINS), help="comma-separated config fields to search (default kp,kd,ki)")
    ap.add_argument("--seeds", type=int, default=2, help="seeds tuned on (the scenario's seed and the next ones)")
    ap.add_argument("--holdout-seeds", type=int, default=2, help="seeds for the check (seed + 1000 ...), never tuned on")
    ap.add_argument("--candidates", type=int, default=8, help="gain sets tried (the scenario's own first)")
    ap.add_argument("--search-seed", type=int, default=0, help="seed of the candidate sampler")
    ap.add_argument("--duration-s", dest="duration", type=float, default=None, help="override the scenario's duration, s")
    ap.add_argument("--duration", dest="duration", type=float, default=None, help=argparse.SUPPRESS)  # the old spelling, hidden
    ap.add_argument("--out", help="write the tuned preset here (a .toml path, or a name: services/follower/presets/NAME.toml)")
    ap.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    args = ap.parse_args(argv)
    for name in ("seeds", "candidates"):
        if getattr(args, name) < 1:
            print(f"uwbf tune: setting `{name}` (--{name}) must be >= 1", file=sys.stderr)
            return 2
    if args.holdout_seeds < 0:
        print("uwbf tune: setting `holdout_seeds` (--holdout-seeds) must be >= 0", file=sys.stderr)
        return 2
    try:
        params = tuple(p.strip() for p in args.params.split(",") if p.strip())
        if not params:
            raise ValueError("setting `params` (--params): name at least one config field")
        res = tune(args.scenario, args.controller, args.seeds, args.holdout_seeds, args.candidates, args.search_seed, args.duration, args.config, params)
    except ValueError as exc:  # ScenarioError and config errors are ValueErrors naming the setting
        print(f"uwbf tune: {exc}", file=sys.stderr)
        return 2
    best = res["best"]
    summary = {
        "scenario": res["scenario"],
        "controller": res["controller"],
        "base_gains": res["base"],
        "best_gains": best["gains"],
        "tune_cost_mean": best["cost_mean"],
        "tried": [{"gains": r["gains"], "cost_mean": r["cost_mean"]} for r in res["tried"]],
    }
    if res["holdout"]:
        summary["holdout_cost_best"] = res["holdout"]["best"]["cost_mean"]
        summary["holdout_cost_base"] = res["holdout"]["base"]["cost_mean"]
        summary["holdout_seeds"] = res["holdout"]["best"]["seeds"]
    if args.out:
        from services.follower.config import PRESETS_DIR, load_preset

        out = Path(args.out)
        if not args.out.endswith(".toml"):
            out = PRESETS_DIR / f"{args.out}.toml"
        name = out.stem
        comment = (
            f"Tuned by `uwbf tune --scenario {res['scenario']} --controller {res['controller']}"
            + (f" --config {args.config}" if args.config else "")
            + f" --params {','.join(params)}` on seeds {best['seeds']}\n"
            f"tuning cost {best['cost_mean']:.3f}"
            + (f"; hold-out seeds {summary['holdout_seeds']}: {summary['holdout_cost_best']:.3f} (base gains {summary['holdout_cost_base']:.3f})" if res["holdout"] else "")
        )
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(preset_toml(res["config"], name, comment))
        load_preset(str(out))  # it must load back
        summary["preset"] = str(out)
    if args.json:
        print(json.dumps(summary))
    else:
        for r in res["tried"]:
            print(f"{r['gains']}  cost {r['cost_mean']:.3f} (worst {r['cost_worst']:.3f})", file=sys.stderr)
        print(f"best {best['gains']} cost {best['cost_mean']:.3f}", file=sys.stderr)
        if res["holdout"]:
            print(f"hold-out {summary['holdout_seeds']}: best {summary['holdout_cost_best']:.3f}, base {summary['holdout_cost_base']:.3f}", file=sys.stderr)
        if args.out:
            print(f"wrote {summary['preset']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
