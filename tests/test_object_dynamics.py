"""Object kernels (thesis sec. 5.3.1): M_o, h_o, J_o, Λ_o, N_o, F_o, estimation, slip."""

import numpy as np
import pytest
import scipy.linalg
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

from primo import models
from primo.models.lwr_hand import hand_object
from primo.systems.controllers.pidc.contact import (
    ContactError,
    drake_to_thesis_rows,
    grasp_matrix,
    partial_grasp_matrix,
    skew,
)
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.contact_set import ContactPoint, ContactSet
from primo.systems.controllers.pidc.object_dynamics import (
    ObjectModel,
    ObjectModelError,
    detect_slip,
    estimate_object_pose,
    estimate_object_twist,
    object_bias,
    object_impedance,
    object_inertia_matrix,
    object_jacobian,
    object_jacobian_bias,
    pose_error,
    record_grasp,
    replace_object_terms,
    robot_block_inverse,
    rotation_vector,
    system_bias,
    system_inertia,
)
from primo.systems.controllers.pidc.pidc_projection import actuated_mask, pidc_torque
from primo.systems.dynamics.model_terms import ModelTerms

OBJECT_V = slice(28, 34)  # lwr_hand: the free object's velocities [ω_WO; v_WO] in Drake


@pytest.fixture(scope="module")
def hand():
    """lwr_hand (box), its ModelTerms, the fingertip contact set and the box's ObjectModel."""
    model = models.load("lwr_hand")
    terms = ModelTerms(model.plant, model.plant.CreateDefaultContext())
    contacts = ContactSet(
        model,
        [ContactPoint(f"arm{i}.fingertip") for i in range(4)],
        mode="relative",
        object_frame="object",
        virtual_object=True,
    )
    spec = hand_object("box")
    return model, terms, contacts, ObjectModel.from_principal(spec.mass, *spec.inertia)


def hand_state(model, terms, contacts, rng, consistent=True):
    """A random lwr_hand state; with ``consistent`` its velocity lies in null(J_c)."""
    q = model.default_q.copy()
    q[:28] += 0.1 * rng.normal(size=28)
    x = np.r_[q, 0.3 * rng.normal(size=34)]
    if consistent:
        terms.set_state(x)
        x[35:] = ContactNullspace(contacts.evaluate(terms).J_c).apply(x[35:])
    terms.set_state(x)
    return x


def advance(model, terms, x, dt):
    """Q advanced by dt along v (q̇ = N(q) v), v unchanged."""
    terms.set_state(x)
    qdot = model.plant.MapVelocityToQDot(terms.context, x[35:])
    return np.r_[x[:35] + dt * qdot, x[35:]]


def object_twist(model, terms):
    """The object's true twist [v; ω] from Drake."""
    J = terms.jacobian_spatial(model.frame("object"))
    return drake_to_thesis_rows(J @ terms.v())


def swap(M):
    """P M P with P the [ω; v] ↔ [v; ω] block swap."""
    return drake_to_thesis_rows(drake_to_thesis_rows(M).T).T


# ------------------------------------------------------------------------------ object model


def test_object_model_validation():
    """Negative/NaN mass, asymmetric or non-physical inertia raise ObjectModelError."""
    ObjectModel(0.0, np.zeros((3, 3)))  # the mass-less object of footnote 4 is valid
    for mass, inertia in [
        (-1.0, np.eye(3)),
        (np.nan, np.eye(3)),
        (1.0, np.diag([1.0, 1.0, 3.0])),  # I₁ + I₂ < I₃
        (1.0, np.diag([-0.1, 1.0, 1.0])),
        (1.0, np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])),
        (1.0, np.ones((2, 2))),
        (0.0, np.eye(3)),  # inertia without mass
    ]:
        with pytest.raises(ObjectModelError):
            ObjectModel(mass, inertia)


def test_object_terms_match_drake_free_body(hand):
    """M_o, h_o (eq. 5.9) equal the object block of Drake's M and h = Cv − τ_g (1e-10)."""
    model, terms, contacts, box = hand
    rng = np.random.default_rng(1)
    x = hand_state(model, terms, contacts, rng, consistent=False)
    x[31:35] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    x[35 + 28 : 35 + 31] = [0.7, -1.1, 2.0]  # a generic object angular velocity
    terms.set_state(x)
    R_WO = terms.pose(model.frame("object")).rotation().matrix()
    w_WO = object_twist(model, terms)[3:]
    M, h = terms.mass_matrix(), terms.h()
    np.testing.assert_allclose(
        swap(M[OBJECT_V, OBJECT_V]), object_inertia_matrix(box, R_WO), atol=1e-10
    )
    np.testing.assert_allclose(
        drake_to_thesis_rows(h[OBJECT_V]), object_bias(box, R_WO, w_WO), atol=1e-10
    )
    np.testing.assert_allclose(M[:28, OBJECT_V], 0, atol=0)
    # The stacked system terms (eqs. 5.13–5.14) in the thesis's object order.
    M_sys = system_inertia(M[:28, :28], object_inertia_matrix(box, R_WO))
    np.testing.assert_allclose(M_sys, swap_object(M), atol=1e-10)
    np.testing.assert_allclose(
        system_bias(h[:28], object_bias(box, R_WO, w_WO))[28:],
        drake_to_thesis_rows(h[OBJECT_V]),
        atol=1e-10,
    )
    # Writing the same model back reproduces Drake's M and h.
    M2, h2 = replace_object_terms(
        M, h, 28, object_inertia_matrix(box, R_WO), object_bias(box, R_WO, w_WO)
    )
    np.testing.assert_allclose(M2, M, atol=1e-10)
    np.testing.assert_allclose(h2, h, atol=1e-10)


def swap_object(M):
    """M with the object block rows/columns in the thesis order [v; ω]."""
    order = np.r_[np.arange(28), 31, 32, 33, 28, 29, 30]
    return M[np.ix_(order, order)]


def test_massless_object_footnote(hand):
    """m_o = 0: M singular, robot_block_inverse inverts the robot block; M_c⁻¹N_c exists."""
    model, terms, contacts, _ = hand
    x = hand_state(model, terms, contacts, np.random.default_rng(2))
    M, h = terms.mass_matrix(), terms.h()
    massless = ObjectModel(0.0, np.zeros((3, 3)))
    M0, _ = replace_object_terms(M, h, 28, object_inertia_matrix(massless, np.eye(3)), np.zeros(6))
    assert np.linalg.matrix_rank(M0) == 28
    inverse = robot_block_inverse(M0, 28)
    np.testing.assert_allclose(inverse[:28, :28] @ M0[:28, :28], np.eye(28), atol=1e-9)
    np.testing.assert_array_equal(inverse[28:], 0)
    N = ContactNullspace(contacts.evaluate(terms).J_c)
    W = N.weighted_inverse(M0)
    M_c = N.constrained_inertia(M0)
    np.testing.assert_allclose(M_c @ W, N.matrix(), atol=1e-8)  # M_c is invertible when held
    with pytest.raises(ContactError, match="singular"):
        ContactNullspace(np.zeros((0, 34))).weighted_inverse(M0)  # not held: singular
    assert x.size == 69


# ------------------------------------------------------------------------------ J_o and bias


def test_object_jacobian_gives_object_twist(hand):
    """J_o q̇ = (G⁺)ᵀJ_ee q̇ is the object's twist for grasp-consistent q̇ (eq. 5.16), 1e-10."""
    model, terms, contacts, _ = hand
    hand_state(model, terms, contacts, np.random.default_rng(3))
    k = contacts.evaluate(terms)
    J_o = object_jacobian(k.G, k.J_ee)
    np.testing.assert_allclose(J_o @ terms.v(), object_twist(model, terms), atol=1e-10)
    # Without the virtual contact: the twist from the fingertips alone (estimation, sec. 5.3.1).
    n_a = 12
    estimated = estimate_object_twist(k.G[:, :n_a], k.J_ee[:n_a] @ terms.v())
    np.testing.assert_allclose(estimated, object_twist(model, terms), atol=1e-10)
    with pytest.raises(ContactError, match="rank 6"):
        estimate_object_twist(k.G[:, :6], k.J_ee[:6] @ terms.v())  # two points: not observable


def test_object_jacobian_bias_finite_differences(hand):
    """J̇_o q̇ equals the central difference of J_o(q(t)) q̇ along a motion (1e-6)."""
    model, terms, contacts, _ = hand
    x = hand_state(model, terms, contacts, np.random.default_rng(4), consistent=False)
    h = 1e-6

    def J_o_at(state):
        terms.set_state(state)
        k = contacts.evaluate(terms)
        return object_jacobian(k.G, k.J_ee), k

    _, k = J_o_at(x)
    bias = object_jacobian_bias(k.G, k.G_dot, k.J_ee, k.Jdot_ee_v, x[35:])
    plus, _ = J_o_at(advance(model, terms, x, h))
    minus, _ = J_o_at(advance(model, terms, x, -h))
    np.testing.assert_allclose(bias, (plus - minus) @ x[35:] / (2 * h), atol=1e-6)


# ------------------------------------------------------------------------------ impedance


def _impedance_case(hand, rng, M=None, h=None):
    model, terms, contacts, _ = hand
    x = hand_state(model, terms, contacts, rng)
    k = contacts.evaluate(terms)
    M = terms.mass_matrix() if M is None else M
    h = terms.h() if h is None else h
    J, Jdot_v = k.J_c_rows, k.Jdot_c_rows_v
    N = ContactNullspace(J)
    J_o = object_jacobian(k.G, k.J_ee)
    Jdot_o_v = object_jacobian_bias(k.G, k.G_dot, k.J_ee, k.Jdot_ee_v, x[35:])
    gains = dict(
        a_ref=rng.normal(size=6),
        x_err=0.05 * rng.normal(size=6),
        v_err=0.1 * rng.normal(size=6),
        K=np.diag([400.0, 300, 500, 40, 30, 50]),
        D=np.diag([40.0, 30, 50, 4, 3, 5]),
        delta=2.0,
    )
    result = object_impedance(
        N, M, h, J_o, Jdot_o_v, N.derivative_times_velocity(Jdot_v), x[35:], **gains
    )
    return x, k, M, h, J, Jdot_v, J_o, Jdot_o_v, gains, result


@pytest.mark.parametrize("massless", [False, True])
def test_object_impedance_closed_loop(hand, massless):
    """PIDC(τ_u of eqs. 5.16–5.17) in the constrained dynamics gives ẍ_o = ẍ_ref + Λ_o⁻¹(Kx̃ + Dx̃̇).

    Checked on the object's true acceleration from Drake (J q̈ + J̇ q̇ of the object frame),
    for random contact torques τ_c (1e-7); also for the mass-less object (footnote 4).
    """
    model, terms, contacts, _ = hand
    rng = np.random.default_rng(5)
    M = h = None
    if massless:
        hand_state(model, terms, contacts, rng)
        zero = ObjectModel(0.0, np.zeros((3, 3)))
        M, h = replace_object_terms(
            terms.mass_matrix(), terms.h(), 28, object_inertia_matrix(zero, np.eye(3)), np.zeros(6)
        )
        rng = np.random.default_rng(5)
    x, k, M, h, J, Jdot_v, J_o, Jdot_o_v, gains, result = _impedance_case(hand, rng, M, h)
    terms.set_state(x)
    frame = model.frame("object")
    J_O = drake_to_thesis_rows(terms.jacobian_spatial(frame))
    Jdot_O_v = drake_to_thesis_rows(terms.jdot_v_spatial(frame))
    expected = gains["a_ref"] + np.linalg.solve(
        result.Lambda_o, gains["K"] @ gains["x_err"] + gains["D"] @ gains["v_err"]
    )
    actuated = actuated_mask(model.plant)
    for _ in range(2):
        tau = pidc_torque(J, actuated, result.tau_u, 20 * rng.normal(size=34))
        np.testing.assert_allclose(tau[28:], 0, atol=1e-9)
        qdd, _ = _kkt(M, h, J, Jdot_v, tau)
        np.testing.assert_allclose(J_O @ qdd + Jdot_O_v, expected, atol=1e-7)
        np.testing.assert_allclose(J_o @ qdd + Jdot_o_v, expected, atol=1e-7)


def test_object_nullspace_produces_no_object_acceleration(hand):
    """J_o M_c⁻¹N_c N_o = 0 (N_o of eq. 5.16 is dynamically consistent), 1e-9."""
    _, _, M, _, J, _, J_o, _, _, result = _impedance_case(hand, np.random.default_rng(6))
    W = np.linalg.solve(ContactNullspace(J).constrained_inertia(M), ContactNullspace(J).matrix())
    np.testing.assert_allclose(J_o @ W @ result.N_o, 0, atol=1e-9)
    np.testing.assert_allclose(result.Lambda_o, np.linalg.inv(J_o @ W @ J_o.T), rtol=1e-8)


def _kkt(M, h, J, Jdot_v, tau):
    m, D = J.shape
    K = np.block([[M, J.T], [J, np.zeros((m, m))]])
    solution = np.linalg.solve(K, np.r_[tau - h, -Jdot_v])
    return solution[:D], solution[D:]


def test_impedance_rejects_negative_damping(hand):
    """δ < 0 in τ_0 = −δq̇ raises ContactError."""
    with pytest.raises(ContactError, match="delta"):
        rng = np.random.default_rng(7)
        model, terms, contacts, _ = hand
        hand_state(model, terms, contacts, rng)
        k = contacts.evaluate(terms)
        N = ContactNullspace(k.J_c_rows)
        J_o = object_jacobian(k.G, k.J_ee)
        object_impedance(
            N, terms.mass_matrix(), terms.h(), J_o, np.zeros(6), np.zeros(34), terms.v(),
            a_ref=np.zeros(6), x_err=np.zeros(6), v_err=np.zeros(6), K=np.eye(6), D=np.eye(6),
            delta=-1.0,
        )  # fmt: skip


# ------------------------------------------------------------------------------ pose, estimation


def test_rotation_vector_inverts_exponential(rng):
    """log(exp(S(w))) = w for |w| < π and tiny w (1e-12); pose_error stacks [Δp; Δθ]."""
    for w in [rng.normal(size=3), 1e-10 * rng.normal(size=3), np.array([0, 0, 3.0])]:
        np.testing.assert_allclose(rotation_vector(scipy.linalg.expm(skew(w))), w, atol=1e-12)
    R = scipy.linalg.expm(skew([0.1, -0.2, 0.3]))
    e = pose_error(np.ones(3), R, np.zeros(3), np.eye(3))
    np.testing.assert_allclose(e, [1, 1, 1, 0.1, -0.2, 0.3], atol=1e-12)


def test_pose_estimate_synthetic(rng):
    """Rigidly moved contact frames give back the object pose exactly (1e-12)."""
    R_WO0, p_WO0 = scipy.linalg.expm(skew(rng.normal(size=3))), rng.normal(size=3)
    R_OC = [scipy.linalg.expm(skew(rng.normal(size=3))) for _ in range(4)]
    p_OC = rng.normal(size=(4, 3))
    grasp = record_grasp([p_WO0 + R_WO0 @ p for p in p_OC], [R_WO0 @ R for R in R_OC], p_WO0, R_WO0)
    R_WO, p_WO = scipy.linalg.expm(skew(rng.normal(size=3))), rng.normal(size=3)
    p_est, R_est = estimate_object_pose(
        np.array([p_WO + R_WO @ p for p in p_OC]), np.array([R_WO @ R for R in R_OC]), grasp
    )
    np.testing.assert_allclose(p_est, p_WO, atol=1e-12)
    np.testing.assert_allclose(R_est, R_WO, atol=1e-12)


def test_pose_estimate_hand_tracks_object(hand):
    """After a rigid-grasp-consistent motion the estimate follows the object to O(dt²) (1e-6)."""
    model, terms, _, _ = hand
    contacts = ContactSet(  # a rigid grasp fixes the fingertip frames' orientations too
        model,
        [ContactPoint(f"arm{i}.fingertip", "full") for i in range(4)],
        mode="relative",
        object_frame="object",
        virtual_object=True,
    )
    x = hand_state(model, terms, contacts, np.random.default_rng(8))
    frames = contacts.frames

    def poses():
        X = [terms.pose(f) for f in frames]
        X_WO = terms.pose(model.frame("object"))
        return (
            np.array([X_.translation() for X_ in X]),
            np.array([X_.rotation().matrix() for X_ in X]),
            X_WO.translation(),
            X_WO.rotation().matrix(),
        )

    p_WC, R_WC, p_WO, R_WO = poses()
    grasp = record_grasp(p_WC, R_WC, p_WO, R_WO)
    terms.set_state(advance(model, terms, x, 2e-3))
    p_WC, R_WC, p_WO1, R_WO1 = poses()
    p_est, R_est = estimate_object_pose(p_WC, R_WC, grasp)
    assert np.linalg.norm(p_WO1 - p_WO) > 1e-4  # the object did move
    np.testing.assert_allclose(p_est, p_WO1, atol=1e-6)
    np.testing.assert_allclose(R_est, R_WO1, atol=1e-5)


def test_slip_detection(hand):
    """Grasp-consistent q̇: no slip; a random q̇: slip flagged on the moving contacts."""
    model, terms, contacts, _ = hand
    hand_state(model, terms, contacts, np.random.default_rng(9))
    k = contacts.evaluate(terms)
    report = detect_slip(k.J_c, terms.v(), k.rows, 1e-6)
    assert not report.any_slip and report.constraint_velocity < 1e-9
    v = terms.v().copy()
    v[7:14] += 0.5  # arm1 moves on its own
    report = detect_slip(k.J_c, v, k.rows, 1e-3)
    assert report.any_slip and report.slipping[1]
    # Each contact's rows are its own: 3 per fingertip point, then the virtual object's 6.
    expected_rows = [(0, 3), (3, 6), (6, 9), (9, 12), (12, 18)]
    assert [(r.start, r.stop) for r in k.rows] == expected_rows
    rate = k.J_c @ v
    per = [np.linalg.norm(rate[a:b]) for a, b in expected_rows]
    np.testing.assert_allclose(report.per_contact, per, rtol=1e-12)
    with pytest.raises(ContactError):
        detect_slip(k.J_c, v, k.rows, -1.0)


# ------------------------------------------------------------------------------ AutoDiffXd


def _ad(values, derivative):
    out = np.empty(values.shape, dtype=object)
    for index in np.ndindex(values.shape):
        out[index] = AutoDiffXd(values[index], np.array([derivative[index]]))
    return out


def test_object_kernels_autodiff(rng):
    """AutoDiffXd J_o, h_o, pose estimate: values = float (1e-12), d/ds = central diff (1e-6)."""
    r = rng.normal(size=(4, 3))
    dr = rng.normal(size=(4, 3))
    J_ee = rng.normal(size=(18, 10))
    box = ObjectModel(2.0, np.diag([0.1, 0.2, 0.25]))
    w = rng.normal(size=3)

    def kernels(s, ad=False):
        rs = _ad(r + s * dr, dr) if ad else r + s * dr
        G = grasp_matrix([partial_grasp_matrix(ri, point=True) for ri in rs], virtual_object=True)
        R = scipy.linalg.expm(skew(np.array([0.3, -0.1, 0.2])))  # fixed orientation
        R = _ad(R, np.zeros((3, 3))) if ad else R
        J_o = object_jacobian(G, J_ee)
        h_o = object_bias(box, R, (_ad(w * (1 + s), w) if ad else w * (1 + s)))
        return J_o, h_o

    s, h = 0.2, 1e-6
    J_ad, h_ad = kernels(s, ad=True)
    J_f, h_f = kernels(s)
    np.testing.assert_allclose(ExtractValue(J_ad), J_f, atol=1e-12)
    np.testing.assert_allclose(ExtractValue(h_ad).ravel(), h_f, atol=1e-12)
    fd_J = (kernels(s + h)[0] - kernels(s - h)[0]) / (2 * h)
    fd_h = (kernels(s + h)[1] - kernels(s - h)[1]) / (2 * h)
    np.testing.assert_allclose(np.vectorize(lambda a: a.derivatives()[0])(J_ad), fd_J, atol=1e-6)
    np.testing.assert_allclose(ExtractGradient(h_ad).ravel(), fd_h, atol=1e-6)
    # Pose estimate: the polar-factor mean of rotations under AutoDiffXd.
    R_WC = np.array([scipy.linalg.expm(skew(rng.normal(size=3) * 0.1)) for _ in range(3)])
    grasp = record_grasp(r[:3], R_WC, np.zeros(3), np.eye(3))
    perturbation = rng.normal(size=(3, 3, 3)) * 1e-2

    def estimate(t, ad=False):
        R = R_WC + t * perturbation
        R = _ad(R, perturbation) if ad else R
        return estimate_object_pose(r[:3], R, grasp)[1]

    R_ad = estimate(0.5, ad=True)
    np.testing.assert_allclose(ExtractValue(R_ad), estimate(0.5), atol=1e-12)
    fd = (estimate(0.5 + h) - estimate(0.5 - h)) / (2 * h)
    np.testing.assert_allclose(np.vectorize(lambda a: a.derivatives()[0])(R_ad), fd, atol=1e-6)


def test_replace_free_body_terms_matches_kernels(hand):
    """The in-place per-tick object terms equal replace_object_terms of eqs. 5.13–5.14."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    from primo.systems.controllers.pidc.object_dynamics import replace_free_body_terms

    rng = np.random.default_rng(21)
    model = ObjectModel(4.0, np.array([[0.2, 0.01, 0.0], [0.01, 0.25, 0.02], [0.0, 0.02, 0.3]]))
    R = RotationMatrix(RollPitchYaw(rng.normal(size=3))).matrix()
    w = rng.normal(size=3)
    M = rng.normal(size=(34, 34))
    M = M @ M.T
    M[28:, :28] = M[:28, 28:] = 0.0
    h = rng.normal(size=34)
    M_ref, h_ref = replace_object_terms(
        M, h, 28, object_inertia_matrix(model, R), object_bias(model, R, w)
    )
    replace_free_body_terms(M, h, 28, model, R, w)
    np.testing.assert_allclose(M, M_ref, atol=1e-14)
    np.testing.assert_allclose(h, h_ref, atol=1e-13)
