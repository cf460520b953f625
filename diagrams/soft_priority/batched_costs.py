"""Many COMAN goal simulations in one diagram: G plants, one controller, one set of stop rules.

The ch. 3 COMAN experiments (force compensation, sec. 3.3; trajectory tracking, sec. 3.4)
score every priority vector λ of an episode on the same goal (eq. 3.2 with T = 1; the
generalization test: one λ on four disturbance seeds). Simulated one goal at a time
(:mod:`primo.diagrams.soft_priority.goal_simulation`), each 1 ms step of a goal pays a Python
controller tick (≈ 48 µs), a stop-rule check (≈ 18 µs) and a disturbance evaluation (≈ 21 µs)
besides the plant's SAP step. Here G goals share one diagram:

- G copies of the **scenario's own discrete plant**, each a ``MultibodyPlant`` of its own. (G
  model instances of *one* SAP plant would couple the goals: SAP solves one problem for all
  trees, to a tolerance, and the arms then differ from their single-goal runs by up to 5e-10
  rad after 1 s. Separate plants solve their own problems, so each goal's trajectory is its
  single-goal trajectory bit for bit.)
- one :class:`~primo.systems.controllers.soft.batched_mixer.BatchedSoftPriorityController`
  (one compiled call per step for all G, the single-goal kernel per arm), fed the plants'
  states through Drake's ``Demultiplexer``/``Multiplexer`` in the kernel's layout (all q, then
  all v);
- one :class:`~primo.systems.monitors.batched_stop_rules.BatchedStopRules` (a goal that
  violates a limit stops on its own: its torque is zero from then on, the others go on);
- one :class:`~primo.systems.sources.disturbances.DmpForceSource` per distinct disturbance
  seed, shared by the plants of that seed (the force depends on time only; the plants are
  copies, so the body index is the same);
- tracking: one minimum-jerk path (:func:`~primo.diagrams.soft_priority.build.AddMinJerkPath`)
  read by every goal through the controller's reference ports.

Diagram::

    plant_g ─state─► Demultiplexer(q_g, v_g) ─► Multiplexer [q_0…q_{G−1}, v_0…v_{G−1}] ─┐
       ▲                                                                              │
       │                         ┌──────────────── BatchedStopRules ◄─────────────────┤
       │                         ▼ active                                             ▼
       └── Demultiplexer(G × n) ◄─torque── BatchedSoftPriorityController ◄── state ───┘
    DmpForceSource (per seed) ─spatial_forces─► plant_g          min-jerk path ─ee_*_desired─┘

Each goal's cost (eq. 3.5 or 3.6) is computed from its own rows of the logs by
:func:`~primo.diagrams.soft_priority.scores.cost_components` (the single-goal function) on
the samples up to its stop time. A run that raises (a non-finite torque or state inside one
plant's solver) is re-run goal by goal with the single-goal simulation, so a failing goal
never changes the others' results. tests/test_batched_costs.py holds every component to
the single-goal simulation.

Scope: ``force`` and ``tracking`` scenarios on a discrete plant (``time_step`` > 0) whose arm
the compiled objectives kernel models; anything else raises
:class:`~primo.systems.core.errors.ConfigError`.

Cache: built diagrams per process, keyed by the JSON of the scenario with the per-goal values
blanked and by the goals' disturbance seeds, at most :data:`_COST_DIAGRAMS_SIZE` entries (a
run's state lives in its own fresh context).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput, Multiplexer

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.soft_priority.build import (
    AddMinJerkPath,
    check_scenario,
    ee_position,
    resolved_parameters,
    trajectory_waypoints,
)
from primo.diagrams.soft_priority.goal_simulation import (
    blank_goal_values,
    cached_diagram,
    simulate_goal,
)
from primo.diagrams.soft_priority.goals import pair_scenarios
from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.soft_priority.scores import cost_components
from primo.diagrams.wall_time import AdvanceOrReport, AttachWallTimeLimit
from primo.systems.controllers.soft.batched_mixer import BatchedSoftPriorityController
from primo.systems.core.errors import ConfigError
from primo.systems.monitors.batched_stop_rules import BatchedStopRules
from primo.systems.sources.disturbances import DmpForceSource

__all__ = ["BatchedCostBuilt", "MakeBatchedCostDiagram", "simulate_cost_batch"]

KINDS = ("force", "tracking")


@dataclass(kw_only=True)
class BatchedCostBuilt(BuiltDiagram):
    """A built batch of G COMAN goals (:func:`MakeBatchedCostDiagram`).

    Attributes:
        plants: the G plants (``plant`` is the first).
        stop_rules: the per-goal :class:`BatchedStopRules`.
        seeds: each goal's disturbance seed (``None`` without a disturbance).
        n: one arm's number of joints.
        ctrl_model: one arm's model (:func:`primo.models.load`), for the EE series.
        ee_parameters: the resolved objective parameters.
        nq: one arm's nq (for :func:`cost_components`).
        resolution: the finer of the plant's step and the logging period [s].
    """

    plants: list
    stop_rules: BatchedStopRules
    seeds: tuple
    n: int
    ctrl_model: object
    ee_parameters: object
    nq: int
    resolution: float


def _check_batchable(scenario: SoftPriorityScenario) -> None:
    if scenario.kind not in KINDS:
        raise ConfigError(
            f"batched cost goals are for {KINDS} scenarios, got kind {scenario.kind!r}",
            key="kind",
            value=scenario.kind,
        )
    if not scenario.time_step > 0:
        raise ConfigError(
            f"batched cost goals need a discrete plant (time_step > 0), got {scenario.time_step}",
            key="time_step",
            value=scenario.time_step,
        )


def MakeBatchedCostDiagram(scenario: SoftPriorityScenario, seeds) -> BatchedCostBuilt:
    """Builds one goal per entry of ``seeds`` (its disturbance seed) as one diagram.

    The priorities and initial states are per context (:func:`simulate_cost_batch` sets them).

    Raises:
        ConfigError: not a force/tracking scenario on a discrete plant, or no goals.
        ModelError: the arm is outside the compiled objectives kernel.
    """
    _check_batchable(scenario)
    seeds = tuple(seeds)
    G = len(seeds)
    if G < 1:
        raise ConfigError("a batch needs at least one goal", key="goals", value=G)
    ctrl_model = models.load(scenario.model)
    arm = ctrl_model.plant
    nq, n = arm.num_positions(), arm.num_velocities()
    params = resolved_parameters(scenario, ctrl_model)
    config = scenario.controller
    builder = DiagramBuilder()
    controller = builder.AddSystem(
        BatchedSoftPriorityController(
            arm, config.objectives, params, G, reference_ports=scenario.kind == "tracking"
        )
    )
    stacked = builder.AddSystem(Multiplexer([nq] * G + [n] * G))
    stacked.set_name("stacked_state")
    torques = builder.AddSystem(Demultiplexer(G * n, n))
    torques.set_name("torques")
    accelerations = builder.AddSystem(Multiplexer([n] * G))
    accelerations.set_name("stacked_acceleration")
    plants = []
    for g in range(G):
        plant = builder.AddSystem(models.load(scenario.model, time_step=scenario.time_step).plant)
        plant.set_name(f"plant_{g}")
        split = builder.AddSystem(Demultiplexer([nq, n]))
        split.set_name(f"state_{g}")
        builder.Connect(plant.get_state_output_port(), split.get_input_port())
        builder.Connect(split.get_output_port(0), stacked.get_input_port(g))
        builder.Connect(split.get_output_port(1), stacked.get_input_port(G + g))
        builder.Connect(torques.get_output_port(g), plant.get_actuation_input_port())
        builder.Connect(
            plant.get_generalized_acceleration_output_port(), accelerations.get_input_port(g)
        )
        plants.append(plant)
    stop_rules = builder.AddSystem(
        BatchedStopRules(
            G,
            (plants[0].GetPositionLowerLimits(), plants[0].GetPositionUpperLimits()),
            (plants[0].GetVelocityLowerLimits(), plants[0].GetVelocityUpperLimits()),
            check_limits=scenario.stop_on_limits,
            rest=None,
            sample_lag=scenario.time_step,
        )
    )
    state = stacked.get_output_port()
    builder.Connect(state, controller.get_state_input_port())
    builder.Connect(state, stop_rules.get_state_input_port())
    builder.Connect(stop_rules.get_active_output_port(), controller.get_active_input_port())
    builder.Connect(controller.get_torque_output_port(), torques.get_input_port())
    _add_disturbances(builder, scenario, ctrl_model, plants, seeds)
    period = scenario.logger.signal_period
    loggers = {
        "state": LogVectorOutput(state, builder, period),
        "regularization": LogVectorOutput(
            controller.get_regularization_output_port(), builder, period
        ),
    }
    if scenario.kind == "tracking":
        q0 = check_scenario(scenario, arm)
        waypoints, durations = trajectory_waypoints(scenario, ee_position(ctrl_model, params, q0))
        path = AddMinJerkPath(builder, waypoints, durations, scenario.trajectory.start_time)
        for name, port in controller.get_ee_reference_input_ports().items():
            builder.Connect(path[name], port)
        loggers["ee_position_desired"] = LogVectorOutput(path["position"], builder, period)
        loggers["acceleration"] = LogVectorOutput(accelerations.get_output_port(), builder, period)
    diagram = builder.Build()
    diagram.set_name(f"soft_priority_{scenario.kind}_batch_{G}")
    return BatchedCostBuilt(
        diagram=diagram,
        plant=plants[0],
        controller=controller,
        loggers=loggers,
        plants=plants,
        stop_rules=stop_rules,
        seeds=seeds,
        n=n,
        ctrl_model=ctrl_model,
        ee_parameters=params,
        nq=nq,
        resolution=min(period, scenario.time_step),
    )


def _add_disturbances(
    builder, scenario: SoftPriorityScenario, ctrl_model, plants: list, seeds
) -> None:
    """One DmpForceSource per distinct seed, connected to the plants of that seed."""
    disturbance = scenario.disturbance
    if not disturbance.enabled:
        return
    frame_name = ctrl_model.frame(disturbance.frame).name()  # the same in every copy
    sources = {}
    for plant, seed in zip(plants, seeds, strict=True):
        if seed not in sources:
            source = builder.AddSystem(
                DmpForceSource(
                    plant,
                    frame_name,
                    mean_force=disturbance.mean_force,
                    t_start=disturbance.t_start,
                    t_end=disturbance.t_end,
                    seed=int(seed),
                    n_basis=disturbance.n_basis,
                    weight_std=disturbance.weight_std,
                )
            )
            source.set_name(f"dmp_force_{seed}")
            sources[seed] = source
        builder.Connect(
            sources[seed].GetOutputPort("spatial_forces"),
            plant.get_applied_spatial_force_input_port(),
        )


# Per-process LRU (module docstring): (scenario JSON with per-goal values blanked, seeds) → built.
_COST_DIAGRAMS: dict = {}
_COST_DIAGRAMS_SIZE = 8


def _cached_cost_diagram(scenario: SoftPriorityScenario, seeds: tuple) -> BatchedCostBuilt:
    keyed = blank_goal_values(scenario)
    key = (json.dumps(dataclasses.asdict(keyed), sort_keys=True), seeds)
    build_scenario = dataclasses.replace(keyed, initial_q=list(scenario.initial_q))
    return cached_diagram(
        _COST_DIAGRAMS,
        _COST_DIAGRAMS_SIZE,
        key,
        lambda: MakeBatchedCostDiagram(build_scenario, seeds),
    )


def simulate_cost_batch(config, lams, goals) -> list[list[dict]]:
    """Every (λ, goal) pair of a force or tracking scenario simulated in one diagram.

    Args:
        config: the scenario (:class:`SoftPriorityScenario` or its plain dict).
        lams: R priority vectors (K each).
        goals: T goals (``{"seed": s}`` for force, ``{}``).

    Returns:
        R lists of T result dicts, each as
        :func:`primo.diagrams.soft_priority.goal_simulation.simulate_goal` returns for the same
        (λ, goal) (``cost``, the terms, ``failed``, ``reason``, ``t_end``) plus ``wall_time``
        [s] (the batch's wall time divided by R T) and ``batched`` (False when the batch raised
        and its goals were re-run one by one).

    Raises:
        ConfigError, PortSizeError, NegativePriorityError: a bad scenario, λ or goal (before
            anything is simulated).
    """
    start = time.perf_counter()
    base, scenarios = pair_scenarios(config, lams, goals, _check_batchable)
    first = scenarios[0]
    seeds = tuple(int(s.disturbance.seed) if s.disturbance.enabled else None for s in scenarios)
    built = _cached_cost_diagram(first, seeds)
    arm = built.ctrl_model.plant
    q0 = [check_scenario(scenario, arm) for scenario in scenarios]
    for scenario in scenarios[1:]:
        if scenario.initial_q != first.initial_q:
            raise ConfigError(
                "a batch of cost goals shares one initial_q", key="initial_q",
                value=scenario.initial_q,
            )  # fmt: skip
    context = built.diagram.CreateDefaultContext()
    controller = built.controller
    rows = [scenario.controller.priorities for scenario in scenarios]
    controller.set_goals(
        controller.GetMyMutableContextFromRoot(context), rows, np.zeros((len(rows), controller.m))
    )  # checks every λ
    for plant, q in zip(built.plants, q0, strict=True):
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q)
    simulator = Simulator(built.diagram, context)
    built.configure_integrator(simulator)
    AttachWallTimeLimit(simulator, built.diagram)
    error = AdvanceOrReport(simulator, base.duration, initialize=True)
    if error:  # one goal broke a solver: every goal on its own, as the single-goal runs end
        results = [simulate_goal(scenario, None, None) for scenario in scenarios]
        for result in results:
            result["batched"] = False
    else:
        results = _results(built, scenarios, context)
        wall = (time.perf_counter() - start) / len(scenarios)
        for result in results:
            result.update(wall_time=wall, batched=True)
    T = len(goals)
    return [results[r * T : (r + 1) * T] for r in range(len(lams))]


def _results(built: BatchedCostBuilt, scenarios, context) -> list[dict]:
    """Each goal's :func:`cost_components` from its rows of the logs, up to its stop time."""
    G, nq, n = len(scenarios), built.nq, built.n
    stop_rules = built.stop_rules
    outcomes = stop_rules.outcomes(stop_rules.GetMyContextFromRoot(context))
    logs = {name: logger.FindLog(context) for name, logger in built.loggers.items()}
    t = np.asarray(logs["state"].sample_times())
    x = np.asarray(logs["state"].data())
    reg = np.asarray(logs["regularization"].data())
    tracking = "acceleration" in logs
    if tracking:
        a = np.asarray(logs["acceleration"].data())
        x_des = np.asarray(logs["ee_position_desired"].data())
    # A stop time is a step's start plus the time step (BatchedStopRules' sample_lag), a plant
    # step boundary: compare with the log's times to half the finer of the step and the period.
    half = 0.5 * built.resolution
    results = []
    for g, scenario in enumerate(scenarios):
        t_stop, outcome = outcomes[g]
        keep = t <= t_stop + half
        rows = np.r_[g * nq : (g + 1) * nq, G * nq + g * n : G * nq + (g + 1) * n]
        x_g = x[rows][:, keep]
        reg_g = reg[g, keep] if keep.sum() >= 2 else None
        extra = (a[g * n : (g + 1) * n][:, keep], x_des[:, keep]) if tracking else ()
        results.append(
            cost_components(
                built, scenario, t[keep], x_g, reg_g, outcome.failed, outcome.reason, *extra
            )
        )
    return results
