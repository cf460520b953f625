"""The protocol of a learning experiment (thesis sec. 3.1): what a run needs, what a goal returns.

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
  the simulation diverges it raises
  :class:`~primo.analysis.learning.errors.GoalDivergedError` (e.g. wrapping an integrator
  failure) or lets
  :class:`~primo.systems.core.errors.NonFiniteInputError` / ``NonFiniteOutputError`` propagate: the
  worker turns those into the worst score with the reason logged and stored, and the job goes
  on. Any other exception is a bug and stops the job.
- ``worst_score`` / ``worst_components``: the score (and its components) of a failed goal
  simulation (eq. 3.4 at d_max, t_max, b_max).
- CMA-ES settings: ``seed`` (trial t uses seed + t), ``popsize`` (default 4 + ⌊3 ln K⌋, eq. 3.1),
  ``sigma_factor`` (σ₀ = 0.2 λ_init as a vector), ``recombination``, ``lower_bound`` (0: λ ≥ 0).

:func:`validate_experiment` checks an experiment before anything is simulated;
:func:`resolve_function` imports the ``"package.module:function"`` paths it names.
"""

from __future__ import annotations

import hashlib
import importlib
import math
import pickle
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from primo.analysis.learning.costs import COST_STD_WEIGHT
from primo.analysis.learning.errors import LearningError
from primo.systems.core.errors import ConfigError

SIGMA_FACTOR = 0.2  # σ₀ = 0.2 λ_init (sec. 3.2)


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
        simulate_batch: optional ``"package.module:function"``, ``function(config, lams,
            goals) -> list[list[GoalResult]]`` (one list of T results per λ): the results
            ``simulate_goal`` gives for every pair, computed many at once (the planar3
            experiments: all goals in one plant, :mod:`primo.diagrams.soft_priority.batched_goals`).
            When set, :func:`~primo.analysis.learning.rollouts.evaluate_rollouts` hands blocks of
            pairs to it; not part of the resume fingerprint (the same results, tested).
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
    simulate_batch: str | None = None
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
    if experiment.simulate_batch:
        resolve_function(experiment.simulate_batch)
    try:
        pickle.dumps(experiment)
    except Exception as error:  # any pickling failure means workers cannot get it
        raise ConfigError(
            f"experiment {experiment.name!r} does not pickle (workers need it): {error}"
        ) from error
