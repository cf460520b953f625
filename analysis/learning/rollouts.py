"""Roll-outs: one priority vector λ evaluated on a goal set (thesis eq. 3.2 over T goal scores).

:func:`evaluate_goal` is the worker's entry point: one goal simulation, a divergence turned into
the worst score (eq. 3.4 at d_max, t_max, b_max) with its reason; :func:`evaluate_goal_batch`
is the same for a block of (λ, goal) pairs simulated at once (an experiment's
``simulate_batch``, blocks from :func:`batch_blocks`). :func:`evaluate_rollouts` hands
every (λ, goal) pair (or block) to an evaluator and builds each :class:`Rollout` (its eq. 3.2
cost, :func:`~primo.analysis.learning.costs.rollout_cost`) as soon as its T goals are done. A
roll-out is one line of ``results.jsonl`` (:mod:`primo.analysis.learning.results_log`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.errors import GoalDivergedError, LearningError
from primo.analysis.learning.experiment import (
    Experiment,
    GoalResult,
    check_priorities,
    resolve_function,
)
from primo.analysis.parallel import Evaluator
from primo.systems.core.errors import ConfigError, NonFiniteInputError, NonFiniteOutputError

logger = logging.getLogger(__name__)


_DIVERGENCE_ERRORS = (GoalDivergedError, NonFiniteInputError, NonFiniteOutputError)


def evaluate_goal(
    function_path: str,
    config,
    lam: tuple[float, ...],
    goal,
    worst_score: float,
    worst_components: Mapping[str, float],
) -> GoalResult:
    """Runs one goal simulation (in a worker); divergence → the worst score with its reason.

    Raises:
        LearningError: ``simulate_goal`` returned something other than a GoalResult.
        Exception: any other error of ``simulate_goal`` (a bug) propagates.
    """
    function = resolve_function(function_path)
    try:
        result = function(config, np.array(lam, dtype=float), goal)
    except _DIVERGENCE_ERRORS as error:
        reason = f"diverged: {type(error).__name__}: {error}"
        logger.warning("goal simulation %r: %s", goal, reason)
        return GoalResult(worst_score, dict(worst_components), True, reason, True)
    return _checked(result, function_path, goal, worst_score, worst_components)


def evaluate_goal_batch(
    function_path: str,
    config,
    lams: tuple[tuple[float, ...], ...],
    goals: tuple,
    worst_score: float,
    worst_components: Mapping[str, float],
) -> list[list[GoalResult]]:
    """Runs a block of goal simulations at once (in a worker): R λ × T goals.

    ``function_path`` is an experiment's ``simulate_batch``; each result is checked as
    :func:`evaluate_goal` checks one, and a divergence error of the batch gives every goal of
    it the worst score with the reason.

    Raises:
        LearningError: the function returned the wrong shape or not GoalResults.
    """
    function = resolve_function(function_path)
    try:
        blocks = function(config, [np.array(lam, dtype=float) for lam in lams], list(goals))
    except _DIVERGENCE_ERRORS as error:
        reason = f"diverged: {type(error).__name__}: {error}"
        logger.warning("goal batch of %d: %s", len(lams) * len(goals), reason)
        worst = GoalResult(worst_score, dict(worst_components), True, reason, True)
        return [[worst] * len(goals) for _ in lams]
    if len(blocks) != len(lams) or any(len(block) != len(goals) for block in blocks):
        raise LearningError(
            f"{function_path} returned {[len(b) for b in blocks]} results, expected "
            f"{len(lams)} lists of {len(goals)}"
        )
    return [
        [
            _checked(result, function_path, goal, worst_score, worst_components)
            for result, goal in zip(block, goals, strict=True)
        ]
        for block in blocks
    ]


def _checked(result, function_path: str, goal, worst_score, worst_components) -> GoalResult:
    """A GoalResult with plain values; non-finite values → the worst score with the reason."""
    if isinstance(result, Mapping):
        result = GoalResult.from_mapping(result, source=function_path)
    if not isinstance(result, GoalResult):
        raise LearningError(
            f"{function_path} returned {type(result).__name__}, expected a GoalResult"
        )
    values = [result.score, *result.components.values()]
    if not all(math.isfinite(float(v)) for v in values):
        reason = f"diverged: non-finite score or components {values}"
        logger.warning("goal simulation %r: %s", goal, reason)
        return GoalResult(worst_score, dict(worst_components), True, reason, True)
    return GoalResult(
        float(result.score),
        {key: float(value) for key, value in result.components.items()},
        bool(result.failed),
        str(result.reason),
        bool(result.diverged),
    )


BATCH_MAX_GOALS = 32
"""The most goal simulations one ``simulate_batch`` call gets (a plant of that many arms).

Measured (planar3, 0.25 ms, idle 2-core AMD EPYC, 2026-12-21): Drake's plant costs 5.4–8.9
µs per arm and step for 16–64 arms but 12.8–14.7 µs at 160 and 16.9–19.5 µs at 320 (it slows
as it grows), and 160 goals take 30.3–32.8 s in blocks of 16, 32 or 64 against 47.6–54.7 s in
one block of 160, with the same scores to the last digit. 32 is one λ's planar3 training set,
so an episode's 10 λ split evenly over 2 workers."""


def batch_blocks(R: int, T: int, workers: int, max_goals: int = BATCH_MAX_GOALS):
    """Blocks (λ indices, goal indices) covering R × T pairs for ``simulate_batch``.

    At least ``workers`` blocks when there are that many pairs (every worker busy), none over
    ``max_goals`` pairs; whole goal sets per λ when that suffices, otherwise each λ's goals
    split into equal parts.
    """
    wanted = max(int(workers), math.ceil(R * T / max_goals), 1)
    if wanted <= R:
        groups = np.array_split(np.arange(R), wanted)
        return [(tuple(int(i) for i in g), tuple(range(T))) for g in groups]
    parts = max(min(T, math.ceil(wanted / R)), math.ceil(T / max_goals))
    goal_groups = [tuple(int(k) for k in g) for g in np.array_split(np.arange(T), parts)]
    return [((r,), goals) for r in range(R) for goals in goal_groups if goals]


@dataclass
class Rollout:
    """One evaluated λ on a goal set (a line of ``results.jsonl``).

    Attributes:
        kind: ``"rollout"`` (training, during CMA-ES) or ``"test"`` (generalization test).
        trial, episode, k: where it belongs (``-1`` where not applicable).
        lam: the priorities λ.
        cost: eq. 3.2 cost of the scores.
        scores: per-goal scores s_1..s_T.
        components: per component name, the per-goal values.
        failed: indices of failed goals; reasons: goal index → reason.
    """

    kind: str
    trial: int
    episode: int
    k: int
    lam: tuple[float, ...]
    cost: float
    scores: tuple[float, ...]
    components: dict[str, tuple[float, ...]]
    failed: tuple[int, ...] = ()
    reasons: dict[int, str] = field(default_factory=dict)
    label: str = ""

    @staticmethod
    def from_results(
        kind, trial, episode, k, lam, results: Sequence[GoalResult], std_weight, label=""
    ):
        """Builds the roll-out from its per-goal results (in goal order)."""
        scores = tuple(float(r.score) for r in results)
        # Components every goal reports (a failed goal may report fewer, e.g. none).
        keys = [k for k in results[0].components if all(k in r.components for r in results)]
        components = {
            key: tuple(float(r.components.get(key, math.nan)) for r in results) for key in keys
        }
        return Rollout(
            kind=kind,
            trial=int(trial),
            episode=int(episode),
            k=int(k),
            lam=tuple(float(v) for v in lam),
            cost=rollout_cost(scores, std_weight=std_weight),
            scores=scores,
            components=components,
            failed=tuple(i for i, r in enumerate(results) if r.failed),
            reasons={i: r.reason for i, r in enumerate(results) if r.failed},
            label=label,
        )

    def to_json(self) -> dict:
        """The JSON record (floats exact through ``repr``)."""
        record = dataclasses.asdict(self)
        record["lam"] = list(self.lam)
        record["scores"] = list(self.scores)
        record["components"] = {key: list(value) for key, value in self.components.items()}
        record["failed"] = list(self.failed)
        record["reasons"] = {str(key): value for key, value in self.reasons.items()}
        return record

    @staticmethod
    def from_json(record: dict) -> Rollout:
        """Parses a JSON record written by :meth:`to_json`."""
        return Rollout(
            kind=record["kind"],
            trial=int(record["trial"]),
            episode=int(record["episode"]),
            k=int(record["k"]),
            lam=tuple(float(v) for v in record["lam"]),
            cost=float(record["cost"]),
            scores=tuple(float(v) for v in record["scores"]),
            components={key: tuple(map(float, v)) for key, v in record["components"].items()},
            failed=tuple(int(i) for i in record.get("failed", ())),
            reasons={int(key): value for key, value in record.get("reasons", {}).items()},
            label=record.get("label", ""),
        )

    def component_means(self) -> dict[str, float]:
        """The mean over goals of every component (Fig. 3.2's per-roll-out criteria)."""
        return {key: float(np.mean(values)) for key, values in self.components.items()}


def _lam_key(lam) -> tuple[str, ...]:
    # Bit-exact identity of a λ (float.hex distinguishes what == would not, e.g. -0.0).
    return tuple(float(v).hex() for v in lam)


def evaluate_rollouts(
    experiment: Experiment,
    lams: Sequence[np.ndarray],
    goals: Sequence,
    evaluator: Evaluator,
    *,
    make_rollout: Callable[[int, list[GoalResult]], Rollout],
    on_rollout: Callable[[int, Rollout], None] | None = None,
    progress=None,
) -> list[Rollout]:
    """Evaluates every λ of ``lams`` on every goal; returns the roll-outs in ``lams`` order.

    All len(lams)·T goal simulations go to the evaluator at once; a roll-out is built (and
    ``on_rollout`` called, e.g. to append it to the results file) as soon as its T goals are
    done. The result order is the input order whatever the completion order.

    Args:
        experiment: the experiment (function path, config, worst score).
        lams: the priority vectors (checked with :func:`check_priorities`).
        goals: the goal set (non-empty).
        evaluator: where the goal simulations run.
        make_rollout: ``(candidate index, goal results in goal order) -> Rollout``.
        on_rollout: called with each finished roll-out, in completion order.
        progress: a tqdm-like bar to ``update(1)`` per goal simulation, or ``None``.
    """
    if not goals:
        raise ConfigError("empty goal set", key="goals", value=[])
    lams = [check_priorities(experiment, lam) for lam in lams]
    T = len(goals)
    results: list[list[GoalResult | None]] = [[None] * T for _ in lams]
    remaining = [T] * len(lams)
    rollouts: list[Rollout | None] = [None] * len(lams)

    def done(candidate: int, goal_index: int, result: GoalResult) -> None:
        results[candidate][goal_index] = result
        remaining[candidate] -= 1
        if progress is not None:
            progress.update(1)
        if result.diverged:
            logger.warning("candidate %d, goal %d: %s", candidate, goal_index, result.reason)
        if remaining[candidate] == 0:
            rollout = make_rollout(candidate, results[candidate])
            rollouts[candidate] = rollout
            if on_rollout is not None:
                on_rollout(candidate, rollout)

    worst = (float(experiment.worst_score), dict(experiment.worst_components))
    if experiment.simulate_batch:
        blocks = batch_blocks(len(lams), T, evaluator.n_workers)
        tasks = [
            (
                experiment.simulate_batch,
                experiment.config,
                tuple(tuple(float(v) for v in lams[r]) for r in rows),
                tuple(goals[k] for k in columns),
                *worst,
            )
            for rows, columns in blocks
        ]
        for index, block in evaluator.imap_unordered(evaluate_goal_batch, tasks):
            rows, columns = blocks[index]
            for r, row in zip(rows, block, strict=True):
                for k, result in zip(columns, row, strict=True):
                    done(r, k, result)
        return rollouts
    tasks = [
        (experiment.simulate_goal, experiment.config, tuple(float(v) for v in lam), goal, *worst)
        for lam in lams
        for goal in goals
    ]
    for index, result in evaluator.imap_unordered(evaluate_goal, tasks):
        done(*divmod(index, T), result)
    return rollouts
