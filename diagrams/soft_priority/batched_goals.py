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
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.soft_priority.build import check_scenario, resolved_parameters
from primo.diagrams.soft_priority.goal_simulation import blank_goal_values, cached_diagram
from primo.diagrams.soft_priority.goals import pair_scenarios
from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.soft_priority.scores import reaching_components
from primo.diagrams.wall_time import AdvanceOrReport, AttachWallTimeLimit
from primo.models.registry import get_add_function
from primo.systems.controllers.soft.batched_mixer import BatchedSoftPriorityController
from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.monitors.batched_stop_rules import (
    EMPTY,
    RUNNING,
    BatchedStopRules,
    outcome_of,
)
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
    params = resolved_parameters(scenario, ctrl_model)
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
_BATCH_DIAGRAMS_SIZE = 12


def _cached_batch_diagram(scenario: SoftPriorityScenario, G: int) -> BatchedReachingBuilt:
    keyed = blank_goal_values(scenario)
    key = (json.dumps(dataclasses.asdict(keyed), sort_keys=True), G)
    return cached_diagram(
        _BATCH_DIAGRAMS, _BATCH_DIAGRAMS_SIZE, key, lambda: MakeBatchedReachingDiagram(keyed, G)
    )


def simulate_reaching_batch(config, lams, goals) -> list[list[dict]]:
    """Every (λ, goal) pair of a reaching scenario simulated in one batch.

    The goals start as G arms of one diagram. Every :data:`SEGMENT_PERIODS` logging periods
    the run pauses (at a logging sample, where the integrator's steps end anyway, so the steps
    are the uninterrupted run's); when the goals still running fit in a diagram of at most half
    the arms (sizes: powers of two), they move to one: each arm's state, stop-rule record, λ
    and target are copied (the fixed-step integrator and the controller keep no other state),
    so a goal's trajectory is the same whichever diagram it ends in, and the cost of the run
    follows the goals still running rather than the longest one.

    Args:
        config: the scenario (:class:`SoftPriorityScenario` or its plain dict).
        lams: R priority vectors (K each).
        goals: T goals ``{"target": [..], "initial_q": [..]}``.

    Returns:
        R lists of T result dicts, each as
        :func:`primo.diagrams.soft_priority.goal_simulation.simulate_goal` returns for the same
        (λ, goal) (``d_end``, ``t_end``, ``b``, ``score``, ``failed``, ``reason``, ...) plus
        ``wall_time`` [s] (the batch's wall time divided by R T) and ``stages`` (the number of
        diagrams the goal ran in).

    Raises:
        ConfigError, PortSizeError, NegativePriorityError: a bad scenario, λ or goal (before
            anything is simulated).
    """
    start = time.perf_counter()
    base, scenarios = pair_scenarios(config, lams, goals, _check_batchable)
    G = len(scenarios)
    first = _cached_batch_diagram(base, G)
    arm = first.ctrl_model.plant
    n = first.n
    q0 = np.array([check_scenario(scenario, arm) for scenario in scenarios])  # G × n
    m = first.controller.m
    for scenario in scenarios:
        if len(scenario.reaching.target) != m:
            raise ConfigError(
                f"reaching.target must have {m} entries", key="reaching.target",
                value=scenario.reaching.target,
            )  # fmt: skip
    target = np.array([scenario.reaching.target for scenario in scenarios], dtype=float)
    rows = [scenario.controller.priorities for scenario in scenarios]
    first.controller.set_goals(first.controller.CreateDefaultContext(), rows, target)  # checks
    lam = np.array(rows, dtype=float)
    run = _BatchRun(base, G, n)
    stage = run.start(first, np.arange(G), q0, np.zeros((G, n)), None, lam, target, 0.0)
    error = ""
    period = base.logger.signal_period
    k = 0
    while True:
        k += SEGMENT_PERIODS
        t_pause = min(base.duration, k * period)  # a logging sample (Drake's k · period)
        error = stage.advance(t_pause)
        record = stage.record()
        running = record[2] == RUNNING
        if error or not running.any() or stage.time() >= base.duration:
            break
        size = _capacity(int(running.sum()))
        if size <= stage.capacity // 2:
            stage = run.move(stage, running, record, _cached_batch_diagram(base, size))
    run.finish(stage)
    results = []
    for g, scenario in enumerate(scenarios):
        t, x, u = run.samples(g)
        t_stop, outcome = run.outcomes[g]
        keep = t <= t_stop
        u_g = u[:, keep] if keep.sum() >= 2 else None
        result = reaching_components(
            first,
            scenario,
            target[g],
            t[keep],
            x[:, keep],
            u_g,
            bool(error) or outcome.failed,
            error or outcome.reason,
            outcome.at_rest,
        )
        result["stages"] = run.stages[g]
        results.append(result)
    wall = (time.perf_counter() - start) / G
    for result in results:
        result["wall_time"] = wall
    T = len(goals)
    return [results[r * T : (r + 1) * T] for r in range(len(lams))]


SEGMENT_PERIODS = 25
"""Logging periods between the checks for a smaller diagram (0.1 s at 4 ms)."""


def _capacity(running: int) -> int:
    """The smallest power of two ≥ ``running`` (the sizes of the smaller diagrams)."""
    return 1 << max(0, running - 1).bit_length()


class _BatchRun:
    """The goals' samples, verdicts and stages over the diagrams of one batch run."""

    def __init__(self, scenario: SoftPriorityScenario, G: int, n: int):
        self.scenario, self.G, self.n = scenario, G, n
        self.chunks: list[list[tuple]] = [[] for _ in range(G)]
        self.outcomes: list = [None] * G
        self.stages = [0] * G

    def start(self, built, goals, q, v, record, lam, target, t: float) -> _Stage:
        """A stage: ``built`` with ``goals`` in its first arms (the rest empty) at time t."""
        stage = _Stage(built, np.asarray(goals), self.scenario)
        stage.load(q, v, record, lam, target, t)
        for g in goals:
            self.stages[g] += 1
        return stage

    def move(self, stage: _Stage, running, record, built) -> _Stage:
        """Collects ``stage``'s samples, retires its stopped goals, continues the rest in built."""
        self.collect(stage, record)
        q, v = stage.arm_states()
        lam, target = stage.goal_values()
        keep = np.flatnonzero(running)
        return self.start(
            built, stage.goals[keep], q[keep], v[keep], record[:, keep], lam[keep],
            target[keep], stage.time(),
        )  # fmt: skip

    def finish(self, stage: _Stage) -> None:
        """Collects the last stage (its goals still running are judged at its final state)."""
        self.collect(stage, stage.record())
        outcomes = stage.outcomes()
        for slot, g in enumerate(stage.goals):
            self.outcomes[g] = outcomes[slot]

    def collect(self, stage: _Stage, record) -> None:
        for slot, g in enumerate(stage.goals):
            self.chunks[g].append(stage.samples(slot))
            if record[2, slot] != RUNNING:
                code, mask, t_stop = record[2, slot], record[3, slot], record[1, slot]
                self.outcomes[g] = outcome_of(code, mask, t_stop, self.n)

    def samples(self, g: int):
        """(t, x, u) of goal g over its stages (a sample repeated at a move kept once)."""
        times, states, torques = [], [], []
        last = -np.inf
        for t, x, u in self.chunks[g]:
            new = t > last
            times.append(t[new])
            states.append(x[:, new])
            torques.append(u[:, new])
            if t.size:
                last = max(last, t[-1])
        return np.concatenate(times), np.hstack(states), np.hstack(torques)


class _Stage:
    """One diagram of a batch run: its context and simulator, goals in its first arms."""

    def __init__(self, built: BatchedReachingBuilt, goals: np.ndarray, scenario):
        self.built, self.goals, self.scenario = built, goals, scenario
        self.capacity = built.goals
        self.context = built.diagram.CreateDefaultContext()
        self.simulator = None

    def _sub(self, system):
        return system.GetMyMutableContextFromRoot(self.context)

    def load(self, q, v, record, lam, target, t: float) -> None:
        """Writes the goals' arm states, records, λ and targets; fills empty arms; time t."""
        built, C, m = self.built, self.capacity, self.built.controller.m
        used = len(self.goals)
        n = built.n
        Q, V = np.zeros((C, n)), np.zeros((C, n))
        Q[:used], V[:used] = q, v
        full = np.zeros((4, C))
        full[0], full[1], full[2] = -np.inf, np.inf, EMPTY
        if record is None:
            full[2, :used] = RUNNING
        else:
            full[:, :used] = record
        lams = np.zeros((C, built.controller.K))
        lams[:used] = lam
        targets = np.zeros((C, m))
        targets[:used] = np.asarray(target).reshape(used, m)
        built.controller.set_goals(self._sub(built.controller), lams, targets)
        built.stop_rules.set_record(self._sub(built.stop_rules), full)
        built.plant.SetPositionsAndVelocities(
            self._sub(built.plant), np.r_[Q.reshape(-1), V.reshape(-1)]
        )
        self.context.SetTime(t)
        self.lam, self.target = lams, targets
        self.simulator = Simulator(built.diagram, self.context)
        built.configure_integrator(self.simulator)
        AttachWallTimeLimit(self.simulator, built.diagram)
        self.initialized = False

    def advance(self, t: float) -> str:
        """Simulates to t (or until every goal stopped); returns an error message or ""."""
        error = AdvanceOrReport(self.simulator, t, initialize=not self.initialized)
        self.initialized = True
        return error

    def time(self) -> float:
        return self.context.get_time()

    def record(self) -> np.ndarray:
        """The stop rules' record of the goals' arms (4 × goals)."""
        stop_rules = self.built.stop_rules
        return stop_rules.get_record(self._sub(stop_rules))[:, : len(self.goals)]

    def outcomes(self) -> list:
        stop_rules = self.built.stop_rules
        return stop_rules.outcomes(self._sub(stop_rules))[: len(self.goals)]

    def arm_states(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the goals' arms (goals × n each)."""
        built, C, n = self.built, self.capacity, self.built.n
        x = built.plant.GetPositionsAndVelocities(self._sub(built.plant))
        used = len(self.goals)
        return x[: C * n].reshape(C, n)[:used], x[C * n :].reshape(C, n)[:used]

    def goal_values(self) -> tuple[np.ndarray, np.ndarray]:
        used = len(self.goals)
        return self.lam[:used], self.target[:used]

    def samples(self, slot: int):
        """(t, x (2n × samples), u (n × samples)) of one arm from this stage's logs."""
        built, C, n = self.built, self.capacity, self.built.n
        state = built.loggers["state"].FindLog(self.context)
        torque = built.loggers["torque"].FindLog(self.context)
        t = np.asarray(state.sample_times())
        rows = np.r_[slot * n : (slot + 1) * n, C * n + slot * n : C * n + (slot + 1) * n]
        x = np.asarray(state.data())[rows]
        u = np.asarray(torque.data())[slot * n : (slot + 1) * n]
        return t, x, u
