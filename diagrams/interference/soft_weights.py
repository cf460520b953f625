"""Learned soft weights on planar4's two tasks: the ch. 3 weighted sum beside ch. 4's Ψ.

The comparison of issue 16 item 3 asks what a learned priority *matrix* gains over learned
*soft weights* (thesis ch. 3, sec. 3.2) on the same tasks. The soft-priority controller of
eq. 2.30, with the compensation added once at weight one (sec. 3.2: "Gravity Compensation (GC)
in joint-space is added with weight equal to one"), on planar4's tasks A and B reads

    τ = h + λ_A τ_A + λ_B τ_B ,    λ_A, λ_B ≥ 0 ,                                      (S.1)

with h = C q̇ − τ_g (eq. 2.9) and τ_i = J_iᵀ F_i the PD task torques (eq. 2.13, F_i without
the J M⁻¹ h term) that DynGHC projects. *The same task set*: the task torques are not
re-derived here; they are the ``task_torques`` output of the very
:class:`~primo.systems.controllers.dynghc.controller.DynGhcController` the Ψ runs use (same
``planar4_tasks`` specs, gains, targets, W = M⁻¹), run at Ψ = 0. With Ψ = 0 every A_i of
Alg. 1 is 0, so N'_i = I (eq. 4.28) and the output is [τ_A; τ_B] unprojected

    task_torques|_{Ψ=0} = [N'_A τ_A; N'_B τ_B] = [τ_A; τ_B] .                           (S.2)

:class:`~primo.systems.controllers.soft.task_weights.SoftTaskWeights` mixes them with the ch. 3
kernel (:func:`~primo.systems.controllers.soft.mixer.soft_priority_mix`, eq. 2.30 with GC := h at
weight one) and h from its own model (:class:`~primo.systems.dynamics.model_terms.ModelTerms`,
Drake's terms). Only the projection differs from the Ψ runs: λ = (1, 1) is DynGHC at Ψ = 0,
λ_B = 0 the A-only controller (both tested). ch. 3's own objectives
(:mod:`primo.systems.controllers.soft.objectives`) have a single end-effector task (EEP/EED,
impedance or without the J̇ q̇ term), so they could not give task B nor the same task law.

Task A's acceleration for the jerk term of eq. Ψ.2. DynGHC's ``A.acceleration`` output is the
acceleration of *its own* command, J_A M⁻¹ (τ_A + τ_B) + J̇_A q̇ at Ψ = 0; its ``coupling``
output holds ẍ_{i→A} = J_A M⁻¹ N'_i τ_i = J_A M⁻¹ τ_i (eq. 4.29, N'_i = I), so the command
(S.1) produces (M q̈ = τ − h, the controller's model)

    ẍ_A = J_A M⁻¹ (λ_A τ_A + λ_B τ_B) + J̇_A q̇ = ẍ_A|_{Ψ=0} + Σ_i (λ_i − 1) ẍ_{i→A} ,      (S.3)

computed from the two logged outputs (:func:`soft_task_acceleration`; tested against
J M⁻¹ (τ − h) + J̇ q̇ from Drake's own terms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from primo import models
from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.psi_goals import PSI_COST, goal_scenario, psi_cost_terms
from primo.diagrams.interference.schema import Planar4GhcScenario
from primo.diagrams.interference.tasks import checked_vector, planar4_tasks
from primo.diagrams.signals import log_arrays
from primo.diagrams.wall_time import SimulateOrReport
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.soft.task_weights import SoftTaskWeights
from primo.systems.core.errors import ConfigError
from primo.systems.core.ports import Connect

__all__ = [
    "MakePlanar4SoftWeightsDiagram", "Planar4SoftBuilt", "simulate_planar4_soft_goal",
    "soft_task_acceleration", "soft_weights_of",
]  # fmt: skip

_LOGGED = ("A.error", "B.error", "A.acceleration", "coupling")  # what eq. Ψ.2 with S.3 needs


def soft_weights_of(lam) -> np.ndarray:
    """λ = (λ_A, λ_B) of eq. S.1 as floats.

    Raises:
        ConfigError: not two finite numbers ≥ 0 (names ``lambda``).
    """
    values = np.asarray(lam, dtype=float).reshape(-1)
    if values.shape != (2,) or not np.all(np.isfinite(values) & (values >= 0.0)):
        raise ConfigError(
            f"soft weights need λ = (λ_A, λ_B), two finite numbers ≥ 0, got {values.tolist()}",
            key="lambda",
            value=values.tolist(),
        )
    return values




@dataclass(kw_only=True)
class Planar4SoftBuilt(BuiltDiagram):
    """The soft-weight planar4 loop.

    Attributes:
        tasks_controller: the DynGhcController at Ψ = 0 that gives the task torques (eq. S.2).
        weights_source: the ConstantVectorSource of λ (its value can change in a context).
    """

    tasks_controller: DynGhcController
    weights_source: ConstantVectorSource


def MakePlanar4SoftWeightsDiagram(
    scenario: Planar4GhcScenario, lam=(1.0, 1.0), *, log_ports=_LOGGED
) -> Planar4SoftBuilt:
    """One planar4 arm under eq. S.1 (one arm of ``planar4_ghc``'s plant, no rerun).

    Diagram::

        weights ──priorities──► SoftTaskWeights ──torque──► plant ──state──┐
        DynGhcController(Ψ = 0) ──task_torques──►  ▲   ▲                  │
                 ▲                                 └───┴── state ◄────────┘
                 └────────── state

    Args:
        scenario: the planar4_ghc scenario (model, time step, effort limit, gains, targets).
        lam: λ = (λ_A, λ_B).
        log_ports: the DynGhcController outputs logged as ``soft.<port>``.

    Raises:
        ConfigError: bad λ or scenario values; a ``controller_mass_error`` (this comparison
            runs the exact model).
    """
    lam = soft_weights_of(lam)
    if len(scenario.controller_mass_error):
        raise ConfigError(
            "controller_mass_error: the soft-weight comparison runs the exact model",
            key="controller_mass_error",
            value=scenario.controller_mass_error,
        )
    builder = DiagramBuilder()
    sim = models.load(
        scenario.model,
        builder=builder,
        time_step=scenario.time_step,
        effort_limit=scenario.effort_limit,
    )
    plant = sim.plant
    q0 = checked_vector(scenario.initial_q, plant.num_positions(), "initial_q")
    ctrl_model = models.load(scenario.model)
    tasks = builder.AddSystem(
        DynGhcController(ctrl_model.plant, planar4_tasks(scenario), np.zeros((2, 2)))
    )
    tasks.set_name("soft.tasks")
    mixer = builder.AddSystem(SoftTaskWeights(ctrl_model.plant, 2, lam))
    mixer.set_name("soft.weights")
    weights = builder.AddSystem(ConstantVectorSource(lam))
    weights.set_name("soft.lambda")
    state = plant.get_state_output_port()
    Connect(builder, state, tasks.get_state_input_port())
    Connect(builder, state, mixer.get_state_input_port())
    Connect(builder, tasks.get_task_torques_output_port(), mixer.get_task_torques_input_port())
    Connect(builder, weights.get_output_port(), mixer.get_priorities_input_port())
    Connect(builder, mixer.get_torque_output_port(), plant.get_actuation_input_port())
    period = scenario.logger.signal_period
    loggers = {
        f"soft.{port}": LogVectorOutput(tasks.GetOutputPort(port), builder, period)
        for port in log_ports
    }
    diagram = builder.Build()
    diagram.set_name("planar4_soft_weights")
    return Planar4SoftBuilt(
        diagram=diagram,
        plant=plant,
        controller=mixer,
        loggers=loggers,
        initial_q=q0,
        tasks_controller=tasks,
        weights_source=weights,
    )


def soft_task_acceleration(acceleration_a, coupling, lam) -> np.ndarray:
    """Eq. S.3: ẍ_A = ẍ_A|_{Ψ=0} + Σ_i (λ_i − 1) ẍ_{i→A} (2 × samples) [m/s²].

    Args:
        acceleration_a: the DynGhcController's ``A.acceleration`` at Ψ = 0 (2 × samples).
        coupling: its ``coupling`` (K·H = 8 × samples; block i, rows 0–1: ẍ_{i→A}).
        lam: λ = (λ_A, λ_B).
    """
    lam = soft_weights_of(lam)
    blocks = np.asarray(coupling).reshape(2, 4, -1)[:, :2, :]  # [i, A's rows, samples]
    return np.asarray(acceleration_a) + np.einsum("i,ijk->jk", lam - 1.0, blocks)


def simulate_planar4_soft_goal(
    config: Planar4GhcScenario, lam, goal: dict, cost=PSI_COST
) -> dict:
    """One goal under eq. S.1: the eq. Ψ.2 cost and its terms (as ``simulate_planar4_psi_goal``).

    Args:
        config: the ``planar4_ghc`` scenario.
        lam: (λ_A, λ_B).
        goal: ``{"target_a": [y, z], "target_b": [y, z], "initial_q": [4 angles]}``.
        cost: the weights of eq. Ψ.2.

    Raises:
        ConfigError: bad λ, goal keys or scenario values (before simulating).
    """
    lam = soft_weights_of(lam)
    scenario = goal_scenario(config, goal)
    built = MakePlanar4SoftWeightsDiagram(scenario, lam)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    simulator, error = SimulateOrReport(built.diagram, context, scenario.duration)
    root = simulator.get_context()
    t, e_a = log_arrays(built, "soft.A.error", root)
    _, e_b = log_arrays(built, "soft.B.error", root)
    _, a_a = log_arrays(built, "soft.A.acceleration", root)
    _, coupling = log_arrays(built, "soft.coupling", root)
    acc_a = soft_task_acceleration(a_a, coupling, lam) if t.size else a_a
    return psi_cost_terms(t, e_a, e_b, acc_a, built.plant.num_velocities(), cost, error)

