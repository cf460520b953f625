"""Batch suites: typed YAML lists of simulation cases (``primo batch run SUITE``).

A suite is a :class:`BatchSuite` loaded with ``yaml_load_typed`` (like the scenarios): a name,
a description and its :class:`BatchCase` list, each a registered scenario with overrides and a
duration. Built-in suites live in ``analysis/suites/<name>.yaml``; a path to a user's YAML
works the same. ``regression`` runs every registered scenario for a short time (a test keeps it
complete).

Example (``analysis/suites/regression.yaml``)::

    name: regression
    description: every registered scenario, short
    cases:
    - {id: planar4_ghc, scenario: planar4_ghc, duration: 1.0}
"""

# No `from __future__ import annotations`: yaml_load_typed needs real (not string) annotations.
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import pydrake.common.schema as schema
from pydrake.common import RandomGenerator
from pydrake.common.yaml import yaml_load_typed

from primo.diagrams.registry import scenario_names
from primo.systems.core.errors import ConfigError

#: A random (or fixed) parameter: Drake's stochastic schema types, e.g. in YAML
#: ``!Uniform {min: 0.8, max: 1.2}``, ``!Gaussian {mean: 0, stddev: 0.1}``,
#: ``!UniformDiscrete {values: [1, 2]}``, ``!Deterministic {value: 3}``, a plain number, or a
#: vector: ``!UniformVector {min: [-1, -1, 0], max: [1, 1, 0]}``, ``!GaussianVector``,
#: ``!DeterministicVector`` (the override then sets a list).
Distribution = typing.Union[
    float,
    schema.Deterministic,
    schema.Gaussian,
    schema.Uniform,
    schema.UniformDiscrete,
    schema.UniformVectorX,
    schema.GaussianVectorX,
    schema.DeterministicVectorX,
]


def _draw(value, generator):
    """One draw of a parameter: a float, or a list of floats for a vector distribution."""
    if isinstance(value, (int, float)):
        return float(value)
    sample = value.Sample(generator)
    if hasattr(sample, "shape") and getattr(sample, "ndim", 0) > 0:
        return [float(x) for x in sample]
    return float(sample)


SUITES = Path(__file__).resolve().parents[1] / "suites"  # analysis/suites


@dataclass
class Criterion:
    """A success condition on one metric of a run: ``min <= metric <= max``."""

    metric: str = ""
    min: float = -math.inf
    max: float = math.inf


@dataclass
class BreakingPoint:
    """A bisection search of one scenario key (:mod:`primo.analysis.batch.bisect`).

    Attributes:
        parameter: the dotted scenario key searched (a float).
        survives: a value where the case succeeds (e.g. no fault).
        fails: a value where it fails (the far end of the search).
        tolerance: stop when the bracket is no wider than this [the key's unit].
        points_per_round: interior points run at once per round (the bracket shrinks by this
            + 1 per round); fixed by the suite, not by the workers, so results never depend
            on them.
        max_rounds: at most this many rounds after the ends.
        as_list: the key is a list set to ``[value]`` (a value for every element, e.g.
            ``controller_mass_error`` of planar4_ghc).
    """

    parameter: str = ""
    survives: float = math.nan
    fails: float = math.nan
    tolerance: float = 0.0
    points_per_round: int = 2
    max_rounds: int = 4
    as_list: bool = False


@dataclass
class BatchCase:
    """One simulation of a suite.

    Attributes:
        id: unique within the suite (the key of its results and golden metrics).
        scenario: a registered scenario name (``primo list``).
        overrides: ``key=value`` scenario overrides, as ``primo simulate --set``.
        duration: simulated time [s]; 0 = the scenario's own.
        timeout: wall-time limit of the case [s] (0: none); a case over it is ``timeout``.
        parameters: scenario keys (dotted, as overrides) → :data:`Distribution`; each of the
            ``samples`` runs draws them from a ``RandomGenerator(seed)`` (:func:`expand_cases`).
        samples: runs of a case with parameters (ids ``<id>/000`` …).
        seed: the generator's seed (the same seed gives the same draws on any machine).
        success: conditions a run must meet to count as a success (besides status ``ok``);
            a study reports the success rate over its samples
            (:func:`primo.analysis.batch.run.study`).
        breaking_point: with a ``parameter``, the case is a bisection search of that key
            between ``survives`` and ``fails`` (:mod:`primo.analysis.batch.bisect`) instead of one
            run.
    """

    id: str = ""
    scenario: str = ""
    overrides: list[str] = field(default_factory=list)
    duration: float = 0.0
    timeout: float = 0.0
    parameters: typing.Dict[str, Distribution] = field(default_factory=dict)
    samples: int = 1
    seed: int = 0
    success: typing.List[Criterion] = field(default_factory=list)
    breaking_point: BreakingPoint = field(default_factory=BreakingPoint)

    @property
    def is_search(self) -> bool:
        """Whether the case is a breaking-point search (rounds decided as it runs)."""
        return bool(self.breaking_point.parameter)


@dataclass
class BatchSuite:
    """A named list of cases (see the module docstring)."""

    name: str = ""
    description: str = ""
    cases: list[BatchCase] = field(default_factory=list)


def suite_names() -> list[str]:
    """The built-in suites (``analysis/suites/*.yaml``)."""
    return sorted(p.stem for p in SUITES.glob("*.yaml"))


def load_suite(name_or_path) -> BatchSuite:
    """A built-in suite by name, or a suite YAML by path; checked (:func:`check_suite`).

    Raises:
        ConfigError: no such suite or file, a YAML/type error, or an invalid case.
    """
    path = Path(name_or_path)
    if not path.suffix:
        path = SUITES / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(
                f"unknown batch suite {str(name_or_path)!r}; built-in: {suite_names()} "
                "(or give the path of a suite YAML)",
                key="suite",
                value=str(name_or_path),
            )
    if not path.exists():
        raise ConfigError(f"batch suite file {str(path)!r} does not exist", key="suite")
    try:  # Drake's typed loader: the !Uniform … tags, unknown keys and wrong types refused
        suite = yaml_load_typed(schema=BatchSuite, filename=str(path), defaults=BatchSuite())
    except (RuntimeError, AssertionError, TypeError, ValueError) as error:
        raise ConfigError(f"batch suite {str(path)!r}: {' '.join(str(error).split())}") from None
    return check_suite(suite)


def check_suite(suite: BatchSuite) -> BatchSuite:
    """Unique, non-empty case ids; registered scenarios; durations and timeouts finite ≥ 0.

    Raises:
        ConfigError: naming the case and the field.
    """
    known = set(scenario_names())
    if not suite.cases:
        raise ConfigError(f"batch suite {suite.name!r} has no cases", key="cases")
    seen: set[str] = set()
    for k, case in enumerate(suite.cases):
        where = f"cases[{k}]"
        if not case.id:
            raise ConfigError(f"{where}: a case needs an id", key=f"{where}.id")
        if case.id in seen:
            raise ConfigError(f"{where}: duplicate case id {case.id!r}", key=f"{where}.id")
        seen.add(case.id)
        if case.scenario not in known:
            raise ConfigError(
                f"case {case.id!r}: unknown scenario {case.scenario!r}; known: {sorted(known)}",
                key=f"{where}.scenario",
                value=case.scenario,
            )
        if case.samples < 1 or (case.samples > 1 and not case.parameters):
            raise ConfigError(
                f"case {case.id!r}: samples must be >= 1, and > 1 only with parameters",
                key=f"{where}.samples",
                value=case.samples,
            )
        if case.is_search:
            _check_breaking_point(case, where)
            if not case.success:
                raise ConfigError(
                    f"case {case.id!r}: a breaking_point search needs success criteria",
                    key=f"{where}.success",
                )
        for key in ("duration", "timeout"):
            value = getattr(case, key)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(
                    f"case {case.id!r}: {key} must be a finite number >= 0 [s], got {value!r}",
                    key=f"{where}.{key}",
                    value=value,
                )
    return suite


def _check_breaking_point(case: BatchCase, where: str) -> None:
    """Finite, distinct ends; tolerance ≥ 0; ≥ 1 point and ≥ 0 rounds; no random parameters.

    Raises:
        ConfigError: naming the case and the field.
    """
    spec = case.breaking_point
    key = f"{where}.breaking_point"
    if not spec.parameter:
        raise ConfigError(f"case {case.id!r}: breaking_point needs a parameter", key=key)
    if case.parameters:
        raise ConfigError(
            f"case {case.id!r}: a breaking_point case searches one key; move the random "
            "parameters to a study case of their own",
            key=f"{where}.parameters",
        )
    if not (math.isfinite(spec.survives) and math.isfinite(spec.fails)):
        raise ConfigError(
            f"case {case.id!r}: breaking_point.survives and .fails must be finite, got "
            f"{spec.survives!r}, {spec.fails!r}",
            key=key,
        )
    if spec.survives == spec.fails:
        raise ConfigError(f"case {case.id!r}: breaking_point ends are equal", key=key)
    if not (math.isfinite(spec.tolerance) and spec.tolerance >= 0):
        raise ConfigError(
            f"case {case.id!r}: breaking_point.tolerance must be ≥ 0, got {spec.tolerance!r}",
            key=f"{key}.tolerance",
        )
    if spec.points_per_round < 1 or spec.max_rounds < 0:
        raise ConfigError(
            f"case {case.id!r}: breaking_point needs points_per_round ≥ 1 and max_rounds ≥ 0",
            key=key,
        )


@dataclass
class Run:
    """One simulation of a case: its id, overrides with the drawn values, and those values."""

    id: str
    case: BatchCase
    overrides: list[str]
    parameters: dict
    sample: int


def expand_cases(suite: BatchSuite) -> list[Run]:
    """The runs of the suite known before it runs: one per case, ``samples`` per random case.

    The draws come from ``RandomGenerator(case.seed)``, parameter by parameter in the YAML's
    order, sample after sample, before anything runs: the same suite gives the same runs on
    one worker, several, or a cluster. Breaking-point searches are not here: their rounds
    depend on earlier outcomes (:func:`primo.analysis.batch.bisect.next_runs`).
    """
    runs = []
    for case in suite.cases:
        if case.is_search:
            continue
        if not case.parameters:
            runs.append(Run(case.id, case, list(case.overrides), {}, 0))
            continue
        generator = RandomGenerator(case.seed)
        for k in range(case.samples):
            drawn = {key: _draw(value, generator) for key, value in case.parameters.items()}
            overrides = list(case.overrides) + [f"{key}={value!r}" for key, value in drawn.items()]
            runs.append(Run(f"{case.id}/{k:03d}", case, overrides, drawn, k))
    return runs
