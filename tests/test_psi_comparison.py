"""The planar4 comparison table: learned Ψ vs strict, hand-set Ψ and learned soft weights.

Independent answers: a second DynGhcController with task A only (λ_B = 0 must give its torque),
DynGHC at Ψ = 0 (λ = (1, 1) must give its torque and its goal cost), Drake's own M, h, J, J̇ q̇
for the task acceleration of eq. S.3, the goal simulations called directly for the strict rows,
and a synthetic grid whose best point is known.
"""

import csv
import dataclasses
import json

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from primo.analysis.learning.costs import rollout_cost
from primo.analysis.learning.loop import run_learning
from primo.analysis.learning.psi_comparison import best_on_grid, grid_points
from primo.analysis.learning.psi_experiments import soft_twin
from primo.analysis.learning.registry import resolve_experiment
from primo.diagrams.interference.psi_goals import simulate_planar4_psi_goal
from primo.diagrams.interference.soft_weights import (
    MakePlanar4SoftWeightsDiagram,
    simulate_planar4_soft_goal,
    soft_task_acceleration,
    soft_weights_of,
)
from primo.diagrams.interference.tasks import planar4_tasks
from primo.diagrams.registry import load_scenario
from primo.systems.controllers.dynghc.controller import DynGhcController
from primo.systems.controllers.soft.mixer import NegativePriorityError
from primo.systems.controllers.soft.task_weights import SoftTaskWeights
from primo.systems.core.errors import ConfigError

RTOL = 1e-12  # one tick: the same task torques, h from Drake vs the controller's own h


def _tick(scenario, lam, seed):
    """The soft build's diagram context at a seeded random state (q, q̇) away from rest."""
    built = MakePlanar4SoftWeightsDiagram(scenario, lam)
    context = built.diagram.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    x = np.r_[rng.uniform(-1.5, 1.5, 4), rng.uniform(-2.0, 2.0, 4)]
    built.plant.SetPositionsAndVelocities(built.plant.GetMyMutableContextFromRoot(context), x)
    mixer = built.controller
    u = mixer.get_torque_output_port().Eval(mixer.GetMyContextFromRoot(context))
    return built, context, x, u


def _torque_of(controller, x):
    context = controller.CreateDefaultContext()
    controller.get_state_input_port().FixValue(context, x)
    return controller.get_torque_output_port().Eval(context)


def test_soft_weights_with_lambda_b_zero_equal_the_a_only_controller():
    """λ = (1, 0) is DynGHC with task A only; λ = (1, 1) is DynGHC at Ψ = 0 (rtol 1e-12)."""
    scenario = load_scenario("planar4_ghc")
    plant = MakePlanar4SoftWeightsDiagram(scenario).tasks_controller.float_plant()
    task_a, task_b = planar4_tasks(scenario)
    a_only = DynGhcController(plant, [task_a], np.zeros((1, 1)))
    both = DynGhcController(plant, [task_a, task_b], np.zeros((2, 2)))
    for seed in range(3):
        _, _, x, u = _tick(scenario, (1.0, 0.0), seed)
        expected = _torque_of(a_only, x)
        assert np.linalg.norm(expected) > 10.0  # a state where the task torque matters
        np.testing.assert_allclose(u, expected, rtol=RTOL, atol=RTOL * np.linalg.norm(expected))
        _, _, x, u = _tick(scenario, (1.0, 1.0), seed)
        expected = _torque_of(both, x)
        np.testing.assert_allclose(u, expected, rtol=RTOL, atol=RTOL * np.linalg.norm(expected))


def test_soft_task_weights_converts_to_autodiff():
    """Eq. S.1 with Drake's h at a seeded input; the AutoDiffXd copy gives the same (1e-12)."""
    plant = MakePlanar4SoftWeightsDiagram(load_scenario("planar4_ghc")).controller.float_plant()
    mixer = SoftTaskWeights(plant, 2, [0.7, 0.3])
    rng = np.random.default_rng(3)
    x, task_torques = rng.normal(size=8), rng.normal(size=8)
    torques = []
    for system in (mixer, mixer.ToAutoDiffXd()):
        context = system.CreateDefaultContext()
        system.get_state_input_port().FixValue(context, x)
        system.get_task_torques_input_port().FixValue(context, task_torques)
        u = system.get_torque_output_port().Eval(context)
        torques.append(np.array([v.value() if hasattr(v, "value") else v for v in u]))
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    h = plant.CalcBiasTerm(context) - plant.CalcGravityGeneralizedForces(context)
    expected = h + 0.7 * task_torques[:4] + 0.3 * task_torques[4:]
    np.testing.assert_allclose(torques[0], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(torques[1], torques[0], rtol=1e-12, atol=1e-12)


def test_soft_task_acceleration_equals_drakes_terms():
    """Eq. S.3 from the logged outputs equals J_A M⁻¹ (τ − h) + J̇_A q̇ from Drake (1e-9)."""
    scenario = load_scenario("planar4_ghc")
    lam = (0.7, 0.2)
    built, context, x, u = _tick(scenario, lam, seed=7)
    tasks = built.tasks_controller
    tasks_context = tasks.GetMyContextFromRoot(context)
    acc = tasks.GetOutputPort("A.acceleration").Eval(tasks_context)
    coupling = tasks.GetOutputPort("coupling").Eval(tasks_context)
    got = soft_task_acceleration(acc[:, None], coupling[:, None], lam)[:, 0]
    plant = tasks.float_plant()
    pc = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(pc, x)
    M = plant.CalcMassMatrix(pc)
    h = plant.CalcBiasTerm(pc) - plant.CalcGravityGeneralizedForces(pc)
    tip, world = plant.GetFrameByName("tip"), plant.world_frame()
    J = plant.CalcJacobianTranslationalVelocity(
        pc, JacobianWrtVariable.kV, tip, np.zeros(3), world, world
    )[1:]
    Jdot_v = plant.CalcBiasTranslationalAcceleration(
        pc, JacobianWrtVariable.kV, tip, np.zeros(3), world, world
    )[1:, 0]
    expected = J @ np.linalg.solve(M, u - h) + Jdot_v
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.linalg.norm(expected))
    # and it is not DynGHC's own (Ψ = 0) acceleration: the weights change it
    assert np.linalg.norm(acc - expected) > 1e-3 * np.linalg.norm(expected)


def test_unit_soft_weights_run_is_the_psi_zero_run():
    """A whole goal: λ = (1, 1) scores as DynGHC at Ψ = 0 (eq. Ψ.2 terms, rtol 1e-9)."""
    scenario = load_scenario("planar4_ghc", ["duration=0.3"])
    goal = {"target_a": [-1.5, 0.3], "target_b": [0.2, -0.7], "initial_q": scenario.initial_q}
    soft = simulate_planar4_soft_goal(scenario, (1.0, 1.0), goal)
    psi = simulate_planar4_psi_goal(scenario, (0.0, 0.0), goal)
    for key in ("cost", "tracking_a", "tracking_b", "jerk"):
        assert soft[key] == pytest.approx(psi[key], rel=1e-9)
    other = simulate_planar4_soft_goal(scenario, (0.5, 1.0), goal)
    assert abs(other["cost"] - soft["cost"]) > 1e-3  # λ matters


def test_grid_search_finds_the_known_best_point():
    """A synthetic bowl with its minimum on a grid point: that point, and every point scored."""
    points = grid_points((0.0, 0.25, 0.5, 0.75, 1.0))
    assert len(points) == 25 and points[1] == (0.0, 0.25)
    best, costs = best_on_grid(lambda p: (p[0] - 0.25) ** 2 + (p[1] - 0.75) ** 2 + 3.0, points)
    assert best == (0.25, 0.75) and costs[best] == 3.0 and len(costs) == 25
    best, _ = best_on_grid(lambda p: abs(p[0] - 0.6), grid_points((0.0, 0.5, 1.0)))
    assert best == (0.5, 0.0)  # nearest to 0.6; of equal ones, the first


def test_bad_input_raises_config_error():
    """Negative or non-finite λ, an empty or out-of-range grid, an unknown kind: ConfigError."""
    for bad in ((-0.1, 1.0), (1.0, np.nan), (1.0,)):
        with pytest.raises(ConfigError, match="λ_A, λ_B"):
            soft_weights_of(bad)
    with pytest.raises(ConfigError, match="λ_A, λ_B"):
        simulate_planar4_soft_goal(load_scenario("planar4_ghc"), (-1.0, 1.0), {})
    with pytest.raises(ConfigError, match="empty"):
        best_on_grid(lambda p: 0.0, [])
    for grid in ((), (0.0, 1.5)):
        with pytest.raises(ConfigError, match="grid"):
            grid_points(grid)
    with pytest.raises(ConfigError, match="no planar4 Ψ experiment"):
        soft_twin(resolve_experiment("toy_reach"))
    plant = MakePlanar4SoftWeightsDiagram(load_scenario("planar4_ghc")).controller.float_plant()
    with pytest.raises(NegativePriorityError):
        SoftTaskWeights(plant, 2, [1.0, -0.5])


def _tiny_psi_experiment():
    """planar4_psi_short with 0.2 s runs, 1 training and 1 test goal (2 × 4 roll-outs)."""
    short = resolve_experiment("planar4_psi_short")
    return dataclasses.replace(
        short,
        train_goals=short.train_goals[:1],
        test_goals=short.test_goals[:1],
        config=dataclasses.replace(short.config, duration=0.2),
    )


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """``run_learning`` of the tiny Ψ experiment: the Ψ run, its soft twin's run, the table."""
    out = tmp_path_factory.mktemp("planar4_psi_tiny")
    experiment = _tiny_psi_experiment()
    return run_learning(experiment, workers=1, out_dir=out, progress=False), out, experiment


def test_seeded_soft_weight_learning_is_reproducible(short_run, tmp_path):
    """The soft twin learned again (seed 1): the same sampled λ, scores and best λ."""
    _, out, experiment = short_run
    again = run_learning(soft_twin(experiment), workers=1, out_dir=tmp_path, progress=False)
    first = json.loads((out / "soft_weights" / "summary.json").read_text())
    assert again["trials_results"][0]["best_lam"] == first["trials_results"][0]["best_lam"]
    assert (tmp_path / "results.jsonl").read_text() == (
        out / "soft_weights" / "results.jsonl"
    ).read_text()
    assert first["trials_results"][0]["best_lam"] != [1.0, 1.0]  # CMA-ES moved


def test_comparison_table_rows_are_consistent(short_run):
    """Strict rows = the strict Ψ simulated directly; improvements = cost ratios; 5 rows."""
    result, out, experiment = short_run
    with open(out / "psi_comparison.csv", newline="") as handle:
        header, *lines = list(csv.reader(handle))
    rows = {line[0]: line for line in lines}
    assert "psi_comparison" in result["files"] and (out / "psi_comparison.md").exists()
    assert len(rows) == 7 and header[:6] == [
        "method", "parameters", "p1", "p2", "train cost", "test cost"
    ]
    for label, lam in (("strict A ▷ B", (0.0, 1.0)), ("strict B ▷ A", (1.0, 0.0))):
        direct = {
            key: rollout_cost(
                [-simulate_planar4_psi_goal(experiment.config, lam, g)["cost"] for g in goals]
            )
            for key, goals in (("train", experiment.train_goals), ("test", experiment.test_goals))
        }
        assert float(rows[label][4]) == pytest.approx(direct["train"], abs=6e-5)
        assert float(rows[label][5]) == pytest.approx(direct["test"], abs=6e-5)
    strict_ab, strict_ba = float(rows["strict A ▷ B"][5]), float(rows["strict B ▷ A"][5])
    for row in rows.values():
        assert float(row[6]) == pytest.approx(strict_ab / float(row[5]), rel=2e-3)
        assert float(row[7]) == pytest.approx(strict_ba / float(row[5]), rel=2e-3)
    best = [row for label, row in rows.items() if label.startswith("best hand-set")][0]
    corners = [float(rows[label][4]) for label in ("strict A ▷ B", "strict B ▷ A")]
    assert float(best[4]) <= min(corners)  # chosen on the training goals among the corners
    soft = json.loads((out / "soft_weights" / "summary.json").read_text())
    soft_lam = np.median([t["best_lam"] for t in soft["trials_results"]], axis=0)
    assert rows["learned soft weights"][2:4] == [f"{v:.3f}" for v in soft_lam]
    learned = np.median([t["best_lam"] for t in result["trials_results"]], axis=0)
    assert rows["learned Ψ"][2:4] == [f"{v:.3f}" for v in np.clip(learned, 0, 1)]
    assert soft["episodes"] == result["episodes"] and soft["popsize"] == result["popsize"]
    for label, run in (("learned Ψ, trial 1", result), ("learned soft weights, trial 1", soft)):
        (trial,) = run["trials_results"]
        assert float(rows[label][4]) == pytest.approx(trial["best_train_cost"], abs=6e-5)
        assert float(rows[label][5]) == pytest.approx(trial["c_best"], abs=6e-5)


@pytest.mark.slow
def test_full_planar4_psi_comparison(tmp_path):
    """``primo learn planar4_psi`` (10 × 2, both learners): the learned Ψ is A ▷ B, B ▷ A loses.

    Recorded run (1 worker, 2026-12-21): learned (α_AB, α_BA) = (0.019, 1), the grid's best
    (0, 1); test costs A ▷ B 0.752, B ▷ A 1.610, learned Ψ 0.783, soft (1.20, 0.54) 0.869.
    """
    run_learning("planar4_psi", workers=2, out_dir=tmp_path, progress=False)
    with open(tmp_path / "psi_comparison.csv", newline="") as handle:
        _, *lines = list(csv.reader(handle))
    rows = {line[0]: line for line in lines}
    learned = [float(v) for v in rows["learned Ψ"][2:4]]
    assert learned[0] < 0.1 and learned[1] > 0.9  # CMA-ES finds the strict A ▷ B corner
    best = [row for label, row in rows.items() if label.startswith("best hand-set")][0]
    assert [float(v) for v in best[2:4]] == [0.0, 1.0]
    test_cost = {label: float(row[5]) for label, row in rows.items()}
    assert test_cost["strict B ▷ A"] > 1.5 * test_cost["strict A ▷ B"]
    assert test_cost["learned soft weights"] > test_cost["strict A ▷ B"]
