"""Learning soft priorities λ with CMA-ES over sets of simulated goals (thesis sec. 3.1).

One **roll-out** evaluates one priority vector λ (every objective but gravity compensation,
whose weight stays 1) on T goals; each **goal simulation** is its own Drake simulation of the
closed loop and yields a goal score s (eq. 3.4 for reaching). The roll-out's cost is eq. 3.2
over the T scores; CMA-ES (eq. 3.1, the ``cma`` package) proposes the roll-outs of each
**episode**; after the last episode the best roll-out's λ* and λ_init are evaluated on a
held-out test goal set and the improvement c_init / c* is reported (sec. 3.1.4).

This module is the CMA-ES loop (its settings, the trials, the generalization test,
:func:`run_learning`). The experiment protocol is :mod:`primo.analysis.learning.experiment`, the
costs :mod:`~primo.analysis.learning.costs`, the roll-outs
:mod:`~primo.analysis.learning.rollouts`, the results file
:mod:`~primo.analysis.learning.results_log`, the registered experiments
:mod:`~primo.analysis.learning.registry` and the tables and figures
:mod:`~primo.analysis.learning.outputs`.

Determinism and resume
----------------------
The results never depend on the backend (in-process, local processes, Dask), the number of
workers or the completion order: a whole population is evaluated, the goal results are put
back in population × goal order, and only then ``es.tell`` gets the costs. CMA-ES draws from
numpy's global random state (pycma's design); each trial keeps its own copy of that state
and swaps it in only around the CMA-ES calls, so nothing else that uses ``np.random`` in this
process can change the search.

Every finished roll-out is appended to ``results.jsonl`` (JSON lines, flushed and fsync'ed)
with its trial, episode, candidate index k, λ, cost and per-goal scores and components; the
test-set evaluations too. ``resume=True`` replays the file: CMA-ES is re-created with the same
seed, each ``es.ask()`` is compared with the stored λ and the stored costs are told; only
roll-outs that are not in the file are simulated. A line cut by a kill is dropped; a different
experiment, or an asked λ that differs from the stored one, is a
:class:`~primo.analysis.learning.errors.ResumeMismatchError`.

On one machine the asked λ equal the stored ones bit for bit (JSON writes floats with
``repr``, which round-trips exactly), and a resumed run is the uninterrupted one. Across
machines they do not: CMA-ES's linear algebra (eigendecomposition, B·D·z) rounds differently
under each OpenBLAS kernel — measured on one results file, Prescott or Haswell against
SkylakeX: 1e-13 relative after one episode, growing to ≤ 2.3e-7 after 100 (each machine tells
its own asked λ with the stored costs). So the comparison allows
:data:`RESUME_RTOL` relative (plus :data:`RESUME_ATOL` times λ_init), 400× the drift measured
and far below the spread of one episode's candidates (σ·‖B D z‖); a run resumed on another
machine continues from that machine's CMA-ES state, which is the stored run's to that drift.

CMA-ES settings (a documented interpretation of the thesis)
------------------------------------------------------------
- "Linear decrease" recombination weights as in Hansen's ``cmaes.m``: w_i ∝ μ + ½ − i for
  i = 1..μ, μ = ⌊popsize/2⌋, without active (negative) covariance update (``cmaes.m``'s
  default); ``recombination="cma"`` selects pycma's defaults instead.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from primo.analysis.learning.costs import improvement
from primo.analysis.learning.errors import ResumeMismatchError
from primo.analysis.learning.experiment import Experiment, resolve_function, validate_experiment
from primo.analysis.learning.outputs import write_outputs
from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.results_log import ResultsLog
from primo.analysis.learning.rollouts import Rollout, _lam_key, evaluate_rollouts
from primo.analysis.parallel import Evaluator, make_evaluator
from primo.systems.core.errors import ConfigError

logger = logging.getLogger(__name__)

RESUME_RTOL = 1e-4  # relative difference allowed between an asked and a stored λ (module doc)
RESUME_ATOL = 1e-9  # …plus this times |λ_init| (components at the lower bound 0)


class _IsolatedNumpyRandom:
    """A private copy of numpy's global random state, swapped in only around CMA-ES calls."""

    def __init__(self):
        self._state = None

    @contextmanager
    def active(self):
        outer = np.random.get_state()
        if self._state is not None:
            np.random.set_state(self._state)
        try:
            yield
        finally:
            self._state = np.random.get_state()
            np.random.set_state(outer)


def cma_options(experiment: Experiment, trial: int) -> dict:
    """The pycma options of trial ``trial`` (see the module docstring)."""
    popsize = experiment.population_size()
    options = {
        "bounds": [experiment.lower_bound, None],
        "CMA_stds": list(experiment.lam_init),  # σ₀ · λ_init per coordinate
        "popsize": popsize,
        "seed": int(experiment.seed) + int(trial),
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
        "verb_filenameprefix": os.devnull,
    }
    if experiment.recombination == "linear":
        mu = popsize // 2
        options["CMA_recombination_weights"] = [mu + 0.5 - i for i in range(1, mu + 1)] + [0.0] * (
            popsize - mu
        )
        options["CMA_active"] = False
    return options


def make_cma(experiment: Experiment, trial: int):
    """A ``cma.CMAEvolutionStrategy`` at λ_init with σ₀ = ``sigma_factor`` (times λ_init)."""
    import cma

    return cma.CMAEvolutionStrategy(
        list(experiment.lam_init), float(experiment.sigma_factor), cma_options(experiment, trial)
    )


def _progress_bar(enabled: bool, total: int, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, leave=False, file=sys.stderr)


def _check_stored(
    experiment: Experiment, trial: int, episode: int, k: int, asked, stored: Rollout
) -> None:
    """Raises unless the stored roll-out's λ is the one CMA-ES asked (to :data:`RESUME_RTOL`)."""
    asked, lam = np.asarray(asked, dtype=float), np.asarray(stored.lam, dtype=float)
    allowed = RESUME_RTOL * np.abs(lam) + RESUME_ATOL * np.abs(np.asarray(experiment.lam_init))
    if lam.shape != asked.shape or not np.all(np.abs(asked - lam) <= allowed):
        raise ResumeMismatchError(
            f"trial {trial}, episode {episode}, candidate {k}: CMA-ES asked "
            f"{list(map(float, asked))} but the results file has {list(stored.lam)}"
        )


def _trial_episodes(
    experiment: Experiment,
    trial: int,
    stored: dict[tuple[int, int, int], Rollout],
    episodes: int | None = None,
):
    """CMA-ES through one trial, episode by episode, with the stored roll-outs filled in.

    Re-creates CMA-ES with the trial's seed; per episode it asks, checks each stored candidate
    against the asked λ (:func:`_check_stored`) and yields ``(episode, asked, rollouts)``, where
    ``rollouts[k]`` is the stored roll-out or ``None``. The caller fills every ``None`` before
    asking for the next episode, whose costs CMA-ES is then told. The one replay of a trial, for
    :func:`replay_trial` and :func:`_run_trial`.

    Args:
        experiment: the run's experiment.
        trial: the trial index.
        stored: roll-outs by (trial, episode, k), e.g. :attr:`ResultsLog.rollouts`.
        episodes: stop after this many episodes (``None``: go on until the caller stops).

    Raises:
        ResumeMismatchError: a stored λ differs from the asked one.
    """
    rng = _IsolatedNumpyRandom()
    with rng.active():
        es = make_cma(experiment, trial)
    popsize = experiment.population_size()
    episode = 0
    while episodes is None or episode < episodes:
        with rng.active():
            asked = es.ask()
        rollouts = [stored.get((trial, episode, k)) for k in range(popsize)]
        for k, rollout in enumerate(rollouts):
            if rollout is not None:
                _check_stored(experiment, trial, episode, k, asked[k], rollout)
        yield episode, asked, rollouts
        with rng.active():
            es.tell(asked, [rollout.cost for rollout in rollouts])
        episode += 1


def replay_trial(
    experiment: Experiment, trial: int, stored: dict[tuple[int, int, int], Rollout]
) -> int:
    """Replays trial ``trial`` of CMA-ES against stored roll-outs, simulating nothing.

    What ``resume`` does before it simulates (:func:`_trial_episodes`): each episode's asked λ
    are compared with the stored ones (to :data:`RESUME_RTOL`) and their costs told, up to the
    first episode with a roll-out missing (its stored candidates are checked too).

    Args:
        experiment: the run's experiment.
        trial: the trial index.
        stored: roll-outs by (trial, episode, k), e.g. :attr:`ResultsLog.rollouts`.

    Returns:
        The number of the trial's stored roll-outs replayed (all of them).

    Raises:
        ResumeMismatchError: an asked λ differs from the stored one, or a roll-out is stored
            beyond the first incomplete episode (not a file one run writes).
    """
    replayed = 0
    for episode, _, rollouts in _trial_episodes(experiment, trial, stored):
        replayed += sum(rollout is not None for rollout in rollouts)
        if any(rollout is None for rollout in rollouts):
            break
    beyond = sum(1 for (t, e, _) in stored if t == trial and e > episode)
    if beyond:
        raise ResumeMismatchError(
            f"trial {trial}: {beyond} roll-outs stored after the incomplete episode {episode}"
        )
    return replayed


def _run_trial(
    experiment: Experiment,
    trial: int,
    episodes: int,
    log: ResultsLog,
    evaluator: Evaluator,
    progress: bool,
    counters: dict,
) -> list[list[Rollout]]:
    """Runs (or replays) one CMA-ES trial; returns its roll-outs per episode."""
    history = []
    for episode, asked, rollouts in _trial_episodes(experiment, trial, log.rollouts, episodes):
        missing = [k for k, rollout in enumerate(rollouts) if rollout is None]
        counters["replayed"] += len(rollouts) - len(missing)
        if missing:
            bar = _progress_bar(
                progress,
                len(missing) * len(experiment.train_goals),
                f"{experiment.name} trial {trial + 1} episode {episode + 1}/{episodes}",
            )

            def make(index, results, episode=episode, asked=asked, missing=missing):
                return Rollout.from_results(
                    "rollout",
                    trial,
                    episode,
                    missing[index],
                    asked[missing[index]],
                    results,
                    experiment.std_weight,
                )

            def store(index, rollout, rollouts=rollouts, missing=missing):
                log.append(rollout)
                rollouts[missing[index]] = rollout

            evaluate_rollouts(
                experiment,
                [asked[k] for k in missing],
                experiment.train_goals,
                evaluator,
                make_rollout=make,
                on_rollout=store,
                progress=bar,
            )
            if bar is not None:
                bar.close()
            counters["simulated_goals"] += len(missing) * len(experiment.train_goals)
        history.append(rollouts)
        best = min(rollouts, key=lambda r: r.cost)
        logger.info(
            "trial %d episode %d: best cost %.4g, mean %.4g",
            trial,
            episode,
            best.cost,
            float(np.mean([r.cost for r in rollouts])),
        )
    return history


def _test_rollouts(experiment, lams_with_labels, log, evaluator, progress, counters):
    """Test-set roll-outs of the given λ (from the results file when already evaluated)."""
    todo, seen = [], set()
    for label, lam in lams_with_labels:
        key = _lam_key(lam)
        if key not in log.tests and key not in seen:
            todo.append((label, lam))
            seen.add(key)
    if todo:
        bar = _progress_bar(
            progress, len(todo) * len(experiment.test_goals), f"{experiment.name} test goals"
        )
        evaluate_rollouts(
            experiment,
            [lam for _, lam in todo],
            experiment.test_goals,
            evaluator,
            make_rollout=lambda i, results: Rollout.from_results(
                "test", -1, -1, -1, todo[i][1], results, experiment.std_weight, todo[i][0]
            ),
            on_rollout=lambda i, rollout: log.append(rollout),
            progress=bar,
        )
        if bar is not None:
            bar.close()
        counters["simulated_goals"] += len(todo) * len(experiment.test_goals)
    return [log.tests[_lam_key(lam)] for _, lam in lams_with_labels]


def _curves(history: list[list[Rollout]]) -> dict:
    """Per episode: the best roll-out's cost and component means, and the best cost so far."""
    best = [min(rollouts, key=lambda r: r.cost) for rollouts in history]
    costs = [r.cost for r in best]
    curves = {"cost": costs, "best_so_far": list(np.minimum.accumulate(costs))}
    for key in best[0].components:
        curves[key] = [r.component_means()[key] for r in best]
    return curves


def default_out_dir(experiment_spec) -> Path:
    """The default output folder of a learning run: ``out/learn/<experiment name>``."""
    return Path("out") / "learn" / resolve_experiment(experiment_spec).name


def run_learning(
    experiment_spec,
    *,
    episodes: int | None = None,
    trials: int | None = None,
    workers: int | None = None,
    scheduler=None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool | None = None,
    connect_timeout: float = 10.0,
) -> dict:
    """Learns λ with CMA-ES for ``trials`` seeds and runs the generalization test (sec. 3.1).

    Writes to ``out_dir``: ``results.jsonl`` (every roll-out, as it completes),
    ``summary.json``, ``improvement.csv``/``.md`` (Table 3.1b), ``priorities.csv``/``.md``
    (Table 3.1a) and ``learning_curves.png`` (Fig. 3.2).

    Args:
        experiment_spec: an :class:`Experiment`, a registered name or ``"module:factory"``.
        episodes: CMA-ES episodes per trial (default: the experiment's).
        trials: independent trials (default: the experiment's).
        workers: local worker processes (``None``: one per CPU, 1: in-process).
        scheduler: Dask scheduler address (``"tcp://host:port"``) or ``distributed.Client``;
            overrides ``workers``.
        out_dir: output folder (default ``out/learn/<experiment name>``).
        resume: continue the run recorded in ``out_dir/results.jsonl``.
        progress: a progress bar per episode (``None``: only on a terminal).
        connect_timeout: seconds to wait for the Dask scheduler [s].

    Returns:
        A dict with ``improvement`` (median c_init / c* over trials on the test goals),
        ``trials`` (per trial: seed, best λ, best training cost, c_init, c*, improvement,
        curves), ``lam_init``, ``objective_names``, counters, ``files`` and ``out_dir``.

    Raises:
        ConfigError: a bad experiment, λ_init, goal set, episode/trial/worker count.
        SchedulerUnreachableError: the Dask scheduler cannot be used.
        ResultsFileError, ResumeMismatchError: see :class:`ResultsLog`.
    """
    start = time.perf_counter()
    experiment = resolve_experiment(experiment_spec)
    validate_experiment(experiment)
    episodes = experiment.episodes if episodes is None else int(episodes)
    trials = experiment.trials if trials is None else int(trials)
    for key, value in (("episodes", episodes), ("trials", trials)):
        if value < 1:
            raise ConfigError(f"{key} must be ≥ 1, got {value}", key=key, value=value)
    if progress is None:
        progress = sys.stderr.isatty()
    out = Path(out_dir) if out_dir is not None else default_out_dir(experiment)
    counters = {"simulated_goals": 0, "replayed": 0}
    with make_evaluator(
        workers=workers, scheduler=scheduler, connect_timeout=connect_timeout
    ) as evaluator:
        log = ResultsLog(out / "results.jsonl", experiment.fingerprint(), resume=resume)
        try:
            histories = [
                _run_trial(experiment, t, episodes, log, evaluator, progress, counters)
                for t in range(trials)
            ]
            bests = [
                min((r for rollouts in history for r in rollouts), key=lambda r: r.cost)
                for history in histories
            ]
            tests = _test_rollouts(
                experiment,
                [("init", experiment.lam_init)]
                + [(f"best{t}", b.lam) for t, b in enumerate(bests)],
                log,
                evaluator,
                progress,
                counters,
            )
        finally:
            log.close()
        description = evaluator.description
    c_init = tests[0].cost
    per_trial = []
    for t, (history, best, test) in enumerate(zip(histories, bests, tests[1:], strict=True)):
        per_trial.append(
            {
                "trial": t,
                "seed": int(experiment.seed) + t,
                "best_lam": list(best.lam),
                "best_episode": best.episode,
                "best_train_cost": best.cost,
                "c_init": c_init,
                "c_best": test.cost,
                "improvement": improvement(c_init, test.cost),
                "curves": _curves(history),
            }
        )
    result = {
        "experiment": experiment.name,
        "objective_names": list(experiment.objective_names),
        "lam_init": list(experiment.lam_init),
        "episodes": episodes,
        "trials": trials,
        "popsize": experiment.population_size(),
        "n_train_goals": len(experiment.train_goals),
        "n_test_goals": len(experiment.test_goals),
        "improvement": float(np.median([t["improvement"] for t in per_trial])),
        "trials_results": per_trial,
        "simulated_goals": counters["simulated_goals"],
        "replayed_rollouts": counters["replayed"],
        "evaluator": description,
        "wall_time_s": time.perf_counter() - start,
        "out_dir": str(out),
    }
    result["files"] = write_outputs(result, out)
    if experiment.report:
        result["files"].update(resolve_function(experiment.report)(out, experiment))
        with open(out / "summary.json", "w") as handle:
            json.dump(result, handle, indent=2)
    return result
