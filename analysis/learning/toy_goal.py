"""A tiny, fast reaching experiment for the learning infrastructure (tests, benchmarks).

Not a thesis experiment: it exercises :mod:`primo.analysis.learning.loop` with real Drake
simulations
rebuilt inside the workers, in a fraction of the cost of the planar3/COMAN experiments. The
``planar2`` arm (two 1 m / 1 kg links in the horizontal plane, velocity limit 2 rad/s,
angle limits ±π) reaches a target under

    τ = τ_GC + λ_EEP J_tipᵀ (p_target − p_tip) − λ_EED J_tipᵀ J_tip q̇ − λ_JD q̇      [N·m]

(a Cartesian spring with 1 N/m per unit λ, a Cartesian damper with 1 N·s/m per unit λ, and a
joint damper with 1 N·m·s/rad per unit λ; GC = −τ_g with weight 1, zero here because
gravity is normal to the plane). The plant is discrete (``time_step``), the controller is a
:class:`ToyReachController` evaluated on its own plant (the primo controller interface).

A goal simulation (:func:`simulate_goal`) is scored with eq. 3.4 exactly as sec. 3.2 says:

- it stops at rest (``RestDetector``: ‖q̇‖∞ < ``rest_speed`` for ``rest_hold``), then
  d_end = ‖p_tip − p_target‖ and t_end = the time rest began;
- not at rest after ``t_max``: d_end = d_max, t_end = t_max;
- a joint angle or velocity limit exceeded: it stops at once with the worst score
  s(d_max, t_max, b_max);
- a non-finite state: :class:`~primo.analysis.learning.errors.GoalDivergedError` (the worker
  gives the worst score and logs the reason).

d_max is the largest possible tip-target distance (reach 2 m + 2 m for a target in the
workspace); b_max = t_max · (effort limit) (every joint at its effort limit all the time).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem

from primo import models
from primo.analysis.learning.costs import (
    REACHING_ALPHA,
    REACHING_BETA,
    REACHING_GAMMA,
    RestDetector,
)
from primo.analysis.learning.errors import GoalDivergedError
from primo.analysis.learning.experiment import Experiment, GoalResult
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.soft.goal_costs import EnergyTerm, ReachingScore
from primo.systems.core.ports import Connect, FixInput

OBJECTIVES = ("EEP", "EED", "JD")


@dataclass(frozen=True)
class ToyReachConfig:
    """Configuration of the toy reaching experiment (hashable: cached per worker)."""

    model: str = "planar2"  # registry model (2 joints, frame "tip")
    time_step: float = 0.004  # plant time step [s]
    t_max: float = 1.5  # maximum duration of a goal simulation [s] (thesis: 4 s)
    rest_speed: float = 0.05  # speed below which a sample counts as at rest [rad/s]
    rest_hold: float = 0.1  # time the arm must stay below rest_speed [s]
    d_max: float = 4.0  # maximum possible tip-target distance [m]


class ToyReachController(LeafSystem, TorqueControllerMixin):
    """The toy objective mix above (float only; a fixture for the learning infrastructure).

    .. pydrake_system::

        name: ToyReachController
        input_ports:
        - state
        - priorities
        - target
        output_ports:
        - torque
    """

    def __init__(self, plant, tip_frame_name: str = "tip"):
        LeafSystem.__init__(self)
        self._init_controller(float, plant)
        self._tip = plant.GetFrameByName(tip_frame_name)
        self._priorities = self.DeclareVectorInputPort("priorities", len(OBJECTIVES))
        self._target = self.DeclareVectorInputPort("target", 3)  # p_WT [m]

    def objective_torques(self, context, terms) -> np.ndarray:
        """The unweighted objective torques τ_i (K × nv) [N·m] at the current state."""
        p_WT = self._eval(self._target, context)
        v = terms.v()
        J = terms.jacobian_translational(self._tip)  # 3 × nv
        return np.stack([J.T @ (p_WT - terms.position(self._tip)), -J.T @ (J @ v), -v])

    def CalcGeneralizedForces(self, context, terms) -> np.ndarray:
        """τ = τ_GC + Σ λ_i τ_i [N·m]."""
        lam = self._eval(self._priorities, context)
        return -terms.gravity_forces() + lam @ self.objective_torques(context, terms)


@dataclass
class _Built:
    diagram: object
    plant: object
    controller: ToyReachController
    tip: object


@functools.lru_cache(maxsize=4)
def _build(config: ToyReachConfig) -> _Built:
    # Built once per worker process and config; every goal gets a fresh context + simulator.
    builder = DiagramBuilder()
    sim = models.load(config.model, builder=builder, time_step=config.time_step)
    controller = builder.AddSystem(ToyReachController(models.load(config.model).plant))
    controller.set_name("toy_reach_controller")
    Connect(builder, sim.plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), sim.plant.get_actuation_input_port())
    builder.ExportInput(controller.GetInputPort("priorities"), "priorities")
    builder.ExportInput(controller.GetInputPort("target"), "target")
    diagram = builder.Build()
    return _Built(diagram, sim.plant, controller, sim.frame("tip"))


def worst_components(config: ToyReachConfig, plant=None) -> dict[str, float]:
    """d_max, t_max and b_max of the toy (see the module docstring)."""
    plant = plant if plant is not None else _build(config).plant
    b_max = config.t_max * float(np.mean(plant.GetEffortUpperLimits()))
    return {"d_end": config.d_max, "t_end": config.t_max, "b": b_max}


_WEIGHTS = dict(alpha=REACHING_ALPHA, beta=REACHING_BETA, gamma=REACHING_GAMMA)


def worst_score(config: ToyReachConfig) -> float:
    """Eq. 3.4 at (d_max, t_max, b_max)."""
    w = worst_components(config)
    return ReachingScore(w["d_end"], w["t_end"], w["b"], **_WEIGHTS)


def simulate_goal(config: ToyReachConfig, lam, goal: dict) -> GoalResult:
    """Simulates one reaching goal ``{"q0": [q1, q2], "target": [x, y]}`` and scores it (eq. 3.4).

    Raises:
        GoalDivergedError: a non-finite state or a simulator failure.
    """
    built = _build(config)
    diagram, plant = built.diagram, built.plant
    context = diagram.CreateDefaultContext()
    FixInput(diagram.GetInputPort("priorities"), context, lam)
    p_WT = np.array([goal["target"][0], goal["target"][1], 0.0])
    FixInput(diagram.GetInputPort("target"), context, p_WT)
    plant_context = plant.GetMyContextFromRoot(context)
    plant.SetPositions(plant_context, np.asarray(goal["q0"], dtype=float))
    q_low, q_high = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    v_high = plant.GetVelocityUpperLimits()
    torque_port = built.controller.get_torque_output_port()
    controller_context = built.controller.GetMyContextFromRoot(context)
    rest = RestDetector(config.rest_speed, config.rest_hold)
    times, torques, outcome = [], [], {}

    def monitor(root_context):
        t = root_context.get_time()
        x = plant.GetPositionsAndVelocities(plant_context)
        if not np.all(np.isfinite(x)):
            outcome["diverged"] = f"non-finite state at t = {t:.4g} s"
            return EventStatus.ReachedTermination(diagram, outcome["diverged"])
        q, v = x[: plant.num_positions()], x[plant.num_positions() :]
        if np.any(q < q_low) or np.any(q > q_high) or np.any(np.abs(v) > v_high):
            outcome["limit"] = f"joint limit exceeded at t = {t:.4g} s (q = {q}, v = {v})"
            return EventStatus.ReachedTermination(diagram, outcome["limit"])
        times.append(t)
        torques.append(torque_port.Eval(controller_context).copy())
        if rest.update(t, v):
            outcome["rest"] = rest.rest_since
            return EventStatus.ReachedTermination(diagram, "at rest")
        return EventStatus.Succeeded()

    simulator = Simulator(diagram, context)
    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(config.t_max)
    except RuntimeError as error:  # a Drake solver/integrator failure
        raise GoalDivergedError(f"simulator failed: {error}") from error
    if "diverged" in outcome:
        raise GoalDivergedError(outcome["diverged"])
    if "limit" in outcome:
        worst = worst_components(config, plant)
        return GoalResult(worst_score(config), worst, failed=True, reason=outcome["limit"])
    # Eq. 3.4's energy over the monitor's samples: one per plant step (time_step apart).
    b = (
        EnergyTerm(np.asarray(torques).T, config.time_step, plant.num_velocities())
        if torques
        else 0.0
    )
    if "rest" in outcome:
        p_tip = plant.CalcPointsPositions(
            plant_context, built.tip, np.zeros(3), plant.world_frame()
        ).ravel()
        d_end, t_end = float(np.linalg.norm(p_tip - p_WT)), float(outcome["rest"])
    else:  # not converged within t_max (thesis: d_end := d_max)
        d_end, t_end = config.d_max, config.t_max
    score = ReachingScore(d_end, t_end, b, **_WEIGHTS)
    return GoalResult(score, {"d_end": d_end, "t_end": t_end, "b": b})


def toy_goals(kind: str = "train") -> tuple[dict, ...]:
    """Deterministic goal sets: train 2 start postures × 2 targets, test 3 other goals."""
    if kind == "train":
        starts = ((0.3, 1.2), (-0.4, 1.6))  # [rad]
        targets = ((1.2, 0.9), (0.8, 1.0))  # [m], 0.2-0.7 m from the start tip positions
        return tuple({"q0": q0, "target": p} for q0 in starts for p in targets)
    return (
        {"q0": (0.0, 1.4), "target": (1.0, 1.0)},
        {"q0": (-0.2, 1.0), "target": (1.5, 0.2)},
        {"q0": (0.5, 1.3), "target": (0.4, 1.4)},
    )


def make_toy_experiment(**overrides) -> Experiment:
    """The toy reaching experiment (λ order EEP, EED, JD; λ_init deliberately untuned)."""
    config = overrides.pop("config", ToyReachConfig())
    settings = dict(
        name="toy_reach",
        objective_names=OBJECTIVES,
        lam_init=(15.0, 3.0, 1.0),
        train_goals=toy_goals("train"),
        test_goals=toy_goals("test"),
        simulate_goal="primo.analysis.learning.toy_goal:simulate_goal",
        worst_score=worst_score(config),
        config=config,
        worst_components=worst_components(config),
        episodes=4,
        trials=2,
        seed=1,
        description="2-link planar reaching toy (infrastructure tests and benchmarks)",
    )
    settings.update(overrides)
    return Experiment(**settings)


# The registry (learning.registry.EXPERIMENT_REGISTRY) declares this name for this module.
EXPERIMENTS = {"toy_reach": make_toy_experiment}
