"""Seeded lockstep runs spread over processes: each seed is independent, so N seeds on J worker processes
give the same results, in the same order, as one process running them one after the other.

Workers start with the ``forkserver`` context (``spawn`` where there is none): workers fork from a clean server
that has imported the simulation once, so no state of the caller is copied into them.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterator
from typing import Any


def parse_jobs(text: str | int) -> int:
    """``--jobs``: a count >= 1 or "auto" (os.cpu_count()); ValueError naming the setting otherwise."""
    if isinstance(text, str) and text.strip().lower() == "auto":
        return max(1, os.cpu_count() or 1)
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise ValueError(f"setting `jobs` (--jobs): expected a count >= 1 or auto, got {text!r}") from None
    if n < 1:
        raise ValueError(f"setting `jobs` (--jobs): must be >= 1 or auto, got {n}")
    return n


def run_one(sc, seed: int, overrides: dict[str, Any] | None) -> tuple[Any, float, float]:
    """One seeded run, its wall time and its process CPU time, s (the worker's job; importable by name from a
    fresh process)."""
    from sim.evaluate import run_scenario

    t0, c0 = time.perf_counter(), time.process_time()
    r = run_scenario(sc, seed, config_overrides=overrides)
    return r, time.perf_counter() - t0, time.process_time() - c0


_PRELOAD = ["sim.evaluate", "sim.world", "services.follower.core"]  # imported once by the fork server, not per worker


def warm_up(sc) -> None:
    """A worker's start: one short run of ``sc`` (its lazy imports and first calls), so that the seeds' own
    runs, and the real-time factor printed for each, are the warm ones a single process sees after its first."""
    from sim.evaluate import run_scenario

    run_scenario(sc.with_overrides(duration_s=min(1.0, sc.duration_s)), sc.seed)


def _context():
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD)
    return ctx


def run_seeds(sc, seeds: list[int], overrides: dict[str, Any] | None = None, jobs: int = 1) -> Iterator[tuple[Any, float, float]]:
    """Yields (RunResult, wall s, CPU s) for each seed, in the order of ``seeds``; on ``jobs`` processes when > 1."""
    jobs = min(int(jobs), len(seeds))
    if jobs <= 1:
        for seed in seeds:
            yield run_one(sc, seed, overrides)
        return
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs, mp_context=_context(), initializer=warm_up, initargs=(sc,)) as pool:
        futures = [pool.submit(run_one, sc, seed, overrides) for seed in seeds]
        try:
            for fut in futures:
                yield fut.result()
        finally:
            for fut in futures:
                fut.cancel()


__all__ = ["parse_jobs", "run_one", "run_seeds"]
