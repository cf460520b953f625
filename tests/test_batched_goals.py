"""Batched reaching goals (diagrams.soft_priority.batched_goals) equal the single-goal runs.

The independent computation is the single-goal goal simulation (one diagram, one controller,
one StopRules per goal, already tested against the objective classes and Drake): every score
component of every (λ, goal) pair must be *equal* (bit for bit: the same kernel on the same
state, Drake's same arithmetic for independent trees), including failed, resting and
not-converged goals. Seeded random states for the kernels.
"""

import copy
import math

import numpy as np
import pytest

from primo import models
from primo.analysis.learning import experiments as ex
from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.rollouts import (
    BATCH_MAX_GOALS,
    Rollout,
    batch_blocks,
    evaluate_rollouts,
)
from primo.analysis.parallel import make_evaluator
from primo.diagrams.soft_priority import batched_goals as bg
from primo.diagrams.soft_priority.build import resolved_parameters
from primo.diagrams.soft_priority.goal_simulation import simulate_goal
from primo.diagrams.soft_priority.schema import as_scenario
from primo.systems.controllers.soft.batched_mixer import BatchedSoftPriorityController
from primo.systems.controllers.soft.batched_objectives import BatchedObjectives
from primo.systems.controllers.soft.fast_objectives import FastObjectives
from primo.systems.controllers.soft.mixer import NegativePriorityError
from primo.systems.controllers.soft.objectives import EndEffectorReference
from primo.systems.core.errors import ConfigError, PortSizeError
from primo.systems.monitors.batched_stop_rules import BatchedStopRules
from primo.systems.monitors.stop_rules import RestCondition, StopRules

THESIS_BEST = (1.2, 5.7, 0.6, 3.0, 68.9, 1.7, 94.2, 177.4, 33.6)  # Table 3.1a, "Best"
KEYS = ("d_end", "t_end", "b", "score", "failed", "reason", "at_rest", "converged")


@pytest.fixture(scope="module")
def planar3():
    """The full planar3 experiment (its config at LEARNING_STEP, its 32 + 48 goals)."""
    return resolve_experiment("planar3")


def _config(experiment, step: float) -> dict:
    config = copy.deepcopy(experiment.config)
    config["integrator_step"] = step
    return config


def test_batched_kernel_equals_the_single_goal_kernel(planar3):
    """τ_g and Σ λ‖τ‖ of each goal equal FastObjectives' on that goal's state (exact)."""
    scenario = as_scenario(planar3.config)
    arm = models.load("planar3")
    params = resolved_parameters(scenario, arm)
    names = scenario.controller.objectives
    G = 7
    rng = np.random.default_rng(3)
    q, v = rng.uniform(-3, 3, (G, 3)), rng.uniform(-2.5, 2.5, (G, 3))  # barriers active too
    lam = rng.uniform(0, 200, (G, len(names)))
    targets = rng.uniform(-0.6, 0.6, (G, 2))
    active = np.ones(G)
    active[4] = 0.0
    tau, regularization = BatchedObjectives(arm.plant, names, params, G).evaluate(
        np.r_[q.ravel(), v.ravel()], lam, targets, active
    )
    single = FastObjectives(arm.plant, names, params)
    for g in range(G):
        if g == 4:
            assert np.all(tau[g] == 0) and regularization[g] == 0
            continue
        reference = EndEffectorReference(targets[g], np.zeros(2), None)
        tau_g, _, reg_g = single.evaluate(np.r_[q[g], v[g]], lam[g], reference)
        np.testing.assert_array_equal(tau[g], tau_g)
        assert regularization[g] == reg_g


@pytest.mark.parametrize("step", [0.002, 0.00025])
def test_batched_goals_equal_single_goal_simulations(planar3, step):
    """λ_init and the thesis's best λ on 6 (3) goals: every component equal, in one batch.

    At 2 ms the thesis's λ violates limits on most goals (failed, early stops); λ_init rests
    on some and runs to 4 s on others, so each stop rule and the not-at-rest case are met.
    """
    config = _config(planar3, step)
    if step != 0.002:  # 2 s runs at the fine step: the suite's time (the end is "ran out")
        config["duration"] = 2.0
    picks = (0, 3, 9, 14, 22, 31) if step == 0.002 else (3, 14, 31)
    goals = [planar3.train_goals[k] for k in picks]
    lams = [planar3.lam_init, THESIS_BEST]
    batch = bg.simulate_reaching_batch(config, lams, goals)
    if step == 0.002:  # goals moved to a smaller diagram as others stopped
        assert max(result["stages"] for row in batch for result in row) >= 2
    seen = set()
    for r, lam in enumerate(lams):
        for k, goal in enumerate(goals):
            single = simulate_goal(config, lam, goal)
            for key in KEYS:
                assert batch[r][k][key] == single[key], (r, k, key)
            seen.add("failed" if single["failed"] else "rest" if single["at_rest"] else "end")
    assert seen == ({"failed", "rest", "end"} if step == 0.002 else {"rest", "end"})


def test_batched_stop_rules_equal_stop_rules_on_scripted_states():
    """Per goal, the same verdict and stop time as StopRules on the same state sequence."""
    arm = models.load("planar3").plant
    rest = RestCondition(0.1, 0.05, 0.03)
    single = StopRules(arm, check_limits=True, rest=rest)
    G, n, dt = 5, 3, 0.01
    batched = BatchedStopRules(
        G,
        (arm.GetPositionLowerLimits(), arm.GetPositionUpperLimits()),
        (arm.GetVelocityLowerLimits(), arm.GetVelocityUpperLimits()),
        check_limits=True,
        rest=rest,
    )
    q_hi = arm.GetPositionUpperLimits()
    rng = np.random.default_rng(5)

    def state(g: int, k: int) -> np.ndarray:
        x = np.r_[rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n) * max(0.0, 1 - k / 20)]
        if g == 1 and k == 12:
            x[1] = q_hi[1] + 0.1  # an angle limit
        if g == 2 and k == 7:
            x[n + 2] = -3.0  # a velocity limit (2 rad/s)
        if g == 3 and k == 9:
            x[0] = math.nan
        return x

    sequences = [[state(g, k) for k in range(40)] for g in range(G)]
    expected = []
    for g in range(G):  # the single rules' scan: publish judges, the update advances
        context = single.CreateDefaultContext()
        verdict = None
        for k, x in enumerate(sequences[g]):
            context.SetTime(k * dt)
            single.get_state_input_port().FixValue(context, x)
            outcome = single.outcome(context)
            if outcome.stopped:
                verdict = (k * dt, outcome)
                break
            single._advance_slow_since(context, context.get_mutable_discrete_state())
        expected.append(verdict)
    context = batched.CreateDefaultContext()
    for k in range(40):
        context.SetTime(k * dt)
        x = np.stack([sequences[g][k] for g in range(G)])
        batched.get_state_input_port().FixValue(
            context, np.r_[x[:, :n].ravel(), x[:, n:].ravel()]
        )
        active = batched.get_active_output_port().Eval(context)
        batched._update(context, context.get_mutable_discrete_state())  # the per-step update
        assert np.array_equal(active, [float(e is None or e[0] >= k * dt) for e in expected])
    outcomes = batched.outcomes(context)
    for g in range(G):
        assert expected[g] is not None, g  # every sequence stops (at rest or failed)
        assert outcomes[g][0] == pytest.approx(expected[g][0], abs=1e-12)
        assert outcomes[g][1] == expected[g][1], g
    reasons = [o.reason.split(" at")[0] for _, o in outcomes]
    assert reasons[1:4] == ["joint angle limit violated", "joint velocity limit violated",
                            "non-finite state"]  # fmt: skip


def test_batched_rollouts_equal_single_goal_rollouts(planar3):
    """evaluate_rollouts through simulate_batch = through simulate_goal (2 λ × 2 goals)."""
    experiment = resolve_experiment("planar3_short")
    lams = [np.array(experiment.lam_init), np.array(experiment.lam_init) * 1.3]
    goals = experiment.train_goals[:2]

    def make(index, results):
        return Rollout.from_results("rollout", 0, 0, index, lams[index], results, 0.05)

    single = experiment.__class__(**{**experiment.__dict__, "simulate_batch": None})
    with make_evaluator(workers=1) as evaluator:
        batched = evaluate_rollouts(experiment, lams, goals, evaluator, make_rollout=make)
        one_by_one = evaluate_rollouts(single, lams, goals, evaluator, make_rollout=make)
    assert [r.to_json() for r in batched] == [r.to_json() for r in one_by_one]


@pytest.mark.parametrize(("R", "T", "workers"), [(10, 32, 2), (1, 32, 2), (1, 48, 1), (3, 5, 8)])
def test_batch_blocks_cover_every_pair_once(R, T, workers):
    """Every (λ, goal) pair in exactly one block, none over max_goals, every worker busy."""
    blocks = batch_blocks(R, T, workers, max_goals=64)
    pairs = [(r, k) for rows, goals in blocks for r in rows for k in goals]
    assert sorted(pairs) == [(r, k) for r in range(R) for k in range(T)]
    assert all(len(rows) * len(goals) <= 64 for rows, goals in blocks)
    assert len(blocks) >= min(workers, R * T)


def test_default_blocks_split_a_planar3_episode_evenly():
    """planar3's episode (10 λ × 32 goals) and test (1 λ × 48) on 2 workers: equal blocks ≤ 32.

    BATCH_MAX_GOALS keeps the plant below the size where it slows per arm (its docstring); an
    uneven split would leave a worker idle for a whole block.
    """
    for R, T in [(10, 32), (1, 48)]:
        blocks = batch_blocks(R, T, 2)
        sizes = {len(rows) * len(goals) for rows, goals in blocks}
        assert len(sizes) == 1 and max(sizes) <= BATCH_MAX_GOALS
        assert len(blocks) % 2 == 0


def test_bad_batches_are_refused(planar3):
    """Bad λ, targets, scenario kind, an empty batch and bad initial q: primo's errors."""
    arm = models.load("planar3")
    scenario = as_scenario(planar3.config)
    params = resolved_parameters(scenario, arm)
    controller = BatchedSoftPriorityController(arm.plant, scenario.controller.objectives, params, 2)
    context = controller.CreateDefaultContext()
    lam = list(planar3.lam_init)
    with pytest.raises(NegativePriorityError, match="batched_soft_priority"):
        controller.set_goals(context, [lam, [-1.0] * 9], np.zeros((2, 2)))
    with pytest.raises(PortSizeError):
        controller.set_goals(context, [lam], np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="targets"):
        controller.set_goals(context, [lam, lam], np.full((2, 2), np.nan))
    with pytest.raises(ConfigError, match="reaching"):
        bg.simulate_reaching_batch(resolve_experiment("coman_force_short").config, [lam], [{}])
    with pytest.raises(ConfigError, match="empty"):
        bg.simulate_reaching_batch(planar3.config, [], planar3.train_goals[:1])
    with pytest.raises(ConfigError, match="initial_q"):
        bad_goal = {"target": [0.3, 0.2], "initial_q": [0.0, 9.0, 0.0]}
        bg.simulate_reaching_batch(planar3.config, [lam], [bad_goal])


def test_learning_step_is_converged_for_the_thesis_priorities(planar3):
    """LEARNING_STEP vs half of it: the thesis's best λ gives the same outcome on 2 goals.

    The full study (80 goals, 2 ms … 0.125 ms) is in the README; here: no goal fails or
    changes its rest outcome, per-goal scores within 0.02 (their t_end resolution is the 4 ms
    logging period).
    """
    goals = [planar3.train_goals[k] for k in (10, 30)]
    step = ex.LEARNING_STEP
    results = [
        bg.simulate_reaching_batch(_config(planar3, h), [THESIS_BEST], goals)[0]
        for h in (step, step / 2)
    ]
    for coarse, fine in zip(*results, strict=True):
        assert not coarse["failed"] and not fine["failed"]
        assert coarse["at_rest"] == fine["at_rest"]
        assert coarse["score"] == pytest.approx(fine["score"], abs=0.02)
    coarse_2ms = bg.simulate_reaching_batch(_config(planar3, 0.002), [THESIS_BEST], goals)[0]
    assert sum(r["failed"] for r in coarse_2ms) >= 1  # why 2 ms is not enough
