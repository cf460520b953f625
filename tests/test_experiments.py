"""The chapter-3 learning experiments (learning/experiments.py): registry, scores, short runs.

The short versions run real CMA-ES jobs in-process (a few episodes, one trial, fewer goals or
shorter runs); the full runs are marked slow.
"""

import copy
import json

import numpy as np
import pytest

from primo.analysis.learning import experiments as ex
from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.loop import run_learning
from primo.analysis.learning.registry import EXPERIMENT_REGISTRY, resolve_experiment
from primo.analysis.learning.thesis_tables import published
from primo.diagrams.soft_priority import build as spb
from primo.diagrams.soft_priority import goal_simulation as spgs
from primo.diagrams.soft_priority import goals as spg
from primo.diagrams.soft_priority import run as spr
from primo.diagrams.soft_priority import schema as spschema
from primo.diagrams.soft_priority import scores as sps
from primo.diagrams.soft_priority.batched_goals import simulate_reaching_batch

NAMES = (
    "planar3",
    "coman_force",
    "coman_force_noreg",
    "coman_tracking",
    "coman_tracking_noreg",
)


def test_experiments_are_registered_with_the_thesis_settings():
    """Every experiment (and its short version) resolves; K, roll-outs, episodes, trials match."""
    for name in NAMES:
        assert name in EXPERIMENT_REGISTRY and f"{name}_short" in EXPERIMENT_REGISTRY
        assert resolve_experiment(f"{name}_short").name == f"{name}_short"
    planar3 = resolve_experiment("planar3")
    assert (planar3.K, planar3.population_size(), planar3.episodes, planar3.trials) == (
        9,
        10,
        25,
        10,
    )
    assert len(planar3.train_goals) == 32 and len(planar3.test_goals) == 48
    assert planar3.lam_init == (0.2, 0.5, 0.5, 1.5, 10.0, 0.5, 15.0, 30.0, 5.0)  # Table 3.1a
    assert planar3.worst_score == pytest.approx(-(15 * 2.0 + 1.0 * 4.0 + 0.005 * 80.0))
    force = resolve_experiment("coman_force")
    assert (force.K, force.population_size(), force.episodes, force.trials) == (6, 9, 100, 20)
    assert force.lam_init == (0.2, 0.5, 10.0, 0.5, 15.0, 0.1)  # Table 3.2 "Initial"
    tracking = resolve_experiment("coman_tracking")
    assert (tracking.K, tracking.population_size(), tracking.episodes) == (8, 10, 100)
    for name, gamma in (("coman_force", 1.0), ("coman_force_noreg", 0.0)):
        assert resolve_experiment(name).config["score"]["gamma_regularization"] == gamma
    assert resolve_experiment("coman_tracking_noreg").config["score"]["gamma_regularization"] == 0


def test_reaching_goal_result_is_the_eq_3_4_score():
    """The reaching GoalResult carries d_end, t_end, b and s = −15 d − t − 0.005 b."""
    experiment = resolve_experiment("planar3_short")
    result = ex.simulate_reaching_goal(
        experiment.config, np.array(experiment.lam_init), experiment.train_goals[1]
    )
    c = result.components
    assert set(c) == {"d_end", "t_end", "b"} and not result.failed
    d = c["d_end"] if c["t_end"] < 4.0 else 2.0  # not at rest: d_max (sec. 3.2)
    assert result.score == pytest.approx(-(15 * d + c["t_end"] + 0.005 * c["b"]))


def test_initial_priorities_reach_and_rest_on_most_training_goals():
    """λ_init (Table 3.1a): ≥ 2/3 of the 32 goals rest within 4 s, none fails, median d < 2 cm."""
    experiment = resolve_experiment("planar3")  # at LEARNING_STEP, batched (= one by one)
    (results,) = simulate_reaching_batch(
        experiment.config, [experiment.lam_init], experiment.train_goals
    )
    assert not any(r["failed"] for r in results)
    assert sum(r["at_rest"] for r in results) >= 21
    resting = [r for r in results if r["at_rest"]]
    assert np.median([r["d_end"] for r in resting]) < 0.02
    assert np.median([r["t_end"] for r in resting]) < 3.5


def test_cached_goal_diagram_gives_the_same_result_as_a_fresh_build():
    """simulate_goal (one diagram reused per worker) equals a freshly built run, goal by goal."""
    experiment = resolve_experiment("planar3_short")
    scenario = spschema.as_scenario(experiment.config)
    lam = np.array(experiment.lam_init) * 1.1
    for goal in experiment.train_goals[:3]:
        cached = spgs.simulate_goal(experiment.config, lam, goal)
        fresh_scenario = spg.with_goal(scenario, lam, goal)
        built = spb.MakeSoftPriorityDiagram(fresh_scenario)
        simulator, error = spr.run_built(built, fresh_scenario)
        fresh = sps.goal_components(built, fresh_scenario, simulator.get_context(), error)
        for key in ("d_end", "t_end", "b", "score"):
            assert cached[key] == pytest.approx(fresh[key], rel=1e-12, abs=1e-12), key


def test_cost_goal_result_is_minus_the_eq_3_5_cost():
    """A COMAN force GoalResult: s = −c, cost_without_reg = ee + q, regularization γ·reg."""
    experiment = resolve_experiment("coman_force_short")
    result = ex.simulate_cost_goal(
        experiment.config, np.array(experiment.lam_init), experiment.train_goals[0]
    )
    c = result.components
    assert not result.failed and result.score == pytest.approx(-c["cost"])
    assert c["cost_without_reg"] == pytest.approx(c["ee_term"] + c["q_term"])
    assert c["cost"] == pytest.approx(c["cost_without_reg"] + c["reg_term"])  # γ = 1
    noreg = resolve_experiment("coman_force_noreg_short")
    result = ex.simulate_cost_goal(noreg.config, np.array(noreg.lam_init), noreg.train_goals[0])
    assert result.components["cost"] == pytest.approx(result.components["cost_without_reg"])


def test_short_planar3_learning_improves_and_writes_tables_and_figures(tmp_path):
    """planar3_short: the best roll-out beats λ_init on the training goals; outputs are written."""
    experiment = resolve_experiment("planar3_short")
    result = run_learning(experiment, workers=1, out_dir=tmp_path, progress=False)
    init_train = rollout_cost(
        [
            ex.simulate_reaching_goal(experiment.config, np.array(experiment.lam_init), g).score
            for g in experiment.train_goals
        ]
    )
    (trial,) = result["trials_results"]
    assert trial["best_train_cost"] < init_train
    assert result["improvement"] > 1.0  # on the held-out test goals
    for name in ("improvement.md", "priorities.md", "learning_curves.png", "summary.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert set(trial["curves"]) >= {"cost", "d_end", "t_end", "b"}
    files = result["files"]  # run_learning ran the experiment's report (Tables 3.2/3.3, Fig 3.3)
    assert files["torque_shares"] and json.loads((tmp_path / "summary.json").read_text())["files"]
    shares = np.loadtxt(tmp_path / "torque_shares.csv", delimiter=",", skiprows=1, usecols=(2, 4))
    np.testing.assert_allclose(shares.sum(axis=0), 100.0, atol=0.5)  # rounded to 0.1 %
    assert (tmp_path / "trajectory_best.png").stat().st_size > 0 and "trajectory" in files
    (tmp_path / "torque_shares.csv").unlink()  # the report command re-creates it from summary
    assert ex.main(["report", str(tmp_path)]) == 0
    np.testing.assert_allclose(
        np.loadtxt(tmp_path / "torque_shares.csv", delimiter=",", skiprows=1, usecols=(2, 4)),
        shares,
    )


@pytest.mark.parametrize("name", ["coman_force_short", "coman_tracking_noreg_short"])
def test_short_coman_learning_runs_and_reports(name, tmp_path):
    """Short COMAN runs write Table 3.2/3.3-style λ and τ tables and Fig. 3.5/3.6-style curves."""
    result = run_learning(name, workers=1, out_dir=tmp_path, progress=False)
    (trial,) = result["trials_results"]
    assert trial["c_init"] > 0 and trial["c_best"] > 0
    assert {"cost", "cost_without_reg", "reg_term"} <= set(trial["curves"])
    assert "torque_shares" in result["files"]  # written by run_learning's report hook
    table = (tmp_path / "torque_shares.md").read_text()
    for objective in resolve_experiment(name).objective_names:
        assert f"| {objective} |" in table
    label, published_rows = published(name)  # the full experiment's published column beside
    assert f"λ best, thesis ({label})" in table.splitlines()[0]
    row = next(line for line in table.splitlines() if line.startswith("| JM |"))
    assert row.rstrip(" |").endswith(
        f"| {published_rows['JM'].lam_best:.1f} | {published_rows['JM'].tau_best:.1f}"
    )
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["popsize"] == 4 and summary["episodes"] == 2


@pytest.mark.parametrize(
    "name", ["coman_force", "coman_force_noreg", "coman_tracking", "coman_tracking_noreg"]
)
def test_published_columns_belong_to_the_experiments(name):
    """Tables 3.2/3.3 as transcribed: the experiment's objectives, its λ_init, shares sum to 100.

    The independent references: the experiment's own definition (objectives, λ_init) and the
    tables' own arithmetic (each τ column sums to 100 % up to the one-decimal rounding).
    """
    experiment = resolve_experiment(name)
    _, rows = published(name)
    assert list(rows) == list(experiment.objective_names)
    assert [row.lam_initial for row in rows.values()] == list(experiment.lam_init)
    for column in ("tau_initial", "tau_best"):
        total = sum(getattr(row, column) for row in rows.values())
        assert abs(total - 100.0) <= 0.05 * len(rows), (column, total)
    assert published("planar3") is None


@pytest.mark.slow
def test_full_planar3_run_meets_the_thesis_improvements(tmp_path):
    """`primo learn planar3` (25 episodes, 10 trials): every trial > 1.0, median ≥ 1.1."""
    result = run_learning("planar3", workers=2, out_dir=tmp_path, progress=False)
    improvements = [t["improvement"] for t in result["trials_results"]]
    assert len(improvements) == 10 and min(improvements) > 1.0
    assert np.median(improvements) >= 1.1


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES[1:])
def test_full_coman_runs_write_their_outputs(name, tmp_path):
    """The full COMAN experiments (100 episodes, 20 trials) run and write their reports."""
    run_learning(name, workers=2, out_dir=tmp_path, progress=False)
    assert (tmp_path / "torque_shares.md").exists()


def test_coman_force_learning_step_runs_the_thesis_priorities():
    """Table 3.2's λ (with R., λ_JM 281.2) fail at 1 ms (λ_JM k_JM h > 2) and converge at 0.5 ms.

    The independent computation is the same goal at half the learning step (0.25 ms): the
    learning step's cost must agree with it to 1e-3 (measured over 5 s: 1.2315 at both).
    """
    force = resolve_experiment("coman_force")
    assert force.config["time_step"] == ex.COMAN_FORCE_LEARNING_STEP
    assert resolve_experiment("coman_force_short").config["time_step"] == 0.001
    thesis = [0.0, 281.2, 0.0, 0.7, 136.8, 0.8]
    results = {}
    for h in (0.001, ex.COMAN_FORCE_LEARNING_STEP, ex.COMAN_FORCE_LEARNING_STEP / 2):
        config = copy.deepcopy(force.config)
        config["time_step"], config["duration"] = h, 0.3
        results[h] = spgs.simulate_goal(config, thesis, force.train_goals[0])
    assert results[0.001]["failed"] and "velocity limit" in results[0.001]["reason"]
    step, half = results[ex.COMAN_FORCE_LEARNING_STEP], results[ex.COMAN_FORCE_LEARNING_STEP / 2]
    assert not step["failed"] and not half["failed"]
    assert step["cost"] == pytest.approx(half["cost"], rel=1e-3)


def test_coman_force_learning_step_caps_joint_momentum_damping_at_its_bound():
    """At the learning step λ_JM is capped by λ_JM k_JM h ≤ 2 (400 at 0.5 ms), not by the cost.

    τ_JM = −λ k_JM M q̇ is held over the SAP step h, an explicit damping step: 2 % below the
    bound runs, 5 % above it fails (a velocity limit). The independent computation is half the
    step, where 5 % above runs and costs less than 2 % below (measured over 5 s: 1.1769 at 410
    vs 1.1808 at 397; README, "COMAN force compensation"); here over 0.3 s.
    """
    force = resolve_experiment("coman_force")
    h = ex.COMAN_FORCE_LEARNING_STEP
    bound = 2.0 / (force.config["controller"]["parameters"]["jm_gain"] * h)
    assert bound == pytest.approx(400.0, rel=1e-12)
    results = {}
    for step in (h, h / 2):
        config = copy.deepcopy(force.config)
        config["time_step"], config["duration"] = step, 0.3
        for factor in (0.98, 1.05):
            lam = [0.0, factor * bound, 0.0, 0.7, 136.8, 0.8]  # Table 3.2's λ, but λ_JM
            results[step, factor] = spgs.simulate_goal(config, lam, force.train_goals[0])
    assert not results[h, 0.98]["failed"]
    assert results[h, 1.05]["failed"] and "velocity limit" in results[h, 1.05]["reason"]
    below, above = results[h / 2, 0.98], results[h / 2, 1.05]
    assert not below["failed"] and not above["failed"]
    assert below["cost"] == pytest.approx(results[h, 0.98]["cost"], rel=1e-3)
    assert above["cost"] < below["cost"]


def test_coman_tracking_step_is_converged_for_stiff_end_effector_priorities():
    """Tracking keeps the scenario's 1 ms step: its cost equals 0.5 ms's for stiff learned λ.

    The medium run's best λ with λ_EEP × 16 (18 080; README: 0.02 % apart over 7 s); the
    independent computation is the same goal at half the step, here over 1 s, to 1e-3.
    """
    tracking = resolve_experiment("coman_tracking")
    assert tracking.config["time_step"] == 0.001
    lam = [3e-6, 1e-5, 225.0, 0.5, 307.0, 0.1, 16 * 1130.0, 5.4]
    costs = []
    for h in (0.001, 0.0005):
        config = copy.deepcopy(tracking.config)
        config["time_step"], config["duration"] = h, 1.0
        result = spgs.simulate_goal(config, lam, tracking.train_goals[0])
        assert not result["failed"], result["reason"]
        costs.append(result["cost"])
    assert costs[0] == pytest.approx(costs[1], rel=1e-3)
