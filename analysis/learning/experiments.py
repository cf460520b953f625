"""The learning experiments of thesis ch. 3, each a registered ``Experiment`` (learning.registry).

=========================  ===========================================================
name                       experiment
=========================  ===========================================================
``planar3``                sec. 3.2: planar3 reaching, 32 training / 48 test goals, K = 9,
                           λ_init of Table 3.1a, 25 episodes, 10 trials (Tables 3.1a/b,
                           Figs. 3.2/3.3)
``coman_force``            sec. 3.3: COMAN upper body under a DMP force, 5 s, K = 6,
                           9 roll-outs per episode, 100 episodes, 20 trials, γ = 1
                           (Table 3.2, Fig. 3.5)
``coman_force_noreg``      the same with γ = 0 (no regularization)
``coman_tracking``         sec. 3.4: COMAN tracks a 7 s minimum-jerk trajectory, K = 8,
                           10 roll-outs per episode, 100 episodes, 20 trials, γ = 1
                           (Table 3.3, Fig. 3.6)
``coman_tracking_noreg``   the same with γ = 0
``*_short``                the same experiments cut down for the default test suite (few
                           episodes, 1 trial, fewer goals, shorter runs)
=========================  ===========================================================

Each goal simulation is :func:`primo.diagrams.soft_priority.goal_simulation.simulate_goal`
(the scenario's closed loop, built once per worker process and reused for every goal). The goal
score is

- reaching: eq. 3.4, s = −α d_end − β t_end − γ b, with the worst score −(α d_max + β t_max +
  γ b_max) for a limit violation and d_end = d_max when the arm is not at rest after 4 s;
- force / tracking: s = −c with c the integrated eq. 3.5 / 3.6 cost (c_max for a limit
  violation), so the roll-out cost of eq. 3.2 with one goal is that cost itself.

Interpretations (documented choices)
------------------------------------
- Sec. 3.3 samples "new external forces" per roll-out and evaluates no goal variations. Roll-outs
  are only comparable on the same goal set (sec. 3.1.2), so every roll-out here sees the same
  disturbance (DMP seed 0, one training goal); the generalization test uses four other seeds.
- Sec. 3.4 has no goal variation: the training and the test goal are the one trajectory.
- :func:`write_report` adds what the generic learning outputs lack: Table 3.2/3.3-style torque
  percentages per objective (λ_init and the median best λ, re-simulated on the training goal,
  beside the thesis's published column: :mod:`~primo.analysis.learning.thesis_tables`) and,
  for planar3, a Fig. 3.3-style trajectory of the best λ. ``primo learn`` writes them after
  the generic outputs (the experiments' ``report``); ``python -m
  primo.analysis.learning.experiments
  report OUT_DIR`` re-creates them from a finished run's ``summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from primo.analysis.learning.experiment import Experiment, GoalResult
from primo.analysis.learning.outputs import _write_table
from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.thesis_tables import published
from primo.diagrams.registry import load_scenario
from primo.diagrams.soft_priority.batched_costs import simulate_cost_batch
from primo.diagrams.soft_priority.batched_goals import simulate_reaching_batch
from primo.diagrams.soft_priority.build import MakeSoftPriorityDiagram
from primo.diagrams.soft_priority.goal_simulation import simulate_goal
from primo.diagrams.soft_priority.goals import planar3_test_goals, planar3_training_goals, with_goal
from primo.diagrams.soft_priority.metrics import torque_shares as _torque_shares
from primo.diagrams.soft_priority.plots import plot_reaching as _plot_reaching
from primo.diagrams.soft_priority.run import run_built
from primo.diagrams.soft_priority.schema import as_scenario as _as_scenario
from primo.diagrams.soft_priority.schema import scenario_to_dict

SIMULATE = {
    "reaching": "primo.analysis.learning.experiments:simulate_reaching_goal",
    "force": "primo.analysis.learning.experiments:simulate_cost_goal",
    "tracking": "primo.analysis.learning.experiments:simulate_cost_goal",
}
# The planar3 goal simulation's fixed step [s]. The scenario YAML's 2 ms step (500 Hz, the
# golden planar3_reaching run) is accurate for λ_init but not for λ as stiff as the thesis's
# best (Table 3.1a, λ_KEP 177, λ_JVL 94): over the 80 training + test goals, 2 / 1 / 0.5 ms
# fail (limit violations) or flip 66 / 37 / 1 goals against 0.125 ms, 0.25 ms none (per-goal
# |Δ score| median 2.0e-5, max 0.016; mean score −10.6529 vs −10.6524); λ_init is converged at
# every step (max 0.016). README "Learning throughput" has the table.
LEARNING_STEP = 0.00025

# The COMAN force goal simulation's SAP step [s]. The scenario YAML's 1 ms step (the golden
# coman_force run) cuts off the stiff joint-momentum damping the thesis learns: τ_JM = −λ k_JM
# M q̇ with k_JM = 10 /s is a damping held over the step, stable only for λ_JM k_JM h ≤ 2 (λ_JM
# ≤ 200 at 1 ms; the full 20-trial run at 1 ms stopped at 195–200 in every trial). At 1 ms the
# thesis's Table 3.2 λ (with and without R., λ_JM 281 / 368) fail within 0.03 s; at 0.5 ms they
# run and cost 1.2315 / 1.1902 on the training goal, equal to 4 digits at 0.25 ms (λ_init
# 13.3870 vs 13.3869). Tracking (λ_JM ≤ 0.7 in Table 3.3) is converged at 1 ms (the thesis's
# λ: 0.3820 vs 0.3821 at 0.25 ms) and keeps the scenario's step. The bound moves, it does not
# go: λ_JM ≤ 400 at 0.5 ms, and learning reaches it (the cost falls with λ_JM up to 700 at
# 0.25 ms; README, "COMAN force compensation").
COMAN_FORCE_LEARNING_STEP = 0.0005

SIMULATE_BATCH = {
    "reaching": "primo.analysis.learning.experiments:simulate_reaching_goals",
    "force": "primo.analysis.learning.experiments:simulate_cost_goals",
    "tracking": "primo.analysis.learning.experiments:simulate_cost_goals",
}
SCENARIO = {"reaching": "planar3_reaching", "force": "coman_force", "tracking": "coman_tracking"}
SECTION = {"reaching": "3.2", "force": "3.3", "tracking": "3.4"}
# run by run_learning after its generic outputs
REPORT = "primo.analysis.learning.experiments:write_report"


# ----------------------------------------------------------------------------------------------
# Goal simulations (run in the workers)
# ----------------------------------------------------------------------------------------------
def simulate_reaching_goal(config: dict, lam, goal: dict) -> GoalResult:
    """Eq. 3.4 score of one planar3 reaching goal (components d_end, t_end, b)."""
    return _reaching_result(simulate_goal(config, lam, goal))


def simulate_reaching_goals(config: dict, lams, goals) -> list[list[GoalResult]]:
    """:func:`simulate_reaching_goal` for every (λ, goal) pair at once (one plant, G arms).

    :func:`primo.diagrams.soft_priority.batched_goals.simulate_reaching_batch`; the results
    equal the single-goal ones (tests/test_batched_goals.py).
    """
    return [
        [_reaching_result(result) for result in row]
        for row in simulate_reaching_batch(config, lams, goals)
    ]


def _reaching_result(result: dict) -> GoalResult:
    components = {key: float(result[key]) for key in ("d_end", "t_end", "b")}
    return GoalResult(float(result["score"]), components, bool(result["failed"]), result["reason"])


def simulate_cost_goal(config: dict, lam, goal: dict) -> GoalResult:
    """S = −(eq. 3.5 or 3.6 cost) of one COMAN goal; components are the cost terms.

    Components: the total ``cost``, ``cost_without_reg`` (the cost minus γ·reg, Figs. 3.5/3.6
    middle), the criteria (``ee_term`` and ``q_term``, or ``tracking_term`` and ``jerk_term``)
    and ``reg_term`` (the integrated (1/D) Σ λ_i ‖τ_i‖ before γ).
    """
    return _cost_result(simulate_goal(config, lam, goal))


def simulate_cost_goals(config: dict, lams, goals) -> list[list[GoalResult]]:
    """:func:`simulate_cost_goal` for every (λ, goal) pair at once (G plants, one controller).

    :func:`primo.diagrams.soft_priority.batched_costs.simulate_cost_batch`; the results equal
    the single-goal ones (tests/test_batched_costs.py).
    """
    return [
        [_cost_result(result) for result in row] for row in simulate_cost_batch(config, lams, goals)
    ]


def _cost_result(result: dict) -> GoalResult:
    terms = ("ee_term", "q_term") if "ee_term" in result else ("tracking_term", "jerk_term")
    cost = float(result["cost"])
    components = {"cost": cost}
    if all(key in result for key in terms):
        components["cost_without_reg"] = float(sum(result[key] for key in terms))
        components.update({key: float(result[key]) for key in (*terms, "reg_term")})
    return GoalResult(-cost, components, bool(result["failed"]), result["reason"])


# ----------------------------------------------------------------------------------------------
# Experiment factories
# ----------------------------------------------------------------------------------------------
def _scenario(kind: str, overrides=()):
    return load_scenario(SCENARIO[kind], list(overrides))


def _config(scenario) -> dict:
    config = scenario_to_dict(scenario)
    config["logger"]["rerun"] = False
    return config


def make_planar3_experiment(
    *,
    name: str = "planar3",
    episodes: int = 25,
    trials: int = 10,
    train_goals: int | None = None,
    test_goals: int | None = None,
    integrator_step: float | None = None,
    batched: bool = True,
    overrides=(),
    **settings,
) -> Experiment:
    """Sec. 3.2: planar3 reaching (Table 3.1a λ_init, 32/48 goals of Fig. 3.1b/c).

    Args:
        name: the experiment name.
        episodes: CMA-ES episodes per trial (thesis 25).
        trials: independent trials (thesis 10).
        train_goals: keep this many of the 32 training goals, spread evenly (short runs).
        test_goals: keep this many of the 48 test goals.
        integrator_step: the goal simulation's fixed step [s] (default
            :data:`LEARNING_STEP`, where the score of the thesis's best λ has converged).
        batched: simulate many goals at once (``simulate_batch``; the same results).
        overrides: scenario overrides (``key=value``), applied after ``integrator_step``.
        **settings: other :class:`Experiment` fields (e.g. ``seed``).
    """
    step = LEARNING_STEP if integrator_step is None else float(integrator_step)
    scenario = _scenario("reaching", [f"integrator_step={step!r}", *overrides])
    train, test = planar3_training_goals(scenario), planar3_test_goals(scenario)
    train, test = _thin(train, train_goals), _thin(test, test_goals)
    s = scenario.score
    worst = {"d_end": s.d_max, "t_end": s.t_max, "b": s.b_max}
    return Experiment(
        name=name,
        objective_names=tuple(scenario.controller.objectives),
        lam_init=tuple(scenario.controller.priorities),
        train_goals=tuple(train),
        test_goals=tuple(test),
        simulate_goal=SIMULATE["reaching"],
        simulate_batch=SIMULATE_BATCH["reaching"] if batched else None,
        worst_score=-(
            s.alpha_distance * s.d_max + s.beta_duration * s.t_max + s.gamma_energy * s.b_max
        ),
        config=_config(scenario),
        worst_components=worst,
        episodes=episodes,
        trials=trials,
        description="planar3 reaching (thesis sec. 3.2, Table 3.1)",
        report=REPORT,
        **settings,
    )


def _thin(goals: list, n: int | None) -> list:
    """Every k-th goal so that ``n`` remain (spread over targets and start postures)."""
    if n is None or n >= len(goals):
        return goals
    return [goals[int(i)] for i in np.linspace(0, len(goals) - 1, n).round()]


def make_coman_experiment(
    kind: str,
    *,
    regularization: bool = True,
    name: str | None = None,
    episodes: int = 100,
    trials: int = 20,
    test_seeds=(1, 2, 3, 4),
    batched: bool = True,
    time_step: float | None = None,
    overrides=(),
    **settings,
) -> Experiment:
    """Sec. 3.3 (``kind="force"``) or 3.4 (``"tracking"``) with γ = 1 or 0.

    Args:
        kind: ``"force"`` or ``"tracking"``.
        regularization: γ = 1 (with) or 0 (without) in eqs. 3.5/3.6.
        name: the experiment name (default ``coman_<kind>[_noreg]``).
        episodes: CMA-ES episodes per trial (thesis 100).
        trials: independent trials (thesis 20).
        test_seeds: force: the DMP seeds of the generalization test (training: seed 0).
        batched: simulate an episode's roll-outs in one diagram (``simulate_batch``; the same
            results).
        time_step: the goal simulation's SAP step [s] (default: force
            :data:`COMAN_FORCE_LEARNING_STEP`, tracking the scenario's 1 ms).
        overrides: scenario overrides (e.g. ``duration=1.0``).
        **settings: other :class:`Experiment` fields.
    """
    gamma = 1.0 if regularization else 0.0
    if time_step is None and kind == "force":
        time_step = COMAN_FORCE_LEARNING_STEP
    step = [] if time_step is None else [f"time_step={float(time_step)!r}"]
    scenario = _scenario(kind, [*step, *overrides, f"score.gamma_regularization={gamma}"])
    if kind == "force":
        train = ({"seed": int(scenario.disturbance.seed)},)
        test = tuple({"seed": int(seed)} for seed in test_seeds)
    else:
        train = test = ({},)
    cost_max = scenario.score.cost_max
    return Experiment(
        name=name or f"coman_{kind}{'' if regularization else '_noreg'}",
        objective_names=tuple(scenario.controller.objectives),
        lam_init=tuple(scenario.controller.priorities),
        train_goals=train,
        test_goals=test,
        simulate_goal=SIMULATE[kind],
        simulate_batch=SIMULATE_BATCH[kind] if batched else None,
        worst_score=-cost_max,
        config=_config(scenario),
        worst_components={"cost": cost_max},
        episodes=episodes,
        trials=trials,
        description=f"COMAN {kind} (thesis sec. {SECTION[kind]}), γ = {gamma:g}",
        report=REPORT,
        **settings,
    )


def planar3() -> Experiment:
    """``planar3``: the full sec. 3.2 experiment."""
    return make_planar3_experiment()


def planar3_short() -> Experiment:
    """``planar3_short``: 2 episodes, 1 trial, 4 training / 4 test goals, 2 ms (test suite).

    The 2 ms step keeps the default suite short; two episodes stay near λ_init, which is
    converged at 2 ms (per-goal |Δ score| ≤ 0.016 against 0.125 ms, :data:`LEARNING_STEP`).
    """
    return make_planar3_experiment(
        name="planar3_short",
        episodes=2,
        trials=1,
        train_goals=4,
        test_goals=4,
        integrator_step=0.002,
    )


def coman_force() -> Experiment:
    """``coman_force``: sec. 3.3 with regularization (γ = 1)."""
    return make_coman_experiment("force")


def coman_force_noreg() -> Experiment:
    """``coman_force_noreg``: sec. 3.3 without regularization (γ = 0)."""
    return make_coman_experiment("force", regularization=False)


def coman_tracking() -> Experiment:
    """``coman_tracking``: sec. 3.4 with regularization (γ = 1)."""
    return make_coman_experiment("tracking")


def coman_tracking_noreg() -> Experiment:
    """``coman_tracking_noreg``: sec. 3.4 without regularization (γ = 0)."""
    return make_coman_experiment("tracking", regularization=False)


# The short runs keep the scenario's 1 ms step (the suite's time): near λ_init it is converged
# (the force training goal: 13.3862 vs 13.3869 at 0.25 ms).
_SHORT = dict(episodes=2, trials=1, popsize=4, time_step=0.001, overrides=("duration=0.5",))


def coman_force_short() -> Experiment:
    """``coman_force_short``: 0.5 s runs, 4 roll-outs, 2 episodes, 1 trial, 1 test seed."""
    return make_coman_experiment("force", name="coman_force_short", test_seeds=(1,), **_SHORT)


def coman_force_noreg_short() -> Experiment:
    """``coman_force_noreg_short``: the short version without regularization."""
    return make_coman_experiment(
        "force", regularization=False, name="coman_force_noreg_short", test_seeds=(1,), **_SHORT
    )


_SHORT_TRACKING = {**_SHORT, "overrides": ("duration=1.0",)}  # the path starts at 0.5 s


def coman_tracking_short() -> Experiment:
    """``coman_tracking_short``: 1 s runs, 4 roll-outs, 2 episodes, 1 trial."""
    return make_coman_experiment("tracking", name="coman_tracking_short", **_SHORT_TRACKING)


def coman_tracking_noreg_short() -> Experiment:
    """``coman_tracking_noreg_short``: the short version without regularization."""
    return make_coman_experiment(
        "tracking", regularization=False, name="coman_tracking_noreg_short", **_SHORT_TRACKING
    )


# The registry (learning.registry.EXPERIMENT_REGISTRY) declares these names for this module.
EXPERIMENTS = {
    factory.__name__: factory
    for factory in (
        planar3,
        planar3_short,
        coman_force,
        coman_force_noreg,
        coman_tracking,
        coman_tracking_noreg,
        coman_force_short,
        coman_force_noreg_short,
        coman_tracking_short,
        coman_tracking_noreg_short,
    )
}


# ----------------------------------------------------------------------------------------------
# Reports: Table 3.2/3.3 torque percentages, Fig. 3.3 trajectory
# ----------------------------------------------------------------------------------------------
def torque_shares(config: dict, lam, goal: dict) -> dict[str, float]:
    """Per objective: share of Σ_t Σ_j |λ_i τ_i,j| over one run [%] (Tables 3.2/3.3 "τ")."""
    scenario = with_goal(_as_scenario(config), lam, goal)
    scenario.logger = dataclasses.replace(scenario.logger, rerun=False)
    built = MakeSoftPriorityDiagram(scenario)
    simulator, _ = run_built(built, scenario)
    return _torque_shares(built, simulator.get_context())


def write_report(out_dir, experiment: Experiment | str | None = None) -> dict[str, str]:
    """Writes ``torque_shares.md/.csv`` (Tables 3.2/3.3 style) and, for planar3, Fig. 3.3.

    Reads ``summary.json`` of a finished ``primo learn`` run in ``out_dir``; λ_init and the
    median (over trials) of the best λ are simulated on the first training goal.

    Returns:
        The written files by name.
    """
    out = Path(out_dir)
    summary = json.loads((out / "summary.json").read_text())
    experiment = resolve_experiment(experiment or summary["experiment"])
    best = np.median([t["best_lam"] for t in summary["trials_results"]], axis=0)
    goal = experiment.train_goals[0]
    init_shares = torque_shares(experiment.config, experiment.lam_init, goal)
    best_shares = torque_shares(experiment.config, best, goal)
    header = ["objective", "λ initial", "τ initial [%]", "λ best (median)", "τ best [%]"]
    rows = [
        [name, f"{lam0:.3g}", f"{init_shares[name]:.1f}", f"{lam1:.3g}", f"{best_shares[name]:.1f}"]
        for name, lam0, lam1 in zip(experiment.objective_names, experiment.lam_init, best)
    ]
    thesis = published(experiment.name)
    if thesis is not None:  # the published median λ and τ beside ours (thesis_tables.py)
        label, table = thesis
        header += ["τ initial, thesis [%]", f"λ best, thesis ({label})", "τ best, thesis [%]"]
        for row, name in zip(rows, experiment.objective_names):
            ref = table[name]
            row += [f"{ref.tau_initial:.1f}", f"{ref.lam_best:.1f}", f"{ref.tau_best:.1f}"]

    files = {"torque_shares": _write_table(out, "torque_shares", header, rows)}
    if experiment.simulate_goal == SIMULATE["reaching"]:
        files["trajectory"] = str(plot_reaching_trajectory(experiment, best, out))
    return files


def plot_reaching_trajectory(experiment: Experiment, lam, out_dir) -> Path:
    """Fig. 3.3 style: snapshots and per-objective torques of λ on the first test goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenario = with_goal(_as_scenario(experiment.config), lam, experiment.test_goals[0])
    built = MakeSoftPriorityDiagram(scenario)
    simulator, _ = run_built(built, scenario)
    path = _plot_reaching(built, scenario, simulator.get_context(), Path(out_dir), plt)
    target = Path(out_dir) / "trajectory_best.png"
    path.replace(target)
    return target


def main(argv=None) -> int:
    """``python -m primo.analysis.learning.experiments report OUT_DIR``: extra tables, figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    report = sub.add_parser("report", help="torque shares (Tables 3.2/3.3), Fig. 3.3")
    report.add_argument("out_dir")
    args = parser.parse_args(argv)
    for name, path in write_report(args.out_dir).items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
