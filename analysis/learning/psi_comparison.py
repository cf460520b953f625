"""The comparison table of learned priorities on planar4 (issue 16 item 3, thesis ch. 6 dir. 1).

After ``primo learn planar4_psi`` (CMA-ES over Ψ = [[0, α_AB], [α_BA, 0]], eq. Ψ.1 of
:mod:`primo.diagrams.interference.psi_goals`), :func:`write_report` scores five controllers of
the same two tasks with the same roll-out cost — eq. 3.2 over the goal scores s = −c of eq. Ψ.2,
c_roll = −(median(s) − 0.05 std(s)) — on the training goals and on the held-out test goals:

=========================  =====================================================================
row                        parameters
=========================  =====================================================================
strict A ▷ B               Ψ with α_AB = 0, α_BA = 1 (eq. 4.25: B in the nullspace of A)
strict B ▷ A               α_AB = 1, α_BA = 0
best hand-set Ψ            the grid point of :data:`HAND_SET_GRID` × :data:`HAND_SET_GRID`
                           (α_AB, α_BA ∈ {0, 0.25, 0.5, 0.75, 1}, 25 points) of least
                           *training* cost (:func:`best_on_grid`), then scored on the test goals
learned Ψ                  the median over trials of each trial's best λ (clipped to [0, 1])
learned soft weights       ch. 3 on the same tasks: τ = h + λ_A τ_A + λ_B τ_B (eq. S.1 of
                           :mod:`primo.diagrams.interference.soft_weights`), CMA-ES with the
                           same cost, goals and budget (``soft_twin``), median λ
=========================  =====================================================================

The improvement factor of a row is c_strict / c_row on the test goals (> 1: better than that
strict hierarchy), against each strict order. Below the five rows, one row per trial of each
learning run (:func:`trial_rows`: its best λ, the run's own training and test costs), which
shows how far the trials' optima scatter around the median. The table goes to
``psi_comparison.md/.csv`` and stdout; the soft-weight run's own outputs to
``<out>/soft_weights/``.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.experiment import Experiment
from primo.analysis.learning.loop import run_learning
from primo.analysis.learning.outputs import _markdown_table, _write_table
from primo.analysis.learning.psi_experiments import (
    simulate_psi_goal,
    simulate_soft_goal,
    soft_twin,
)
from primo.analysis.learning.registry import resolve_experiment
from primo.diagrams.interference.psi_goals import psi_of
from primo.diagrams.interference.soft_weights import soft_weights_of
from primo.systems.core.errors import ConfigError

__all__ = ["HAND_SET_GRID", "best_on_grid", "compare", "grid_points", "write_report"]

HAND_SET_GRID = (0.0, 0.25, 0.5, 0.75, 1.0)  # the values of α_AB and of α_BA [-]
GRID_OF = {"planar4_psi_short": (0.0, 1.0)}  # the test suite's grid: the 4 corners
STRICT_A_B = (0.0, 1.0)  # (α_AB, α_BA): A ▷ B
STRICT_B_A = (1.0, 0.0)  # B ▷ A
HEADER = [
    "method", "parameters", "p1", "p2", "train cost", "test cost",
    "improvement vs A ▷ B", "improvement vs B ▷ A",
]  # fmt: skip


def grid_points(values: Iterable[float]) -> list[tuple[float, float]]:
    """All pairs (α_AB, α_BA) of ``values`` × ``values``, α_AB major.

    Raises:
        ConfigError: no values, or a value outside [0, 1] or not finite (names ``grid``).
    """
    values = [float(v) for v in values]
    if not values or not all(0.0 <= v <= 1.0 for v in values):
        raise ConfigError(
            f"the hand-set Ψ grid needs values in [0, 1], got {values}", key="grid", value=values
        )
    return list(itertools.product(values, values))


def best_on_grid(
    cost: Callable[[tuple[float, ...]], float], points: Iterable[tuple[float, ...]]
) -> tuple[tuple[float, ...], dict[tuple[float, ...], float]]:
    """The point of least ``cost`` (the first of equal ones) and every point's cost.

    Raises:
        ConfigError: an empty grid, or a cost that is not finite (names ``grid``).
    """
    costs = {tuple(float(v) for v in point): None for point in points}
    if not costs:
        raise ConfigError("the hand-set Ψ grid is empty", key="grid", value=[])
    for point in costs:
        costs[point] = float(cost(point))
        if not np.isfinite(costs[point]):
            raise ConfigError(f"grid point {point}: cost {costs[point]}", key="grid", value=point)
    best = min(costs, key=costs.get)
    return best, costs


class _Scorer:
    """Roll-out costs (eq. 3.2) of one controller family on a goal set, each computed once."""

    def __init__(self, experiment: Experiment, simulate):
        self.experiment, self.simulate, self.memo = experiment, simulate, {}

    def __call__(self, lam, goals: str) -> float:
        key = (tuple(float(v) for v in lam), goals)
        if key not in self.memo:
            scores = [
                self.simulate(self.experiment.config, key[0], goal).score
                for goal in getattr(self.experiment, goals)
            ]
            self.memo[key] = rollout_cost(scores, std_weight=self.experiment.std_weight)
        return self.memo[key]


def compare(
    experiment: Experiment, learned_psi, learned_soft, *, grid: Iterable[float] | None = None
) -> list[dict]:
    """The five rows of the table (module docstring) for ``planar4_psi``-style experiments.

    Args:
        experiment: the Ψ experiment (its goals, scenario and std weight).
        learned_psi: the learned (α_AB, α_BA) (clipped to [0, 1] as the goal simulation does).
        learned_soft: the learned (λ_A, λ_B) ≥ 0.
        grid: the hand-set values (default :data:`GRID_OF` / :data:`HAND_SET_GRID`).

    Raises:
        ConfigError: a bad grid, learned Ψ or soft weights.
    """
    grid = GRID_OF.get(experiment.name, HAND_SET_GRID) if grid is None else grid
    psi = _Scorer(experiment, simulate_psi_goal)
    soft = _Scorer(experiment, simulate_soft_goal)
    best, _ = best_on_grid(lambda lam: psi(lam, "train_goals"), grid_points(grid))
    learned = psi_of(learned_psi)
    candidates = [
        ("strict A ▷ B", "α_AB, α_BA", STRICT_A_B, psi),
        ("strict B ▷ A", "α_AB, α_BA", STRICT_B_A, psi),
        (f"best hand-set Ψ ({len(tuple(grid))}² grid)", "α_AB, α_BA", best, psi),
        ("learned Ψ", "α_AB, α_BA", (learned[0, 1], learned[1, 0]), psi),
        ("learned soft weights", "λ_A, λ_B", tuple(soft_weights_of(learned_soft)), soft),
    ]
    rows = [
        {
            "method": label,
            "parameters": names,
            "lam": tuple(float(v) for v in lam),
            "train_cost": scorer(lam, "train_goals"),
            "test_cost": scorer(lam, "test_goals"),
        }
        for label, names, lam, scorer in candidates
    ]
    return _with_improvements(rows, rows)


def _with_improvements(rows: list[dict], strict: list[dict]) -> list[dict]:
    """Adds c_strict / c_row on the test goals for both strict rows (``strict[0]``, ``[1]``)."""
    for row in rows:
        row["improvement_vs_a_b"] = strict[0]["test_cost"] / row["test_cost"]
        row["improvement_vs_b_a"] = strict[1]["test_cost"] / row["test_cost"]
    return rows


def trial_rows(summary: dict, label: str, parameters: str, clip: bool) -> list[dict]:
    """One row per trial from a finished run: its best λ, training and test cost (no new run).

    The run's own numbers: the best roll-out's training cost and the generalization test's
    cost of that λ (both eq. 3.2, as the table's); ``clip``: Ψ's λ as the simulation uses it.
    """
    rows = []
    for trial in summary["trials_results"]:
        lam = np.asarray(trial["best_lam"], dtype=float)
        rows.append(
            {
                "method": f"{label}, trial {trial['trial'] + 1}",
                "parameters": parameters,
                "lam": tuple(np.clip(lam, 0.0, 1.0) if clip else lam),
                "train_cost": float(trial["best_train_cost"]),
                "test_cost": float(trial["c_best"]),
            }
        )
    return rows


def _learned(summary: dict) -> np.ndarray:
    """The median over trials of each trial's best λ (Table 3.1a's statistic)."""
    return np.median([t["best_lam"] for t in summary["trials_results"]], axis=0)


def _workers(summary: dict) -> int:
    """The local worker count of a finished run (1 for in-process or Dask runs)."""
    match = re.match(r"process pool \((\d+) workers", summary.get("evaluator", ""))
    return int(match.group(1)) if match else 1


def write_report(out_dir, experiment: Experiment | str | None = None) -> dict[str, list[str]]:
    """Learns the soft weights, then writes and prints ``psi_comparison.md/.csv``.

    Args:
        out_dir: the finished Ψ run's folder (its ``summary.json``).
        experiment: the Ψ experiment (default: the one the summary names).

    Raises:
        ConfigError: not a planar4 Ψ experiment (:func:`soft_twin`).
    """
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text())
    experiment = resolve_experiment(experiment or summary["experiment"])
    soft_out = out / "soft_weights"
    soft_summary = run_learning(
        soft_twin(experiment),
        episodes=summary["episodes"],
        trials=summary["trials"],
        workers=_workers(summary),
        out_dir=soft_out,
        resume=(soft_out / "results.jsonl").exists(),  # a rerun replays, a mismatch raises
        progress=False,
    )
    rows = compare(experiment, _learned(summary), _learned(soft_summary))
    per_trial = trial_rows(summary, "learned Ψ", "α_AB, α_BA", True) + trial_rows(
        soft_summary, "learned soft weights", "λ_A, λ_B", False
    )
    rows += _with_improvements(per_trial, rows)
    table = [
        [
            row["method"], row["parameters"], f"{row['lam'][0]:.3f}", f"{row['lam'][1]:.3f}",
            f"{row['train_cost']:.4f}", f"{row['test_cost']:.4f}",
            f"{row['improvement_vs_a_b']:.3f}", f"{row['improvement_vs_b_a']:.3f}",
        ]
        for row in rows
    ]  # fmt: skip
    print(f"{experiment.name}: roll-out cost (eq. 3.2 of eq. Ψ.2), held-out test goals")
    print(_markdown_table(HEADER, table))
    return {"psi_comparison": _write_table(out, "psi_comparison", HEADER, table)}
