"""Learning the transition times of the lwr priority swap (issue 16 item 3, thesis ch. 6 dir. 1).

CMA-ES (the ch. 3 loop, :mod:`primo.analysis.learning.loop`) over λ = (t₁, T), the start and
duration [s] of the DynGHC swap of A and B in ``lwr_priority_swap`` (eqs. 4.35–4.36; eq. W.1
of :mod:`primo.diagrams.interference.swap_goals`), scored with the ch. 3 cost terms (eq. W.2):

==================  ==========================================================================
name                experiment
==================  ==========================================================================
``lwr_swap``        3 s runs (1 s settle), 3 training / 3 test goals, 4 episodes × 1 trial of
                    6 roll-outs, σ₀ = 0.5 λ_init; t₁ ∈ [0, 0.5] s, T ∈ [0.02, 2.5] s
``lwr_swap_short``  0.4 s runs (0.2 s settle), 1 / 1 goal, 1 episode of 3 roll-outs (tests);
                    t₁ ∈ [0, 0.1] s, T ∈ [0.02, 0.3] s
==================  ==========================================================================

Goals (:func:`swap_goals`): the scenario's end-effector target (task A) moved by a seeded
uniform offset in [−5, 5] cm per axis (training seed 0, test seed 1), the elbow target (task
B, on the 0.4 m shoulder sphere) kept. λ_init = (0.5, 1.0) s, the scenario's hand-set t₁ and
middle duration (``lwr_swap_short``: (0.05, 0.15) s). The scenario's yaml, defaults and
golden metrics are untouched: the goal runs shorten ``duration`` and ``settle_duration``
through overrides.

The report (:func:`write_report`, run by ``primo learn lwr_swap``) scores the scenario's
hand-set swaps (t₁ = 0.5 s, T = 0.1, 1, 4 s; T clipped to the range) and the learned λ (median
over trials) with the roll-out cost eq. 3.2 on the training and held-out test goals
(``swap_comparison.md/.csv``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.experiment import Experiment, GoalResult
from primo.analysis.learning.outputs import _markdown_table, _write_table
from primo.diagrams.interference.swap_goals import (
    SWAP_COST,
    SwapSetup,
    simulate_lwr_swap_goal,
    swap_times,
)
from primo.diagrams.registry import load_scenario

SIMULATE = "primo.analysis.learning.swap_experiments:simulate_swap_goal"
REPORT = "primo.analysis.learning.swap_experiments:write_report"
SWAP_NAMES = ("t1", "T")
HAND_SET = ((0.5, 0.1), (0.5, 1.0), (0.5, 4.0))  # the scenario's (t₁, T) swaps [s]
TARGET_OFFSET = 0.05  # the goals' end-effector target offset bound per axis [m]
_KEYS = ("cost", "tracking_a", "tracking_b", "jerk", "duration", "t1", "T")


def simulate_swap_goal(setup: SwapSetup, lam, goal: dict) -> GoalResult:
    """The score −c (eq. W.2) of one goal under the swap λ = (t₁, T); components: its terms."""
    result = simulate_lwr_swap_goal(setup, lam, goal)
    components = {key: float(result[key]) for key in _KEYS if math.isfinite(result[key])}
    return GoalResult(-float(result["cost"]), components, bool(result["failed"]), result["reason"])


def swap_goals(count: int, seed: int, ee_target) -> list[dict]:
    """``count`` goals: ``ee_target`` plus a seeded uniform offset in ±5 cm per axis [m]."""
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-TARGET_OFFSET, TARGET_OFFSET, size=(count, 3))
    return [{"ee_target": (np.asarray(ee_target) + d).round(4).tolist()} for d in offsets]


def make_swap_experiment(
    *,
    name: str = "lwr_swap",
    goals: int = 3,
    t1_max: float = 0.5,
    T_max: float = 2.5,
    T_min: float = 0.02,
    lam_init=(0.5, 1.0),
    overrides=("duration=3.0", "settle_duration=1.0"),
    **settings,
) -> Experiment:
    """The lwr swap experiment (module docstring).

    Args:
        name: the experiment name.
        goals: training goals, and as many test goals.
        t1_max: the latest swap start [s] (eq. W.1).
        T_max: the longest swap duration [s].
        T_min: the shortest swap duration [s].
        lam_init: the initial (t₁, T) [s] (clipped to the ranges).
        overrides: ``lwr_priority_swap`` scenario overrides (``key=value``).
        **settings: other :class:`Experiment` fields.

    Raises:
        ConfigError: bad overrides, or a range that does not fit in the run (key ``duration``).
    """
    scenario = load_scenario("lwr_priority_swap", list(overrides))
    setup = SwapSetup(scenario, t1_max=t1_max, T_min=T_min, T_max=T_max)
    return Experiment(
        name=name,
        objective_names=SWAP_NAMES,
        lam_init=swap_times(setup, lam_init),
        train_goals=tuple(swap_goals(goals, 0, scenario.ee_target)),
        test_goals=tuple(swap_goals(goals, 1, scenario.ee_target)),
        simulate_goal=SIMULATE,
        worst_score=-SWAP_COST.cost_max,
        config=setup,
        worst_components={"cost": SWAP_COST.cost_max},
        description="lwr DynGHC swap A ↔ B: start t1 and duration T (eqs. 4.35-4.36)",
        **{"report": REPORT, **settings},
    )


def lwr_swap() -> Experiment:
    """``lwr_swap``: 3 / 3 goals of 3 s, 4 episodes × 1 trial of 6 roll-outs, σ₀ = 0.5 λ_init."""
    return make_swap_experiment(episodes=4, trials=1, popsize=6, sigma_factor=0.5)


def lwr_swap_short() -> Experiment:
    """``lwr_swap_short``: 0.4 s runs, 1 / 1 goal, 1 episode of 3 roll-outs, 1 trial."""
    return make_swap_experiment(
        name="lwr_swap_short",
        goals=1,
        t1_max=0.1,
        T_max=0.3,
        lam_init=(0.05, 0.15),
        overrides=("duration=0.4", "settle_duration=0.2"),
        episodes=1,
        trials=1,
        popsize=3,
        report=None,
    )


def compare(experiment: Experiment, learned) -> list[dict]:
    """Rows (hand-set swaps, learned λ): the clipped (t₁, T) and the eq. 3.2 roll-out costs."""
    rows = []
    candidates = [(f"hand-set T = {T:g} s", (t1, T)) for t1, T in HAND_SET]
    for label, lam in [*candidates, ("learned (median of trials)", tuple(learned))]:
        t1, T = swap_times(experiment.config, lam)
        row = {"method": label, "t1": t1, "T": T}
        for goals in ("train_goals", "test_goals"):
            scores = [
                simulate_swap_goal(experiment.config, (t1, T), goal).score
                for goal in getattr(experiment, goals)
            ]
            row[goals.replace("goals", "cost")] = rollout_cost(
                scores, std_weight=experiment.std_weight
            )
        rows.append(row)
    return rows


def write_report(out_dir, experiment: Experiment) -> dict[str, list[str]]:
    """Writes and prints ``swap_comparison.md``: :func:`compare` with the learned median λ."""
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text())
    learned = np.median([t["best_lam"] for t in summary["trials_results"]], axis=0)
    rows = compare(experiment, learned)
    header = ["method", "t1 [s]", "T [s]", "train cost", "test cost"]
    table = [
        [r["method"], f"{r['t1']:.3f}", f"{r['T']:.3f}", f"{r['train_cost']:.4f}",
         f"{r['test_cost']:.4f}"]
        for r in rows
    ]  # fmt: skip
    print(_markdown_table(header, table))
    return {"swap_comparison": _write_table(out, "swap_comparison", header, table)}


# The registry (learning.registry.EXPERIMENT_REGISTRY) declares these names for this module.
EXPERIMENTS = {factory.__name__: factory for factory in (lwr_swap, lwr_swap_short)}
