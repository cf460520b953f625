"""Rest states of the interference experiments: initial states and linearization points.

- ``planar4_ghc``: the target equilibrium (both targets reached, at rest), found by inverse
  kinematics from q0 — the state the DynGHC runs converge to. At e = 0 every task torque is
  zero, so it is an equilibrium for every Ψ and both weightings.
- ``lwr_priority_swap``: the experiment starts from the state a settle run under Ψ_{A▷B▷C}
  reaches (settle_rest_state); its linearization point is the posture C with the A and B
  targets moved to the posture's own end-effector and elbow positions (all tasks satisfied).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.schema import LwrPrioritySwapScenario, Planar4GhcScenario
from primo.diagrams.interference.tasks import (
    PSI_A_B_C,
    checked_vector,
    lwr_tasks,
    weighting_of,
)
from primo.diagrams.simulate import SimulateBuilt
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.core.errors import PrimoError
from primo.systems.core.ports import Connect


class EquilibriumError(PrimoError, RuntimeError):
    """No rest equilibrium was found where one was expected (names the scenario, residual)."""


def planar4_target_equilibrium(scenario: Planar4GhcScenario) -> np.ndarray:
    """q* with both tasks at their targets (inverse kinematics from q0, least squares).

    Raises:
        EquilibriumError: the targets are not reachable (residual > 1e-10 m).
    """
    from scipy.optimize import least_squares  # lazy: ≈ 0.26 s, for linearization only

    model = models.load(scenario.model)
    plant = model.plant
    context = plant.CreateDefaultContext()
    tip, link2 = model.frame("tip"), model.frame("link2_end")
    target = np.r_[
        checked_vector(scenario.target_a, 2, "target_a"),
        checked_vector(scenario.target_b, 2, "target_b"),
    ]

    def residual(q):
        plant.SetPositions(context, q)
        p_a = tip.CalcPoseInWorld(context).translation()[1:]
        p_b = link2.CalcPoseInWorld(context).translation()[1:]
        return np.r_[p_a, p_b] - target

    q0 = checked_vector(scenario.initial_q, plant.num_positions(), "initial_q")
    result = least_squares(residual, q0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    if np.max(np.abs(result.fun)) > 1e-10:
        raise EquilibriumError(
            f"planar4_ghc: the targets are not reachable (residual {np.max(np.abs(result.fun))})"
        )
    return result.x


def settle_rest_state(
    model_name: str,
    tasks: list[TaskSpec],
    priorities: np.ndarray,
    weighting: str,
    start_q: np.ndarray,
    settle_duration: float,
) -> tuple[np.ndarray, float]:
    """The rest state the (Dyn)GHC loop settles to from ``start_q`` under constant Ψ.

    A settle simulation (discrete 1 ms plant) of ``settle_duration``; returns (q, ‖q̇‖ at the
    end [rad/s]). No Newton polish: with conflicting Cartesian targets the lower task's optimum
    is a kinematic singularity (the LWR's forearm stretched towards the elbow target, q6 = 0),
    where Alg. 2's ε-rank decision switches and Σ N'_i τ_i is not smooth.

    Args:
        model_name: the registered model of the simulated plant and the controller's model.
        tasks: the controller's tasks.
        priorities: the constant Ψ (K × K).
        weighting: the controller weighting (``inverse_inertia`` | ``identity``).
        start_q: the settle run's initial positions [rad].
        settle_duration: its length [s]; ≤ 0 returns ``start_q`` at once.
    """
    ctrl_model = models.load(model_name)
    q = np.asarray(start_q, dtype=float)
    if settle_duration <= 0:
        return q, 0.0
    builder = DiagramBuilder()
    sim = models.load(model_name, builder=builder, time_step=1e-3)
    controller = builder.AddSystem(DynGhcController(ctrl_model.plant, tasks, priorities, weighting))
    Connect(builder, sim.plant.get_state_output_port(), controller.get_state_input_port())
    Connect(builder, controller.get_torque_output_port(), sim.plant.get_actuation_input_port())
    built = BuiltDiagram(
        diagram=builder.Build(), plant=sim.plant, controller=controller, initial_q=q
    )
    simulator, _ = SimulateBuilt(built, settle_duration)
    plant_context = sim.plant.GetMyContextFromRoot(simulator.get_context())
    return sim.plant.GetPositions(plant_context), float(
        np.linalg.norm(sim.plant.GetVelocities(plant_context))
    )


def lwr_initial_state(
    scenario: LwrPrioritySwapScenario, weighting: str
) -> tuple[np.ndarray, float]:
    """The experiment's initial (settled) state under Ψ_{A▷B▷C} for one weighting label."""
    start = (
        checked_vector(scenario.start_q, 7, "start_q")
        if scenario.start_q
        else checked_vector(scenario.posture, 7, "posture")
    )
    return settle_rest_state(
        scenario.model,
        lwr_tasks(scenario),
        PSI_A_B_C,
        weighting_of(weighting, "weightings"),
        start,
        scenario.settle_duration,
    )


def lwr_consistent_tasks(scenario: LwrPrioritySwapScenario) -> tuple[list[TaskSpec], np.ndarray]:
    """The tasks with the A and B targets moved to the posture's own ee/elbow positions.

    At q = posture, v = 0 every task error is zero, so it is an equilibrium for any Ψ and both
    weightings (the linearization point of ``primo linearize lwr_priority_swap``). The
    experiment's own initial state is no use there: with conflicting targets the elbow's
    optimum under A ▷ B is the stretched-forearm singularity (q6 = 0), where Alg. 2's ε-rank
    decision switches, so Σ N'_i τ_i is not differentiable there.
    """
    model = models.load(scenario.model)
    context = model.plant.CreateDefaultContext()
    q_star = checked_vector(scenario.posture, 7, "posture")
    model.plant.SetPositions(context, q_star)
    p_ee = model.frame("ee").CalcPoseInWorld(context).translation()
    p_elbow = model.frame("elbow").CalcPoseInWorld(context).translation()
    tasks = lwr_tasks(scenario)
    tasks[0] = replace(tasks[0], target=tuple(p_ee))
    tasks[1] = replace(tasks[1], target=tuple(p_elbow))
    return tasks, q_star
