"""Closed-loop linearization with Drake's Linearize and the stability verdict."""

import numpy as np
import pytest

from primo.analysis.linearization import (
    AnalyzeStability,
    FiniteDifferenceA,
    LinearizeClosedLoop,
    NotAnEquilibriumError,
)
from primo.diagrams.joint_motion.build import MakeJointMotionDiagram
from primo.diagrams.registry import load_scenario


def _loop(overrides=(), allow_unstable=False):
    scenario = load_scenario("lwr_joint_motion", overrides, allow_unstable=allow_unstable)
    built = MakeJointMotionDiagram(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    return scenario, built, context


def test_linearize_matches_central_finite_differences():
    """Linearize's A equals a central finite-difference A of the same loop to 1e-5 relative."""
    _, built, context = _loop()
    linear, _ = LinearizeClosedLoop(built.diagram, context)
    A = np.asarray(linear.A())
    A_fd = FiniteDifferenceA(built.diagram, context, step=1e-6)
    assert np.linalg.norm(A - A_fd) <= 1e-5 * np.linalg.norm(A_fd)
    np.testing.assert_allclose(A, A_fd, rtol=1e-5, atol=1e-5 * np.abs(A_fd).max())


def test_linearization_equals_the_eq_2_12_error_dynamics():
    """With an exact model, A = [[0, I], [−K, −D]] (ë + D ė + K e = 0), to 1e-8."""
    scenario, built, context = _loop()
    linear, _ = LinearizeClosedLoop(built.diagram, context)
    n = built.plant.num_positions()
    K, D = scenario.controller.kp[0], scenario.controller.kd[0]
    expected = np.block([[np.zeros((n, n)), np.eye(n)], [-K * np.eye(n), -D * np.eye(n)]])
    np.testing.assert_allclose(np.asarray(linear.A()), expected, atol=1e-8)


def test_lwr_loop_at_posture_target_is_stable():
    """The lwr loop at its posture target is asymptotically stable (abscissa −D/2 = −20)."""
    _, built, context = _loop()
    report = AnalyzeStability(built.diagram, context)
    assert report.stable and not report.discrete
    assert report.margin == pytest.approx(-20.0, abs=1e-3)  # double pole at −√K = −D/2
    assert "asymptotically stable" in report.verdict()
    # Every pole, not only the abscissa: K × 2 keeps the abscissa at −20 (poles −20 ± 20i), so
    # all 14 must sit at the double root of s² + D s + K. Rounding splits a double root by
    # ≈ √ε·20 ≈ 3e-7; a 10 % error in K moves the poles by ±6.3i, in D by 2 along the axis.
    assert np.abs(report.eigenvalues - (-20.0)).max() < 1e-4


def test_negative_gains_are_reported_unstable():
    """With K = −100, D = 40 the loop is unstable; abscissa −20 + √500 (closed form), 1e-6.

    (A negative gain is refused unless allowed: this is the study of the unstable loop.)
    """
    _, built, context = _loop(["controller.kp=[-100.0]"], allow_unstable=True)
    report = AnalyzeStability(built.diagram, context)
    assert not report.stable
    assert report.margin == pytest.approx(-20.0 + np.sqrt(500.0), abs=1e-6)
    assert "NOT" in report.verdict()


def test_off_equilibrium_state_is_rejected():
    """Linearizing at a state that is not an equilibrium raises NotAnEquilibriumError."""
    _, built, context = _loop()
    plant_context = built.plant.GetMyMutableContextFromRoot(context)
    built.plant.SetVelocities(plant_context, np.full(built.plant.num_velocities(), 0.1))
    with pytest.raises(NotAnEquilibriumError, match="not an equilibrium"):
        LinearizeClosedLoop(built.diagram, context)
