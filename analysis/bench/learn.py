"""Benchmark of the learning infrastructure: goal simulations per second on 1 and 2 workers.

Each goal simulation is one real planar3 reaching goal of the ``planar3`` experiment (thesis
sec. 3.2: the soft-priority closed loop, up to 4 s simulated with a 2 ms semi-explicit Euler
step, stopped at rest or at a limit violation; :mod:`primo.analysis.learning.experiments`) through
the same
path the learning loop uses (:func:`primo.analysis.learning.rollouts.evaluate_rollouts` over an
:class:`~primo.analysis.parallel.Evaluator`), for λ near λ_init on the 32 training goals. Worker
start-up (spawning, importing pydrake, compiling/loading the numba kernel, building the
diagram) is measured separately by a warm-up batch and excluded from the rate. A benchmark,
never a timed assertion in a test.
"""

from __future__ import annotations

import importlib
import os
import time

import numpy as np

from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.rollouts import Rollout, evaluate_rollouts
from primo.analysis.parallel import make_evaluator


def _warm_task(module_name: str) -> int:
    """Imports ``module_name`` (pydrake with it), holds the worker briefly, returns its pid."""
    importlib.import_module(module_name)
    time.sleep(0.2)  # keeps this worker busy so that the next task goes to another one
    return os.getpid()


def warm_up_workers(evaluator, module_name: str, *, rounds: int = 10) -> int:
    """Runs import tasks until every worker has done one (pool workers start lazily).

    Returns the number of distinct worker processes seen.
    """
    seen: set[int] = set()
    for _ in range(rounds):
        tasks = [(module_name,)] * evaluator.n_workers
        seen.update(pid for _, pid in evaluator.imap_unordered(_warm_task, tasks))
        if len(seen) >= evaluator.n_workers:
            break
    return len(seen)


def bench_goal_simulations(
    workers: int = 1, *, rollouts: int = 2, scheduler=None, experiment=None
) -> dict:
    """Goal simulations per second of ``rollouts`` × T planar3 goals on ``workers`` workers.

    Args:
        workers: local workers (1: in-process); ignored with ``scheduler``.
        rollouts: λ vectors to evaluate (each on the experiment's T training goals).
        scheduler: optional Dask scheduler address.
        experiment: the experiment (default: ``planar3``; e.g. the toy for a quick check).

    Returns:
        ``goal_sims_per_s``, ``goal_sims``, ``wall_time_s``, ``startup_s``, ``evaluator``.
    """
    experiment = experiment or resolve_experiment("planar3")
    rng = np.random.default_rng(0)
    lams = [
        np.asarray(experiment.lam_init) * rng.uniform(0.8, 1.2, experiment.K)
        for _ in range(rollouts)
    ]

    def make(index, results, lams=lams):
        return Rollout.from_results("rollout", 0, 0, index, lams[index], results, 0.05)

    start = time.perf_counter()
    with make_evaluator(workers=workers, scheduler=scheduler) as evaluator:
        # Warm-up: start every worker, import the simulation module, build the diagrams.
        warm_up_workers(evaluator, experiment.simulate_goal.split(":")[0])
        warm = [experiment.lam_init] * evaluator.n_workers
        evaluate_rollouts(
            experiment,
            warm,
            experiment.train_goals[:1],
            evaluator,
            make_rollout=lambda index, results: make(index, results, lams=warm),
        )
        startup = time.perf_counter() - start
        begin = time.perf_counter()
        evaluate_rollouts(experiment, lams, experiment.train_goals, evaluator, make_rollout=make)
        wall = time.perf_counter() - begin
        description = evaluator.description
    sims = rollouts * len(experiment.train_goals)
    return {
        "goal_sims_per_s": sims / wall,
        "goal_sims": sims,
        "wall_time_s": wall,
        "startup_s": startup,
        "evaluator": description,
        "experiment": experiment.name,
    }


def run_bench_learn(workers=(1, 2), rollouts: int = 2, experiment=None) -> dict:
    """Runs :func:`bench_goal_simulations` for each worker count and prints one line each."""
    results = {}
    for n in workers:
        result = bench_goal_simulations(n, rollouts=rollouts, experiment=experiment)
        results[n] = result
        print(
            f"goal simulations ({result['experiment']}, {result['evaluator']}): "
            f"{result['goal_sims_per_s']:.1f} /s over {result['goal_sims']} "
            f"(start-up {result['startup_s']:.1f} s)"
        )
    return results


if __name__ == "__main__":
    run_bench_learn()
