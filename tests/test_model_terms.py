"""ModelTerms (sec. 2.1 quantities) against independent computations."""

import numpy as np
from pydrake.multibody.tree import MultibodyForces

from primo.systems.dynamics.model_terms import ModelTerms


def _terms(plant, x):
    terms = ModelTerms(plant, plant.CreateDefaultContext())
    terms.set_state(x)
    return terms


def test_h_equals_inverse_dynamics_at_zero_acceleration(chain_plant, rng):
    """H = C v − τ_g equals RNEA inverse dynamics with v̇ = 0 and gravity (eq. 2.9), 1e-10."""
    x = rng.normal(size=6)
    terms = _terms(chain_plant, x)
    forces = MultibodyForces(chain_plant)
    chain_plant.CalcForceElementsContribution(terms.context, forces)
    tau_id = chain_plant.CalcInverseDynamics(terms.context, np.zeros(3), forces)
    np.testing.assert_allclose(terms.h(), tau_id, atol=1e-10)


def test_mass_matrix_from_inverse_dynamics_columns(chain_plant, rng):
    """M(:, i) = ID(e_i) − ID(0) with gravity off (a second formula for M), 1e-10."""
    terms = _terms(chain_plant, np.r_[rng.normal(size=3), np.zeros(3)])
    zero = MultibodyForces(chain_plant)
    columns = [chain_plant.CalcInverseDynamics(terms.context, e, zero) for e in np.eye(3)]
    base = chain_plant.CalcInverseDynamics(terms.context, np.zeros(3), zero)
    np.testing.assert_allclose(
        terms.mass_matrix(), np.column_stack(columns) - base[:, None], atol=1e-10
    )


def test_jacobian_and_bias_against_finite_differences(chain_plant, rng):
    """J v = d/dt p and J̇ v = d/dt (J v) − J v̇ along a motion (central differences, 1e-6)."""
    frame = chain_plant.GetFrameByName("l2")
    p_F = np.array([0.0, 0.0, 0.4])
    q, v = rng.normal(size=3), rng.normal(size=3)
    h = 1e-6

    def at(qq):
        return _terms(chain_plant, np.r_[qq, v])

    terms = at(q)
    J = terms.jacobian_translational(frame, p_F)
    dp = (at(q + h * v).position(frame, p_F) - at(q - h * v).position(frame, p_F)) / (2 * h)
    np.testing.assert_allclose(J @ v, dp, atol=1e-6)
    # d/dt (J(q) v) with v constant (v̇ = 0) is J̇ v.
    Jv_plus = at(q + h * v).jacobian_translational(frame, p_F) @ v
    Jv_minus = at(q - h * v).jacobian_translational(frame, p_F) @ v
    np.testing.assert_allclose(
        terms.jdot_v_translational(frame, p_F), (Jv_plus - Jv_minus) / (2 * h), atol=1e-6
    )
    Js = terms.jacobian_spatial(frame, p_F)
    np.testing.assert_allclose(Js[3:], J, atol=1e-12)
    Js_plus = at(q + h * v).jacobian_spatial(frame, p_F) @ v
    Js_minus = at(q - h * v).jacobian_spatial(frame, p_F) @ v
    np.testing.assert_allclose(
        terms.jdot_v_spatial(frame, p_F), (Js_plus - Js_minus) / (2 * h), atol=1e-6
    )
