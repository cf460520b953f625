"""Contact kernels (thesis secs. 2.3, 5.2–5.3): grasp matrix, J_c, N_c, Ṅ_c, PIDC eq. 5.7."""

import numpy as np
import pytest
import scipy.linalg
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

from primo import models
from primo.systems.controllers.pidc.contact import (
    ContactError,
    drake_to_thesis_rows,
    grasp_matrix,
    grasp_nullspace_projector,
    partial_grasp_matrix,
    relative_constraint_jacobian,
    skew,
)
from primo.systems.controllers.pidc.contact_forces import (
    centroid_contact_forces,
    friction_cone_margins,
    pushing_contact_forces,
)
from primo.systems.controllers.pidc.contact_nullspace import (
    ContactNullspace,
    FullRankConstraintBasis,
)
from primo.systems.controllers.pidc.contact_set import ContactPoint, ContactSet
from primo.systems.controllers.pidc.pidc_projection import (
    PidcProjection,
    actuated_mask,
    pidc_torque,
)
from primo.systems.core.errors import UnknownNameError
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics.linalg import range_basis

FEET = ("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")


# ------------------------------------------------------------------------------ helpers


@pytest.fixture(scope="module")
def hand():
    """The lwr_hand model (4 LWR arms + free box) and ModelTerms on its own context."""
    model = models.load("lwr_hand")
    return model, ModelTerms(model.plant, model.plant.CreateDefaultContext())


@pytest.fixture(scope="module")
def anymal():
    """The anymal model and ModelTerms on its own context."""
    model = models.load("anymal")
    return model, ModelTerms(model.plant, model.plant.CreateDefaultContext())


def random_state(model, rng, q_noise=0.1, v_scale=0.3):
    """Default q with noise on the revolute joints (quaternions untouched), random v."""
    plant = model.plant
    q = model.default_q.copy()
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.type_name() == "revolute":
            q[joint.position_start()] += q_noise * rng.normal()
    return np.r_[q, v_scale * rng.normal(size=plant.num_velocities())]


def hand_contacts(model, kind="point"):
    """The four fingertip contacts, relative constraint with the virtual object contact."""
    return ContactSet(
        model,
        [ContactPoint(f"arm{i}.fingertip", kind) for i in range(4)],
        mode="relative",
        object_frame="object",
        virtual_object=True,
    )


def feet_contacts(model, feet=FEET):
    """Absolute point contacts of the given feet (sec. 5.5.1)."""
    return ContactSet(model, [ContactPoint(f) for f in feet], mode="absolute")


def svd_pinv(A, rtol=1e-9):
    """Moore–Penrose inverse with an explicit relative cutoff on the singular values."""
    U, s, Vt = np.linalg.svd(A)
    k = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
    return Vt[:k].T @ np.diag(1 / s[:k]) @ U[:, :k].T


def svd_nullspace(J, rtol=1e-9):
    """N_c = I − J⁺J from an SVD with an explicit rank cutoff."""
    D = J.shape[1]
    if J.shape[0] == 0:
        return np.eye(D)
    return np.eye(D) - svd_pinv(J, rtol) @ J


def reference_pidc(J, actuated, tau_u, tau_c):
    """Eq. 5.7 evaluated literally with careful SVD pseudoinverses (rtol 1e-9)."""
    D = J.shape[1]
    S, eye = np.diag(actuated.astype(float)), np.eye(D)
    N = svd_nullspace(J)
    contact = (eye - svd_pinv((eye - S) @ (eye - N))) @ (eye - N)
    return svd_pinv(N @ S) @ N @ tau_u + contact @ tau_c


def kkt_dynamics(M, h, J, Jdot_v, tau):
    """Constrained dynamics M q̈ + h + Jᵀ F = τ, J q̈ + J̇ q̇ = 0 (eqs. 2.9, 2.32); J full rank."""
    m, D = J.shape
    K = np.block([[M, J.T], [J, np.zeros((m, m))]])
    solution = np.linalg.solve(K, np.r_[tau - h, -Jdot_v])
    return solution[:D], solution[D:]


def advance(model, terms, x, dt):
    """State with q advanced by dt along v (q̇ = N(q) v), v unchanged."""
    plant = model.plant
    nq = plant.num_positions()
    terms.set_state(x)
    qdot = plant.MapVelocityToQDot(terms.context, x[nq:])
    return np.r_[x[:nq] + dt * qdot, x[nq:]]


# ------------------------------------------------------------------------------ grasp matrix


def test_skew_is_cross_product(rng):
    """S(r) x = r × x (eq. 2.34), 1e-15."""
    r, x = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(r) @ x, np.cross(r, x), atol=1e-15)


def test_partial_grasp_matrix_maps_wrench_and_twist(rng):
    """G_i[f; m] = [R f; r × R f + R m] and G_iᵀ[v; ω] = Rᵀ[v + ω × r; ω] (eq. 2.33), 1e-14."""
    r = rng.normal(size=3)
    R = scipy.linalg.expm(skew(rng.normal(size=3)))
    f, m = rng.normal(size=3), rng.normal(size=3)
    G = partial_grasp_matrix(r, R)
    np.testing.assert_allclose(
        G @ np.r_[f, m], np.r_[R @ f, np.cross(r, R @ f) + R @ m], atol=1e-14
    )
    v, w = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(
        G.T @ np.r_[v, w], np.r_[R.T @ (v + np.cross(w, r)), R.T @ w], atol=1e-14
    )
    np.testing.assert_allclose(partial_grasp_matrix(r, R, point=True), G[:, :3], atol=0)


def test_grasp_matrix_with_virtual_contact():
    """G = [G_1..G_B, I₆] (eqs. 2.35, 5.11); GFc = 0 on the internal-wrench projector's range."""
    rng = np.random.default_rng(3)
    partials = [partial_grasp_matrix(rng.normal(size=3), point=p) for p in (True, False, True)]
    G = grasp_matrix(partials, virtual_object=True)
    assert G.shape == (6, 3 + 6 + 3 + 6)
    np.testing.assert_array_equal(G[:, -6:], np.eye(6))
    P = grasp_nullspace_projector(G)
    np.testing.assert_allclose(G @ P, 0, atol=1e-12)
    np.testing.assert_allclose(P @ P, P, atol=1e-12)
    # not just any projector in the nullspace (0 would pass the two lines above): the whole
    # nullspace, I − G⁺G of the full-row-rank G (σ_min/σ_max = 0.28: numpy's pinv is exact here)
    assert np.linalg.matrix_rank(G, tol=1e-9) == 6
    np.testing.assert_allclose(P, np.eye(18) - np.linalg.pinv(G) @ G, atol=1e-12)
    with pytest.raises(ContactError):
        grasp_matrix([])


def test_drake_rows_convert_to_thesis_order(hand):
    """Drake's spatial Jacobian [ω; v] becomes [v; ω]: its top rows are J_v (1e-15)."""
    model, terms = hand
    terms.set_state(random_state(model, np.random.default_rng(1)))
    frame = model.frame("arm1.fingertip")
    J = drake_to_thesis_rows(terms.jacobian_spatial(frame))
    np.testing.assert_allclose(J[:3], terms.jacobian_translational(frame), atol=1e-15)


# ------------------------------------------------------------------------------ J_c, N_c


@pytest.mark.parametrize("kind", ["point", "full"])
def test_hand_constraint_means_rigid_grasp(hand, kind):
    """q̇ ∈ null(J_c) (eq. 2.36 with I₆) ⇔ fingertips move as points of the object (1e-10)."""
    model, terms = hand
    rng = np.random.default_rng(5)
    terms.set_state(random_state(model, rng))
    contacts = hand_contacts(model, kind)
    k = contacts.evaluate(terms)
    N = ContactNullspace(k.J_c)
    assert N.rank == (12 if kind == "point" else 24)
    # The full-rank rows of the same constraint have the same nullspace.
    np.testing.assert_allclose(N.matrix(), ContactNullspace(k.J_c_rows).matrix(), atol=1e-10)
    np.testing.assert_allclose(N.matrix(), svd_nullspace(k.J_c), atol=1e-10)
    v = N.apply(rng.normal(size=34))
    object_frame = model.frame("object")
    V_O = drake_to_thesis_rows(terms.jacobian_spatial(object_frame) @ v)
    for i, frame in enumerate(contacts.frames):
        r = k.p_WC[i] - k.p_WO
        expected = V_O[:3] + np.cross(V_O[3:], r)
        np.testing.assert_allclose(terms.jacobian_translational(frame) @ v, expected, atol=1e-10)
        if kind == "full":
            w = terms.jacobian_spatial(frame)[:3] @ v
            np.testing.assert_allclose(w, V_O[3:], atol=1e-10)


def test_nullspace_properties_random(rng):
    """N_c = N_cᵀ = N_c², J_c N_c = 0, rank = D − tr N_c, also for rank-deficient J_c (1e-12)."""
    for m, D, rank in [(3, 7, 3), (6, 10, 4), (12, 9, 9), (0, 5, 0)]:
        J = rng.normal(size=(m, rank)) @ rng.normal(size=(rank, D)) if m else np.zeros((0, D))
        N = ContactNullspace(J)
        Nm = N.matrix()
        assert N.rank == rank
        np.testing.assert_allclose(Nm, Nm.T, atol=1e-12)
        np.testing.assert_allclose(Nm @ Nm, Nm, atol=1e-12)
        np.testing.assert_allclose(J @ Nm, 0, atol=1e-12)
        np.testing.assert_allclose(np.trace(Nm), D - rank, atol=1e-12)
        np.testing.assert_allclose(Nm, svd_nullspace(J), atol=1e-10)


def test_constrained_inertia_solves(anymal):
    """M_c = N_cM + I − N_c (eq. 2.46); M_c⁻¹y and M_c⁻¹N_c equal dense solves (1e-9)."""
    model, terms = anymal
    rng = np.random.default_rng(7)
    terms.set_state(random_state(model, rng))
    J_c = feet_contacts(model).evaluate(terms).J_c
    N = ContactNullspace(J_c)
    M = terms.mass_matrix()
    M_c = N.constrained_inertia(M)
    np.testing.assert_allclose(M_c, N.matrix() @ M + np.eye(18) - N.matrix(), atol=0)
    y = rng.normal(size=18)
    np.testing.assert_allclose(
        N.solve_constrained_inertia(M, y), np.linalg.solve(M_c, y), rtol=1e-9, atol=1e-9
    )
    W = np.linalg.solve(M_c, N.matrix())
    np.testing.assert_allclose(N.weighted_inverse(M), W, atol=1e-9)
    np.testing.assert_allclose(W, W.T, atol=1e-9)  # M_c⁻¹N_c is symmetric


def test_full_rank_basis_matches_nullspace(anymal):
    """FullRankConstraintBasis: N_c, M_c⁻¹N_c, Ṅ_cq̇, (J_cᵀ)⁺ equal ContactNullspace's (1e-9).

    Also M_c⁻¹y from the rotated form Q₁ỹ₁ + Q₂K⁻¹(ỹ₂ − M̃₂₁ỹ₁) equals a dense solve, and a
    rank-deficient J_c is flagged (full_rank False).
    """
    model, terms = anymal
    rng = np.random.default_rng(17)
    terms.set_state(random_state(model, rng))
    k = feet_contacts(model).evaluate(terms)
    J_c, M = k.J_c, terms.mass_matrix()
    reference = ContactNullspace(J_c)
    basis = FullRankConstraintBasis(J_c)
    assert basis.full_rank and basis.rank == 12
    x = rng.normal(size=18)
    np.testing.assert_allclose(basis.apply(x), reference.apply(x), atol=1e-12)
    np.testing.assert_allclose(
        basis.weighted_inverse(M), reference.weighted_inverse(M), rtol=1e-9, atol=1e-9
    )
    b = rng.normal(size=12)
    np.testing.assert_allclose(
        basis.derivative_times_velocity(b), reference.derivative_times_velocity(b), atol=1e-9
    )
    np.testing.assert_allclose(basis.pinv_apply(x), reference.basis.pinv_apply(x), atol=1e-9)
    np.testing.assert_allclose(basis.R_times(b), basis.Q1.T @ (J_c.T @ b), atol=1e-9)
    m, Q, Mt = basis.m, basis.Q, basis.Mt
    y_t = Q.T @ x
    x_t = np.r_[y_t[:m], basis.solve_reduced(y_t[m:] - Mt[m:, :m] @ y_t[:m])]
    np.testing.assert_allclose(
        Q @ x_t, np.linalg.solve(reference.constrained_inertia(M), x), rtol=1e-9, atol=1e-9
    )
    assert not FullRankConstraintBasis(np.r_[J_c, J_c[:1]]).full_rank
    with pytest.raises(ContactError):
        FullRankConstraintBasis(np.full((3, 18), np.nan))


def test_nullspace_derivative_random_against_finite_differences(rng):
    """Ṅ_c from J̇_c equals the central difference of N_c(J(t)), J(t) = A + tB + t²C (1e-7)."""
    A, B, C = (rng.normal(size=(4, 9)) for _ in range(3))
    t, h = 0.3, 1e-5

    def J(s):
        return A + s * B + s * s * C

    N_dot = ContactNullspace(J(t)).derivative(B + 2 * t * C)
    fd = (ContactNullspace(J(t + h)).matrix() - ContactNullspace(J(t - h)).matrix()) / (2 * h)
    np.testing.assert_allclose(N_dot, fd, atol=1e-7)


@pytest.mark.parametrize("which", ["hand", "anymal"])
def test_bias_terms_and_nullspace_rate_along_motion(hand, anymal, which):
    """J̇_c q̇ and Ṅ_c (eq. 2.43) vs central differences along a motion of the model (1e-6)."""
    model, terms = hand if which == "hand" else anymal
    contacts = hand_contacts(model) if which == "hand" else feet_contacts(model)
    rng = np.random.default_rng(11)
    x = random_state(model, rng)
    nq, h = model.plant.num_positions(), 1e-6

    def at(state):
        terms.set_state(state)
        return contacts.evaluate(terms)

    k = at(x)
    plus, minus = at(advance(model, terms, x, h)), at(advance(model, terms, x, -h))
    v = x[nq:]
    np.testing.assert_allclose(k.Jdot_c_v, (plus.J_c @ v - minus.J_c @ v) / (2 * h), atol=1e-6)
    if k.J_c_rows is not None:
        fd_rows = (plus.J_c_rows @ v - minus.J_c_rows @ v) / (2 * h)
        np.testing.assert_allclose(k.Jdot_c_rows_v, fd_rows, atol=1e-6)
    J_dot = (plus.J_c - minus.J_c) / (2 * h)
    N_dot = ContactNullspace(k.J_c).derivative(J_dot)
    fd = (ContactNullspace(plus.J_c).matrix() - ContactNullspace(minus.J_c).matrix()) / (2 * h)
    np.testing.assert_allclose(N_dot, fd, atol=1e-6)
    # On the constraint (J_c q̇ = 0) Ṅ_c q̇ needs only J̇_c q̇.
    N = ContactNullspace(k.J_c)
    x_c = np.r_[x[:nq], N.apply(v)]
    k_c = at(x_c)
    plus, minus = at(advance(model, terms, x_c, h)), at(advance(model, terms, x_c, -h))
    J_dot_c = (plus.J_c - minus.J_c) / (2 * h)
    np.testing.assert_allclose(
        N.derivative_times_velocity(k_c.Jdot_c_v), N.derivative(J_dot_c) @ x_c[nq:], atol=1e-6
    )


# ------------------------------------------------------------------------------ PIDC (eq. 5.7)


def _random_case(rng, D, m, n_u, rank=None):
    rank = m if rank is None else rank
    J = rng.normal(size=(m, rank)) @ rng.normal(size=(rank, D)) if m else np.zeros((0, D))
    actuated = np.ones(D, dtype=bool)
    actuated[rng.choice(D, n_u, replace=False)] = False
    return J, actuated, rng.normal(size=D), rng.normal(size=D)


@pytest.mark.parametrize(
    "D, m, n_u, rank",
    [(10, 4, 2, 4), (12, 8, 6, 8), (12, 3, 6, 3), (9, 6, 3, 4), (8, 0, 3, 0), (7, 5, 0, 5)],
)
def test_pidc_matches_svd_reference_random(D, m, n_u, rank):
    """Eq. 5.7 from QR equals the literal SVD evaluation (rtol 1e-9), (I − S)τ = 0 (1e-10)."""
    rng = np.random.default_rng(100 + D + m + n_u + rank)
    for _ in range(5):
        J, actuated, tau_u, tau_c = _random_case(rng, D, m, n_u, rank)
        tau = pidc_torque(J, actuated, tau_u, tau_c)
        expected = reference_pidc(J, actuated, tau_u, tau_c)
        np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.linalg.norm(expected))
        np.testing.assert_allclose(tau[~actuated], 0, atol=1e-10)
        class_path = PidcProjection(ContactNullspace(J), actuated).torque(tau_u, tau_c)
        np.testing.assert_allclose(tau, class_path, atol=1e-12)


@pytest.mark.parametrize("kind", ["point", "full"])
def test_pidc_hand_matches_reference(hand, kind):
    """Hand (D = 34, S of eq. 5.15): QR τ = SVD reference (1e-9), passive τ = 0 (1e-10)."""
    model, terms = hand
    rng = np.random.default_rng(21)
    actuated = actuated_mask(model.plant)
    np.testing.assert_array_equal(actuated, np.r_[np.ones(28, bool), np.zeros(6, bool)])
    for _ in range(3):
        terms.set_state(random_state(model, rng))
        k = hand_contacts(model, kind).evaluate(terms)
        tau_u, tau_c = 10 * rng.normal(size=34), 10 * rng.normal(size=34)
        expected = reference_pidc(k.J_c, actuated, tau_u, tau_c)
        scale = np.linalg.norm(expected)
        for J in (k.J_c, k.J_c_rows):  # rank-deficient eq. 2.36 and its full-rank rows
            projection = PidcProjection(ContactNullspace(J), actuated)
            assert projection.exact
            tau = pidc_torque(J, actuated, tau_u, tau_c)
            np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * scale)
            np.testing.assert_allclose(tau[28:], 0, atol=1e-10 * scale)


@pytest.mark.parametrize(
    "feet, exact", [(FEET, True), (FEET[:3], True), (FEET[:2], False), (FEET[:1], False)]
)
def test_pidc_anymal_matches_reference(anymal, feet, exact):
    """Quadruped (passive base first): τ = SVD reference (1e-9) for 4…1 feet in contact.

    Fewer than 3 point feet cannot balance the base's rotation about the feet (rank(B) < 6):
    eq. 5.7 is then the least-squares solution (thesis sec. 5.3.2, case 2).
    """
    model, terms = anymal
    rng = np.random.default_rng(31 + len(feet))
    actuated = actuated_mask(model.plant)
    terms.set_state(random_state(model, rng))
    J = feet_contacts(model, feet).evaluate(terms).J_c
    tau_u, tau_c = 10 * rng.normal(size=18), 10 * rng.normal(size=18)
    projection = PidcProjection(ContactNullspace(J), actuated)
    assert projection.exact == exact
    tau = pidc_torque(J, actuated, tau_u, tau_c)
    expected = reference_pidc(J, actuated, tau_u, tau_c)
    np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9 * np.linalg.norm(expected))
    np.testing.assert_allclose(tau[:6], 0, atol=1e-10 * np.linalg.norm(expected))


def test_pidc_table_5_1_special_cases(rng):
    """S = I gives eq. 2.49; N_c = I gives Sτ_u; both give τ_u (Table 5.1), 1e-12."""
    J, actuated, tau_u, tau_c = _random_case(rng, 9, 4, 3)
    N = svd_nullspace(J)
    all_actuated = np.ones(9, dtype=bool)
    np.testing.assert_allclose(
        pidc_torque(J, all_actuated, tau_u, tau_c), N @ tau_u + (np.eye(9) - N) @ tau_c, atol=1e-12
    )
    empty = np.zeros((0, 9))
    np.testing.assert_allclose(
        pidc_torque(empty, actuated, tau_u, tau_c), actuated * tau_u, atol=1e-12
    )
    np.testing.assert_allclose(pidc_torque(empty, all_actuated, tau_u, tau_c), tau_u, atol=1e-12)


def test_pidc_equals_eq_5_6_when_exact(rng):
    """With rank(B) = n_u eq. 5.7 equals eq. 5.6 [I − ((I−S)(I−N_c))⁺][N_cτ_u + (I−N_c)τ_c]."""
    J, actuated, tau_u, tau_c = _random_case(rng, 11, 7, 4)
    N, eye = svd_nullspace(J), np.eye(11)
    S = np.diag(actuated.astype(float))
    eq_5_6 = (eye - svd_pinv((eye - S) @ (eye - N))) @ (N @ tau_u + (eye - N) @ tau_c)
    np.testing.assert_allclose(pidc_torque(J, actuated, tau_u, tau_c), eq_5_6, atol=1e-10)


def test_structural_zero_singular_values_exist(anymal):
    """With one point foot, N_c S has rank 12: 12 singular values ≥ 1e-9, the rest < 1e-12.

    (The rest are zero in exact arithmetic; whether LAPACK returns 0 or rounding is not asserted.)
    """
    model, terms = anymal
    terms.set_state(random_state(model, np.random.default_rng(41)))
    J = feet_contacts(model, FEET[:1]).evaluate(terms).J_c
    S = np.diag(actuated_mask(model.plant).astype(float))
    s = np.linalg.svd(svd_nullspace(J) @ S, compute_uv=False)
    assert s[0] > 0.5 and np.sum(s > 1e-9) == 12 and np.all(s[12:] < 1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pidc_where_default_pinv_fails(anymal, seed):
    """Eq. 5.7 from a κ ≈ 5e4 J_c: numpy's default pinv is wrong by > 1e6, the QR kernel holds.

    Two point feet always admit an internal squeeze F₁ = −F₂ along the line between them: a
    contact force with zero net wrench on the base, so one actuated torque direction lies in
    range(J_cᵀ) and N_c S has rank 11, not 12 (and (I − S)(I − N_c) rank 5, not 6) — a
    structurally zero singular value. Formed in floating point, that singular value is the
    rounding error of N_c = I − J_c⁺J_c, about ε·κ(J_c). For the plain feet rows (κ ≈ 5)
    it is 2e-16 … 1.7e-15 (measured over seeds and OpenBLAS kernels), on both sides of
    numpy's cutoff 1e-15·σ_max = 1e-15 (σ_max = 1 for a projector): whether the literal
    formula inverts it is a coin toss that depends on the CPU, not a property to assert.
    Here the second foot's rows are replaced by (foot 1 + 1e-4·foot 2): the same constraint
    (same row space, so the same N_c and the same eq. 5.7 τ in exact arithmetic), with
    κ(J_c) ≈ 5e4. The computed singular value is then ≈ ε·κ ≈ 1e-11 (measured 2e-12 … 6e-12
    under the Prescott, Haswell, Zen and SkylakeX kernels), three decades above the cutoff,
    so the naive formula divides by it on every CPU. primo's kernel never forms N_c nor
    decides a rank of N_c S (QR basis of range(J_cᵀ), eq. 5.7 on it): its error is
    backward-stable, measured 1e-12 … 5e-12 ≈ 0.1–0.5 ε·κ; asserted ≤ 10 ε·κ relative.
    """
    model, terms = anymal
    rng = np.random.default_rng(seed)
    terms.set_state(random_state(model, rng))
    J = feet_contacts(model, FEET[:2]).evaluate(terms).J_c
    J_mixed = np.r_[J[:3], J[:3] + 1e-4 * J[3:]]  # same row space, ill-conditioned rows
    kappa = np.linalg.cond(J_mixed)
    assert 1e4 < kappa < 1e6
    tau_u, tau_c = rng.normal(size=18), rng.normal(size=18)
    actuated = actuated_mask(model.plant)
    expected = reference_pidc(J, actuated, tau_u, tau_c)  # from the well-conditioned rows

    S, eye = np.diag(actuated.astype(float)), np.eye(18)
    N = eye - np.linalg.pinv(J_mixed) @ J_mixed
    numpy_cutoff = 1e-15 * np.linalg.norm(N @ S, 2)  # numpy's default rcond
    structural_zero = np.linalg.svd(N @ S, compute_uv=False)[11]
    assert structural_zero > 100 * numpy_cutoff  # the cause, with two decades to spare
    naive = np.linalg.pinv(N @ S) @ N @ tau_u
    naive += (eye - np.linalg.pinv((eye - S) @ (eye - N))) @ (eye - N) @ tau_c
    assert np.linalg.norm(naive - expected) > 1e6 * np.linalg.norm(expected)

    tau = pidc_torque(J_mixed, actuated, tau_u, tau_c)
    tolerance = 10 * np.finfo(float).eps * kappa * np.linalg.norm(expected)
    assert np.linalg.norm(tau - expected) <= tolerance


# ------------------------------------------------------------------------------ decoupling


def test_decoupling_fully_actuated(anymal):
    """S = I: q̈ (eq. 2.47) ignores τ_c, and τ_c = J_cᵀF + h + ε realizes F for any τ_u (2.48)."""
    model, terms = anymal
    rng = np.random.default_rng(51)
    x = random_state(model, rng)
    nq = model.plant.num_positions()
    contacts = feet_contacts(model)
    terms.set_state(x)
    N = ContactNullspace(contacts.evaluate(terms).J_c)
    x[nq:] = N.apply(x[nq:])  # a constraint-consistent velocity (eq. 2.42)
    terms.set_state(x)
    k = contacts.evaluate(terms)
    N = ContactNullspace(k.J_c)
    M, h = terms.mass_matrix(), terms.h()
    Ndot_v = N.derivative_times_velocity(k.Jdot_c_v)
    everything = np.ones(18, dtype=bool)
    F_des = rng.normal(size=12) * 20
    accelerations = []
    for _ in range(3):
        tau_u = rng.normal(size=18) * 10
        qdd_247 = N.solve_constrained_inertia(M, N.apply(tau_u - h) + Ndot_v)
        epsilon = M @ qdd_247
        for F in (F_des, -3 * F_des):
            tau = pidc_torque(k.J_c, everything, tau_u, k.J_c.T @ F + h + epsilon)
            qdd, F_kkt = kkt_dynamics(M, h, k.J_c, k.Jdot_c_v, tau)
            np.testing.assert_allclose(qdd, qdd_247, atol=1e-8)
            np.testing.assert_allclose(F_kkt, F, atol=1e-7 * (1 + np.abs(F).max()))
            accelerations.append(qdd)


@pytest.mark.parametrize("which", ["hand", "anymal"])
def test_decoupling_underactuated(hand, anymal, which):
    """Underactuated eq. 5.7: τ_c changes no acceleration; q̈ is eq. 2.47 of τ_u (1e-8)."""
    model, terms = hand if which == "hand" else anymal
    contacts = hand_contacts(model) if which == "hand" else feet_contacts(model)
    rng = np.random.default_rng(61)
    nq, D = model.plant.num_positions(), model.plant.num_velocities()
    x = random_state(model, rng)
    terms.set_state(x)
    x[nq:] = ContactNullspace(contacts.evaluate(terms).J_c).apply(x[nq:])
    terms.set_state(x)
    k = contacts.evaluate(terms)
    J = k.J_c_rows if k.J_c_rows is not None else k.J_c
    Jdot_v = k.Jdot_c_rows_v if k.J_c_rows is not None else k.Jdot_c_v
    N = ContactNullspace(J)
    actuated = actuated_mask(model.plant)
    M, h = terms.mass_matrix(), terms.h()
    tau_u = rng.normal(size=D) * 10
    qdd_247 = N.solve_constrained_inertia(
        M, N.apply(tau_u - h) + N.derivative_times_velocity(Jdot_v)
    )
    for _ in range(3):
        tau = pidc_torque(J, actuated, tau_u, rng.normal(size=D) * 30)
        assert np.abs(tau[~actuated]).max() < 1e-10 * np.abs(tau).max()
        qdd, _ = kkt_dynamics(M, h, J, Jdot_v, tau)
        np.testing.assert_allclose(qdd, qdd_247, atol=1e-8)


# ------------------------------------------------------------------------------ AutoDiffXd


def _ad(values, derivative):
    out = np.empty(values.shape, dtype=object)
    for index in np.ndindex(values.shape):
        out[index] = AutoDiffXd(values[index], np.array([derivative[index]]))
    return out


@pytest.mark.parametrize("dependent", [False, True])
def test_pidc_autodiff_values_and_derivatives(dependent):
    """AutoDiffXd τ and N_c: values = float path (1e-12), d/dθ = central differences (1e-6)."""
    rng = np.random.default_rng(71)
    D, m = 10, 5
    A, B = rng.normal(size=(m, D)), rng.normal(size=(m, D))
    U0, U1 = rng.normal(size=(2, D)), rng.normal(size=(2, D))
    actuated = np.ones(D, dtype=bool)
    actuated[[2, 7, 8]] = False

    def inputs(theta):
        J = A + theta * B + 0.5 * theta**2 * B[::-1]
        if dependent:  # a row that stays the sum of two others: constant rank 4 (eq. 2.36-like)
            J = np.vstack([J[:4], J[0] + J[1]])
        return J, U0[0] + theta * U1[0], U0[1] * np.cos(theta) + U1[1]

    def dinputs(theta):
        dJ = B + theta * B[::-1]
        if dependent:
            dJ = np.vstack([dJ[:4], dJ[0] + dJ[1]])
        return dJ, U1[0], -U0[1] * np.sin(theta)

    theta, h = 0.4, 1e-6
    values, derivs = inputs(theta), dinputs(theta)
    J_ad, tu_ad, tc_ad = (_ad(np.asarray(v), np.asarray(d)) for v, d in zip(values, derivs))
    tau_ad = pidc_torque(J_ad, actuated, tu_ad, tc_ad)
    N_ad = ContactNullspace(J_ad).matrix()
    np.testing.assert_allclose(
        ExtractValue(tau_ad).ravel(), pidc_torque(*values[:1], actuated, *values[1:]), atol=1e-12
    )
    np.testing.assert_allclose(ExtractValue(N_ad), ContactNullspace(values[0]).matrix(), atol=1e-12)

    def tau_at(s):
        J, tu, tc = inputs(s)
        return pidc_torque(J, actuated, tu, tc)

    fd = (tau_at(theta + h) - tau_at(theta - h)) / (2 * h)
    np.testing.assert_allclose(ExtractGradient(tau_ad).ravel(), fd, atol=1e-6)
    fd_N = (
        ContactNullspace(inputs(theta + h)[0]).matrix()
        - ContactNullspace(inputs(theta - h)[0]).matrix()
    ) / (2 * h)
    np.testing.assert_allclose(np.vectorize(lambda a: a.derivatives()[0])(N_ad), fd_N, atol=1e-6)


def test_range_basis_autodiff_matches_lapack(rng):
    """The object-path pivoted Householder QR picks the same rank, pivots and Q as LAPACK."""
    A = rng.normal(size=(9, 3)) @ rng.normal(size=(3, 6))
    basis = range_basis(A, try_unpivoted=False)
    ad = range_basis(_ad(A, np.zeros_like(A)), try_unpivoted=False)
    assert basis.rank == ad.rank == 3
    np.testing.assert_array_equal(basis.perm[:3], ad.perm[:3])
    np.testing.assert_allclose(ExtractValue(ad.Q), basis.Q, atol=1e-12)


# ------------------------------------------------------------------------------ forces, errors


def test_centroid_forces_hand_are_internal_and_in_cone(hand):
    """Hand heuristic (sec. 5.4.1): forces toward the centroid, radial ⇒ margin μf, ΣF ≈ 0."""
    model, terms = hand
    terms.set_state(np.r_[model.default_q, np.zeros(34)])
    k = hand_contacts(model).evaluate(terms)
    F = centroid_contact_forces(k.p_WC, 40.0)
    np.testing.assert_allclose(np.linalg.norm(F, axis=1), 40.0, atol=1e-12)
    np.testing.assert_allclose(F.sum(axis=0), 0, atol=1e-6)
    outward = k.p_WC - k.p_WO
    outward[:, 2] = 0  # side faces: horizontal outward normals
    report = friction_cone_margins(F, outward, 0.5)
    assert report.all_inside
    np.testing.assert_allclose(report.margin, 0.5 * 40.0, atol=1e-5)


def test_feet_push_down_and_cone_flags():
    """Feet push along −n (margin μf); a tangential or pulling force is flagged outside."""
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    F = pushing_contact_forces(normals, [50, 60, 70, 80])
    np.testing.assert_allclose(F[:, 2], [-50, -60, -70, -80])
    report = friction_cone_margins(F, normals, 0.8)
    np.testing.assert_allclose(report.margin, 0.8 * np.array([50, 60, 70, 80]))
    bad = F.copy()
    bad[0] = [45.0, 0.0, -50.0]  # tangential 45 > 0.8·50
    bad[1] = [0.0, 0.0, 10.0]  # pulling
    report = friction_cone_margins(bad, normals, 0.8)
    np.testing.assert_array_equal(report.inside, [False, False, True, True])
    assert not report.all_inside and report.margin[0] == pytest.approx(40 - 45)


def test_bad_contact_input_raises(hand):
    """Empty set, unknown frame/kind/mode, NaN J_c, bad mask and bad forces raise clear errors."""
    model, _ = hand
    with pytest.raises(ContactError, match="empty contact set"):
        ContactSet(model, [])
    assert ContactSet(model, [], allow_empty=True).contacts == []
    with pytest.raises(UnknownNameError, match="arm9.fingertip"):
        ContactSet(model, [ContactPoint("arm9.fingertip")])
    with pytest.raises(UnknownNameError):
        ContactSet(model, [ContactPoint("arm0.fingertip", "line")])
    with pytest.raises(UnknownNameError):
        ContactSet(model, [ContactPoint("arm0.fingertip")], mode="sideways")
    with pytest.raises(ContactError, match="object_frame"):
        ContactSet(model, [ContactPoint("arm0.fingertip")], mode="relative")
    J = np.ones((3, 6))
    J[1, 2] = np.nan
    with pytest.raises(ContactError, match="non-finite"):
        pidc_torque(J, np.ones(6, bool), np.zeros(6), np.zeros(6))
    with pytest.raises(ContactError, match="non-finite"):
        ContactNullspace(J)
    with pytest.raises(ContactError, match="non-finite"):
        pidc_torque(np.ones((1, 6)), np.ones(6, bool), np.full(6, np.nan), np.zeros(6))
    with pytest.raises(ContactError, match="mask"):
        PidcProjection(np.ones((2, 6)), np.ones(5, bool))
    with pytest.raises(ContactError):
        centroid_contact_forces(np.zeros((2, 3)), 1.0)  # both contacts at the centroid
    with pytest.raises(ContactError):
        centroid_contact_forces(np.eye(3), -1.0)
    with pytest.raises(ContactError):
        friction_cone_margins(np.ones((2, 3)), np.zeros((2, 3)), 0.5)
    with pytest.raises(ContactError):
        relative_constraint_jacobian(np.zeros((6, 6)), np.ones((6, 4)))  # G of rank 0


# -------------------------------------------------------------------------------------------
# edges: exact ties, refusals, the numba kernels' own helpers


def test_range_basis_drops_an_exactly_zero_pivot_at_zero_tolerances():
    """At rtol = atol = 0 a zero column (|R_jj| = 0 = the threshold) is not in the range.

    Rank 1 of [e₀, 0], on the float (LAPACK) and the AutoDiffXd (loop) paths.
    """
    A = np.array([[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    basis = range_basis(A, rtol=0.0, atol=0.0)
    assert basis.rank == 1 and basis.Q.shape == (3, 1)
    np.testing.assert_allclose(np.abs(basis.Q[:, 0]), [1.0, 0.0, 0.0], atol=1e-15)
    A_ad = np.vectorize(lambda v: AutoDiffXd(v, np.ones(1)), otypes=[object])(A)
    basis_ad = range_basis(A_ad, rtol=0.0, atol=0.0)
    assert basis_ad.rank == 1


def test_grasp_matrix_and_relative_constraint_refuse_wrong_row_counts():
    """A partial grasp matrix of 3 or 7 rows, or a G of 5 or 7 rows, raises ContactError."""
    for rows in (3, 7):
        with pytest.raises(ContactError, match=f"block 0 has {rows} rows, not 6"):
            grasp_matrix([np.zeros((rows, 6))])
    for rows in (5, 7):
        with pytest.raises(ContactError, match="relative_constraint_jacobian"):
            relative_constraint_jacobian(np.ones((rows, 12)), np.ones((12, 4)))
    with pytest.raises(ContactError, match="relative_constraint_jacobian"):
        relative_constraint_jacobian(np.ones((6, 12)), np.ones((11, 4)))


def test_friction_cone_boundaries_and_refusals():
    """A zero normal force is not inside (margin 0); μ < 0 and shape mismatches raise.

    μ = 0 is allowed; more or fewer normals than forces are refused.
    """
    normals = np.tile([0.0, 0.0, 1.0], (2, 1))
    report = friction_cone_margins(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -5.0]]), normals, 0.0)
    np.testing.assert_array_equal(report.margin, [0.0, 0.0])
    np.testing.assert_array_equal(report.inside, [False, True])  # no push: not in the cone
    with pytest.raises(ContactError, match="negative friction coefficient"):
        friction_cone_margins(np.zeros((2, 3)), normals, [0.5, -0.1])
    for count in (1, 3):
        with pytest.raises(ContactError, match="vs normals"):
            friction_cone_margins(np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (count, 1)), 0.5)


def test_centroid_forces_of_a_single_contact_are_refused_as_coinciding():
    """One contact is its own centroid: refused with that reason (not as 'no contacts')."""
    with pytest.raises(ContactError, match="coincides with the centroid"):
        centroid_contact_forces(np.array([[0.1, 0.2, 0.3]]), 1.0)
    with pytest.raises(ContactError, match="no contacts"):
        centroid_contact_forces(np.zeros((0, 3)), 1.0)


def test_cholesky_kernel_equals_numpy_and_refuses_a_singular_matrix():
    """The PIDC kernel's Cholesky = numpy's (1e-14); singular and indefinite K give ok = False.

    The singular K has an exactly zero pivot (d = 1 − 1 = 0).
    """
    from primo.systems.numerics.compiled import CHOLESKY_PIVOT_RTOL, cholesky_lower

    def _cholesky_lower(K):
        return cholesky_lower(K, CHOLESKY_PIVOT_RTOL)

    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5))
    K = A @ A.T + 0.5 * np.eye(5)
    L, ok = _cholesky_lower(K)
    assert ok
    np.testing.assert_allclose(L, np.linalg.cholesky(K), rtol=1e-14, atol=1e-14)
    assert not _cholesky_lower(np.array([[1.0, 1.0], [1.0, 1.0]]))[1]  # d = 1 − 1 = 0 exactly
    assert not _cholesky_lower(np.array([[1.0, 2.0], [2.0, 1.0]]))[1]


def test_householder_kernel_on_rows_that_need_no_reflection():
    """Rows that need no reflection get τ = 0; the kernel's Q R reproduces Aᵀ (1e-14).

    Rows e₀, 2e₁ are already triangular; the third is general; Q is orthonormal.
    """
    from primo.systems.numerics.compiled import householder_q as _householder_q
    from primo.systems.numerics.compiled import householder_rows as _householder_rows

    A = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [0.3, -0.2, 0.5, 0.7]])
    work, taus = A.copy(), np.empty(3)
    _householder_rows(work, taus)
    assert taus[0] == 0.0 and taus[1] == 0.0
    Q = _householder_q(work, taus, 3)
    R = np.triu(work.T[:3, :3])  # R[:j, j] in work[j, :j], R_jj on the diagonal
    np.testing.assert_allclose(Q @ R, A.T, atol=1e-14)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-14)


def test_pidc_kernel_rank_test_is_relative_to_the_largest_pivot():
    """The fused kernel's rank test compares pivots relative to the largest one.

    Rows of scale 1e3 with a third row dependent to 1e-13 relative (pivot ratio < RANK_RTOL =
    1e-9): refused as dependent (status 2); scaled to 1, the same verdict. Well-separated rows
    pass (status 0).
    """
    from primo.systems.controllers.pidc.pidc_projection import passive_array
    from primo.systems.controllers.pidc.projection_kernels import (
        FUSED_DEPENDENT,
        FUSED_OK,
        pidc_torque_kernel,
    )

    rng = np.random.default_rng(5)
    actuated = np.ones(6, bool)
    tau_u, tau_c, out = rng.normal(size=6), rng.normal(size=6), np.empty(6)
    for scale in (1e3, 1.0):
        J = scale * rng.normal(size=(3, 6))
        J[2] = J[0] + J[1] + scale * 1e-13 * rng.normal(size=6)
        status = pidc_torque_kernel(J, passive_array(actuated), tau_u, tau_c, out)
        assert status == FUSED_DEPENDENT, scale
        J[2] = scale * rng.normal(size=6)
        assert pidc_torque_kernel(J, passive_array(actuated), tau_u, tau_c, out) == FUSED_OK


def test_pidc_with_passive_joints_the_contacts_do_not_move(rng):
    """Eq. 5.7 = the SVD reference (1e-9) when the contacts do not move the passive joint.

    Then B (the passive rows of Q₁) is 0, rank 0, B⁺ = 0; also with passive joints that are
    not contiguous (1 and 3) on dependent rows (the rank-revealing route). Both pidc_torque
    and PidcProjection.
    """
    D = 7
    for passive in ([6], [1, 3]):
        actuated = np.ones(D, bool)
        actuated[passive] = False
        J = rng.normal(size=(4, D))
        if passive == [6]:
            J[:, 6] = 0.0  # the contact rows do not involve the passive joint: B = 0
        else:  # a dependent fourth row (rank 3 ≥ the span 1..3 of the passive joints): the
            J[3] = J[0] + J[1]  # rank-revealing (LAPACK) route, not the fused kernel
        tau_u, tau_c = rng.normal(size=D), rng.normal(size=D)
        expected = reference_pidc(J, actuated, tau_u, tau_c)
        for tau in (
            pidc_torque(J, actuated, tau_u, tau_c),
            PidcProjection(ContactNullspace(J), actuated).torque(tau_u, tau_c),
        ):
            np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-9)
