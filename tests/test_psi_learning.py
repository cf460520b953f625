"""Learning planar4's priority matrix Ψ (diagrams.interference.psi_goals, learning.psi_experiments).

The independent computations: the ``planar4_ghc`` scenario's own run (all outputs logged, Ψ
from its one-parameter family) gives the task errors the eq. Ψ.2 terms are summed from by hand
here; targets the arm reaches together must be reached whatever Ψ (both errors < 1 mm).
"""

import dataclasses
import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from primo.analysis.learning.registry import resolve_experiment
from primo.diagrams.interference.build import MakePlanar4GhcDiagram
from primo.diagrams.interference.psi_goals import PSI_COST, psi_of, simulate_planar4_psi_goal
from primo.diagrams.registry import load_scenario
from primo.diagrams.signals import log_arrays
from primo.systems.core.errors import ConfigError


def test_psi_of_clips_to_the_unit_interval_and_refuses_bad_lambda():
    """Ψ = [[0, α_AB], [α_BA, 0]] with each α clipped to [0, 1]; bad λ is a ConfigError."""
    np.testing.assert_array_equal(psi_of((0.25, 3.0)), [[0.0, 0.25], [1.0, 0.0]])
    np.testing.assert_array_equal(psi_of((-1.0, 0.5)), [[0.0, 0.0], [0.5, 0.0]])
    for bad in ((0.5,), (0.1, np.nan), (1, 2, 3)):
        with pytest.raises(ConfigError, match="α_AB, α_BA"):
            psi_of(bad)
    with pytest.raises(ConfigError, match="unknown goal keys"):
        simulate_planar4_psi_goal(load_scenario("planar4_ghc"), (0.0, 1.0), {"target": [0, 0]})


def test_cost_terms_equal_the_scenario_run_summed_by_hand():
    """α_AB = 0.3 (α_BA = 0.7): eq. Ψ.2 from the planar4_ghc build with every output logged."""
    scenario = load_scenario("planar4_ghc", ["duration=0.5"])
    result = simulate_planar4_psi_goal(scenario, (0.3, 0.7), {})
    full = dataclasses.replace(
        scenario,
        alphas=[0.3],
        weightings=["dynghc"],
        logger=dataclasses.replace(scenario.logger, rerun=False),
    )
    built = MakePlanar4GhcDiagram(full)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    simulator = Simulator(built.diagram, context)
    simulator.AdvanceTo(full.duration)
    t, e_a = log_arrays(built, "dynghc_a030.A.error", context)
    _, e_b = log_arrays(built, "dynghc_a030.B.error", context)
    _, acc = log_arrays(built, "dynghc_a030.A.acceleration", context)
    dt = t[1] - t[0]
    tracking_a = PSI_COST.w_a * dt * sum(np.hypot(*e_a[:, k]) for k in range(t.size))
    tracking_b = PSI_COST.w_b * dt * sum(np.hypot(*e_b[:, k]) for k in range(t.size))
    jerk = PSI_COST.beta_jerk / 4 * dt * sum(
        np.hypot(*(acc[:, k] - acc[:, k - 1])) for k in range(1, t.size)
    )
    assert result["tracking_a"] == pytest.approx(tracking_a, rel=1e-12)
    assert result["tracking_b"] == pytest.approx(tracking_b, rel=1e-12)
    assert result["jerk"] == pytest.approx(jerk, rel=1e-12)
    assert result["cost"] == pytest.approx(tracking_a + tracking_b + jerk, rel=1e-12)


def test_compatible_targets_are_reached_under_every_psi():
    """The default targets are reachable together: every Ψ ends with both errors < 1 mm."""
    scenario = load_scenario("planar4_ghc")
    for lam in ((0.0, 1.0), (0.5, 0.5)):
        result = simulate_planar4_psi_goal(scenario, lam, {})
        assert not result["failed"]
        assert result["final_error_a"] < 1e-3 and result["final_error_b"] < 1e-3


def test_goal_sets_conflict_and_differ():
    """Training and test pairs differ; some pairs are farther apart than links 3+4 (1 m)."""
    experiment = resolve_experiment("planar4_psi")
    assert len(experiment.train_goals) == len(experiment.test_goals) == 8
    assert not {json.dumps(g) for g in experiment.train_goals} & {
        json.dumps(g) for g in experiment.test_goals
    }
    gaps = [
        np.linalg.norm(np.subtract(g["target_a"], g["target_b"])) for g in experiment.train_goals
    ]
    assert min(gaps) < 1.0 < max(gaps)
