"""Batched COMAN goals (diagrams.soft_priority.batched_costs) equal the single-goal runs.

The independent computation is the single-goal goal simulation (one diagram, one controller,
one StopRules per goal, already tested against the objective classes and Drake): every cost
component of every (λ, goal) pair must be *equal* (bit for bit: each goal has its own plant,
the same kernel gives the same torque for the same state), including a goal that violates a
limit and stops early. Seeded random priorities.
"""

import copy

import numpy as np
import pytest

from primo import models
from primo.analysis.learning import experiments as ex
from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.rollouts import Rollout, evaluate_rollouts
from primo.analysis.parallel import make_evaluator
from primo.diagrams.soft_priority import batched_costs as bc
from primo.diagrams.soft_priority.build import resolved_parameters
from primo.diagrams.soft_priority.goal_simulation import simulate_goal
from primo.diagrams.soft_priority.schema import as_scenario
from primo.systems.controllers.soft.batched_mixer import BatchedSoftPriorityController
from primo.systems.controllers.soft.batched_objectives import BatchedObjectives
from primo.systems.controllers.soft.fast_objectives import FastObjectives
from primo.systems.controllers.soft.objectives import EndEffectorReference
from primo.systems.core.errors import ConfigError
from primo.systems.monitors.batched_stop_rules import BatchedStopRules


def _config(name: str, duration: float) -> dict:
    config = copy.deepcopy(resolve_experiment(name).config)
    config["duration"] = duration
    return config


def _lams(name: str, count: int, spread: float) -> list[np.ndarray]:
    lam0 = np.array(resolve_experiment(name).lam_init)
    rng = np.random.default_rng(0)
    return [lam0] + [lam0 * np.exp(rng.normal(0, spread, lam0.size)) for _ in range(count - 1)]


def _assert_equal_to_single(config, lams, goals, batch) -> set:
    kinds = set()
    for r, lam in enumerate(lams):
        for k, goal in enumerate(goals):
            single = simulate_goal(config, lam, goal)
            assert batch[r][k]["batched"]
            for key, value in single.items():
                if key != "wall_time":
                    assert batch[r][k][key] == value, (r, k, key)
            kinds.add("failed" if single["failed"] else "ran")
    return kinds


def test_batched_force_goals_equal_single_goal_simulations():
    """9 λ × 2 disturbance seeds, 0.6 s: every component equal, one goal fails (a limit)."""
    config = _config("coman_force", 0.6)
    lams = _lams("coman_force", 9, 1.5)  # λ index 3 on seed 3 exceeds a velocity limit
    goals = [{"seed": 0}, {"seed": 3}]
    batch = bc.simulate_cost_batch(config, lams, goals)
    assert _assert_equal_to_single(config, lams, goals, batch) == {"failed", "ran"}
    assert batch[3][1]["t_end"] < 0.6  # the failed goal's samples end at its stop


def test_batched_goals_stopping_between_logging_samples_equal_single_goal_simulations():
    """0.5 ms SAP steps, 2 ms logging: a goal stops between two logged samples (0.453 s)."""
    config = _config("coman_force", 0.6)
    config["time_step"] = 0.0005
    config["logger"]["signal_period"] = 0.002
    lams = _lams("coman_force", 9, 2.6)[:6]  # λ 3 and 5 on seed 3 exceed a velocity limit
    batch = bc.simulate_cost_batch(config, lams, [{"seed": 3}])
    assert _assert_equal_to_single(config, lams, [{"seed": 3}], batch) == {"failed", "ran"}
    stops = [row[0]["reason"] for row in batch if row[0]["failed"]]
    assert any("t = 0.4530 s" in reason for reason in stops), stops  # not a 2 ms sample


def test_batched_tracking_goals_equal_single_goal_simulations():
    """4 λ on the tracked path, 1 s (the path starts at 0.5 s): every component equal."""
    config = _config("coman_tracking", 1.0)
    lams = _lams("coman_tracking", 4, 1.0)
    batch = bc.simulate_cost_batch(config, lams, [{}])
    assert _assert_equal_to_single(config, lams, [{}], batch) == {"ran"}
    assert batch[0][0]["tracking_error_max"] > 0


def test_a_batch_that_raises_is_rerun_goal_by_goal(monkeypatch):
    """A solver error inside the batch: each goal is simulated on its own (the same result)."""
    config = _config("coman_force", 0.2)
    lams = _lams("coman_force", 2, 0.5)
    monkeypatch.setattr(bc, "AdvanceOrReport", lambda *args, **kwargs: "RuntimeError: SAP")
    batch = bc.simulate_cost_batch(config, lams, [{"seed": 0}])
    for r, lam in enumerate(lams):
        single = simulate_goal(config, lam, {"seed": 0})
        assert batch[r][0]["batched"] is False
        assert batch[r][0]["cost"] == single["cost"]


def test_batched_kernel_with_velocity_references_equals_the_single_goal_kernel():
    """τ_g and Σ λ‖τ‖ with per-goal ẋ_des ≠ 0 equal FastObjectives' (exact), COMAN EEP/EED."""
    scenario = as_scenario(resolve_experiment("coman_tracking").config)
    arm = models.load("coman_upper")
    params = resolved_parameters(scenario, arm)
    names = scenario.controller.objectives
    G, n = 5, arm.plant.num_velocities()
    rng = np.random.default_rng(11)
    lower, upper = arm.plant.GetPositionLowerLimits(), arm.plant.GetPositionUpperLimits()
    q = rng.uniform(lower, upper, (G, n))
    v = rng.uniform(-1.5, 1.5, (G, n))
    lam = rng.uniform(0, 50, (G, len(names)))
    x_des, v_des = rng.uniform(-0.5, 0.5, (G, 3)), rng.uniform(-0.3, 0.3, (G, 3))
    tau, regularization = BatchedObjectives(arm.plant, names, params, G).evaluate(
        np.r_[q.ravel(), v.ravel()], lam, x_des, np.ones(G), v_des
    )
    single = FastObjectives(arm.plant, names, params)
    for g in range(G):
        reference = EndEffectorReference(x_des[g], v_des[g], None)
        tau_g, _, reg_g = single.evaluate(np.r_[q[g], v[g]], lam[g], reference)
        np.testing.assert_array_equal(tau[g], tau_g)
        assert regularization[g] == reg_g
        assert np.any(v_des[g] != 0)


def test_batched_coman_rollouts_equal_single_goal_rollouts():
    """The learning loop's roll-outs: through simulate_batch = through simulate_goal, exactly."""
    experiment = ex.make_coman_experiment(
        "force", name="force_batch_check", test_seeds=(1,), overrides=("duration=0.3",)
    )
    single = ex.make_coman_experiment(
        "force", name="force_single_check", batched=False, overrides=("duration=0.3",)
    )
    assert experiment.simulate_batch and not single.simulate_batch
    lams = _lams("coman_force", 3, 0.5)
    goals = list(experiment.test_goals) + list(experiment.train_goals)

    def make(index, results):
        return Rollout.from_results("test", -1, -1, index, lams[index], results, 0.0)

    with make_evaluator(workers=1) as evaluator:
        batched = evaluate_rollouts(experiment, lams, goals, evaluator, make_rollout=make)
        one_by_one = evaluate_rollouts(single, lams, goals, evaluator, make_rollout=make)
    assert [r.to_json() for r in batched] == [r.to_json() for r in one_by_one]


def test_bad_batches_are_refused():
    """Wrong kinds, continuous plants, empty batches, bad lags: ConfigError naming the key."""
    config = _config("coman_force", 0.2)
    with pytest.raises(ConfigError, match="no priorities or no goals"):
        bc.simulate_cost_batch(config, [], [{"seed": 0}])
    with pytest.raises(ConfigError) as error:
        bc.simulate_cost_batch({**config, "time_step": 0.0}, _lams("coman_force", 1, 0), [{}])
    assert error.value.key == "time_step"
    reaching = copy.deepcopy(resolve_experiment("planar3_short").config)
    with pytest.raises(ConfigError) as error:
        bc.simulate_cost_batch(reaching, [resolve_experiment("planar3_short").lam_init], [{}])
    assert error.value.key == "kind"
    arm = models.load("coman_upper").plant
    limits = (arm.GetPositionLowerLimits(), arm.GetPositionUpperLimits())
    for lag in (-1e-3, float("nan")):
        with pytest.raises(ConfigError) as error:
            BatchedStopRules(2, limits, limits, check_limits=True, rest=None, sample_lag=lag)
        assert error.value.key == "sample_lag"
    scenario = as_scenario(config)  # force: no EE objective, so no reference ports
    model = models.load("coman_upper")
    with pytest.raises(ConfigError) as error:
        BatchedSoftPriorityController(
            model.plant,
            scenario.controller.objectives,
            resolved_parameters(scenario, model),
            2,
            reference_ports=True,
        )
    assert error.value.key == "controller.objectives"
