"""Many reaching goals in one simulation: G copies of the arm in one plant, one controller.

The ch. 3 learning loop scores every priority vector λ on T goals (eq. 3.2), and an episode
evaluates several λ; each goal simulation is independent. Simulated one at a time
(:mod:`primo.diagrams.soft_priority.goal_simulation`), each step of each goal pays a Python
controller tick, a stop-rule check and a framework step. Here G goals (any mix of λ, targets and
initial configurations) are G model instances of the arm in **one** continuous
``MultibodyPlant``, integrated by the scenario's fixed-step integrator, driven by one
:class:`~primo.systems.controllers.soft.batched_mixer.BatchedSoftPriorityController` (one
compiled call per step for all G) and watched by one
:class:`~primo.systems.monitors.batched_stop_rules.BatchedStopRules`: each goal stops on its
own (its torque is then zero and it is no longer judged), the run ends when all have stopped.

The arms do not interact (no contact geometry, welded bases), so each goal's trajectory is
the single-goal simulation's: the same kernel gives the same torque for the same state, and
Drake integrates the independent trees with the same arithmetic. Each goal's score is
computed from its own rows of the logs by
:func:`~primo.diagrams.soft_priority.scores.reaching_components` (the single-goal function)
on the samples up to its stop time. tests/test_batched_goals.py holds every component to the
single-goal simulation.

Scope: reaching scenarios (kind ``reaching``) whose arm the compiled objectives kernel models
(fixed-base revolute chains, impedance EE terms), on a continuous plant with a fixed-step
integrator; anything else raises :class:`~primo.systems.core.errors.ConfigError` (the caller
uses the single-goal simulation).

Cache: built diagrams per process, keyed by the JSON of the scenario with the per-goal values
blanked and by G, at most :data:`_BATCH_DIAGRAMS_SIZE` entries (a goal's run state lives in its
own fresh context).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.soft_priority.build import _resolved_parameters, check_scenario
from primo.diagrams.soft_priority.goal_simulation import blank_goal_values
from primo.diagrams.soft_priority.goals import with_goal
from primo.diagrams.soft_priority.run import run_built_in
from primo.diagrams.soft_priority.schema import SoftPriorityScenario, as_scenario
from primo.diagrams.soft_priority.scores import reaching_components
from primo.models.registry import get_add_function
from primo.systems.controllers.soft.batched_mixer import BatchedSoftPriorityController
from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.monitors.batched_stop_rules import BatchedStopRules
from primo.systems.monitors.stop_rules import RestCondition

__all__ = ["BatchedReachingBuilt", "MakeBatchedReachingDiagram", "simulate_reaching_batch"]


@dataclass(kw_only=True)
class BatchedReachingBuilt(BuiltDiagram):
    """A built batch of G reaching goals (:func:`MakeBatchedReachingDiagram`).

    Attributes:
        stop_rules: the per-goal :class:`BatchedStopRules`.
        goals: G.
        n: one arm's number of joints.
        ctrl_model: one arm's model (:func:`primo.models.load`), for the EE series.
        ee_parameters: the resolved objective parameters.
        nq: one arm's nq (for :func:`reaching_components`).
    """

    stop_rules: BatchedStopRules
    goals: int
    n: int
    ctrl_model: object
    ee_parameters: object
    nq: int


def _check_batchable(scenario: SoftPriorityScenario) -> None:
    if scenario.kind != "reaching":
        raise ConfigError(
            f"batched goal simulation is for reaching scenarios, got kind {scenario.kind!r}",
            key="kind",
            value=scenario.kind,
        )
    if scenario.time_step != 0 or not scenario.integrator or scenario.integrator_step <= 0:
        raise ConfigError(
            "batched goal simulation needs a continuous plant (time_step 0) with a fixed-step "
            f"integrator, got time_step {scenario.time_step}, integrator "
            f"{scenario.integrator!r} at {scenario.integrator_step}",
            key="integrator",
            value=scenario.integrator,
        )


def MakeBatchedReachingDiagram(scenario: SoftPriorityScenario, goals: int) -> BatchedReachingBuilt:
    """Builds G reaching goals of ``scenario`` as one diagram (module docstring).

    The priorities, targets and initial configurations are per context
    (:func:`simulate_reaching_batch` sets them).

    Raises:
        ConfigError: not a reaching scenario on a continuous fixed-step plant, G < 1, or a
            model whose add function cannot name its instances.
        ModelError: the arm is outside the compiled objectives kernel.
    """
    _check_batchable(scenario)
    G = int(goals)
    if G < 1:
        raise ConfigError(f"a batch needs at least one goal, got {goals}", key="goals", value=G)
    ctrl_model = models.load(scenario.model)
    arm = ctrl_model.plant
    n = arm.num_velocities()
    if not (arm.num_positions() == n == arm.num_actuators()):
        raise ModelError(f"batched reaching needs nq = nv = nu, model {scenario.model!r}")
    add = get_add_function(scenario.model)
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant.set_name("plant")
    try:
        for g in range(G):
            add(plant, instance_name=f"goal{g}")
    except TypeError as error:
        raise ConfigError(
            f"model {scenario.model!r}: its add function takes no instance_name ({error})",
            key="model",
            value=scenario.model,
        ) from None
    plant.Finalize()
    _check_layout(plant, G, n)
    params = _resolved_parameters(scenario, ctrl_model)
    config = scenario.controller
    controller = builder.AddSystem(
        BatchedSoftPriorityController(arm, config.objectives, params, G)
    )
    reaching = scenario.reaching
    rest = RestCondition(reaching.min_time, reaching.rest_velocity, reaching.rest_hold)
    stop_rules = builder.AddSystem(
        BatchedStopRules(
            G,
            (arm.GetPositionLowerLimits(), arm.GetPositionUpperLimits()),
            (arm.GetVelocityLowerLimits(), arm.GetVelocityUpperLimits()),
            check_limits=scenario.stop_on_limits,
            rest=rest,
        )
    )
    state = plant.get_state_output_port()
    builder.Connect(state, controller.get_state_input_port())
    builder.Connect(state, stop_rules.get_state_input_port())
    builder.Connect(stop_rules.get_active_output_port(), controller.get_active_input_port())
    builder.Connect(controller.get_torque_output_port(), plant.get_actuation_input_port())
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(state, builder, period),
        "torque": LogVectorOutput(controller.get_torque_output_port(), builder, period),
    }
    diagram = builder.Build()
    diagram.set_name(f"soft_priority_reaching_batch_{G}")
    return BatchedReachingBuilt(
        diagram=diagram,
        plant=plant,
        controller=controller,
        loggers=loggers,
        integrator=(scenario.integrator, scenario.integrator_step),
        stop_rules=stop_rules,
        goals=G,
        n=n,
        ctrl_model=ctrl_model,
        ee_parameters=params,
        nq=n,
    )


def _check_layout(plant, G: int, n: int) -> None:
    """The plant's state and actuation are goal-major (the kernel's layout), or ModelError."""
    positions = np.arange(plant.num_positions(), dtype=float)
    velocities = np.arange(plant.num_velocities(), dtype=float)
    for g in range(G):
        instance = plant.GetModelInstanceByName(f"goal{g}")
        expected = np.arange(g * n, (g + 1) * n, dtype=float)
        if not (
            np.array_equal(plant.GetPositionsFromArray(instance, positions), expected)
            and np.array_equal(plant.GetVelocitiesFromArray(instance, velocities), expected)
        ):
            raise ModelError(f"batched reaching: goal {g}'s joints are not at {g * n}..")
    if not np.array_equal(plant.MakeActuationMatrix(), np.eye(G * n)):
        raise ModelError("batched reaching: the actuators are not in velocity order")


# Per-process LRU (module docstring): (scenario JSON with per-goal values blanked, G) → built.
_BATCH_DIAGRAMS: dict = {}
_BATCH_DIAGRAMS_SIZE = 4


def _cached_batch_diagram(scenario: SoftPriorityScenario, G: int) -> BatchedReachingBuilt:
    keyed = blank_goal_values(scenario)
    key = (json.dumps(dataclasses.asdict(keyed), sort_keys=True), G)
    built = _BATCH_DIAGRAMS.pop(key, None)
    if built is None:
        built = MakeBatchedReachingDiagram(keyed, G)
        while len(_BATCH_DIAGRAMS) >= _BATCH_DIAGRAMS_SIZE:
            _BATCH_DIAGRAMS.pop(next(iter(_BATCH_DIAGRAMS)))
    _BATCH_DIAGRAMS[key] = built  # most recently used last
    return built


def simulate_reaching_batch(config, lams, goals) -> list[list[dict]]:
    """Every (λ, goal) pair of a reaching scenario simulated in one batch.

    Args:
        config: the scenario (:class:`SoftPriorityScenario` or its plain dict).
        lams: R priority vectors (K each).
        goals: T goals ``{"target": [..], "initial_q": [..]}``.

    Returns:
        R lists of T result dicts, each as
        :func:`primo.diagrams.soft_priority.goal_simulation.simulate_goal` returns for the same
        (λ, goal) (``d_end``, ``t_end``, ``b``, ``score``, ``failed``, ``reason``, ...) plus
        ``wall_time`` [s], the batch's wall time divided by R T.

    Raises:
        ConfigError, PortSizeError, NegativePriorityError: a bad scenario, λ or goal (before
            anything is simulated).
    """
    start = time.perf_counter()
    base = config if isinstance(config, SoftPriorityScenario) else as_scenario(config)
    _check_batchable(base)
    lams = [np.asarray(lam, dtype=float).reshape(-1) for lam in lams]
    pairs = [(r, goal) for r in range(len(lams)) for goal in goals]
    if not pairs:
        raise ConfigError("an empty batch (no priorities or no goals)", key="goals", value=[])
    G = len(pairs)
    built = _cached_batch_diagram(base, G)
    arm = built.ctrl_model.plant
    scenarios = [with_goal(base, lams[r], goal) for r, goal in pairs]
    q0 = np.concatenate([check_scenario(scenario, arm) for scenario in scenarios])
    targets = [np.asarray(scenario.reaching.target, dtype=float) for scenario in scenarios]
    context = built.diagram.CreateDefaultContext()
    controller = built.controller
    controller.set_goals(
        controller.GetMyMutableContextFromRoot(context),
        [scenario.controller.priorities for scenario in scenarios],
        np.array(targets).reshape(G, controller.m),
    )
    built.initial_q = q0
    simulator, error = run_built_in(built, base, context)
    results = _goal_results(built, scenarios, targets, simulator.get_context(), error)
    wall = (time.perf_counter() - start) / G
    for result in results:
        result["wall_time"] = wall
    T = len(goals)
    return [results[r * T : (r + 1) * T] for r in range(len(lams))]


def _goal_results(built: BatchedReachingBuilt, scenarios, targets, root_context, error: str):
    """Each goal's :func:`reaching_components` from its rows of the logs, up to its stop."""
    G, n = built.goals, built.n
    state_log = built.loggers["state"].FindLog(root_context)
    torque_log = built.loggers["torque"].FindLog(root_context)
    t = np.asarray(state_log.sample_times())
    x = np.asarray(state_log.data())
    u = np.asarray(torque_log.data())
    monitor = built.stop_rules
    outcomes = monitor.outcomes(monitor.GetMyContextFromRoot(root_context))
    results = []
    for g, scenario in enumerate(scenarios):
        t_stop, outcome = outcomes[g]
        keep = t <= t_stop
        rows = np.r_[g * n : (g + 1) * n, G * n + g * n : G * n + (g + 1) * n]
        x_g = x[rows][:, keep]
        u_g = u[g * n : (g + 1) * n][:, keep] if keep.sum() >= 2 else None
        failed = bool(error) or outcome.failed
        reason = error or outcome.reason
        results.append(
            reaching_components(
                built, scenario, targets[g], t[keep], x_g, u_g, failed, reason, outcome.at_rest
            )
        )
    return results
