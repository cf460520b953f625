"""controllers.soft.goal_costs: eqs. 3.4–3.6 against hand computations and closed-form integrals."""

import numpy as np
import pytest

from primo.systems.controllers.soft.goal_costs import (
    DisplacementTerm,
    EnergyTerm,
    ReachingScore,
    RegularizationTerm,
    TrackingTerm,
)

THESIS = dict(alpha=15.0, beta=1.0, gamma=0.005)  # eq. 3.4's weights (sec. 3.2)


def test_reaching_score_eq_3_4_hand_computed():
    """S = −(15·0.1 + 1·2 + 0.005·40) = −3.7 for d = 0.1 m, t = 2 s, b = 40 N·m·s (1e-15)."""
    assert ReachingScore(0.1, 2.0, 40.0, **THESIS) == pytest.approx(-3.7, abs=1e-15)
    assert ReachingScore(1.0, 1.0, 1.0, alpha=1, beta=2, gamma=3) == -6.0


def test_energy_term_converges_to_the_closed_form_integral():
    """∫₀^π (|sin t| + |2 cos t|) dt / 2 = (2 + 4)/2 = 3: the rectangle sum converges to it.

    The integrand has equal values at both ends, so the rectangle rule's O(Δt) term cancels
    and its error is O(Δt²): 2.5e-8 at Δt = π/10000, a quarter of that at half the step.
    """
    errors = []
    for n in (10000, 20000):
        t = np.linspace(0.0, np.pi, n + 1)[:-1]
        tau = np.vstack([np.sin(t), 2 * np.cos(t)])
        errors.append(abs(EnergyTerm(tau, np.pi / n, D=2) - 3.0))
    assert errors[0] < 1e-7
    assert errors[1] == pytest.approx(errors[0] / 4, rel=0.05)


def test_force_compensation_terms_eq_3_5_hand_computed():
    """Eq. 3.5 on 3 samples (Δt = 0.1 s): 5000·(5 + 10) mm·0.1 s and 8000/2·0.5 rad·0.1 s."""
    x = np.array([[0, 0, 0], [0.003, 0.004, 0], [0.003, 0.004, 0.01]]).T  # steps of 5, 10 mm
    q = np.array([[0, 0], [0.3, 0.4], [0.3, 0.4]]).T  # one joint step of 0.5 rad, D = 2
    assert DisplacementTerm(x, 0.1, 5000.0) == pytest.approx(7.5, rel=1e-14)
    assert DisplacementTerm(q, 0.1, 8000.0 / 2) == pytest.approx(200.0, rel=1e-14)


def test_tracking_and_jerk_terms_eq_3_6_hand_computed():
    """Eq. 3.6 on 3 samples (Δt = 0.5 s): errors 0, 0.1, 0.2 m; jerk norms 5 and 0 (D = 4)."""
    x_des = np.zeros((3, 3))
    x = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.2, 0]]).T
    error = np.linalg.norm(x_des - x, axis=0)
    assert TrackingTerm(error, 0.5, 25.0) == pytest.approx(25 * 0.3 * 0.5, rel=1e-14)
    xdd = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 0]]).T
    assert DisplacementTerm(xdd, 0.5, 0.06 / 4) == pytest.approx(0.06 / 4 * 5 * 0.5, rel=1e-14)


def test_regularization_term_is_the_mean_weighted_norm_over_the_joints():
    """Σ_i λ_i ‖τ_i‖ = 2·5 + 0.5·2 = 11 N·m at 3 samples, D = 2, Δt = 0.1: 3·11/2·0.1 = 1.65."""
    lam = np.array([2.0, 0.5])
    tau = np.array([[3.0, 4.0], [0.0, 2.0]])  # ‖τ_1‖ = 5, ‖τ_2‖ = 2 [N·m]
    weighted = np.full(3, lam @ np.linalg.norm(tau, axis=1))
    assert RegularizationTerm(weighted, 0.1, 2) == pytest.approx(1.65, rel=1e-14)
