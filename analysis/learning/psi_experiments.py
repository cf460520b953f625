"""Learning the priority matrix Ψ (thesis ch. 6, future direction 1): the planar4 experiment.

CMA-ES (the ch. 3 loop, :mod:`primo.analysis.learning.loop`) over the two free entries
λ = (α_AB, α_BA) of planar4's Ψ (eq. Ψ.1 of :mod:`primo.diagrams.interference.psi_goals`),
scored with the ch. 3 cost terms (eq. Ψ.2) on goal sets of conflicting target pairs:

======================  ========================================================================
name                    experiment
======================  ========================================================================
``planar4_psi``         8 training / 8 test goals, 10 episodes × 2 trials (6 roll-outs each)
``planar4_psi_short``   0.3 s runs, 2 / 2 goals, 2 episodes, 1 trial (the default test suite)
``planar4_soft``        the same goals, cost and budget, CMA-ES over the soft weights λ =
                        (λ_A, λ_B) of eq. S.1 (:mod:`primo.diagrams.interference.soft_weights`)
``planar4_soft_short``  the short version of ``planar4_soft`` (:func:`soft_twin`)
======================  ========================================================================

Goals (:func:`psi_goals`): task A's target (the tip) at radius r_A and angle θ from the
base, task B's (the end of link 2) at 0.8 m and angle θ + δ; links 3 and 4 span 1 m, so pairs
farther apart than that conflict. The training and test sets use different θ and δ.

The report of ``planar4_psi`` (:func:`primo.analysis.learning.psi_comparison.write_report`, run
by ``primo learn`` after the generic outputs) learns the soft weights (``planar4_soft``, same
budget) and compares on the held-out test goals the strict hierarchies, the best hand-set Ψ of
a 5 × 5 grid, the learned Ψ and the learned soft weights (``psi_comparison.md``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from primo.analysis.learning.experiment import Experiment, GoalResult
from primo.diagrams.interference.psi_goals import PSI_COST, simulate_planar4_psi_goal
from primo.diagrams.interference.soft_weights import simulate_planar4_soft_goal
from primo.diagrams.registry import load_scenario
from primo.systems.core.errors import ConfigError

SIMULATE = {
    "psi": "primo.analysis.learning.psi_experiments:simulate_psi_goal",
    "soft": "primo.analysis.learning.psi_experiments:simulate_soft_goal",
}
REPORT = "primo.analysis.learning.psi_comparison:write_report"
PSI_NAMES = ("alpha_AB", "alpha_BA")
LINK2_RADIUS = 0.8  # [m] the end of link 2 with links 1, 2 stretched (0.5 m each) less a bend


def _goal_result(result: dict) -> GoalResult:
    keys = ("cost", "tracking_a", "tracking_b", "jerk")
    components = {key: float(result[key]) for key in keys if math.isfinite(result[key])}
    return GoalResult(-float(result["cost"]), components, bool(result["failed"]), result["reason"])


def simulate_psi_goal(config, lam, goal: dict) -> GoalResult:
    """The score −c (eq. Ψ.2) of one goal under Ψ(λ); components: the cost and its terms."""
    return _goal_result(simulate_planar4_psi_goal(config, lam, goal))


def simulate_soft_goal(config, lam, goal: dict) -> GoalResult:
    """The score −c (eq. Ψ.2) of one goal under the soft weights λ (eq. S.1)."""
    return _goal_result(simulate_planar4_soft_goal(config, lam, goal))


def psi_goals(radii, angles_deg, offsets_deg, initial_q) -> list[dict]:
    """Target pairs: A at (r, θ), B at (0.8 m, θ + δ) in the y-z plane, from ``initial_q``."""
    goals = []
    for r in radii:
        for theta in np.radians(angles_deg):
            for delta in np.radians(offsets_deg):
                a = [r * math.cos(theta), r * math.sin(theta)]
                b = [LINK2_RADIUS * math.cos(theta + delta), LINK2_RADIUS * math.sin(theta + delta)]
                goals.append({"target_a": a, "target_b": b, "initial_q": list(initial_q)})
    return goals


def make_psi_experiment(
    *,
    name: str = "planar4_psi",
    episodes: int = 10,
    trials: int = 2,
    overrides=(),
    short: bool = False,
    **settings,
) -> Experiment:
    """The planar4 Ψ experiment (module docstring).

    Args:
        name: the experiment name.
        episodes: CMA-ES episodes per trial.
        trials: independent trials.
        overrides: ``planar4_ghc`` scenario overrides (``key=value``).
        short: 2 training and 2 test goals (the test suite's version).
        **settings: other :class:`Experiment` fields.
    """
    scenario = load_scenario("planar4_ghc", list(overrides))
    q0 = scenario.initial_q
    train = psi_goals((1.3, 1.7), (150.0, 210.0), (-45.0, 45.0), q0)
    test = psi_goals((1.4, 1.6), (165.0, 195.0), (-70.0, 70.0), q0)
    if short:
        train, test = train[:: len(train) // 2], test[:: len(test) // 2]
    return Experiment(
        name=name,
        objective_names=PSI_NAMES,
        lam_init=(0.5, 0.5),
        train_goals=tuple(train),
        test_goals=tuple(test),
        simulate_goal=SIMULATE["psi"],
        worst_score=-PSI_COST.cost_max,
        config=scenario,
        worst_components={"cost": PSI_COST.cost_max},
        episodes=episodes,
        trials=trials,
        description="planar4 Ψ = [[0, α_AB], [α_BA, 0]] (thesis ch. 6, direction 1)",
        report=REPORT,
        **settings,
    )


def planar4_psi() -> Experiment:
    """``planar4_psi``: 8 / 8 goals, 10 episodes × 2 trials."""
    return make_psi_experiment()


def planar4_psi_short() -> Experiment:
    """``planar4_psi_short``: 0.3 s runs, 2 / 2 goals, 2 episodes of 4 roll-outs, 1 trial."""
    return make_psi_experiment(
        name="planar4_psi_short",
        episodes=2,
        trials=1,
        popsize=4,
        overrides=("duration=0.3",),
        short=True,
    )


def soft_twin(experiment: Experiment) -> Experiment:
    """The soft-weight experiment of a Ψ experiment: its goals, scenario, cost and budget.

    Everything but what is learned is the Ψ experiment's (goals, scenario, episodes, trials,
    seed, popsize, σ₀ factor, eq. 3.2's std weight, worst score): λ = (λ_A, λ_B) of eq. S.1
    from λ_init = (1, 1), the unit task torques (DynGHC at Ψ = 0), so σ₀ = 0.2. Named
    ``<name>`` with ``psi`` replaced by ``soft``; no report.

    Raises:
        ConfigError: ``experiment`` does not learn (α_AB, α_BA) with :func:`simulate_psi_goal`.
    """
    if experiment.objective_names != PSI_NAMES or experiment.simulate_goal != SIMULATE["psi"]:
        raise ConfigError(
            f"experiment {experiment.name!r} is no planar4 Ψ experiment (objectives "
            f"{list(experiment.objective_names)}, simulate_goal {experiment.simulate_goal!r})",
            key="experiment",
            value=experiment.name,
        )
    name = experiment.name.replace("psi", "soft") if "psi" in experiment.name else None
    return dataclasses.replace(
        experiment,
        name=name or f"{experiment.name}_soft",
        objective_names=("lambda_A", "lambda_B"),
        lam_init=(1.0, 1.0),
        simulate_goal=SIMULATE["soft"],
        description="planar4 soft weights τ = h + λ_A τ_A + λ_B τ_B (ch. 3 on Ψ's tasks)",
        report=None,
    )


def planar4_soft() -> Experiment:
    """``planar4_soft``: ``planar4_psi``'s goals, cost and budget, soft weights (eq. S.1)."""
    return soft_twin(planar4_psi())


def planar4_soft_short() -> Experiment:
    """``planar4_soft_short``: the soft twin of ``planar4_psi_short``."""
    return soft_twin(planar4_psi_short())


# The registry (learning.registry.EXPERIMENT_REGISTRY) declares these names for this module.
EXPERIMENTS = {
    factory.__name__: factory
    for factory in (planar4_psi, planar4_psi_short, planar4_soft, planar4_soft_short)
}
