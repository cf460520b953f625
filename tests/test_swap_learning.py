"""Learning the lwr swap's transition times (diagrams.interference.swap_goals, swap_experiments).

The independent computations: the ``lwr_priority_swap`` scenario's own build (loaded with the
swap as yaml overrides, every output logged) gives the task errors and accelerations the
eq. W.2 terms are summed from by hand here, and its logged schedule Ψ(t) is checked against
the sigmoid of eq. 4.35 at the learned (t₁, T).
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from primo.analysis.learning.loop import run_learning
from primo.analysis.learning.registry import resolve_experiment
from primo.analysis.learning.swap_experiments import simulate_swap_goal
from primo.diagrams.interference.build import MakeLwrPrioritySwapDiagram
from primo.diagrams.interference.swap_goals import (
    SWAP_COST,
    SwapSetup,
    simulate_lwr_swap_goal,
    swap_times,
)
from primo.diagrams.registry import load_scenario
from primo.diagrams.signals import log_arrays
from primo.systems.core.errors import ConfigError

SHORT = ("duration=0.4", "settle_duration=0.2")


@pytest.fixture(scope="module")
def setup():
    """The short experiment's setup: 0.4 s runs, t₁ ∈ [0, 0.1] s, T ∈ [0.02, 0.3] s."""
    return resolve_experiment("lwr_swap_short").config


def test_cost_terms_equal_the_scenario_run_summed_by_hand(setup):
    """(t₁, T) = (0.05, 0.2) s: eq. W.2 from the scenario's own build, rel 1e-12."""
    goal = {"ee_target": [-0.53, -0.27, 0.46]}
    result = simulate_lwr_swap_goal(setup, (0.05, 0.2), goal)
    overrides = [*SHORT, "weightings=[dynghc]", "transition_start=0.05",
                 "transition_durations=[0.2]", "ee_target=[-0.53, -0.27, 0.46]",
                 "logger.rerun=false"]  # fmt: skip
    scenario = load_scenario("lwr_priority_swap", overrides)
    built = MakeLwrPrioritySwapDiagram(scenario)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    Simulator(built.diagram, context).AdvanceTo(scenario.duration)
    t, e_a = log_arrays(built, "dynghc_T0200ms.A.error", context)
    _, e_b = log_arrays(built, "dynghc_T0200ms.B.error", context)
    _, acc_a = log_arrays(built, "dynghc_T0200ms.A.acceleration", context)
    _, acc_b = log_arrays(built, "dynghc_T0200ms.B.acceleration", context)
    dt = t[1] - t[0]
    tracking_a = SWAP_COST.w_a * dt * sum(math.dist(e_a[:, k], (0, 0, 0)) for k in range(t.size))
    tracking_b = SWAP_COST.w_b * dt * sum(math.dist(e_b[:, k], (0, 0, 0)) for k in range(t.size))
    jerk = SWAP_COST.beta_jerk / 7 * dt * sum(
        math.dist([*acc_a[:, k], *acc_b[:, k]], [*acc_a[:, k - 1], *acc_b[:, k - 1]])
        for k in range(1, t.size)
    )
    duration = SWAP_COST.gamma_time * 0.25
    assert not result["failed"]
    assert result["tracking_a"] == pytest.approx(tracking_a, rel=1e-12)
    assert result["tracking_b"] == pytest.approx(tracking_b, rel=1e-12)
    assert result["jerk"] == pytest.approx(jerk, rel=1e-12)
    assert result["duration"] == pytest.approx(duration, rel=1e-12)
    assert result["cost"] == pytest.approx(tracking_a + tracking_b + jerk + duration, rel=1e-12)
    assert jerk > 0.0 and tracking_b > 0.0
    # the run swapped on [t₁, t₁ + T] (eq. 4.35): α_AB of the logged schedule, 1e-12
    ts, psi = log_arrays(built, "schedule_0.2", context)
    inside = (ts >= 0.05) & (ts <= 0.25)
    expected = 0.5 - 0.5 * np.cos((ts[inside] - 0.05) / 0.2 * np.pi)
    np.testing.assert_allclose(psi[1, inside], expected, atol=1e-12)
    np.testing.assert_allclose(psi[3, inside], 1.0 - expected, atol=1e-12)  # eq. 4.36
    # the goal simulation's score is −c
    assert simulate_swap_goal(setup, (0.05, 0.2), goal).score == pytest.approx(-result["cost"])


def test_swap_times_clip_to_the_range_and_refuse_bad_lambda(setup):
    """Above the range: clipped; T below T_min: raised to it; negative, NaN: ConfigError."""
    assert swap_times(setup, (5.0, 9.0)) == (0.1, 0.3)
    assert swap_times(setup, (0.0, 0.0)) == (0.0, 0.02)
    assert swap_times(setup, (0.07, 0.15)) == (0.07, 0.15)
    with pytest.raises(ConfigError, match="transition_duration") as info:
        swap_times(setup, (0.1, -0.5))
    assert info.value.key == "transition_duration"
    with pytest.raises(ConfigError, match="transition_start") as info:
        swap_times(setup, (-0.1, 0.5))
    assert info.value.key == "transition_start"
    for bad in ((0.1, math.nan), (0.1,), (math.inf, 0.1)):
        with pytest.raises(ConfigError, match="two finite numbers") as info:
            simulate_lwr_swap_goal(setup, bad, {})
        assert info.value.key == "lambda"
    with pytest.raises(ConfigError, match="unknown goal keys"):
        simulate_lwr_swap_goal(setup, (0.0, 0.1), {"target": [0, 0, 0]})
    with pytest.raises(ConfigError, match="ee_target") as info:
        simulate_lwr_swap_goal(setup, (0.0, 0.1), {"ee_target": [math.nan, 0.0, 0.5]})
    assert info.value.key == "ee_target"
    with pytest.raises(ConfigError, match="after the run's duration") as info:
        SwapSetup(setup.scenario, t1_max=0.2, T_min=0.02, T_max=0.3)
    assert info.value.key == "duration"
    with pytest.raises(ConfigError, match="T_min"):
        SwapSetup(setup.scenario, t1_max=0.1, T_min=0.0, T_max=0.3)


def test_short_experiment_runs_end_to_end_and_is_seed_reproducible(tmp_path):
    """``lwr_swap_short`` learned twice: byte-identical roll-outs, λ inside the ranges."""
    first = run_learning("lwr_swap_short", workers=1, out_dir=tmp_path / "a", progress=False)
    again = run_learning("lwr_swap_short", workers=1, out_dir=tmp_path / "b", progress=False)
    text = (tmp_path / "a" / "results.jsonl").read_text()
    assert text and text == (tmp_path / "b" / "results.jsonl").read_text()
    best = first["trials_results"][0]["best_lam"]
    assert best == again["trials_results"][0]["best_lam"]
    assert best != list(resolve_experiment("lwr_swap_short").lam_init)
    assert np.isfinite(first["trials_results"][0]["c_best"])
