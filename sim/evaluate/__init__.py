"""`uwbf evaluate`: World + FollowerCore stepped in lockstep in one process (no Zenoh), deterministic per seed.

Python API (used by the tuner)::

    from sim.evaluate import run_scenario, summarize
    r = run_scenario("paper-sim", seed=3, controller="paper", config_overrides={"kp": 2.0})
    r.metrics["loc_err_rms_m"], r.modes, r.traces
    summarize([r, ...]) -> {"loc_err_rms_m": {"mean": .., "worst": ..}, ..., "seeds": [...], "mode_sequence": [...]}

The messages exchanged are the bus's own message objects; only the transport is replaced by calls.
Order within a world step (dt 0.01 s): vehicle events, then vehicle state (50 Hz), then the UWB block
(10 Hz: the scenario's sensor.block_period_s), then the follower's tick, once per block, half a block after
it. Command results reach the follower one step (10 ms) after the command, as a gateway's would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sim.evaluate.metrics import MetricSpec, compute_metrics, summarize_metrics
from sim.evaluate.traces import TraceRecorder, Traces
from sim.scenarios import Scenario, load_scenario


@dataclass
class RunResult:
    """One seeded run: its metrics (see sim.evaluate.metrics), traces and the follower's mode sequence."""

    scenario: Scenario
    seed: int
    metrics: dict[str, Any]
    traces: Traces
    modes: list[str]
    spec: MetricSpec
    setpoints: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def resolve(scenario: Scenario | str, controller: str | None = None, config: str | None = None, sensor: str | None = None) -> Scenario:
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return sc.with_overrides(controller=controller, config=config, sensor=sensor)


def metric_spec(scenario: Scenario, fcfg) -> MetricSpec:
    return MetricSpec.from_tables(fcfg.following_distance_m, fcfg.flight_height_m, scenario.evaluate, fcfg.min_distance_m)


def run_scenario(
    scenario: Scenario | str,
    seed: int | None = None,
    controller: str | None = None,
    config_overrides: dict[str, Any] | None = None,
    duration_s: float | None = None,
) -> RunResult:
    """Runs one scenario for one seed in lockstep and returns its metrics and traces."""
    from services.follower.core import FollowerCore
    from sim.world import World, follower_config

    sc = resolve(scenario, controller=controller)
    if duration_s is not None:
        sc = sc.with_overrides(duration_s=duration_s)
    seed = sc.seed if seed is None else int(seed)
    fcfg = follower_config(sc)
    if config_overrides:
        fcfg = fcfg.with_overrides(dict(config_overrides))
    world = World(sc, seed, follower_cfg=fcfg)
    core = FollowerCore(fcfg, controller=sc.controller, auto_start=True)
    rec = TraceRecorder()
    pending: list = []
    tick_every = world.uwb_every_steps  # the follower ticks once per UWB block (sensor.block_period_s, 0.1 s)
    tick_phase = tick_every // 2

    def handle(out) -> None:
        if out is None:
            return
        if out.setpoint is not None:
            world.apply_setpoint(out.setpoint)
            rec.setpoints += 1
        for cmd in out.commands:
            pending.extend(world.command(cmd))
        if out.status is not None:
            rec.status.append(out.status)

    step = world.step
    on_event, on_state, on_uwb, tick = core.on_vehicle_event, core.on_vehicle_state, core.on_uwb, core.tick
    add_event, add_state, add_uwb = rec.events.append, rec.state.append, rec.uwb.append
    add_tv, add_tt = rec.truth_vehicle.append, rec.truth_target.append
    n_steps = int(round(sc.duration_s / world.dt_s))
    for n in range(1, n_steps + 1):
        out = step()
        now = out.t
        if pending:
            events, pending[:] = list(pending), []
            events.extend(out.events)
        else:
            events = out.events
        for ev in events:
            add_event(ev)
            handle(on_event(ev, now))
        if out.state is not None:
            add_state(out.state)
            add_tv(out.truth_vehicle)
            add_tt(out.truth_target)
            handle(on_state(out.state, now))
        if out.uwb is not None:
            add_uwb(out.uwb)
            handle(on_uwb(out.uwb, now))
        if n % tick_every == tick_phase:
            handle(tick(now))
    traces = rec.traces()
    spec = metric_spec(sc, fcfg)
    metrics = compute_metrics(traces, spec)
    metrics["seed"] = seed
    return RunResult(sc, seed, metrics, traces, traces.mode_sequence(), spec, rec.setpoints)


def summarize(results: list[RunResult] | list[dict]) -> dict[str, Any]:
    """{metric: {"mean", "worst"}} over the runs, plus seeds, the mode sequence and whether all agree."""
    per = [r.metrics if isinstance(r, RunResult) else r for r in results]
    out = summarize_metrics(per)
    seqs = [m.get("mode_sequence") or [] for m in per]
    out["seeds"] = [m.get("seed") for m in per]
    out["mode_sequence"] = seqs[0] if seqs else []
    out["modes_agree"] = all(s == seqs[0] for s in seqs)
    return out


__all__ = ["RunResult", "metric_spec", "resolve", "run_scenario", "summarize"]
