"""Learning soft priorities λ with CMA-ES over sets of simulated goals (thesis sec. 3.1).

One **roll-out** evaluates one priority vector λ (every objective but gravity compensation,
whose weight stays 1) on T goals; each **goal simulation** is its own Drake simulation of the
closed loop and yields a goal score s (eq. 3.4 for reaching). The roll-out's cost is eq. 3.2
over the T scores; CMA-ES (eq. 3.1, the ``cma`` package) proposes the roll-outs of each
**episode**; after the last episode the best roll-out's λ* and λ_init are evaluated on a
held-out test goal set and the improvement c_init / c* is reported (sec. 3.1.4).

The experiment protocol
-----------------------
An :class:`Experiment` (a picklable dataclass) names everything a run needs:

- ``objective_names`` (the order of λ) and ``lam_init``;
- ``train_goals`` and ``test_goals``: sequences of picklable goals (dicts or dataclasses);
- ``simulate_goal``: the path ``"package.module:function"`` of a module-level function
  ``simulate_goal(config, lam, goal) -> GoalResult`` and ``config``, a picklable object
  (typically a frozen scenario dataclass with a deterministic ``repr``) it gets. Workers
  import the function by its path and rebuild the Drake diagram from ``config`` — Drake
  objects never cross process boundaries. The function checks joint angle/velocity limits
  and convergence itself and returns a :class:`GoalResult` (or a plain dict with ``score``,
  ``failed``, ``reason`` and numeric components, see :meth:`GoalResult.from_mapping`); when
  the simulation diverges it raises :class:`GoalDivergedError` (e.g. wrapping an integrator
  failure) or lets
  :class:`~primo.systems.core.errors.NonFiniteInputError` / ``NonFiniteOutputError`` propagate: the
  worker turns those into the worst score with the reason logged and stored, and the job goes
  on. Any other exception is a bug and stops the job.
- ``worst_score`` / ``worst_components``: the score (and its components) of a failed goal
  simulation (eq. 3.4 at d_max, t_max, b_max).
- CMA-ES settings: ``seed`` (trial t uses seed + t), ``popsize`` (default 4 + ⌊3 ln K⌋),
  ``sigma_factor`` (σ₀ = 0.2 λ_init as a vector), ``recombination``, ``lower_bound`` (0: λ ≥ 0).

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
seed, each ``es.ask()`` is compared bit for bit with the stored λ (JSON writes floats with
``repr``, which round-trips exactly) and the stored costs are told; only roll-outs that are
not in the file are simulated. A line cut by a kill is dropped; a different experiment, or an
asked λ that differs from the stored one, is a :class:`ResumeMismatchError`.

Interpretations of the thesis (documented choices)
--------------------------------------------------
- Eq. 3.4 scores are ≤ 0 (higher is better) while sec. 3.1.4 calls all costs positive and
  CMA-ES minimizes: the roll-out cost is the negated eq. 3.2,
  c = −(median(s) − 0.05·std(s)) = −median(s) + 0.05·std(s) ≥ 0, which penalizes the spread
  of the scores (the reason eq. 3.2 adds it: failed goals). std is the sample standard deviation
  (N − 1, Matlab's ``std``, the thesis' CMA-ES ran in Matlab); 0 for T = 1.
- "Linear decrease" recombination weights as in Hansen's ``cmaes.m``: w_i ∝ μ + ½ − i for
  i = 1..μ, μ = ⌊popsize/2⌋, without active (negative) covariance update (``cmaes.m``'s
  default); ``recombination="cma"`` selects pycma's defaults instead.
- Eqs. 3.5/3.6 are "integrated over time" as Σ_k c(t_k)(t_k − t_{k−1}) over the sampled steps
  k ≥ 1 (the difference terms need t_{k−1}); the displacement terms are per-step differences
  as printed, so the sample period is part of the cost definition (pass a fixed period).
- t_end "until rest": the first time from which ‖q̇‖∞ stays below a speed tolerance for a hold
  time (:class:`RestDetector`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import logging
import math
import os
import pickle
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from primo.analysis.parallel import Evaluator, make_evaluator
from primo.systems.core.errors import (
    ConfigError,
    NonFiniteInputError,
    NonFiniteOutputError,
    PrimoError,
    UnknownNameError,
)

logger = logging.getLogger(__name__)

# Thesis eq. 3.4 factors.
REACHING_ALPHA = 15.0  # weight of the end-effector distance d_end [1/m]
REACHING_BETA = 1.0  # weight of the time until rest t_end [1/s]
REACHING_GAMMA = 0.005  # weight of the energy b [1/(N·m·s)]
COST_STD_WEIGHT = 0.05  # eq. 3.2
SIGMA_FACTOR = 0.2  # σ₀ = 0.2 λ_init (sec. 3.2)


# ----------------------------------------------------------------------------------------
# Errors
# ----------------------------------------------------------------------------------------
class LearningError(PrimoError):
    """Base class of the learning errors."""


class GoalDivergedError(LearningError, ArithmeticError):
    """A goal simulation diverged (non-finite state, integrator failure); carries the reason."""


class ResumeMismatchError(LearningError):
    """The results file does not belong to this run (other experiment, other λ sequence)."""


class ResultsFileError(LearningError):
    """The results file exists (without ``resume``) or is corrupt."""


# ----------------------------------------------------------------------------------------
# Goal helpers (the scores and costs themselves: primo.systems.controllers.soft.goal_costs)
# ----------------------------------------------------------------------------------------
class RestDetector:
    """Online detection of "at rest" for t_end in eq. 3.4.

    The robot is at rest from time t when ‖q̇‖∞ < ``speed_tolerance`` at every sample from t on,
    for at least ``hold`` seconds; :attr:`rest_since` is that t (t_end).

    Args:
        speed_tolerance: joint speed below which a sample counts as at rest [rad/s].
        hold: how long the robot must stay below it [s].
    """

    def __init__(self, speed_tolerance: float, hold: float):
        if not (speed_tolerance > 0 and hold >= 0):
            raise ConfigError(
                f"RestDetector needs speed_tolerance > 0 and hold ≥ 0, got "
                f"{speed_tolerance!r}, {hold!r}"
            )
        self.speed_tolerance = float(speed_tolerance)
        self.hold = float(hold)
        self.rest_since: float | None = None

    def update(self, t: float, v) -> bool:
        """Feeds the sample (t [s], q̇ [rad/s]); True once the robot has rested for ``hold``."""
        if float(np.max(np.abs(v), initial=0.0)) < self.speed_tolerance:
            if self.rest_since is None:
                self.rest_since = float(t)
            return float(t) - self.rest_since >= self.hold
        self.rest_since = None
        return False


def rollout_cost(scores: Sequence[float], *, std_weight: float = COST_STD_WEIGHT) -> float:
    """Roll-out cost c = −(median(s) − 0.05·std(s)) (thesis eq. 3.2, negated for minimizing).

    With scores s ≤ 0 (eq. 3.4) the cost is ≥ 0 and grows with the spread of the scores.
    std is the sample standard deviation (N − 1); 0 for a single goal.

    Raises:
        LearningError: no scores, or a non-finite score.
    """
    s = np.asarray(scores, dtype=float)
    if s.size == 0:
        raise LearningError("a roll-out needs at least one goal score")
    if not np.all(np.isfinite(s)):
        raise LearningError(f"non-finite goal scores: {s.tolist()}")
    std = float(np.std(s, ddof=1)) if s.size > 1 else 0.0
    return -(float(np.median(s)) - std_weight * std)


def improvement(c_init: float, c_best: float) -> float:
    """The improvement measure c_init / c* of sec. 3.1.4 (> 1: λ* is better).

    Raises:
        LearningError: a cost is not positive (the measure assumes positive costs).
    """
    if not (c_init > 0 and c_best > 0):
        raise LearningError(f"improvement needs positive costs, got c_init={c_init}, c*={c_best}")
    return float(c_init) / float(c_best)


# ----------------------------------------------------------------------------------------
# The protocol
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GoalResult:
    """The outcome of one goal simulation.

    Attributes:
        score: the goal score s (higher is better, ≤ 0; e.g. eq. 3.4, or −(eq. 3.5 total)).
        components: named criteria behind the score, e.g. ``{"d_end": .., "t_end": .., "b": ..}``
            (the same keys for every goal of an experiment; plotted per episode).
        failed: the simulation was stopped early (limits violated, diverged); ``score`` is
            then the worst score.
        reason: why it failed (empty when it did not).
        diverged: it failed because the simulation diverged (non-finite state, solver failure).
    """

    score: float
    components: Mapping[str, float] = field(default_factory=dict)
    failed: bool = False
    reason: str = ""
    diverged: bool = False

    #: keys of a result mapping that are not score components (wall_time varies run to run)
    NON_COMPONENT_KEYS = ("score", "failed", "reason", "diverged", "wall_time")

    @classmethod
    def from_mapping(cls, data: Mapping, *, source: str = "simulate_goal") -> "GoalResult":
        """A GoalResult from a plain dict ``{"score", "failed", "reason", ...}``.

        Every other real-number entry (not bool, not ``wall_time``) is a component, in the
        dict's order; a ``"components"`` mapping, if present, is used instead.

        Raises:
            LearningError: no ``score`` entry.
        """
        if "score" not in data:
            raise LearningError(f"{source} returned a dict without 'score': {sorted(data)}")
        if "components" in data:
            components = dict(data["components"])
        else:
            components = {
                key: float(value)
                for key, value in data.items()
                if key not in cls.NON_COMPONENT_KEYS
                and isinstance(value, (int, float, np.floating, np.integer))
                and not isinstance(value, (bool, np.bool_))
            }
        return cls(
            float(data["score"]),
            components,
            bool(data.get("failed", False)),
            str(data.get("reason", "") or ""),
            bool(data.get("diverged", False)),
        )


@dataclass(frozen=True)
class Experiment:
    """Everything a learning run needs (see the module docstring); picklable.

    Attributes:
        name: experiment name (default output folder ``out/learn/<name>``).
        objective_names: names of the learned objectives, the order of λ (GC excluded).
        lam_init: initial priorities λ_init (> 0; σ₀ = ``sigma_factor`` · λ_init).
        train_goals: the T training goals of every roll-out.
        test_goals: the held-out goals of the generalization test.
        simulate_goal: ``"package.module:function"``, ``function(config, lam, goal) -> GoalResult``.
        worst_score: the score of a failed goal simulation.
        config: picklable configuration passed to ``simulate_goal`` (deterministic ``repr``).
        worst_components: the components reported with ``worst_score``.
        episodes: default number of CMA-ES episodes per trial.
        trials: default number of independent trials (seeds ``seed``, ``seed + 1``, ...).
        seed: CMA-ES seed of trial 0 (≥ 1; pycma treats 0 as "time").
        popsize: roll-outs per episode; ``None``: 4 + ⌊3 ln K⌋ (eq. 3.1).
        sigma_factor: σ₀ as a fraction of λ_init (thesis 0.2).
        recombination: ``"linear"`` (cmaes.m linear decrease, no active update) or ``"cma"``.
        std_weight: the weight of std in eq. 3.2 (thesis 0.05).
        lower_bound: lower bound on every λ_i (thesis 0: non-negative priorities).
        description: one line for listings.
        report: ``"package.module:function"``, ``function(out_dir, experiment) -> {name: path}``
            run after the generic outputs (experiment-specific tables and figures, e.g.
            Tables 3.2/3.3); not part of the resume fingerprint.
    """

    name: str
    objective_names: tuple[str, ...]
    lam_init: tuple[float, ...]
    train_goals: tuple
    test_goals: tuple
    simulate_goal: str
    worst_score: float
    config: Any = None
    worst_components: Mapping[str, float] = field(default_factory=dict)
    episodes: int = 25
    trials: int = 10
    seed: int = 1
    popsize: int | None = None
    sigma_factor: float = SIGMA_FACTOR
    recombination: str = "linear"
    std_weight: float = COST_STD_WEIGHT
    lower_bound: float = 0.0
    description: str = ""
    report: str | None = None

    def __post_init__(self):
        for name in ("objective_names", "lam_init", "train_goals", "test_goals"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "lam_init", tuple(float(v) for v in self.lam_init))
        object.__setattr__(self, "worst_components", dict(self.worst_components))

    @property
    def K(self) -> int:
        """The number of learned priorities K = dim(λ)."""
        return len(self.objective_names)

    def population_size(self) -> int:
        """Roll-outs per episode: ``popsize`` or 4 + ⌊3 ln K⌋ (eq. 3.1)."""
        if self.popsize is not None:
            return int(self.popsize)
        return 4 + int(math.floor(3 * math.log(self.K)))

    def fingerprint(self) -> dict:
        """A JSON-able identity of the experiment (episodes/trials excluded) for resuming."""
        digest = hashlib.sha256(
            repr((self.train_goals, self.test_goals, self.config)).encode()
        ).hexdigest()
        return {
            "name": self.name,
            "objective_names": list(self.objective_names),
            "lam_init": list(self.lam_init),
            "n_train_goals": len(self.train_goals),
            "n_test_goals": len(self.test_goals),
            "simulate_goal": self.simulate_goal,
            "worst_score": float(self.worst_score),
            "seed": int(self.seed),
            "popsize": self.population_size(),
            "sigma_factor": float(self.sigma_factor),
            "recombination": self.recombination,
            "std_weight": float(self.std_weight),
            "lower_bound": float(self.lower_bound),
            "goals_and_config_sha256": digest,
        }


def resolve_function(path: str) -> Callable:
    """Imports ``"package.module:function"`` and returns the function.

    Raises:
        ConfigError: malformed path, module not importable, or no such callable.
    """
    if not isinstance(path, str) or path.count(":") != 1:
        raise ConfigError(
            f"expected 'package.module:function', got {path!r}", key="simulate_goal", value=path
        )
    module_name, attribute = path.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ConfigError(
            f"cannot import module {module_name!r} of {path!r}: {error}",
            key="simulate_goal",
            value=path,
        ) from error
    function = getattr(module, attribute, None)
    if not callable(function):
        raise ConfigError(
            f"{path!r}: module {module_name!r} has no callable {attribute!r}",
            key="simulate_goal",
            value=path,
        )
    return function


def check_priorities(experiment: Experiment, lam, *, what: str = "lambda") -> np.ndarray:
    """λ as a float array after checking its length (K), finiteness and the lower bound.

    Raises:
        ConfigError: wrong length, non-finite or below ``experiment.lower_bound`` entries.
    """
    lam = np.asarray(lam, dtype=float).reshape(-1)
    names = experiment.objective_names
    if lam.size != len(names):
        raise ConfigError(
            f"{what} has {lam.size} entries, experiment {experiment.name!r} has "
            f"{len(names)} objectives {list(names)}",
            key=what,
            value=lam.tolist(),
        )
    bad = [names[i] for i in np.flatnonzero(~np.isfinite(lam) | (lam < experiment.lower_bound))]
    if bad:
        raise ConfigError(
            f"{what} must be finite and ≥ {experiment.lower_bound:g}; offending objectives "
            f"{bad} in {lam.tolist()}",
            key=what,
            value=lam.tolist(),
        )
    return lam


def validate_experiment(experiment: Experiment) -> None:
    """Checks an experiment before anything is simulated.

    Raises:
        ConfigError: empty/duplicate objective names, bad λ_init (wrong length, negative, or
            zero — σ₀ = 0.2 λ_init must be positive), empty goal sets, an unresolvable
            ``simulate_goal``, a non-finite worst score, bad CMA-ES settings, or an
            experiment that does not pickle.
    """
    if not isinstance(experiment, Experiment):
        raise ConfigError(f"expected an Experiment, got {type(experiment).__name__}")
    names = experiment.objective_names
    if not names or len(set(names)) != len(names):
        raise ConfigError(
            f"experiment {experiment.name!r}: objective names must be non-empty and unique, "
            f"got {list(names)}",
            key="objective_names",
            value=list(names),
        )
    lam = check_priorities(experiment, experiment.lam_init, what="lam_init")
    if np.any(lam <= 0):
        raise ConfigError(
            f"experiment {experiment.name!r}: lam_init must be > 0 (σ₀ = "
            f"{experiment.sigma_factor:g}·λ_init), got {lam.tolist()}",
            key="lam_init",
            value=lam.tolist(),
        )
    for key in ("train_goals", "test_goals"):
        if len(getattr(experiment, key)) == 0:
            raise ConfigError(f"experiment {experiment.name!r}: {key} is empty", key=key, value=[])
    if not math.isfinite(experiment.worst_score):
        raise ConfigError(
            f"experiment {experiment.name!r}: worst_score must be finite",
            key="worst_score",
            value=experiment.worst_score,
        )
    if experiment.recombination not in ("linear", "cma"):
        raise ConfigError(
            f"recombination must be 'linear' or 'cma', got {experiment.recombination!r}",
            key="recombination",
            value=experiment.recombination,
        )
    if int(experiment.seed) < 1:
        raise ConfigError("seed must be ≥ 1 (pycma treats 0 as 'time')", key="seed")
    if experiment.population_size() < 2 or not experiment.sigma_factor > 0:
        raise ConfigError("popsize must be ≥ 2 and sigma_factor > 0", key="popsize")
    resolve_function(experiment.simulate_goal)
    try:
        pickle.dumps(experiment)
    except Exception as error:  # any pickling failure means workers cannot get it
        raise ConfigError(
            f"experiment {experiment.name!r} does not pickle (workers need it): {error}"
        ) from error


# Registered experiments: name → "module:factory" (factory() -> Experiment). Scenario modules
# add theirs with register_experiment.
EXPERIMENTS: dict[str, str] = {"toy_reach": "primo.analysis.learning.toy_goal:make_toy_experiment"}


def register_experiment(name: str, factory_path: str) -> None:
    """Registers ``factory_path`` (``"module:function"`` returning an Experiment) as ``name``."""
    EXPERIMENTS[name] = factory_path


def resolve_experiment(spec) -> Experiment:
    """An :class:`Experiment` from itself, a registered name or a ``"module:factory"`` path.

    Raises:
        UnknownNameError: an unknown name (lists the registered ones).
        ConfigError: the factory does not return an Experiment.
    """
    if isinstance(spec, Experiment):
        return spec
    if isinstance(spec, str) and spec in EXPERIMENTS:
        spec = EXPERIMENTS[spec]
    elif isinstance(spec, str) and ":" not in spec:
        raise UnknownNameError("experiment", spec, EXPERIMENTS)
    experiment = resolve_function(spec)()
    if not isinstance(experiment, Experiment):
        raise ConfigError(f"{spec!r} returned {type(experiment).__name__}, not an Experiment")
    return experiment


# ----------------------------------------------------------------------------------------
# The worker's entry point
# ----------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------
# Roll-outs and the results file
# ----------------------------------------------------------------------------------------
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


class ResultsLog:
    """The append-only ``results.jsonl`` of a run (header line + one line per roll-out).

    Args:
        path: the file.
        fingerprint: :meth:`Experiment.fingerprint` of the run.
        resume: read and continue an existing file; otherwise an existing non-empty file is an
            error (nothing is overwritten).

    Raises:
        ResultsFileError: the file exists without ``resume``, or a line other than the last
            one is corrupt.
        ResumeMismatchError: the file belongs to another experiment.
    """

    def __init__(self, path: Path, fingerprint: dict, *, resume: bool):
        self.path = Path(path)
        self.rollouts: dict[tuple[int, int, int], Rollout] = {}
        self.tests: dict[tuple[str, ...], Rollout] = {}
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists and not resume:
            raise ResultsFileError(
                f"{self.path} exists; resume the run (--resume) or choose another output folder"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if exists:
            self._read(fingerprint)
        else:
            with open(self.path, "w") as handle:
                handle.write(json.dumps({"kind": "header", "experiment": fingerprint}) + "\n")
        self._handle = open(self.path, "a")

    def _read(self, fingerprint: dict) -> None:
        with open(self.path, "rb") as handle:
            data = handle.read()
        pieces = data.split(b"\n")
        try:
            header = json.loads(pieces[0])
        except json.JSONDecodeError:
            raise ResultsFileError(f"{self.path}: missing header line") from None
        if header.get("kind") != "header":
            raise ResultsFileError(f"{self.path}: missing header line")
        stored = header["experiment"]
        if stored != fingerprint:
            differing = sorted(
                k for k in set(stored) | set(fingerprint) if stored.get(k) != fingerprint.get(k)
            )
            raise ResumeMismatchError(
                f"{self.path} belongs to another experiment (differs in {differing})"
            )
        records, offset = [], 0
        for number, piece in enumerate(pieces):
            if piece.strip():
                try:
                    records.append(json.loads(piece))
                except json.JSONDecodeError:
                    if any(rest.strip() for rest in pieces[number + 1 :]):
                        raise ResultsFileError(
                            f"{self.path}: line {number + 1} is corrupt"
                        ) from None
                    # The last line was cut by a kill in the middle of a write: drop it.
                    logger.warning("%s: dropping the cut last line %d", self.path, number + 1)
                    with open(self.path, "r+b") as handle:
                        handle.truncate(offset)
                    data = data[:offset]
                    break
            offset += len(piece) + 1
        if data and not data.endswith(b"\n"):  # a complete record cut before its newline
            with open(self.path, "ab") as handle:
                handle.write(b"\n")
        for record in records[1:]:
            rollout = Rollout.from_json(record)
            if rollout.kind == "rollout":
                self.rollouts[(rollout.trial, rollout.episode, rollout.k)] = rollout
            else:
                self.tests[_lam_key(rollout.lam)] = rollout

    def append(self, rollout: Rollout) -> None:
        """Appends one roll-out and makes it durable (flush + fsync) before returning."""
        self._handle.write(json.dumps(rollout.to_json(), allow_nan=False) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        if rollout.kind == "rollout":
            self.rollouts[(rollout.trial, rollout.episode, rollout.k)] = rollout
        else:
            self.tests[_lam_key(rollout.lam)] = rollout

    def close(self) -> None:
        """Closes the file."""
        self._handle.close()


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
    tasks = [
        (
            experiment.simulate_goal,
            experiment.config,
            tuple(float(v) for v in lam),
            goal,
            float(experiment.worst_score),
            dict(experiment.worst_components),
        )
        for lam in lams
        for goal in goals
    ]
    results: list[list[GoalResult | None]] = [[None] * T for _ in lams]
    remaining = [T] * len(lams)
    rollouts: list[Rollout | None] = [None] * len(lams)
    for index, result in evaluator.imap_unordered(evaluate_goal, tasks):
        candidate, goal_index = divmod(index, T)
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
    return rollouts


# ----------------------------------------------------------------------------------------
# CMA-ES
# ----------------------------------------------------------------------------------------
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


# ----------------------------------------------------------------------------------------
# The run
# ----------------------------------------------------------------------------------------
def _progress_bar(enabled: bool, total: int, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, leave=False, file=sys.stderr)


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
    rng = _IsolatedNumpyRandom()
    with rng.active():
        es = make_cma(experiment, trial)
    popsize = experiment.population_size()
    history = []
    for episode in range(episodes):
        with rng.active():
            asked = es.ask()
        rollouts: list[Rollout | None] = [None] * popsize
        missing = []
        for k, lam in enumerate(asked):
            stored = log.rollouts.get((trial, episode, k))
            if stored is None:
                missing.append(k)
                continue
            if _lam_key(stored.lam) != _lam_key(lam):
                raise ResumeMismatchError(
                    f"trial {trial}, episode {episode}, candidate {k}: CMA-ES asked "
                    f"{list(map(float, lam))} but the results file has {list(stored.lam)}"
                )
            rollouts[k] = stored
            counters["replayed"] += 1
        if missing:
            bar = _progress_bar(
                progress,
                len(missing) * len(experiment.train_goals),
                f"{experiment.name} trial {trial + 1} episode {episode + 1}/{episodes}",
            )

            def make(index, results, episode=episode):
                return Rollout.from_results(
                    "rollout",
                    trial,
                    episode,
                    missing[index],
                    asked[missing[index]],
                    results,
                    experiment.std_weight,
                )

            def store(index, rollout):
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
        with rng.active():
            es.tell(asked, [rollout.cost for rollout in rollouts])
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


# ----------------------------------------------------------------------------------------
# Outputs
# ----------------------------------------------------------------------------------------
def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _write_table(out: Path, stem: str, header: list[str], rows: list[list[str]]) -> list[str]:
    import csv

    with open(out / f"{stem}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    (out / f"{stem}.md").write_text(_markdown_table(header, rows))
    return [str(out / f"{stem}.csv"), str(out / f"{stem}.md")]


def write_outputs(result: dict, out: Path) -> dict[str, str]:
    """Writes the summary, Table 3.1a/b-style tables and the Fig. 3.2-style plot."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"results": str(out / "results.jsonl")}
    per_trial = result["trials_results"]
    rows = [
        [
            str(t["trial"] + 1),
            str(t["seed"]),
            f"{t['c_init']:.4g}",
            f"{t['c_best']:.4g}",
            f"{t['improvement']:.2f}",
        ]
        for t in per_trial
    ]
    rows.append(["median", "", "", "", f"{result['improvement']:.2f}"])
    files["improvement"] = _write_table(
        out, "improvement", ["trial", "seed", "c_init", "c_best", "improvement"], rows
    )
    best = np.array([t["best_lam"] for t in per_trial])
    rows = [
        [name, f"{result['lam_init'][i]:.3g}", f"{np.median(best[:, i]):.3g}"]
        + [f"{b:.3g}" for b in best[:, i]]
        for i, name in enumerate(result["objective_names"])
    ]
    header = ["objective", "initial", "best (median)"] + [
        f"trial {t + 1}" for t in range(len(best))
    ]
    files["priorities"] = _write_table(out, "priorities", header, rows)
    files["plot"] = str(plot_learning_curves(result, out / "learning_curves.png"))
    files["summary"] = str(out / "summary.json")
    with open(out / "summary.json", "w") as handle:
        json.dump({**result, "files": files}, handle, indent=2)
    return files


def plot_learning_curves(result: dict, path: Path) -> Path:
    """Fig. 3.2/3.5-style plot: the best roll-out per episode, mean ± std over trials.

    One panel for the cost (best per episode, and best so far) and one per score component
    (mean over the goals of the episode's best roll-out).
    """
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [t["curves"] for t in result["trials_results"]]
    keys = [key for key in curves[0] if key not in ("cost", "best_so_far")]
    figure, axes = plt.subplots(1 + len(keys), 1, figsize=(6, 2.2 * (1 + len(keys))), sharex=True)
    axes = np.atleast_1d(axes)
    episodes = np.arange(1, len(curves[0]["cost"]) + 1)

    def band(axis, key, color, label):
        values = np.array([c[key] for c in curves])
        mean, std = values.mean(axis=0), values.std(axis=0)
        axis.plot(episodes, mean, color=color, label=label)
        axis.fill_between(episodes, mean - std, mean + std, color=color, alpha=0.25)

    band(axes[0], "cost", "tab:red", "best roll-out per episode")
    band(axes[0], "best_so_far", "tab:blue", "overall best roll-out")
    axes[0].set_ylabel("cost")
    axes[0].legend(fontsize=8)
    for axis, key in zip(axes[1:], keys, strict=True):
        band(axis, key, "tab:red", key)
        axis.set_ylabel(key)
    axes[-1].set_xlabel("episode")
    axes[-1].xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    figure.suptitle(f"{result['experiment']}: mean ± std over {len(curves)} trials", fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


from primo.analysis.learning import experiments as _thesis_experiments  # noqa: E402, F401  (registers ch. 3)
