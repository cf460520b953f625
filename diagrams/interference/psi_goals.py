"""Goal simulations for learning the priority matrix Ψ of planar4 (thesis ch. 6, direction 1).

The thesis's first future direction: learn the continuous priority matrices of ch. 4 with the
optimization of ch. 3. The controlled system is the ``planar4_ghc`` loop (secs. 4.4.3–4.4.4:
the 4-DOF point-mass arm, DynGHC with W = M⁻¹, task A = tip (y, z), task B = end of link 2
(y, z), PD K, D) with a free priority matrix

    Ψ = [[0, α_AB], [α_BA, 0]] ,    α_AB, α_BA ∈ [0, 1]                              (Ψ.1)

(eq. 4.25/4.29: α_AB = 0, α_BA = 1 is the strict hierarchy A ▷ B; the ``planar4_ghc``
scenario ties α_BA = 1 − α_AB, here both entries are free). A *goal* is a pair of targets and a
start posture; targets the arm cannot reach together make the tasks conflict, so Ψ decides
how the conflict is shared.

Score (the ch. 3 cost terms of :mod:`primo.systems.controllers.soft.goal_costs`, eq. 3.6 with
two tracking criteria): over the run, with Δt the logging period and D = 4 joints,

    c = Σ_t (w_A ‖e_A(t)‖ + w_B ‖e_B(t)‖) Δt + (β/D) Σ_t ‖ẍ_A(t) − ẍ_A(t−1)‖ Δt ,     (Ψ.2)

the first terms :func:`TrackingTerm` of each task's error norm, the last the jerk term
(:func:`DisplacementTerm` of task A's acceleration); the goal score is s = −c (as the COMAN
experiments'). The weights say what matters: the primary task A (w_A = 1) more than B
(:data:`PSI_COST` defaults). A run that ends in an error (a solver failure) scores
``cost_max``.

The priority vector the learning loop optimizes is λ = (α_AB, α_BA); CMA-ES samples λ ≥ 0
(the experiment's lower bound) and a value above 1 is clipped to 1 (:func:`psi_of`: a flat
region of the cost, documented rather than hidden).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from primo.diagrams.interference.build import MakePlanar4GhcDiagram
from primo.diagrams.interference.schema import LwrPrioritySwapScenario, Planar4GhcScenario
from primo.diagrams.interference.tasks import run_label
from primo.diagrams.signals import log_arrays
from primo.diagrams.wall_time import SimulateOrReport
from primo.systems.controllers.soft.goal_costs import DisplacementTerm, TrackingTerm
from primo.systems.core.errors import ConfigError

__all__ = [
    "PSI_COST", "PsiCost", "dynghc_goal_scenario", "goal_scenario", "psi_cost_terms", "psi_of",
    "simulate_planar4_psi_goal",
]  # fmt: skip


@dataclass(frozen=True)
class PsiCost:
    """The weights of eq. Ψ.2.

    Attributes:
        w_a: task A's tracking weight [1/(m·s)].
        w_b: task B's tracking weight [1/(m·s)].
        beta_jerk: the jerk weight β (divided by D) [s²/m].
        cost_max: the cost of a run that ended in an error.
    """

    w_a: float = 1.0
    w_b: float = 0.3
    beta_jerk: float = 1e-3
    cost_max: float = 100.0


PSI_COST = PsiCost()
_LOGGED = ("A.error", "B.error", "A.acceleration")  # what eq. Ψ.2 needs


def learned_pair(lam, what: str) -> np.ndarray:
    """λ as two finite numbers (the Ψ and swap learners' parameters), or ConfigError ``lambda``.

    ``what`` names the pair in the message (e.g. ``"Ψ learning needs λ = (α_AB, α_BA)"``).
    """
    values = np.asarray(lam, dtype=float).reshape(-1)
    if values.shape != (2,) or not np.all(np.isfinite(values)):
        raise ConfigError(
            f"{what}, two finite numbers, got {values.tolist()}",
            key="lambda",
            value=values.tolist(),
        )
    return values


def psi_of(lam) -> np.ndarray:
    """Ψ of eq. Ψ.1 from λ = (α_AB, α_BA), each clipped to [0, 1].

    Raises:
        ConfigError: not two finite numbers.
    """
    values = learned_pair(lam, "Ψ learning needs λ = (α_AB, α_BA)")
    a_ab, a_ba = np.clip(values, 0.0, 1.0)
    return np.array([[0.0, a_ab], [a_ba, 0.0]])


def dynghc_goal_scenario(
    scenario: Planar4GhcScenario | LwrPrioritySwapScenario,
    goal: dict,
    goal_keys: tuple[str, ...],
    **fields,
) -> Planar4GhcScenario | LwrPrioritySwapScenario:
    """``scenario`` with the goal's ``goal_keys`` replaced, one DynGHC weighting, no Rerun.

    The shape every goal simulation of this package shares (Ψ goals here, swap goals in
    :mod:`primo.diagrams.interference.swap_goals`): a key the goal omits keeps the scenario's
    value; ``fields`` are the caller's further dataclass fields (its free parameters).

    Args:
        scenario: a scenario dataclass with ``weightings``, ``logger`` and the ``goal_keys``.
        goal: the goal's values, by key (a subset of ``goal_keys``).
        goal_keys: the keys a goal may set.
        **fields: further fields to replace.

    Raises:
        ConfigError: a goal key not in ``goal_keys`` (key: the first unknown one).
    """
    unknown = set(goal) - set(goal_keys)
    if unknown:
        raise ConfigError(
            f"unknown goal keys {sorted(unknown)} ({', '.join(goal_keys)})",
            key=sorted(unknown)[0],
        )
    replaced = {key: list(goal.get(key, getattr(scenario, key))) for key in goal_keys}
    return dataclasses.replace(
        scenario,
        **replaced,
        **fields,
        weightings=["dynghc"],
        logger=dataclasses.replace(scenario.logger, rerun=False),
    )


def goal_scenario(scenario: Planar4GhcScenario, goal: dict) -> Planar4GhcScenario:
    """One DynGHC run of ``scenario`` with the goal's targets and start posture."""
    return dynghc_goal_scenario(scenario, goal, ("target_a", "target_b", "initial_q"), alphas=[0.0])


def simulate_planar4_psi_goal(config: Planar4GhcScenario, lam, goal: dict, cost=PSI_COST) -> dict:
    """One goal under Ψ(λ): the eq. Ψ.2 cost and its terms (plain floats).

    Args:
        config: the ``planar4_ghc`` scenario (its plant, gains, duration, logging).
        lam: (α_AB, α_BA).
        goal: ``{"target_a": [y, z], "target_b": [y, z], "initial_q": [4 angles]}``.
        cost: the weights of eq. Ψ.2.

    Returns:
        ``cost``, ``tracking_a``, ``tracking_b``, ``jerk``, ``final_error_a``,
        ``final_error_b`` [m], ``failed``, ``reason``.

    Raises:
        ConfigError: bad λ, goal keys or scenario values (before simulating).
    """
    psi = psi_of(lam)
    scenario = goal_scenario(config, goal)
    built = MakePlanar4GhcDiagram(scenario, log_ports=_LOGGED)
    label = run_label("dynghc", 0.0)
    context = built.diagram.CreateDefaultContext()
    source = built.priority_sources[label]
    source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
        psi.reshape(-1)
    )
    built.set_initial_state(context)
    simulator, error = SimulateOrReport(built.diagram, context, scenario.duration)
    root = simulator.get_context()
    t, e_a = log_arrays(built, f"{label}.A.error", root)
    _, e_b = log_arrays(built, f"{label}.B.error", root)
    _, a_a = log_arrays(built, f"{label}.A.acceleration", root)
    D = built.plant.num_velocities() // len(built.runs)
    return psi_cost_terms(t, e_a, e_b, a_a, D, cost, error)


def psi_cost_terms(t, e_a, e_b, acc_a, dofs: int, cost=PSI_COST, error: str = "") -> dict:
    """The eq. Ψ.2 cost and its terms from one run's logged signals (plain floats).

    Args:
        t: the sample times [s].
        e_a: task A's error x̃_A (2 × samples) [m].
        e_b: task B's error x̃_B (2 × samples) [m].
        acc_a: task A's acceleration ẍ_A (2 × samples) [m/s²].
        dofs: D, the arm's number of joints (the jerk weight is β/D).
        cost: the weights of eq. Ψ.2.
        error: the simulation's error ("" when it ended normally).

    Returns:
        ``cost``, ``tracking_a``, ``tracking_b``, ``jerk``, ``final_error_a``,
        ``final_error_b`` [m], ``failed``, ``reason`` (a failed run costs ``cost.cost_max``).
    """
    if error or t.size < 2:
        return {
            "cost": cost.cost_max, "tracking_a": np.nan, "tracking_b": np.nan, "jerk": np.nan,
            "final_error_a": np.nan, "final_error_b": np.nan,
            "failed": True, "reason": error or "no samples",
        }  # fmt: skip
    dt = float(np.median(np.diff(t)))
    norm_a, norm_b = np.linalg.norm(e_a, axis=0), np.linalg.norm(e_b, axis=0)
    terms = {
        "tracking_a": TrackingTerm(norm_a, dt, cost.w_a),
        "tracking_b": TrackingTerm(norm_b, dt, cost.w_b),
        "jerk": DisplacementTerm(acc_a, dt, cost.beta_jerk / dofs),
    }
    return {
        "cost": float(sum(terms.values())),
        **terms,
        "final_error_a": float(norm_a[-1]),
        "final_error_b": float(norm_b[-1]),
        "failed": False,
        "reason": "",
    }
