"""Projector kernels (thesis eqs. 2.17–2.31, 4.2–4.28, App. B): each against an independent answer.

The reference for DynGHC is a plain, literal copy of Alg. 1 and Alg. 2 kept here (explicit
inverse (Lᵀ)⁻¹ (I − Q A Qᵀ) Lᵀ, explicit Gram–Schmidt), independent of the module's code.
"""

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from primo import models
from primo.systems.controllers.dynghc.fast_torque import DynGhcTorque, dynghc_combine
from primo.systems.controllers.dynghc.priority_projector import (
    PriorityMatrixError,
    dynghc_projector,
    priority_matrix_check,
)
from primo.systems.controllers.dynghc.projectors import (
    DEFAULT_EPS,
    augmented_nullspaces,
    modified_qr,
    nullspace_projector,
    range_projector,
    shaped_augmented_nullspaces,
    successive_nullspaces,
    weighted_pinv,
)
from primo.systems.controllers.dynghc.shaped_projectors import (
    FloatOnlyError,
    acceleration_shaped_task_torque,
    dls_nullspace,
    dls_nullspace_qr,
    dls_nullspace_svd,
    qr_basis,
    shaped_projector,
    shaped_range_projector,
    shaped_task_torque,
    svd_basis,
    task_shaping_direction,
    task_shaping_svd,
)
from primo.systems.core.errors import PrimoError
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg

TOL = 1e-9  # fast path vs literal Alg. 1/2, relative to max |τ|
EXACT = 1e-10  # two closed forms of one operator (backward-stable at these sizes)
EPS = DEFAULT_EPS


# -------------------------------------------------------------------------------------------
# independent references


def _literal_qr(X, eps):
    """Alg. 2 as printed (Gram–Schmidt with skipping and the r = n stop)."""
    n, m = X.shape
    Q, p, i = np.zeros((n, n)), [], 0
    for k in range(m):
        if i >= n:
            break
        q = X[:, k].copy()
        for j in range(i):
            q = q - Q[:, j] * (q @ Q[:, j])
        r_ii = np.linalg.norm(q)
        if r_ii > eps:
            Q[:, i] = q / r_ii
            p.append(k)
            i += 1
    return Q[:, :i], p


def _literal_projector(W, alpha, J_aug, dims, eps=EPS):
    """Alg. 1 as printed, with the explicit inverse of eq. 4.28."""
    a = np.repeat(alpha, dims)
    index = np.argsort(-a, kind="stable")
    L = np.linalg.cholesky(W)
    Q, p = _literal_qr(L.T @ J_aug[index].T, eps)
    A = np.diag(a[index][p])
    return np.linalg.inv(L.T) @ (np.eye(W.shape[0]) - Q @ A @ Q.T) @ L.T


def _literal_tau(Psi, J_aug, T, dims, W, eps=EPS):
    return sum(_literal_projector(W, Psi[i], J_aug, dims, eps) @ T[:, i] for i in range(len(dims)))


def _spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T / n + 0.3 * np.eye(n))


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def _strict_psi(order):
    """α_{i,j} = 1 iff j is above i in the stack ``order`` (highest first)."""
    K = len(order)
    rank = {task: level for level, task in enumerate(order)}
    return np.array([[1.0 if rank[j] < rank[i] else 0.0 for j in range(K)] for i in range(K)])


@pytest.fixture
def rng():
    """A seeded random generator."""
    return np.random.default_rng(20190521)


# -------------------------------------------------------------------------------------------
# pseudoinverse and projectors (eqs. 2.17–2.29, App. B)


def test_weighted_pinv_matches_closed_form_and_penrose(rng):
    """J^{W,+} via L (J L)⁺ (B.1) equals W Jᵀ (J W Jᵀ)⁻¹ (2.4); W = I gives numpy's pinv."""
    J, W = rng.normal(size=(4, 7)), _spd(rng, 7)
    closed = W @ J.T @ np.linalg.inv(J @ W @ J.T)
    assert _rel(weighted_pinv(J, W), closed) < EXACT
    assert _rel(weighted_pinv(J), np.linalg.pinv(J)) < EXACT


def test_weighted_pinv_rank_deficient_is_L_pinv_JL(rng):
    """For rank-deficient J, J^{W,+} = L (J L)⁺ (B.1) with numpy's SVD pinv; no NaN."""
    J, W = rng.normal(size=(4, 6)), _spd(rng, 6)
    J[2] = J[0] - 0.5 * J[1]
    L = np.linalg.cholesky(W)
    result = weighted_pinv(J, W)
    assert np.all(np.isfinite(result))
    # rank 3 by construction: the reference cuts at 1e-10 σ₁ (σ₄ is rounding, ≈ 4e-17 σ₁, about
    # a decade below numpy's default cutoff — a CPU-dependent decision without it)
    assert _rel(result, L @ np.linalg.pinv(J @ L, rcond=1e-10)) < 1e-8


def test_range_and_nullspace_projectors_eqs_2_17_to_2_26(rng):
    """H (2.17), H^W_q̇ (2.23), H^W_τ (2.24) closed forms; idempotent; N Jᵀ = 0, H Jᵀ = Jᵀ."""
    J, W = rng.normal(size=(3, 6)), _spd(rng, 6)
    eye = np.eye(6)
    H = range_projector(J)
    assert _rel(H, J.T @ np.linalg.inv(J @ J.T) @ J) < EXACT
    assert _rel(H, H.T) < EXACT
    H_tau = range_projector(J, W)
    H_qd = range_projector(J, W, kind="velocity")
    G_inv = np.linalg.inv(J @ W @ J.T)
    assert _rel(H_tau, J.T @ G_inv @ J @ W) < EXACT
    assert _rel(H_qd, W @ J.T @ G_inv @ J) < EXACT
    N_tau = nullspace_projector(J, W)
    assert _rel(N_tau, eye - H_tau) < EXACT
    assert _rel(N_tau @ N_tau, N_tau) < EXACT
    assert np.max(np.abs(N_tau @ J.T)) < EXACT  # eq. 2.25
    assert _rel(H_tau @ J.T, J.T) < EXACT  # eq. 2.26
    N_qd = nullspace_projector(J, W, kind="velocity")
    assert np.max(np.abs(N_qd @ weighted_pinv(J, W))) < EXACT  # eq. 2.25, velocity form


def test_successive_and_augmented_nullspaces(rng):
    """Eq. 2.28 is the product of single nullspaces; eq. 2.29 is idempotent, annihilates J_jᵀ."""
    D = 7
    Js = [rng.normal(size=(2, D)), rng.normal(size=(2, D)), rng.normal(size=(3, D))]
    M = _spd(rng, D)
    W = np.linalg.inv(M)
    succ = successive_nullspaces(Js, W)
    aug = augmented_nullspaces(Js, W)
    assert _rel(succ[0], np.eye(D)) < EXACT and _rel(aug[0], np.eye(D)) < EXACT
    N1 = np.eye(D) - Js[0].T @ np.linalg.inv(Js[0] @ W @ Js[0].T) @ Js[0] @ W
    N2 = np.eye(D) - Js[1].T @ np.linalg.inv(Js[1] @ W @ Js[1].T) @ Js[1] @ W
    assert _rel(succ[2], N1 @ N2) < EXACT
    assert _rel(aug[1], N1) < EXACT
    for i, N in enumerate(aug):
        assert _rel(N @ N, N) < EXACT
        for j in range(i):
            assert np.max(np.abs(N @ Js[j].T)) < EXACT
            assert np.max(np.abs(Js[j] @ W @ N)) < 1e-9  # dynamically consistent: J_j M⁻¹ N_i = 0


def test_shaped_augmented_nullspaces_eq_4_24(rng):
    """T_j = I gives eq. 2.29; a 0/1 selection annihilates kept rows and passes released ones."""
    D = 6
    Js = [rng.normal(size=(3, D)), rng.normal(size=(2, D)), rng.normal(size=(2, D))]
    W = _spd(rng, D)
    eyes = [np.eye(3), np.eye(2), np.eye(2)]
    for a, b in zip(shaped_augmented_nullspaces(Js, eyes, W), augmented_nullspaces(Js, W)):
        assert _rel(a, b) < EXACT
    select = [np.diag([1.0, 0.0, 1.0]), np.diag([0.0, 1.0]), np.eye(2)]
    N = shaped_augmented_nullspaces(Js, select, W)[2]
    kept = np.vstack([Js[0][[0, 2]], Js[1][[1]]])
    released = np.vstack([Js[0][[1]], Js[1][[0]]])
    assert _rel(N @ N, N) < 1e-9  # idempotent T ⇒ a proper (oblique) projector
    assert np.max(np.abs(N @ kept.T)) < 1e-9  # kept rows stay strictly above
    assert _rel(N @ released.T, released.T) < 1e-9  # released DOFs pass to the next level
    # The AutoDiffXd route (object shapings of sizes 3 and 2 on a block diagonal) = float.
    flat = InitializeAutoDiff(np.concatenate([J.reshape(-1) for J in Js])).reshape(-1)
    J_ad = [flat[:18].reshape(3, D), flat[18:30].reshape(2, D), flat[30:].reshape(2, D)]
    select_ad = [np.array(T, dtype=object) * J_ad[0][0, 0] ** 0 for T in select]
    N_ad = shaped_augmented_nullspaces(J_ad, select_ad, W)[2]
    N_values = np.asarray(ExtractValue(N_ad), dtype=float).reshape(N.shape)
    assert _rel(N_values, N) < 1e-12


# -------------------------------------------------------------------------------------------
# bases and shaping (eqs. 4.2–4.17)


def test_svd_basis_eqs_4_5_to_4_8(rng):
    """Jᵀ = V S Uᵀ (4.5), J⁺ = V S⁻¹ Uᵀ (4.7), H = V Vᵀ (4.8), incl. rank deficiency."""
    J = rng.normal(size=(4, 7))
    J[3] = J[0] + J[1]
    b = svd_basis(J)
    assert b.rank == 3
    U_r = b.U[:, : b.rank]
    assert _rel(b.V @ np.diag(b.s) @ U_r.T, J.T) < EXACT
    assert np.all(np.diff(b.s) <= 0)
    # rank 3 by construction: σ₄ is rounding (≈ 1e-16 σ₁, a decade from numpy's default cutoff
    # 1e-15 σ₁), so the reference pinv gets a cutoff between it and σ₃ (≈ 0.1 σ₁)
    assert _rel(b.V @ np.diag(1 / b.s) @ U_r.T, np.linalg.pinv(J, rcond=1e-10)) < 1e-9
    assert _rel(b.V @ b.V.T, range_projector(J)) < 1e-9


def test_qr_basis_eqs_4_9_to_4_12(rng):
    """Jᵀ P = Q R (4.9), positive non-increasing diag; J⁺ = Q R⁻ᵀ Pᵀ (4.11); H = Q Qᵀ (4.12)."""
    J = rng.normal(size=(3, 6))
    b = qr_basis(J)
    assert _rel(b.Q @ b.R, J.T[:, b.perm]) < EXACT
    d = np.diag(b.R)
    assert np.all(d > 0) and np.all(np.diff(d) <= 1e-12)
    Pm = np.eye(3)[:, b.perm]  # Jᵀ Pm = Q R
    assert _rel(b.Q @ np.linalg.inv(b.R.T) @ Pm.T, np.linalg.pinv(J)) < EXACT
    assert _rel(b.Q @ b.Q.T, range_projector(J)) < EXACT


def test_shaped_projector_eq_4_2(rng):
    """H' = B T Bᵀ has T's eigenvalues on range(B) and is idempotent iff T is."""
    B, _ = np.linalg.qr(rng.normal(size=(6, 3)))
    basis = rng.normal(size=(3, 3))
    a = np.array([1.0, 0.4, 0.0])
    T = basis @ np.diag(a) @ np.linalg.inv(basis)
    eig = np.sort(np.linalg.eigvals(shaped_projector(B, T)).real)
    assert np.allclose(eig, np.sort(np.r_[a, 0, 0, 0]), atol=1e-9)
    T_idem = basis @ np.diag([1.0, 1.0, 0.0]) @ np.linalg.inv(basis)
    H = shaped_projector(B, T_idem)
    assert _rel(H @ H, H) < 1e-9


def test_svd_and_direction_shaping_closed_forms(rng):
    """Sec. 4.1.6: H'_SVD = V S A (SᵀS)⁻¹ Sᵀ Vᵀ = B A Bᵀ, H'_QRD = Q R Pᵀ A P (RᵀR)⁻¹ Rᵀ Qᵀ."""
    J = rng.normal(size=(3, 6))
    a = np.array([0.9, 0.3, 0.0])
    b = svd_basis(J)
    S = np.diag(b.s)
    closed = b.V @ S @ np.diag(a) @ np.linalg.inv(S.T @ S) @ S.T @ b.V.T
    H_svd = shaped_range_projector(J, task_shaping_svd(J, a))
    assert _rel(H_svd, closed) < EXACT
    assert _rel(H_svd, shaped_projector(b.V, np.diag(a))) < EXACT
    q = qr_basis(J)
    Pm = np.eye(3)[:, q.perm]
    A = task_shaping_direction(a)
    closed_qr = q.Q @ q.R @ Pm.T @ A @ Pm @ np.linalg.inv(q.R.T @ q.R) @ q.R.T @ q.Q.T
    assert _rel(shaped_range_projector(J, A), closed_qr) < EXACT


def test_three_interpretations_of_task_shaping_eq_4_3(rng):
    """τ = H Jᵀ T F equals Jᵀ (T F) (i), (Jᵀ T) F (ii) and H' Jᵀ F (iii); weighted (4.16) too."""
    J, F, W = rng.normal(size=(3, 6)), rng.normal(size=3), _spd(rng, 6)
    T = task_shaping_svd(J, [1.0, 0.5, 0.2])
    tau = shaped_task_torque(J, T, F)
    assert _rel(tau, J.T @ (T @ F)) < EXACT
    assert _rel(tau, shaped_range_projector(J, T) @ (J.T @ F)) < EXACT
    H_w = shaped_range_projector(J, T, W)
    assert _rel(H_w, J.T @ T @ np.linalg.inv(J @ W @ J.T) @ J @ W) < EXACT  # eq. 4.16
    assert _rel(shaped_task_torque(J, T, F, W), H_w @ (J.T @ F)) < EXACT


def test_acceleration_shaping_eqs_4_17_and_4_31(rng):
    """J M⁻¹ τ = T ẍ for eq. 4.17, and J M⁻¹ (I − H^{M⁻¹}') τ = (I − T) J M⁻¹ τ (eq. 4.31)."""
    J, M, xdd = rng.normal(size=(3, 7)), _spd(rng, 7), rng.normal(size=3)
    T = task_shaping_direction([1.0, 0.3, 0.0])
    Minv = np.linalg.inv(M)
    tau = acceleration_shaped_task_torque(J, M, T, xdd)
    assert _rel(J @ Minv @ tau, T @ xdd) < 1e-9
    H = shaped_range_projector(J, T, Minv, shaping="acceleration")
    assert _rel(J.T @ np.linalg.inv(J @ Minv @ J.T) @ T @ J @ Minv, H) < EXACT
    tau0 = rng.normal(size=7)
    lhs = J @ Minv @ (np.eye(7) - H) @ tau0
    assert _rel(lhs, (np.eye(3) - T) @ J @ Minv @ tau0) < 1e-9


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("deficient", [False, True])
def test_dls_equals_shaped_projectors_eqs_2_31_4_14_4_15(rng, weighted, deficient):
    """For random J and z, DLS (2.31) = I − V A Vᵀ (4.14) = I − Q A Qᵀ (4.15)."""
    for _ in range(5):
        J = rng.normal(size=(4, 7))
        if deficient:
            J[1] = 2.0 * J[3]
        z = rng.uniform(0.05, 2.0)
        W = _spd(rng, 7) if weighted else None
        N = dls_nullspace(J, z, W)
        Wm = np.eye(7) if W is None else W
        # cond(J W Jᵀ + z² I) ≤ (σ_max² + z²) / z² ≈ 1e4 for z ≥ 0.05: 1e-9 leaves 3 decades
        # above the solve's rounding, and a 10 % error in N (or z² → 1.21 z²) is ≫ 1e-9
        reference = np.eye(7) - J.T @ np.linalg.solve(J @ Wm @ J.T + z**2 * np.eye(4), J @ Wm)
        assert _rel(N, reference) < 1e-9
        assert _rel(dls_nullspace_svd(J, z, W), N) < 1e-9
        assert _rel(dls_nullspace_qr(J, z, W), N) < 1e-9


# -------------------------------------------------------------------------------------------
# Alg. 2, Alg. 1


def test_modified_qr_skips_dependent_and_surplus_columns(rng):
    """Alg. 2: X[:, p] = Q R, Q orthonormal, dependent column skipped, stop at r = n rows."""
    X = rng.normal(size=(4, 7))
    X[:, 2] = X[:, 0] - 3 * X[:, 1]
    Q, R, p, r = modified_qr(X, EPS)
    assert r == 4 and list(p) == [0, 1, 3, 4]
    assert _rel(Q.T @ Q, np.eye(4)) < EXACT
    assert _rel(Q @ R, X[:, p]) < EXACT
    Q_ref, p_ref = _literal_qr(X, EPS)
    assert list(p_ref) == list(p) and _rel(Q, Q_ref) < EXACT


def test_dynghc_projector_matches_literal(rng):
    """The module's Alg. 1 equals the test's literal Alg. 1 (soft Ψ row, W = M⁻¹ and I)."""
    dims = [3, 2, 6]
    J = rng.normal(size=(11, 6))
    W = np.linalg.inv(_spd(rng, 6))
    for alpha in (rng.uniform(size=3), np.array([0.0, 1.0, 0.5]), np.array([1.0, 1.0, 0.2])):
        assert (
            _rel(dynghc_projector(W, alpha, J, dims), _literal_projector(W, alpha, J, dims)) < EXACT
        )
        assert (
            _rel(
                dynghc_projector(None, alpha, J, dims),
                _literal_projector(np.eye(6), alpha, J, dims),
            )
            < EXACT
        )


def test_dynghc_projector_level_sum_formula(rng):
    """Independent form: N'_i = I − Σ_l (a_l − a_{l+1}) H^W(J_{α ≥ a_l}) (numpy pinv projectors)."""
    dims = [3, 3, 2, 7]
    J = rng.normal(size=(15, 7))
    J[4] = J[0] + J[7]  # a dependent row in the middle
    W = np.linalg.inv(_spd(rng, 7))
    L = np.linalg.cholesky(W)
    for alpha in (rng.uniform(size=4), np.array([0.7, 0.7, 0.2, 0.9])):
        a = np.repeat(alpha, dims)
        levels = np.r_[np.unique(a)[::-1], 0.0]
        N = np.eye(7)
        for hi, lo in zip(levels[:-1], levels[1:]):
            X = L.T @ J[a >= hi].T
            N = N - (hi - lo) * np.linalg.inv(L.T) @ X @ np.linalg.pinv(X) @ L.T
        assert _rel(dynghc_projector(W, alpha, J, dims), N) < 1e-9


# -------------------------------------------------------------------------------------------
# fast path vs literal


# The exact ε-skipping route gives the right τ on its own, so a defect of the fast route (a
# wrong Gram gather, padding or τ-block diagonal, a skipped pivot test) shows only as a group
# sent to the exact route: these tests also assert *which* route ran (``fallbacks``).

FULL_RANK_CASES = [
    (7, [3, 3, 7]),
    (7, [6, 3, 2]),  # groups of 5 and 7 rows: the shorter one padded
    (7, [1, 2, 4]),  # a one-row task
    (5, [5, 2, 5]),  # a top task of D rows: strict Ψ leaves no room below it (I − Q Qᵀ = 0)
    (18, [6, 6, 3, 18]),
    (11, [3, 3, 3, 11]),
]


@pytest.mark.parametrize("D, dims", FULL_RANK_CASES)
def test_fast_path_takes_no_exact_route_on_full_rank_stacks(rng, D, dims):
    """DynGhcTorque = the literal Alg. 1/2 Σ N'_i τ_i (1e-9) by its fast route alone.

    Random full-rank stacks, strict / soft / tied Ψ, W = M⁻¹, W and I; no group takes the
    exact route (fallbacks = 0).
    """
    K, H = len(dims), sum(dims)
    engine = DynGhcTorque(dims, D)
    for trial in range(12):
        M, J, T = _spd(rng, D, 3.0), rng.normal(size=(H, D)), rng.normal(size=(D, K))
        Psi = [
            rng.uniform(size=(K, K)),
            _strict_psi(range(K)),
            _strict_psi(rng.permutation(K)),
            np.round(rng.uniform(size=(K, K)) * 2) / 2,
        ][trial % 4]
        weighting = ("M", "W", "I")[trial % 3]
        W = {"M": np.linalg.inv(M), "W": _spd(rng, D), "I": np.eye(D)}[weighting]
        kwargs = {"M": {"M": M}, "W": {"W": W}, "I": {}}[weighting]
        assert _rel(engine(Psi, J, T, **kwargs), _literal_tau(Psi, J, T, dims, W)) < TOL
    assert engine.fallbacks == 0


@pytest.mark.parametrize("strict", [True, False])
def test_pivot_test_is_relative_to_the_row_norm(rng, strict):
    """A row nearly dependent relative to its norm takes the exact route; ε alone does not decide.

    Residual δ ≥ ε but δ² ≤ pivot_rtol ‖x‖²: exact route; δ² ≥ 100 pivot_rtol ‖x‖²: fast.
    Rows of norm ≈ 100, so the relative bound (1e-2) and the absolute ε² (1e-12) differ by ten
    decades. One group (strict Ψ) and several (soft Ψ).
    """
    D, dims = 6, [2, 2, 6]
    Psi = _strict_psi(range(3)) if strict else np.array(
        [[0.0, 0.3, 0.0], [0.9, 0.0, 0.0], [0.9, 0.6, 0.0]])  # fmt: skip
    T = rng.normal(size=(D, 3))
    for delta, exact_route in ((1e-2, True), (3.0, False)):
        J = 40.0 * rng.normal(size=(10, D))
        basis, _ = np.linalg.qr(J[[0, 1, 2]].T, mode="complete")
        J[3] = J[0] - J[2] + delta * basis[:, 3]  # residual exactly δ against rows 0–2 (W = I)
        engine = DynGhcTorque(dims, D)
        tau = engine(Psi, J, T)
        assert _rel(tau, _literal_tau(Psi, J, T, dims, np.eye(D))) < TOL
        assert (engine.fallbacks > 0) == exact_route, delta


def test_reused_engine_after_an_exact_group_equals_literal(rng):
    """One engine, one Ψ, alternating full-rank and exact-route stacks: every τ = literal.

    The fast route's buffers (the coefficient vector of the groups) carry nothing over.
    """
    D, dims = 7, [3, 3, 7]
    Psi = np.array([[0.0, 0.4, 0.1], [0.8, 0.0, 0.2], [0.9, 0.6, 0.0]])
    engine = DynGhcTorque(dims, D)
    M, T = _spd(rng, D), rng.normal(size=(D, 3))
    good = rng.normal(size=(13, D))
    # This Ψ's plan has three groups: rows 0–5 (for task 3), 0–2 + 6–12 (task 2), 3–12 (task 1).
    bad_first, bad_second = good.copy(), good.copy()
    bad_first[4] = good[0] - 2.0 * good[2]  # dependent inside the first group only
    bad_second[6] = good[0] + good[1]  # dependent inside the second group only
    for J in (good, bad_first, good, bad_second, good, bad_second, bad_first):
        before = engine.fallbacks
        tau = engine(Psi, J, T, M=M)
        assert _rel(tau, _literal_tau(Psi, J, T, dims, np.linalg.inv(M))) < TOL
        assert (engine.fallbacks > before) == (J is not good)


def test_all_zero_psi_gives_the_sum_of_task_torques(rng):
    """Ψ = 0: every N'_i = I, τ = Σ_i τ_i (D ≠ K, so a sum over the wrong axis cannot pass)."""
    D, dims = 7, [3, 2]
    T = rng.normal(size=(D, 2))
    tau = DynGhcTorque(dims, D)(np.zeros((2, 2)), rng.normal(size=(5, D)), T, M=_spd(rng, D))
    np.testing.assert_array_equal(tau, T[:, 0] + T[:, 1])


def test_same_psi_reuses_its_plan(rng, monkeypatch):
    """Ψ unchanged (bit for bit) between ticks: the sort-order plan is not looked up again."""
    D, dims = 7, [3, 3, 7]
    engine = DynGhcTorque(dims, D)
    calls = []
    plan = engine._plan
    monkeypatch.setattr(engine, "_plan", lambda orders: calls.append(orders) or plan(orders))
    Psi, M = rng.uniform(size=(3, 3)), _spd(rng, D)
    for _ in range(3):
        engine(Psi.copy(), rng.normal(size=(13, D)), rng.normal(size=(D, 3)), M=M)
    assert len(calls) == 1
    engine(Psi * 0.5, rng.normal(size=(13, D)), rng.normal(size=(D, 3)), M=M)
    assert len(calls) == 2


@pytest.mark.parametrize("shape", [(12, 7), (14, 7), (13, 6), (13, 8)])
def test_wrong_stack_shape_is_refused_by_name(rng, shape):
    """A J_aug of the wrong size (rows or columns, fewer or more) raises, naming the sizes."""
    engine = DynGhcTorque([3, 3, 7], 7)
    with pytest.raises(ValueError, match="expected J_aug 13×7"):
        engine(np.zeros((3, 3)), rng.normal(size=shape), rng.normal(size=(7, 3)))


@pytest.mark.parametrize("shape", [(7, 2), (7, 4), (6, 3), (8, 3)])
def test_wrong_torques_shape_is_refused_by_name(rng, shape):
    """Task torques not D × K (fewer or more joints or tasks) raise, naming the sizes."""
    engine = DynGhcTorque([3, 3, 7], 7)
    with pytest.raises(ValueError, match="torques 7×3"):
        engine(np.zeros((3, 3)), rng.normal(size=(13, 7)), rng.normal(size=shape))


def test_zero_jacobian_pinv_is_zero_of_the_transposed_shape(rng):
    """J = 0 (2 × 3): J⁺ = 0 (3 × 2), unweighted and weighted (no NaN from the empty range)."""
    J = np.zeros((2, 3))
    for W in (None, _spd(rng, 3)):
        pinv = weighted_pinv(J, W)
        assert pinv.shape == (3, 2)
        np.testing.assert_array_equal(pinv, 0.0)


def _rank_deficient_cases(rng):
    D = 7
    M = _spd(rng, D)
    dims = [3, 3, 7]
    J = rng.normal(size=(13, D))
    J[4] = J[0] - 2.0 * J[2]  # a dependent row in the middle (task 2, row 1)
    yield "dependent_row", dims, J, M
    J = rng.normal(size=(13, D))
    J[3:6] = J[0:3]  # a duplicated task
    yield "duplicate_task", dims, J, M
    dims = [6, 6, 6, 7]
    yield "surplus_rows", dims, rng.normal(size=(25, D)), M
    J = rng.normal(size=(13, D))
    J[1] = 0.0
    yield "zero_row", [3, 3, 7], J, M


def test_fast_path_rank_deficient_stacks(rng):
    """Dependent rows, duplicated tasks, more rows than joints, zero rows: finite, = literal."""
    for name, dims, J, M in _rank_deficient_cases(rng):
        K, D = len(dims), J.shape[1]
        engine = DynGhcTorque(dims, D)
        for Psi in (rng.uniform(size=(K, K)), _strict_psi(range(K)), np.ones((K, K)) * 0.5):
            T = rng.normal(size=(D, K))
            tau = engine(Psi, J, T, M=M)
            assert np.all(np.isfinite(tau)), name
            assert _rel(tau, _literal_tau(Psi, J, T, dims, np.linalg.inv(M))) < TOL, name


@pytest.mark.parametrize("factor", [3.0, 1.0 / 3.0])
def test_fast_path_eps_decision_matches_alg2(rng, factor):
    """A row with residual 3ε is kept and one with ε/3 skipped, by both fast and literal paths."""
    D, dims = 6, [2, 2, 6]
    J = rng.normal(size=(10, D))
    basis, _ = np.linalg.qr(J[:3].T, mode="complete")  # W = I: residual of row 3 is exactly δ
    J[3] = J[0] - J[2] + factor * EPS * basis[:, 3]
    Psi = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.9, 0.6, 0.0]])
    T = rng.normal(size=(D, 3))
    engine = DynGhcTorque(dims, D)
    tau = engine(Psi, J, T)
    assert _rel(tau, _literal_tau(Psi, J, T, dims, np.eye(D))) < TOL
    assert engine.fallbacks > 0  # the nearly dependent row was decided by the exact route
    _, p = _literal_qr(J[np.argsort(-np.repeat(Psi[2], dims), kind="stable")].T, EPS)
    assert (3 in p) == (factor > 1)


def _model_problem(name, rng, singular=False):
    """M and [J_A, J_B, I] at a random q (or the stretched, singular q = 0)."""
    model = models.load(name)
    plant = model.plant
    context = plant.CreateDefaultContext()
    terms = ModelTerms(plant, context)
    nq, nv = plant.num_positions(), plant.num_velocities()
    x = np.zeros(nq + nv)
    if not singular:
        x[:nq] = rng.uniform(-1.5, 1.5, size=nq)
    terms.set_state(x)
    if name == "lwr":
        Js = [
            terms.jacobian_spatial(model.frame("ee")),
            terms.jacobian_translational(model.frame("elbow")),
        ]
    else:
        Js = [
            terms.jacobian_translational(model.frame("tip"))[1:],
            terms.jacobian_translational(model.frame("link2_end"))[1:],
        ]
    Js.append(np.eye(nv))
    return terms.mass_matrix(), Js


@pytest.mark.parametrize("name", ["lwr", "planar4"])
def test_fast_path_on_model_jacobians(rng, name):
    """Real M and J (lwr, planar4, random q and the stretched singular q = 0): fast = literal."""
    for singular in (False, False, True):
        M, Js = _model_problem(name, rng, singular)
        dims = [J.shape[0] for J in Js]
        J = np.vstack(Js)
        D, K = J.shape[1], len(dims)
        engine = DynGhcTorque(dims, D)
        for Psi in (rng.uniform(size=(K, K)), _strict_psi([0, 1, 2]), _strict_psi([1, 0, 2])):
            T = rng.normal(size=(D, K)) * 10.0
            tau = engine(Psi, Js, list(T.T), M=M)
            assert np.all(np.isfinite(tau))
            assert _rel(tau, _literal_tau(Psi, J, T, dims, np.linalg.inv(M))) < TOL


# -------------------------------------------------------------------------------------------
# DynGHC properties


def test_strict_psi_is_dynamically_consistent_sot(rng):
    """Strict Ψ = SoT with augmented M⁻¹-nullspaces (2.29); J_j M⁻¹ N'_i τ_i = 0 for j above i."""
    M, Js = _model_problem("lwr", rng)
    dims = [J.shape[0] for J in Js]
    Minv = np.linalg.inv(M)
    engine = DynGhcTorque(dims, 7)
    for order in ([0, 1, 2], [1, 0, 2], [2, 0, 1]):
        Psi = _strict_psi(order)
        T = rng.normal(size=(7, 3)) * 10
        stack = [Js[k] for k in order]
        N_aug = augmented_nullspaces(stack, Minv)
        sot = sum(N_aug[level] @ T[:, task] for level, task in enumerate(order))
        assert _rel(engine(Psi, Js, T, M=M), sot) < TOL
        for level, task in enumerate(order):
            T_only = np.zeros((7, 3))
            T_only[:, task] = T[:, task]
            tau_i = engine(Psi, Js, T_only, M=M)
            for higher in order[:level]:
                acc = Js[higher] @ Minv @ tau_i  # eq. 4.29 without J̇ q̇
                assert np.max(np.abs(acc)) < 1e-9 * np.max(np.abs(Minv @ T[:, task]))


def test_two_task_closed_form_eq_4_33(rng):
    """For two tasks with α_AA = α_BB = 0, τ = N'_B J_Aᵀ F_A + N'_A J_Bᵀ F_B (eq. 4.33)."""
    M, Js = _model_problem("planar4", rng)
    JA, JB = Js[0], Js[1]
    FA, FB = rng.normal(size=2), rng.normal(size=2)
    for a_ab, weighting in ((0.0, "M"), (0.5, "M"), (1.0, "I"), (0.3, "I")):
        a_ba = 1.0 - a_ab
        W = np.linalg.inv(M) if weighting == "M" else np.eye(4)
        N_B = np.eye(4) - JB.T @ np.linalg.inv(JB @ W @ JB.T) * a_ab @ JB @ W
        N_A = np.eye(4) - JA.T @ np.linalg.inv(JA @ W @ JA.T) * a_ba @ JA @ W
        expected = N_B @ JA.T @ FA + N_A @ JB.T @ FB
        Psi = np.array([[0.0, a_ab], [a_ba, 0.0]])
        T = np.column_stack([JA.T @ FA, JB.T @ FB])
        kwargs = {"M": M} if weighting == "M" else {}
        assert _rel(dynghc_combine(Psi, [JA, JB], T, **kwargs), expected) < TOL


def test_alpha_ii_one_removes_task(rng):
    """α_ii = 1 gives N'_i J_iᵀ = 0; with α_ji = 0 too, τ equals DynGHC without task i."""
    D, dims = 7, [3, 3, 2, 7]
    J, M = rng.normal(size=(15, D)), _spd(rng, D)
    F = rng.normal(size=3)
    Psi = rng.uniform(0.1, 0.9, size=(4, 4))
    Psi[1, 1] = 1.0
    T = rng.normal(size=(D, 4))
    T[:, 1] = J[3:6].T @ F
    engine = DynGhcTorque(dims, D)
    T_only = np.zeros((D, 4))
    T_only[:, 1] = T[:, 1]
    assert np.max(np.abs(engine(Psi, J, T_only, M=M))) < 1e-9 * np.max(np.abs(T[:, 1]))
    Psi[:, 1] = 0.0
    Psi[1, 1] = 1.0
    keep = [0, 2, 3]
    rows = np.r_[0:3, 6:15]
    reduced = DynGhcTorque([3, 2, 7], D)(Psi[np.ix_(keep, keep)], J[rows], T[:, keep], M=M)
    assert _rel(engine(Psi, J, T, M=M), reduced) < TOL


def test_tau_is_continuous_in_psi_across_a_sort_order_change(rng):
    """τ(Ψ) is Lipschitz through a tie α_{0,1} = α_{0,2} (where Alg. 1's order swaps)."""
    D, dims = 7, [3, 3, 3, 7]
    J, M, T = rng.normal(size=(16, D)), _spd(rng, D), rng.normal(size=(D, 4))
    Psi = rng.uniform(0.1, 0.9, size=(4, 4))
    c = Psi[0, 2]
    engine = DynGhcTorque(dims, D)

    def tau(alpha):
        Psi_a = Psi.copy()
        Psi_a[0, 1] = alpha
        return engine(Psi_a, J, T, M=M)

    slope_coarse = np.linalg.norm(tau(c + 1e-2) - tau(c - 1e-2)) / 2e-2
    for h in (1e-5, 1e-8):
        slope = np.linalg.norm(tau(c + h) - tau(c - h)) / (2 * h)
        assert slope < 2.0 * slope_coarse + 1e-6
    # piecewise linear in α (fixed order): central differences equal one-sided ones away from c
    h = 1e-4
    d_central = (tau(c + 3 * h) - tau(c + h)) / (2 * h)
    d_forward = (tau(c + 5 * h) - tau(c + 3 * h)) / (2 * h)
    assert _rel(d_central, d_forward) < 1e-6


def test_identity_weighting_is_ghc(rng):
    """W = I: N'_i = I − Q A Qᵀ with Q from numpy's Householder QR of the sorted rows (GHC)."""
    D, dims = 7, [2, 3, 2]
    J, T = rng.normal(size=(7, D)), rng.normal(size=(D, 3))
    Psi = rng.uniform(0.1, 0.9, size=(3, 3))
    expected = np.zeros(D)
    for i in range(3):
        a = np.repeat(Psi[i], dims)
        index = np.argsort(-a, kind="stable")
        Q, _ = np.linalg.qr(J[index].T)
        expected += (np.eye(D) - Q @ np.diag(a[index]) @ Q.T) @ T[:, i]
    assert _rel(dynghc_combine(Psi, np.split(J, [2, 5]), T), expected) < TOL
    assert _rel(dynghc_combine(Psi, np.split(J, [2, 5]), T, W=np.eye(D)), expected) < TOL


def test_equal_soft_alpha_is_weighted_mixture(rng):
    """α_{i,j} = a_i for all j with a spanning stack: τ = Σ (1 − a_i) τ_i (eq. 2.30)."""
    D, dims = 7, [3, 3, 7]
    J, M, T = rng.normal(size=(13, D)), _spd(rng, D), rng.normal(size=(D, 3))
    a = np.array([0.2, 0.5, 0.9])
    Psi = np.repeat(a[:, None], 3, axis=1)
    tau = DynGhcTorque(dims, D)(Psi, J, T, M=M)
    assert _rel(tau, T @ (1.0 - a)) < TOL


def test_plan_cache_is_consistent(rng):
    """Reusing a DynGhcTorque across Ψ changes gives the same τ as a fresh one."""
    D, dims = 7, [3, 3, 7]
    J, M, T = rng.normal(size=(13, D)), _spd(rng, D), rng.normal(size=(D, 3))
    Psis = [rng.uniform(size=(3, 3)) for _ in range(3)] + [_strict_psi([2, 0, 1])]
    engine = DynGhcTorque(dims, D)
    first = [engine(Psi, J, T, M=M) for Psi in Psis]
    again = [engine(Psi, J, T, M=M) for Psi in Psis[::-1]][::-1]
    J_copy, T_copy = J.copy(), T.copy()
    for a, b, Psi in zip(first, again, Psis):
        assert np.array_equal(a, b)
        assert np.array_equal(a, DynGhcTorque(dims, D)(Psi, J, T, M=M))
    assert np.array_equal(J, J_copy) and np.array_equal(T, T_copy)  # inputs untouched


@pytest.mark.parametrize(
    "Psi, index",
    [
        (np.array([[0.0, 1.2], [0.0, 0.0]]), (0, 1)),
        (np.array([[0.0, 0.0], [-0.1, 0.0]]), (1, 0)),
        (np.array([[0.0, 0.0], [np.nan, 0.0]]), (1, 0)),
        (np.zeros((3, 3)), None),
        (np.zeros((2, 1)), None),
        (np.zeros((1, 2)), None),
    ],
)
def test_bad_priority_matrix_raises(Psi, index):
    """Wrong shape, entries outside [0, 1] or NaN raise PriorityMatrixError naming the entry."""
    engine = DynGhcTorque([2, 2], 4)
    with pytest.raises(PriorityMatrixError) as info:
        engine(Psi, np.ones((4, 4)), np.ones((4, 2)))
    assert isinstance(info.value, PrimoError) and isinstance(info.value, ValueError)
    assert info.value.index == index
    if index is not None:
        assert f"Psi[{index[0]}, {index[1]}]" in str(info.value)
        assert "(alpha_{%d,%d}; 1 bad entry)" % index in str(info.value)
    with pytest.raises(PriorityMatrixError):
        priority_matrix_check(Psi, 2)


def test_bad_priority_matrix_counts_its_bad_entries():
    """The message counts the bad entries (first one named): "3 bad entries"."""
    with pytest.raises(PriorityMatrixError, match=r"Psi\[0, 1\] = 2.0 .*; 3 bad entries\)"):
        priority_matrix_check(np.array([[0.0, 2.0], [-1.0, np.inf]]), 2)


# -------------------------------------------------------------------------------------------
# AutoDiffXd path


def _autodiff_problem(rng):
    D, dims = 5, [2, 2, 5]
    M0, J0, T0 = _spd(rng, D), rng.normal(size=(9, D)), rng.normal(size=(D, 3))
    dM = [0.1 * (lambda A: A + A.T)(rng.normal(size=(D, D))) for _ in range(2)]
    dJ, dT = rng.normal(size=(2, 9, D)), rng.normal(size=(2, D, 3))
    Psi = np.array([[0.0, 0.35, 0.1], [0.8, 0.0, 0.2], [0.9, 0.6, 0.05]])

    def inputs(x):
        M = M0 + x[0] * dM[0] + x[1] * dM[1]
        J = J0 + x[0] * dJ[0] + x[1] * dJ[1]
        T = T0 + x[0] * dT[0] + x[1] * dT[1]
        return M, J, T

    return dims, D, Psi, inputs


def test_autodiff_path_values_and_derivatives(rng):
    """The AutoDiffXd path equals the float fast path (1e-12) and central differences (1e-6)."""
    dims, D, Psi, inputs = _autodiff_problem(rng)
    engine = DynGhcTorque(dims, D)
    x0 = np.array([0.1, -0.2])
    x_ad = InitializeAutoDiff(x0).reshape(-1)
    M, J, T = inputs(x_ad)
    tau_ad = engine(Psi, J, T, M=M)
    value = np.asarray(ExtractValue(tau_ad), dtype=float).reshape(-1)
    assert _rel(value, engine(Psi, *inputs(x0)[1:], M=inputs(x0)[0])) < 1e-12
    h = 1e-6
    fd = np.column_stack(
        [
            (
                engine(Psi, *inputs(x0 + h * e)[1:], M=inputs(x0 + h * e)[0])
                - engine(Psi, *inputs(x0 - h * e)[1:], M=inputs(x0 - h * e)[0])
            )
            / (2 * h)
            for e in np.eye(2)
        ]
    )
    assert np.max(np.abs(ExtractGradient(tau_ad) - fd)) < 1e-6 * max(1.0, np.max(np.abs(fd)))


def test_autodiff_priority_derivative(rng):
    """The derivative dτ/dα_{i,j} via AutoDiffXd Ψ matches central differences (fixed order)."""
    dims, D, Psi, inputs = _autodiff_problem(rng)
    M, J, T = inputs(np.zeros(2))
    Psi_ad = InitializeAutoDiff(Psi.reshape(-1)).reshape(3, 3)
    engine = DynGhcTorque(dims, D)
    grad = ExtractGradient(engine(Psi_ad, J, T, M=M))
    h = 1e-6
    for k in (1, 3, 7):
        E = np.zeros(9)
        E[k] = h
        E = E.reshape(3, 3)
        fd = (engine(Psi + E, J, T, M=M) - engine(Psi - E, J, T, M=M)) / (2 * h)
        assert np.max(np.abs(grad[:, k] - fd)) < 1e-6


def test_autodiff_generic_projectors_match_float(rng):
    """Object-array pinv, projectors, augmented nullspaces, DLS and Alg. 2 equal the float path."""
    J, W = rng.normal(size=(3, 5)), _spd(rng, 5)
    J_ad = InitializeAutoDiff(J.reshape(-1)).reshape(J.shape)
    W_ad = np.array(W, dtype=object) * J_ad[0, 0] ** 0  # AutoDiffXd entries, same values

    def val(X):
        return np.asarray(ExtractValue(X), dtype=float).reshape(np.shape(X))

    assert _rel(val(weighted_pinv(J_ad, W_ad)), weighted_pinv(J, W)) < 1e-12
    assert _rel(val(nullspace_projector(J_ad, W_ad)), nullspace_projector(J, W)) < 1e-12
    assert _rel(val(dls_nullspace(J_ad, 0.3, W_ad)), dls_nullspace(J, 0.3, W)) < 1e-12
    aug_ad = augmented_nullspaces([J_ad[:1], J_ad[1:]], W_ad)
    assert _rel(val(aug_ad[1]), augmented_nullspaces([J[:1], J[1:]], W)[1]) < 1e-12
    Q_ad, R_ad, p_ad, r_ad = modified_qr(J_ad.T)
    Q, R, p, r = modified_qr(J.T)
    assert r_ad == r and list(p_ad) == list(p) and _rel(val(Q_ad), Q) < 1e-12
    assert _rel(val(R_ad), R) < 1e-12 and not np.tril(val(R_ad), -1).any()  # zeros below
    with pytest.raises(FloatOnlyError):
        svd_basis(J_ad)


def test_non_positive_definite_inertia_raises(rng):
    """An indefinite M raises LinAlgError instead of returning NaN torques."""
    M = -np.eye(4)
    with pytest.raises(linalg.LinAlgError):
        DynGhcTorque([2, 2], 4)(
            np.array([[0.0, 0.5], [0.5, 0.0]]),
            rng.normal(size=(4, 4)),
            rng.normal(size=(4, 2)),
            M=M,
        )


def test_torque_and_velocity_range_projectors_are_transposes(rng):
    """kind="torque" is Jᵀ (J^{W,+})ᵀ, kind="velocity" its transpose J^{W,+} J (1e-10).

    Closed forms with numpy's inverse; they differ for W ≠ I.
    """
    J, W = rng.normal(size=(2, 5)), _spd(rng, 5)
    pinv = W @ J.T @ np.linalg.inv(J @ W @ J.T)
    torque = range_projector(J, W, kind="torque")
    velocity = range_projector(J, W, kind="velocity")
    assert _rel(torque, J.T @ pinv.T) < EXACT and _rel(velocity, pinv @ J) < EXACT
    assert np.abs(torque - velocity).max() > 0.1


def test_single_jacobian_stack_has_only_the_identity(rng):
    """One task: the (shaped) augmented nullspaces are [I] (nothing above it)."""
    J = rng.normal(size=(2, 4))
    for result in (augmented_nullspaces([J]), shaped_augmented_nullspaces([J], [np.eye(2)])):
        assert len(result) == 1
        np.testing.assert_array_equal(result[0], np.eye(4))


def test_qr_basis_has_a_positive_diagonal_at_any_scale(rng):
    """R_jj > 0 (the thesis' sign convention) for entries of scale 0.01 as well as 100."""
    for scale in (0.01, 100.0):
        J = scale * rng.normal(size=(3, 6))
        basis = qr_basis(J)
        R = np.asarray(basis.R)
        assert np.all(np.diag(R)[: basis.rank] > 0), scale


def test_unknown_projector_kind_is_refused(rng):
    """Kind must be 'torque' or 'velocity'; any other name raises ValueError naming it.

    Names sorting before and after them in the alphabet.
    """
    J = rng.normal(size=(2, 4))
    for kind in ("acceleration", "wrench"):
        with pytest.raises(ValueError, match=repr(kind)):
            range_projector(J, kind=kind)
