"""Benchmark of the learning infrastructure: goal simulations per second on 1 and 2 workers.

The full benchmark also times one episode of each COMAN experiment (sec. 3.3 force
compensation, 9 roll-outs of 5 s; sec. 3.4 tracking, 10 roll-outs of 7 s; the discrete SAP
plant at 1 ms), batched (:mod:`primo.diagrams.soft_priority.batched_costs`) and one by one.

Each goal simulation is one real planar3 reaching goal of the ``planar3`` experiment (thesis
sec. 3.2: the soft-priority closed loop, up to 4 s simulated with a fixed-step semi-explicit
Euler integrator, 0.25 ms (``LEARNING_STEP``) or the former 2 ms, stopped at rest or at a limit
violation; :mod:`primo.analysis.learning.experiments`), batched (many goals in one plant,
:mod:`primo.diagrams.soft_priority.batched_goals`) or one at a time, through the same
path the learning loop uses (:func:`primo.analysis.learning.rollouts.evaluate_rollouts` over an
:class:`~primo.analysis.parallel.Evaluator`), for λ near λ_init on the 32 training goals. Worker
start-up (spawning, importing pydrake, compiling/loading the numba kernel, building the
diagram) is measured separately by a warm-up batch and excluded from the rate. A benchmark,
never a timed assertion in a test.
"""

from __future__ import annotations

import dataclasses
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
        # A batched experiment builds one diagram per block size: warm up with the timed
        # blocks (the learning loop reuses them in every episode after its first).
        warm, warm_goals = [experiment.lam_init] * evaluator.n_workers, experiment.train_goals[:1]
        if experiment.simulate_batch:
            warm, warm_goals = lams, experiment.train_goals
        evaluate_rollouts(
            experiment,
            warm,
            warm_goals,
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
        "batched": experiment.simulate_batch is not None,
    }


def run_bench_learn(workers=(1, 2), rollouts: int | None = None, experiment=None) -> dict:
    """Goal simulations per second, one line each.

    With an ``experiment`` (e.g. the toy for ``--quick``): ``rollouts`` (default 2) λ on its
    training goals on each worker count. Without: the ``planar3`` experiment as the learning
    loop runs it — one episode (10 λ × 32 goals), batched, at the learning step
    (:data:`~primo.analysis.learning.experiments.LEARNING_STEP`) on each worker count — and,
    for comparison on 1 worker, the same goals one simulation at a time at the learning step
    (1 λ) and at the former 2 ms step (2 λ), and batched at 2 ms (10 λ); then one episode of
    COMAN force compensation (9 λ, batched on each worker count) and tracking (10 λ, batched
    on 1 worker), and 3 λ of each one by one on 1 worker.
    """
    results = {}

    def report(key, result) -> None:
        results[key] = result
        print(
            f"goal simulations ({result['experiment']}, {result['evaluator']}): "
            f"{result['goal_sims_per_s']:.1f} /s over {result['goal_sims']} "
            f"(start-up {result['startup_s']:.1f} s)"
        )

    if experiment is not None:
        for n in workers:
            report(n, bench_goal_simulations(n, rollouts=rollouts or 2, experiment=experiment))
        return results
    # Lazy: the planar3 factory (its scenario files) only for the full benchmark.
    from primo.analysis.learning.experiments import make_planar3_experiment

    planar3 = resolve_experiment("planar3")
    for n in workers:
        result = bench_goal_simulations(n, rollouts=rollouts or 10, experiment=planar3)
        result["integrator_step_s"] = float(planar3.config["integrator_step"])
        report(n, result)
    cases = {
        "one_by_one_learning_step": (dataclasses.replace(planar3, simulate_batch=None), 1),
        "one_by_one_2ms": (make_planar3_experiment(integrator_step=0.002, batched=False), 2),
        "batched_2ms": (make_planar3_experiment(integrator_step=0.002), 10),
    }
    for key, (case, count) in cases.items():
        result = bench_goal_simulations(1, rollouts=count, experiment=case)
        result["integrator_step_s"] = float(case.config["integrator_step"])
        report(key, result)
    # Lazy: as above.
    from primo.analysis.learning.experiments import make_coman_experiment

    for kind, count, worker_counts in (("force", 9, workers), ("tracking", 10, (1,))):
        coman = make_coman_experiment(kind)  # one episode: `count` roll-outs on its goal
        for n in worker_counts:
            report(f"coman_{kind}_batched_workers={n}", bench_goal_simulations(
                n, rollouts=count, experiment=coman
            ))  # fmt: skip
        one_by_one = dataclasses.replace(coman, simulate_batch=None)
        report(f"coman_{kind}_one_by_one", bench_goal_simulations(
            1, rollouts=3, experiment=one_by_one
        ))  # fmt: skip
    return results


if __name__ == "__main__":
    run_bench_learn()
