"""Goal sets of the planar3 reaching experiment (thesis sec. 3.2, Fig. 3.1) and goal overrides.

A *goal* is plain data: ``target`` and ``initial_q`` (reaching) or ``seed`` (the disturbance
of a COMAN goal); :func:`with_goal` applies one to a scenario.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from primo.diagrams.soft_priority.schema import ReachingConfig, SoftPriorityScenario, as_scenario
from primo.systems.core.errors import ConfigError


def reaching_targets(radius: float, rings: int, sectors: int) -> np.ndarray:
    """Targets (y, z) [m] spread equally over the area of the right half disc (y ≥ 0).

    The half disc of ``radius`` is cut into ``rings`` annuli of equal area (boundaries
    r_k = R √(k/rings)) and each annulus into ``sectors`` equal angular sectors of the angles
    (−90°, 90°) from +y; a target sits in each cell at the area-median radius
    √((r_in² + r_out²)/2) and the mid angle. The planar3 arm under gravity is mirror-symmetric
    about the vertical axis, so the right half disc covers all targets (the thesis "exploited
    symmetry to reduce the number of targets").
    """
    targets = []
    for k in range(rings):
        r_in, r_out = radius * math.sqrt(k / rings), radius * math.sqrt((k + 1) / rings)
        r = math.sqrt((r_in**2 + r_out**2) / 2)
        for s in range(sectors):
            angle = -math.pi / 2 + (s + 0.5) * math.pi / sectors
            targets.append((r * math.cos(angle), r * math.sin(angle)))
    return np.array(targets)


def _goal_set(reaching: ReachingConfig, displacements, sectors: int) -> list[dict]:
    nominal = np.asarray(reaching.nominal_q, dtype=float)
    grids = np.meshgrid(*([np.asarray(displacements, dtype=float)] * nominal.size), indexing="ij")
    deltas = np.stack([g.ravel() for g in grids], axis=1)
    goals = []
    for target in reaching_targets(reaching.target_radius, 2, sectors):
        for delta in deltas:
            goals.append({"target": target.tolist(), "initial_q": (nominal + delta).tolist()})
    return goals


def planar3_training_goals(config) -> list[dict]:
    """The 32 training goals of Fig. 3.1b: 4 targets × 2³ initial joint displacements.

    Targets: :func:`reaching_targets` with 2 rings × ``train_sectors`` (2) sectors; initial
    configurations: ``nominal_q`` + δ with δ_i ∈ ``train_displacements`` for each joint (the
    thesis: "two different joint angle displacements for each joint"), starting at rest.
    """
    scenario = as_scenario(config)
    r = scenario.reaching
    return _goal_set(r, r.train_displacements, r.train_sectors)


def planar3_test_goals(config) -> list[dict]:
    """The 48 test goals of Fig. 3.1c: 6 new targets × 2³ new initial displacements.

    Targets: 2 rings × ``test_sectors`` (3) sectors (none coincides with a training target);
    displacements δ_i ∈ ``test_displacements``.
    """
    scenario = as_scenario(config)
    r = scenario.reaching
    return _goal_set(r, r.test_displacements, r.test_sectors)


def with_goal(scenario: SoftPriorityScenario, lam=None, goal: dict | None = None):
    """A copy of ``scenario`` with priorities ``lam`` and a goal applied.

    Goal keys: ``target`` and ``initial_q`` (reaching), ``seed`` (the disturbance seed).

    Raises:
        ConfigError: an unknown goal key.
    """
    scenario = dataclasses.replace(
        scenario,
        controller=dataclasses.replace(scenario.controller),
        reaching=dataclasses.replace(scenario.reaching),
        disturbance=dataclasses.replace(scenario.disturbance),
    )
    if lam is not None:
        scenario.controller.priorities = [float(v) for v in np.asarray(lam).reshape(-1)]
    for key, value in (goal or {}).items():
        if key == "target":
            scenario.reaching.target = [float(v) for v in value]
        elif key == "initial_q":
            scenario.initial_q = [float(v) for v in value]
        elif key == "seed":
            scenario.disturbance.seed = int(value)
        else:
            raise ConfigError(f"unknown goal key {key!r} (target, initial_q, seed)", key=key)
    return scenario


def pair_scenarios(config, lams, goals, check) -> tuple[SoftPriorityScenario, list]:
    """The base scenario and one scenario per (λ, goal) pair, λ-major (a batch of goals).

    Args:
        config: the scenario (:class:`SoftPriorityScenario` or its plain dict).
        lams: R priority vectors.
        goals: T goals (:func:`with_goal`).
        check: called with the base scenario before anything else (raises for an unsupported
            one).

    Raises:
        ConfigError: no pairs (no priorities or no goals), an unknown goal key.
    """
    base = config if isinstance(config, SoftPriorityScenario) else as_scenario(config)
    check(base)
    lams = [np.asarray(lam, dtype=float).reshape(-1) for lam in lams]
    pairs = [(r, goal) for r in range(len(lams)) for goal in goals]
    if not pairs:
        raise ConfigError("an empty batch (no priorities or no goals)", key="goals", value=[])
    return base, [with_goal(base, lams[r], goal) for r, goal in pairs]
