"""Goal simulations for learning the transition times of the lwr priority swap (issue 16 item 3).

The thesis's first future direction (ch. 6) applied to the continuous swap of sec. 4.4.5: the
``lwr_priority_swap`` loop (the KUKA LWR, DynGHC, tasks A = end-effector, B = elbow, C =
posture, conflicting targets) starts at rest under Ψ_{A▷B▷C} (eq. 4.34) and swaps A and B with
the sigmoid of eqs. 4.35–4.36 on [t₁, t₂]. Here t₁ and the duration T = t₂ − t₁ are the
learned parameters,

    λ = (t₁, T) ,   t₁ ∈ [0, t₁_max] ,   T ∈ [T_min, T_max]   [s]                      (W.1)

(:class:`SwapSetup`: values above the range are clipped to it, 0 ≤ T < T_min is raised to
T_min; a negative or non-finite λ raises ConfigError). A *goal* is an end-effector target
(task A) and an elbow target (task B); the run starts at the rest state the scenario's settle
run finds for these targets (:func:`primo.diagrams.interference.equilibria.lwr_initial_state`).

Score (the ch. 3 cost terms of :mod:`primo.systems.controllers.soft.goal_costs`): over the
run, with Δt the logging period and D = 7 joints,

    c = Σ_t (w_A ‖e_A(t)‖ + w_B ‖e_B(t)‖) Δt + (β/D) Σ_t ‖ẍ_AB(t) − ẍ_AB(t−1)‖ Δt
        + γ (t₁ + T) ,                                                             (W.2)

the first two terms eq. 3.6's tracking term (``TrackingTerm``) of each task's error norm, the
third eq. 3.6's jerk term (``DisplacementTerm``) of the stacked accelerations ẍ_AB = (ẍ_A, ẍ_B)
of both swapped tasks (both through eq. Ψ.2's :func:`psi_cost_terms`), the last a penalty on
the swap's end time t₂ (the swap is the request: "never swap" costs γ t₂ → large, "swap
instantly" costs the jerk of the abrupt change of hierarchy). A run that ends in an error
scores ``cost_max``. The goal score is s = −c.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from primo.diagrams.interference.build import MakeLwrPrioritySwapDiagram
from primo.diagrams.interference.psi_goals import (
    PsiCost,
    dynghc_goal_scenario,
    learned_pair,
    psi_cost_terms,
)
from primo.diagrams.interference.schema import LwrPrioritySwapScenario
from primo.diagrams.signals import log_arrays
from primo.diagrams.wall_time import SimulateOrReport
from primo.systems.core.errors import ConfigError

__all__ = [
    "SWAP_COST", "SwapCost", "SwapSetup", "swap_cost_terms", "swap_goal_scenario", "swap_times",
    "simulate_lwr_swap_goal",
]  # fmt: skip


@dataclass(frozen=True)
class SwapCost(PsiCost):
    """The weights of eq. W.2: eq. Ψ.2's (:class:`PsiCost`) and the swap time's.

    Attributes:
        w_b: task B's tracking weight [1/(m·s)], as task A's (B is primary after the swap).
        beta_jerk: the jerk weight β (divided by D) [s/m]; 10 makes the jerk of a 20 ms swap
            ≈ 0.1, a quarter of the 3 s run's tracking cost.
        gamma_time: the weight γ of the swap's end time t₁ + T [1/s].
    """

    w_b: float = 1.0
    beta_jerk: float = 10.0
    gamma_time: float = 0.05


SWAP_COST = SwapCost()


@dataclass(frozen=True)
class SwapSetup:
    """The goal simulation's configuration: the scenario, the ranges of eq. W.1, the cost.

    Attributes:
        scenario: the ``lwr_priority_swap`` scenario (its plant, gains, duration, logging).
        t1_max: the latest swap start t₁ [s].
        T_min: the shortest swap duration T [s].
        T_max: the longest swap duration T [s]; t₁_max + T_max ≤ the run's duration.
        cost: the weights of eq. W.2.
    """

    scenario: LwrPrioritySwapScenario
    t1_max: float
    T_min: float
    T_max: float
    cost: SwapCost = SWAP_COST

    def __post_init__(self):
        if not 0.0 < self.T_min <= self.T_max:
            raise ConfigError(
                f"swap duration range needs 0 < T_min ≤ T_max, got [{self.T_min}, {self.T_max}]",
                key="T_min",
                value=self.T_min,
            )
        if not 0.0 <= self.t1_max or self.t1_max + self.T_max > self.scenario.duration:
            raise ConfigError(
                f"the latest swap ends at t1_max + T_max = {self.t1_max + self.T_max} s, after "
                f"the run's duration {self.scenario.duration} s",
                key="duration",
                value=self.scenario.duration,
            )


_LOGGED = ("A.error", "B.error", "A.acceleration", "B.acceleration")  # what eq. W.2 needs


def swap_times(setup: SwapSetup, lam) -> tuple[float, float]:
    """(t₁, T) of eq. W.1 from λ, clipped to the setup's ranges [s].

    Raises:
        ConfigError: not two finite numbers (key ``lambda``), a negative start (key
            ``transition_start``) or a negative duration (key ``transition_duration``).
    """
    values = learned_pair(lam, "swap learning needs λ = (t1, T) [s]")
    for value, key in zip(values, ("transition_start", "transition_duration"), strict=True):
        if value < 0.0:
            raise ConfigError(f"negative {key} {value} s", key=key, value=float(value))
    t1 = min(float(values[0]), setup.t1_max)
    T = min(max(float(values[1]), setup.T_min), setup.T_max)
    return t1, T


def swap_goal_scenario(
    scenario: LwrPrioritySwapScenario, goal: dict, t1: float, T: float
) -> LwrPrioritySwapScenario:
    """One DynGHC swap run of ``scenario`` with the goal's targets, swapping on [t₁, t₁ + T]."""
    return dynghc_goal_scenario(
        scenario,
        goal,
        ("ee_target", "elbow_target"),
        transition_start=float(t1),
        transition_durations=[float(T)],
    )


def simulate_lwr_swap_goal(setup: SwapSetup, lam, goal: dict) -> dict:
    """One goal under the swap (t₁, T) = λ: the eq. W.2 cost and its terms (plain floats).

    Args:
        setup: the scenario, the ranges of eq. W.1 and the weights of eq. W.2.
        lam: (t₁, T) [s].
        goal: ``{"ee_target": [x, y, z], "elbow_target": [x, y, z]}`` [m] (either optional).

    Returns:
        :func:`swap_cost_terms`' dict plus the clipped ``t1`` and ``T`` [s].

    Raises:
        ConfigError: bad λ, goal keys or scenario values (before simulating).
    """
    t1, T = swap_times(setup, lam)
    scenario = swap_goal_scenario(setup.scenario, goal, t1, T)
    built = MakeLwrPrioritySwapDiagram(scenario)
    label = built.runs[0][2]
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    simulator, error = SimulateOrReport(built.diagram, context, scenario.duration)
    root = simulator.get_context()
    signals = {port: log_arrays(built, f"{label}.{port}", root) for port in _LOGGED}
    t = signals["A.error"][0]
    acc = np.vstack([signals["A.acceleration"][1], signals["B.acceleration"][1]])
    D = built.plant.num_velocities() // len(built.runs)
    terms = swap_cost_terms(
        t, signals["A.error"][1], signals["B.error"][1], acc, D, t1 + T, setup.cost, error
    )
    return {**terms, "t1": t1, "T": T}


def swap_cost_terms(
    t, e_a, e_b, acc_ab, dofs: int, t_end: float, cost=SWAP_COST, error: str = ""
) -> dict:
    """The eq. W.2 cost and its terms from one run's logged signals (plain floats).

    The tracking and jerk terms are eq. Ψ.2's (:func:`psi_cost_terms`, here with both tasks'
    accelerations), plus the swap time's term γ (t₁ + T).

    Args:
        t: the sample times [s].
        e_a: task A's error x̃_A (3 × samples) [m].
        e_b: task B's error x̃_B (3 × samples) [m].
        acc_ab: the stacked accelerations (ẍ_A, ẍ_B) (6 × samples) [m/s²].
        dofs: D, the arm's number of joints (the jerk weight is β/D).
        t_end: the swap's end time t₁ + T [s].
        cost: the weights of eq. W.2.
        error: the simulation's error ("" when it ended normally).

    Returns:
        ``cost``, ``tracking_a``, ``tracking_b``, ``jerk``, ``duration``, ``final_error_a``,
        ``final_error_b`` [m], ``failed``, ``reason`` (a failed run costs ``cost.cost_max``).
    """
    terms = psi_cost_terms(t, e_a, e_b, acc_ab, dofs, cost, error)
    if terms["failed"]:
        return {**terms, "duration": math.nan}
    duration = float(cost.gamma_time * t_end)
    return {**terms, "cost": terms["cost"] + duration, "duration": duration}
