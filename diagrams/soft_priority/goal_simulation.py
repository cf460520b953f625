"""Goal simulations for the learning helper: build once per process, then one context per goal.

:func:`simulate_goal` takes plain data (picklable, for worker processes) and returns a plain
dict; it never raises for a failed simulation. The two caches below are per process and small:

- ``_PARSED``: the dict → :class:`SoftPriorityScenario` parse, keyed by the JSON of the dict,
  at most 17 entries (cleared when full);
- ``_GOAL_DIAGRAMS``: built goal diagrams, keyed by the JSON of the scenario with the per-goal
  values blanked (those are set per context), LRU of ``_GOAL_DIAGRAMS_SIZE`` = 4 entries.

Both are safe: a key holds every value that changes what is cached, and a goal's run state is
in its own fresh context (the stop rules keep theirs there); the per-goal values written on the
cached :class:`SoftPriorityBuilt` (priorities, target, initial q) are set before every run.
"""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np

from primo.diagrams.soft_priority.build import (
    MakeSoftPriorityDiagram,
    SoftPriorityBuilt,
    check_scenario,
)
from primo.diagrams.soft_priority.goals import with_goal
from primo.diagrams.soft_priority.run import run_built_in
from primo.diagrams.soft_priority.schema import SoftPriorityScenario, as_scenario
from primo.diagrams.soft_priority.scores import goal_components
from primo.systems.controllers.soft.mixer import check_priorities
from primo.systems.core.errors import ConfigError


def simulate_goal(config, lam, goal: dict | None = None) -> dict:
    """One goal simulation for the learning helper: build (once), simulate, score components.

    The diagram is built once per worker process and (scenario, disturbance seed) and reused:
    each goal gets a fresh context in which the priorities and the reaching target (constant
    sources) and the initial configuration are set (:func:`_cached_goal_diagram`).

    Args:
        config: the scenario as a :class:`SoftPriorityScenario` or plain dict
            (:func:`scenario_to_dict`); logging to rerun is off.
        lam: the K priorities (list of floats, configured objective order, GC excluded).
        goal: ``{"target": [y, z], "initial_q": [...]}`` (reaching), ``{"seed": s}`` (force:
            the disturbance), or ``{}``.

    Returns:
        The dict of :func:`goal_components` plus ``wall_time`` [s]. A failed simulation (limit
        violation, non-finite state, a solver error) returns ``failed=True`` and a ``reason``;
        only invalid configurations (ConfigError & co., raised before simulating) propagate.

    Raises:
        ConfigError: an unknown goal key, initial_q outside the limits.
        NegativePriorityError, PortSizeError: bad priorities.
    """
    start = time.perf_counter()
    base = _parsed_scenario(config)
    scenario = with_goal(base, lam, goal)
    scenario.logger = dataclasses.replace(scenario.logger, rerun=False)
    K = len(scenario.controller.objectives)
    lam = check_priorities(scenario.controller.priorities, K, system="soft_priority")
    built = _cached_goal_diagram(scenario)
    q0 = check_scenario(scenario, built.plant)
    context = built.diagram.CreateDefaultContext()
    if scenario.kind != "switching":
        source = built.priorities_source
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
            lam
        )
    built.priorities = lam
    if built.ee_target_source is not None and scenario.kind == "reaching":
        target = np.asarray(scenario.reaching.target, dtype=float)
        if target.shape != built.ee_target.shape:
            raise ConfigError(
                f"reaching.target must have {built.ee_target.size} entries",
                key="reaching.target",
                value=scenario.reaching.target,
            )
        source = built.ee_target_source
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
            target
        )
        built.ee_target = target
    built.initial_q = q0
    simulator, error = run_built_in(built, scenario, context)
    result = goal_components(built, scenario, simulator.get_context(), error)
    result["wall_time"] = time.perf_counter() - start
    return result


# Per-process cache (module docstring): JSON of the config dict → its parse, ≤ 17 entries.
_PARSED: dict = {}


def _parsed_scenario(config) -> SoftPriorityScenario:
    """``as_scenario`` of the schema module, with the dict → dataclass parse cached per process."""
    if isinstance(config, SoftPriorityScenario):
        return config
    key = json.dumps(config, sort_keys=True, default=str) if isinstance(config, dict) else None
    if key is None:
        return as_scenario(config)
    if key not in _PARSED:
        if len(_PARSED) > 16:
            _PARSED.clear()
        _PARSED[key] = as_scenario(config)
    return _PARSED[key]


# Per-process LRU (module docstring): scenario JSON, per-goal values blanked → its built
# diagram, ≤ _GOAL_DIAGRAMS_SIZE entries; a run's state lives in its own context.
_GOAL_DIAGRAMS: dict = {}
# The signals each kind's score (goal_components) reads.
GOAL_SIGNALS = {
    "reaching": ("state", "torque"),
    "force": ("state", "torque", "regularization"),
    "tracking": ("state", "torque", "regularization", "acceleration", "ee_position_desired"),
    "switching": ("state", "torque", "regularization", "acceleration", "ee_position_desired"),
}
_GOAL_DIAGRAMS_SIZE = 4


def blank_goal_values(scenario: SoftPriorityScenario) -> SoftPriorityScenario:
    """A copy with the per-goal values (priorities, reaching target, initial q) blanked.

    The key of the per-process diagram caches: those values are set per context.
    """
    return dataclasses.replace(
        scenario,
        initial_q=[],
        controller=dataclasses.replace(
            scenario.controller, priorities=[1.0] * len(scenario.controller.objectives)
        ),
        reaching=dataclasses.replace(scenario.reaching, target=[]),
    )


def cached_diagram(cache: dict, size: int, key, build):
    """``cache[key]``, built by ``build()`` when missing; an LRU of at most ``size`` entries.

    The per-process diagram caches of the goal simulations (this module's and the batched
    ones'): the most recently used entry is kept last, the oldest is dropped when full.
    """
    built = cache.pop(key, None)
    if built is None:
        built = build()
        while len(cache) >= size:
            cache.pop(next(iter(cache)))
    cache[key] = built  # most recently used last
    return built


def _cached_goal_diagram(scenario: SoftPriorityScenario) -> SoftPriorityBuilt:
    """The goal diagram of ``scenario``, built once per process (small LRU cache).

    The key is the scenario with the per-goal values (priorities, reaching target, initial
    configuration) blanked: those are set per context; everything else (e.g. the disturbance
    seed, baked into the DMP source) selects its own diagram.
    """
    keyed = blank_goal_values(scenario)
    if scenario.kind == "switching":  # λ_A is baked into the policy selector
        keyed.controller.priorities = list(scenario.controller.priorities)
    key = json.dumps(dataclasses.asdict(keyed), sort_keys=True)

    def build() -> SoftPriorityBuilt:
        build_scenario = dataclasses.replace(
            keyed, initial_q=list(scenario.initial_q), reaching=scenario.reaching
        )
        build_scenario.controller = dataclasses.replace(
            keyed.controller, priorities=list(scenario.controller.priorities)
        )
        return MakeSoftPriorityDiagram(build_scenario, log_signals=GOAL_SIGNALS[scenario.kind])

    return cached_diagram(_GOAL_DIAGRAMS, _GOAL_DIAGRAMS_SIZE, key, build)


def simulate_planar3_goal(config, lam, goal: dict) -> dict:
    """:func:`simulate_goal` for planar3 reaching: d_end, t_end, b, failed, reason, score."""
    return simulate_goal(config, lam, goal)
