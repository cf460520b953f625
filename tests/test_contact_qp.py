"""QP contact-force distribution for PIDC (pidc/contact_qp.py; thesis sec. 5.6, refs [96]/[112])."""

import math

import numpy as np
import pytest

from primo import models
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_forces import (
    centroid_contact_forces,
    friction_cone_margins,
)
from primo.systems.controllers.pidc.contact_nullspace import FullRankConstraintBasis
from primo.systems.controllers.pidc.contact_qp import (
    SOLVERS,
    ContactForceQPError,
    contact_force_map,
    distribute_contact_forces,
    friction_pyramid,
)
from primo.systems.controllers.pidc.contact_set import ContactPoint, ContactSet
from primo.systems.controllers.pidc.pidc_projection import actuated_mask, pidc_torque
from primo.systems.core.errors import UnknownNameError
from primo.systems.dynamics.model_terms import ModelTerms

G_Z = 9.81  # [m/s²] the plants' gravity
MU = 0.5
BOX_MASS = 9.2  # [kg] lwr_hand's box (thesis sec. 5.4.1)
FINGERTIPS = [f"arm{i}.fingertip" for i in range(4)]


# ------------------------------------------------------------------------------ helpers


def predicted_force(J_c, actuated, tau_u, tau_rest, F):
    """λ(F) = (J_cᵀ)⁺(pidc_torque(J_c, S, τ_u, J_cᵀF + τ_rest) − τ_rest), evaluated directly."""
    tau = pidc_torque(J_c, actuated, tau_u, J_c.T @ F + tau_rest)
    return FullRankConstraintBasis(J_c).pinv_apply(tau - tau_rest)


def random_hand_state(model, rng):
    """Default q with noise on the 28 arm joints, random velocities (34)."""
    q = model.default_q.copy()
    q[:28] += 0.05 * rng.normal(size=28)
    return np.r_[q, 0.3 * rng.normal(size=34)]


def hand_kinematics(model, terms, frames=FINGERTIPS):
    """Rigid-grasp rows J_c (as analysis/bench/pidc.py) of point contacts at ``frames``."""
    contacts = ContactSet(
        model,
        [ContactPoint(frame, "point") for frame in frames],
        mode="relative",
        object_frame="object",
        virtual_object=True,
    )
    return contacts.evaluate(terms)


def radial_normals(p_WC, p_WO):
    """The box's outward (horizontal, radial) surface normals at the fingertips (B × 3)."""
    radial = (p_WC - p_WO) * np.array([1.0, 1.0, 0.0])
    return radial / np.linalg.norm(radial, axis=1)[:, None]


@pytest.fixture(scope="module")
def hand():
    """lwr_hand and its ModelTerms."""
    model = models.load("lwr_hand")
    return model, ModelTerms(model.plant, model.plant.CreateDefaultContext())


@pytest.fixture(scope="module")
def hand_hold(hand):
    """The hand holding the 9.2 kg box at rest: A, b, J_c, normals, the heuristic F_c (5 N).

    At rest (q̇ = 0) the static hold τ_u = h gives ε = M M_c⁻¹(N_c(τ_u − h) + Ṅ_c q̇) = 0
    (eq. 2.48), so τ_rest = h + ε = h — what the controller computes at its reference with
    zero posture error.
    """
    model, terms = hand
    terms.set_state(np.r_[model.default_q, np.zeros(34)])
    k = hand_kinematics(model, terms)
    h = terms.h()
    actuated = actuated_mask(model.plant)
    A, b = contact_force_map(k.J_c_rows, actuated, h, h)
    return {
        "A": A,
        "b": b,
        "J_c": k.J_c_rows,
        "G_a": k.G[:, :12],
        "h": h,
        "actuated": actuated,
        "normals": radial_normals(k.p_WC, k.p_WO),
        "F_heuristic": centroid_contact_forces(k.p_WC, 5.0).reshape(-1),
    }


def assert_feasible(result, A, b, normals, mu, f_min, margin, *, pyramid=True, facets=4):
    """Every QP constraint holds to 1e-6 N (independently re-evaluated from λ = A F + b)."""
    lam = A @ result.F + b
    np.testing.assert_allclose(result.lam, lam, rtol=0, atol=1e-12)
    forces = lam.reshape(-1, 3)
    f_n = -(forces * normals).sum(axis=1)
    assert np.all(f_n >= f_min - 1e-6), f_n
    report = friction_cone_margins(forces, normals, mu)
    assert np.all(report.margin >= margin - 1e-6), report.margin
    np.testing.assert_allclose(result.margins, report.margin, rtol=0, atol=1e-12)
    if pyramid:
        G, _ = friction_pyramid(normals, mu, facets=facets)
        assert np.all(np.einsum("ijl,il->ij", G, forces) <= -margin + 1e-6)
    assert np.all(np.isfinite(result.F))


# ------------------------------------------------------------------------------ the map λ(F)


def test_force_map_matches_direct_evaluation_on_the_hand(hand):
    """λ(F) from pidc_torque equals A F + b for random F, τ_u, τ_rest and states (rtol 1e-9)."""
    model, terms = hand
    rng = np.random.default_rng(0)
    actuated = actuated_mask(model.plant)
    for frames in (FINGERTIPS, FINGERTIPS[:1]):  # exact coupling; rank(B) < n_u (1 contact)
        for _ in range(3):
            terms.set_state(random_hand_state(model, rng))
            J_c = hand_kinematics(model, terms, frames).J_c_rows
            tau_u, tau_rest = 20 * rng.normal(size=34), 20 * rng.normal(size=34)
            A, b = contact_force_map(J_c, actuated, tau_u, tau_rest)
            for _ in range(3):
                F = 50 * rng.normal(size=J_c.shape[0])
                direct = predicted_force(J_c, actuated, tau_u, tau_rest, F)
                expected = A @ F + b
                np.testing.assert_allclose(
                    direct, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
                )


def test_force_map_of_the_hand_moves_only_internal_forces(hand_hold):
    """At rest, G_a A = 0 and G_a b = [0, 0, m g, 0, 0, 0]: F only changes internal forces."""
    A, b, G_a = hand_hold["A"], hand_hold["b"], hand_hold["G_a"]
    weight = BOX_MASS * G_Z  # [N] the fingers carry the box: wrench on the box cancels gravity
    np.testing.assert_allclose(G_a @ A, 0.0, atol=1e-9)
    np.testing.assert_allclose(G_a @ b, [0, 0, weight, 0, 0, 0], atol=1e-9 * weight)
    np.testing.assert_allclose(A @ A, A, atol=1e-9)  # an (oblique) projector
    # 12 force rows − 6 passive object joints. The rank is decided with a cutoff from the problem:
    # A's kept singular values are ≥ 1 (a projector), its structural zeros are rounding (≈ 1e-15,
    # too close to numpy's default cutoff 12 ε σ_max ≈ 4e-15 to decide on every CPU).
    assert np.linalg.matrix_rank(A, tol=1e-9 * np.linalg.norm(A, 2)) == 12 - 6


def test_force_map_is_identity_for_a_fully_actuated_arm():
    """For the fixed-base LWR (S = I) with an ee point contact, A = I and b = 0 (1e-9)."""
    model = models.load("lwr")
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    rng = np.random.default_rng(1)
    terms.set_state(np.r_[model.default_q + 0.2 * rng.normal(size=7), rng.normal(size=7)])
    k = ContactSet(model, [ContactPoint("ee", "point")]).evaluate(terms)
    actuated = actuated_mask(model.plant)
    assert actuated.all()
    tau_u, tau_rest = 10 * rng.normal(size=7), 10 * rng.normal(size=7)
    A, b = contact_force_map(k.J_c, actuated, tau_u, tau_rest)
    np.testing.assert_allclose(A, np.eye(3), rtol=0, atol=1e-9)
    np.testing.assert_allclose(b, 0.0, atol=1e-9)
    F = 30 * rng.normal(size=3)
    np.testing.assert_allclose(predicted_force(k.J_c, actuated, tau_u, tau_rest, F), F, atol=1e-9)


def test_force_map_on_anymal_carries_the_weight():
    """ANYmal's four feet (absolute), at rest with τ_u = h: λ(F) = A F + b, Σ b_z = −m g."""
    model = models.load("anymal")
    plant = model.plant
    terms = ModelTerms(plant, plant.CreateDefaultContext())
    terms.set_state(np.r_[model.default_q, np.zeros(plant.num_velocities())])
    feet = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
    J_c = ContactSet(model, [ContactPoint(f) for f in feet]).evaluate(terms).J_c
    actuated = actuated_mask(plant)
    h = terms.h()
    A, b = contact_force_map(J_c, actuated, h, h)
    rng = np.random.default_rng(2)
    F = 40 * rng.normal(size=12)
    expected = A @ F + b
    np.testing.assert_allclose(
        predicted_force(J_c, actuated, h, h, F), expected, rtol=1e-9, atol=1e-9 * 100
    )
    mass = plant.CalcTotalMass(plant.CreateDefaultContext(), [model.instances["anymal"]])
    # Feet push down on the ground (λ_z < 0 in the eq. 2.9 convention) with the robot's weight.
    assert b.reshape(4, 3)[:, 2].sum() == pytest.approx(-mass * G_Z, rel=1e-9)
    assert expected.reshape(4, 3)[:, 2].sum() == pytest.approx(-mass * G_Z, rel=1e-9)


def test_force_map_rejects_dependent_rows_and_bad_input(hand):
    """Eq. 2.36's rank-deficient J_c, wrong shapes, a non-boolean mask → ContactError."""
    model, terms = hand
    terms.set_state(np.r_[model.default_q, np.zeros(34)])
    k = hand_kinematics(model, terms)
    actuated = actuated_mask(model.plant)
    h = terms.h()
    with pytest.raises(ContactError, match="full row rank"):
        contact_force_map(k.J_c, actuated, h, h)
    with pytest.raises(ContactError, match="tau_u"):
        contact_force_map(k.J_c_rows, actuated, h[:-1], h)
    with pytest.raises(ContactError, match="tau_rest"):
        contact_force_map(k.J_c_rows, actuated, h, np.full(34, np.nan))
    with pytest.raises(ContactError, match="boolean mask"):
        contact_force_map(k.J_c_rows, actuated.astype(float), h, h)
    with pytest.raises(ContactError, match="non-empty"):
        contact_force_map(np.zeros((0, 34)), actuated, h, h)


# ------------------------------------------------------------------------------ the pyramid


def test_pyramid_is_inscribed_in_the_cone():
    """Pyramid (margin m) ⊂ cone (margin m), and the cone of μ cos(π/k) (margin m) ⊂ pyramid."""
    rng = np.random.default_rng(3)
    for facets in (4, 6, 8):
        normals = rng.normal(size=(200, 3))
        normals /= np.linalg.norm(normals, axis=1)[:, None]
        mu, m = rng.uniform(0.2, 1.2, size=200), 1.5
        G, mu_eff = friction_pyramid(normals, mu, facets=facets)
        np.testing.assert_allclose(mu_eff, mu * math.cos(math.pi / facets))
        # Half pushing with tangential loads of either side of the cone, half arbitrary.
        f_n = rng.uniform(0.0, 30.0, size=200)
        tangential = 15 * rng.normal(size=(200, 3))
        tangential -= (tangential * normals).sum(axis=1)[:, None] * normals
        forces = -f_n[:, None] * normals + tangential
        forces[100:] = 20 * rng.normal(size=(100, 3))
        in_pyramid = np.all(np.einsum("ijl,il->ij", G, forces) <= -m, axis=1)
        margins = friction_cone_margins(forces, normals, mu).margin
        assert 20 < in_pyramid.sum() < 180  # both cases occur
        assert np.all(margins[in_pyramid] >= m - 1e-12)
        inner = friction_cone_margins(forces, normals, mu_eff).margin
        assert (inner >= m).sum() > 10
        assert np.all(in_pyramid[inner >= m])


# ------------------------------------------------------------------------------ the QP


def test_single_contact_solution_matches_closed_forms():
    """A = I, n = z: F = −f_min n for F_ref = 0; F = the projection of F_ref onto a facet."""
    A, b, n = np.eye(3), np.zeros(3), np.array([[0.0, 0.0, 1.0]])
    for solver in SOLVERS:
        result = distribute_contact_forces(A, b, n, MU, f_min=10.0, solver=solver)
        np.testing.assert_allclose(result.F, [0, 0, -10.0], atol=1e-5)
    # F_ref = (10, 0, −4) N pushes 4 N down with 10 N along +x: outside the cone of μ = 0.5.
    # The 4-facet pyramid (facets along ±x, ±y for n = z) projects it onto the +x facet
    # g·F ≤ 0, g = (1, 0, μ_eff); the cost ½‖F − F_ref‖² + ½ε‖F‖² shrinks F_ref by 1/(1 + ε).
    F_ref = np.array([10.0, 0.0, -4.0]) / (1 + 1e-6)
    g = np.array([1.0, 0.0, MU * math.cos(math.pi / 4)])
    expected = F_ref - (g @ F_ref) / (g @ g) * g
    for solver in ("osqp", "clarabel"):
        result = distribute_contact_forces(A, b, n, MU, f_min=0.0, F_ref=F_ref, solver=solver)
        np.testing.assert_allclose(result.F, expected, atol=1e-5)
    # The exact cone (SOCP) projects onto the cone surface: ‖f_t‖ = μ f_n.
    result = distribute_contact_forces(A, b, n, MU, f_min=0.0, F_ref=F_ref, solver="clarabel_socp")
    assert result.margins[0] == pytest.approx(0.0, abs=1e-6)
    assert result.F[1] == pytest.approx(0.0, abs=1e-6)


def test_heuristic_force_violates_the_cone_and_qp_fixes_it(hand_hold):
    """5 N toward the centroid: predicted λ outside μ = 0.5; the QP's F: all λ inside by 2 N."""
    A, b, normals = hand_hold["A"], hand_hold["b"], hand_hold["normals"]
    J_c, actuated, h = hand_hold["J_c"], hand_hold["actuated"], hand_hold["h"]
    F_c = hand_hold["F_heuristic"]
    heuristic = friction_cone_margins(predicted_force(J_c, actuated, h, h, F_c), normals, MU)
    assert not heuristic.inside.any()  # the fingers do not even push: f_n < 0
    margin, f_min = 2.0, 1.0
    for solver in SOLVERS:
        result = distribute_contact_forces(
            A, b, normals, MU, f_min=f_min, margin=margin, F_ref=F_c, solver=solver
        )
        assert result.solver == solver and result.status == "kSolutionFound"
        assert_feasible(result, A, b, normals, MU, f_min, margin, pyramid=solver != "clarabel_socp")
        # What the controller would predict for this command (pidc_torque, not the map).
        lam = predicted_force(J_c, actuated, h, h, result.F)
        report = friction_cone_margins(lam, normals, MU)
        assert report.all_inside and report.margin.min() >= margin - 1e-6


def test_osqp_and_clarabel_agree(hand_hold):
    """OSQP and Clarabel give the same F (1e-5 N) for minimum force and for F_ref = heuristic."""
    A, b, normals = hand_hold["A"], hand_hold["b"], hand_hold["normals"]
    for F_ref in (None, hand_hold["F_heuristic"]):
        kwargs = dict(f_min=1.0, margin=2.0, F_ref=F_ref)
        osqp = distribute_contact_forces(A, b, normals, MU, solver="osqp", **kwargs)
        clarabel = distribute_contact_forces(A, b, normals, MU, solver="clarabel", **kwargs)
        np.testing.assert_allclose(osqp.F, clarabel.F, rtol=0, atol=1e-5)
        np.testing.assert_allclose(osqp.lam, clarabel.lam, rtol=0, atol=1e-5)
        assert_feasible(osqp, A, b, normals, MU, 1.0, 2.0)
        assert_feasible(clarabel, A, b, normals, MU, 1.0, 2.0)


def test_feasible_reference_is_kept_and_minimum_force_is_smaller(hand_hold):
    """F_ref feasible (margins ≥ 10 N) and w = 1e3: F ≈ F_ref; F_ref = 0 gives a smaller ‖F‖."""
    A, b, normals = hand_hold["A"], hand_hold["b"], hand_hold["normals"]
    rng = np.random.default_rng(4)
    # A strictly feasible command: the QP with a 10 N margin plus a random internal squeeze.
    squeeze = distribute_contact_forces(A, b, normals, MU, f_min=1.0, margin=10.0).F
    F_ref = squeeze + rng.uniform(0.0, 2.0) * hand_hold["F_heuristic"]
    reference = friction_cone_margins(A @ F_ref + b, normals, MU)
    assert reference.margin.min() >= 10.0 - 1e-6
    for solver in ("osqp", "clarabel"):
        result = distribute_contact_forces(
            A, b, normals, MU, f_min=1.0, margin=2.0, F_ref=F_ref, weight=1e3, solver=solver
        )
        np.testing.assert_allclose(result.F, F_ref, rtol=0, atol=1e-6 * np.abs(F_ref).max())
        minimum = distribute_contact_forces(A, b, normals, MU, f_min=1.0, margin=2.0, solver=solver)
        assert np.linalg.norm(minimum.F) < np.linalg.norm(F_ref)


def test_infeasible_problem_raises_naming_the_solver(hand_hold):
    """μ tiny + f_min large against a big b (F has no effect), and same-side normals → raise."""
    A, b = np.zeros((3, 3)), np.array([10.0, 0.0, -5.0])  # 10 N tangential, 5 N normal
    for solver in SOLVERS:
        with pytest.raises(ContactForceQPError, match=solver) as info:
            distribute_contact_forces(A, b, [0.0, 0.0, 1.0], 1e-3, f_min=100.0, solver=solver)
        assert info.value.solver == solver and "Infeasible" in info.value.status
    # The hand cannot push on all four fingertips toward −x: the box's Σf_x is fixed (zero).
    same_side = np.tile([1.0, 0.0, 0.0], (4, 1))
    with pytest.raises(ContactForceQPError, match="osqp"):
        distribute_contact_forces(hand_hold["A"], hand_hold["b"], same_side, MU, f_min=5.0)


def test_bad_input_raises_clear_errors():
    """Bad shapes, μ ≤ 0, f_min < 0, NaN, a bad facet count, an unknown solver: clear errors."""
    A, b, n = np.eye(6), np.zeros(6), np.tile([0.0, 0.0, 1.0], (2, 1))
    cases = [
        (dict(A=np.eye(5)), "3 rows per point contact"),
        (dict(b=np.zeros(5)), r"b must have shape \(6,\)"),
        (dict(normals=np.ones((3, 3))), "normals must have shape"),
        (dict(normals=np.zeros((2, 3))), "zero or non-finite normal"),
        (dict(mu=-0.5), "mu must be > 0"),
        (dict(mu=[0.5, 0.0]), "mu must be > 0"),
        (dict(mu=[0.5, 0.5, 0.5]), "mu must be a scalar"),
        (dict(f_min=-1.0), "f_min must be ≥ 0"),
        (dict(b=np.full(6, np.nan)), "non-finite"),
        (dict(margin=-1.0), "margin must be finite and ≥ 0"),
        (dict(facets=2), "facets must be an integer ≥ 3"),
        (dict(F_ref=np.zeros(4)), r"F_ref must have shape \(6,\)"),
        (dict(weight=0.0, regularization=0.0), "weight \\+ regularization"),
    ]
    for change, message in cases:
        args = dict(A=A, b=b, normals=n, mu=MU, f_min=1.0) | change
        with pytest.raises(ContactError, match=message):
            distribute_contact_forces(
                args.pop("A"), args.pop("b"), args.pop("normals"), args.pop("mu"), **args
            )
    with pytest.raises(UnknownNameError, match="osqp"):
        distribute_contact_forces(A, b, n, MU, f_min=1.0, solver="gurobi")
