"""Learning the priority matrix Ψ (thesis ch. 6, future direction 1): the planar4 experiment.

CMA-ES (the ch. 3 loop, :mod:`primo.analysis.learning.loop`) over the two free entries
λ = (α_AB, α_BA) of planar4's Ψ (eq. Ψ.1 of :mod:`primo.diagrams.interference.psi_goals`),
scored with the ch. 3 cost terms (eq. Ψ.2) on goal sets of conflicting target pairs:

=====================  =========================================================================
name                   experiment
=====================  =========================================================================
``planar4_psi``        8 training / 8 test goals, 10 episodes × 2 trials (6 roll-outs each)
``planar4_psi_short``  0.5 s runs, 2 / 2 goals, 2 episodes, 1 trial (the default test suite)
=====================  =========================================================================

Goals (:func:`psi_goals`): task A's target (the tip) at radius r_A and angle θ from the
base, task B's (the end of link 2) at 0.8 m and angle θ + δ; links 3 and 4 span 1 m, so pairs
farther apart than that conflict. The training and test sets use different θ and δ.

The report (:func:`write_report`, run by ``primo learn`` after the generic outputs) compares on
the held-out test goals, by the eq. 3.2 roll-out cost of their scores: the strict hierarchy
A ▷ B (α_AB = 0, α_BA = 1), the best hand-set Ψ of ``planar4_ghc``'s one-parameter family
(α_BA = 1 − α_AB, α_AB on a grid of 11 — 3 for the short version — chosen on the training
goals) and the learned Ψ (the
median over trials of each trial's best λ), in ``psi_comparison.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.experiment import Experiment, GoalResult
from primo.analysis.learning.outputs import _write_table
from primo.analysis.learning.registry import resolve_experiment
from primo.diagrams.interference.psi_goals import PSI_COST, psi_of, simulate_planar4_psi_goal
from primo.diagrams.registry import load_scenario

SIMULATE = "primo.analysis.learning.psi_experiments:simulate_psi_goal"
REPORT = "primo.analysis.learning.psi_experiments:write_report"
LINK2_RADIUS = 0.8  # [m] the end of link 2 with links 1, 2 stretched (0.5 m each) less a bend
HAND_SET_GRID = np.linspace(0.0, 1.0, 11)  # α_AB of the one-parameter family (α_BA = 1 − α_AB)
GRID_OF = {"planar4_psi_short": np.linspace(0.0, 1.0, 3)}  # the test suite's coarser grid


def simulate_psi_goal(config, lam, goal: dict) -> GoalResult:
    """The score −c (eq. Ψ.2) of one goal; components: the cost and its terms."""
    result = simulate_planar4_psi_goal(config, lam, goal)
    keys = ("cost", "tracking_a", "tracking_b", "jerk")
    components = {key: float(result[key]) for key in keys if math.isfinite(result[key])}
    return GoalResult(-float(result["cost"]), components, bool(result["failed"]), result["reason"])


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
        objective_names=("alpha_AB", "alpha_BA"),
        lam_init=(0.5, 0.5),
        train_goals=tuple(train),
        test_goals=tuple(test),
        simulate_goal=SIMULATE,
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
    """``planar4_psi_short``: 0.5 s runs, 2 / 2 goals, 2 episodes of 4 roll-outs, 1 trial."""
    return make_psi_experiment(
        name="planar4_psi_short",
        episodes=2,
        trials=1,
        popsize=4,
        overrides=("duration=0.5",),
        short=True,
    )


# The registry (learning.registry.EXPERIMENT_REGISTRY) declares these names for this module.
EXPERIMENTS = {factory.__name__: factory for factory in (planar4_psi, planar4_psi_short)}


def _cost(experiment: Experiment, lam, goals) -> float:
    scores = [simulate_psi_goal(experiment.config, lam, goal).score for goal in goals]
    return rollout_cost(scores, std_weight=experiment.std_weight)


def compare(experiment: Experiment, learned_lam) -> list[dict]:
    """Test-goal costs of the strict, best hand-set and learned Ψ (module docstring)."""
    train = experiment.train_goals
    grid = GRID_OF.get(experiment.name, HAND_SET_GRID)
    hand = {float(a): _cost(experiment, (a, 1.0 - a), train) for a in grid}
    best_alpha = min(hand, key=hand.get)
    candidates = [
        ("strict A ▷ B", (0.0, 1.0)),
        (f"best hand-set (α_AB = {best_alpha:.1f}, α_BA = {1 - best_alpha:.1f})",
         (best_alpha, 1.0 - best_alpha)),
        ("learned", tuple(float(v) for v in learned_lam)),
    ]  # fmt: skip
    rows = []
    for label, lam in candidates:
        psi = psi_of(lam)
        rows.append(
            {
                "psi": label,
                "alpha_AB": float(psi[0, 1]),
                "alpha_BA": float(psi[1, 0]),
                "train_cost": _cost(experiment, lam, experiment.train_goals),
                "test_cost": _cost(experiment, lam, experiment.test_goals),
            }
        )
    strict = rows[0]["test_cost"]
    for row in rows:
        row["improvement_vs_strict"] = strict / row["test_cost"]
    return rows


def write_report(out_dir, experiment: Experiment | str | None = None) -> dict[str, list[str]]:
    """Writes ``psi_comparison.md/.csv`` from a finished run's ``summary.json``."""
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text())
    experiment = resolve_experiment(experiment or summary["experiment"])
    learned = np.median([t["best_lam"] for t in summary["trials_results"]], axis=0)
    rows = compare(experiment, learned)
    header = ["Ψ", "α_AB", "α_BA", "train cost", "test cost", "improvement vs strict"]
    table = [
        [
            row["psi"], f"{row['alpha_AB']:.3f}", f"{row['alpha_BA']:.3f}",
            f"{row['train_cost']:.4f}", f"{row['test_cost']:.4f}",
            f"{row['improvement_vs_strict']:.3f}",
        ]
        for row in rows
    ]  # fmt: skip
    return {"psi_comparison": _write_table(out, "psi_comparison", header, table)}
