"""Fused float numba kernels of the PIDC tick (thesis eqs. 2.47–2.51, 5.7) in rotated coordinates.

One job: the compiled float fast path of the PIDC projection: :func:`pidc_torque_kernel` (τ of
eq. 5.7 from an unpivoted Householder QR of J_cᵀ, used by
:func:`~primo.systems.controllers.pidc.pidc_projection.pidc_torque`) and
:func:`rotated_pidc_kernel` (one whole tick: the
:class:`~primo.systems.controllers.pidc.contact_nullspace.FullRankConstraintBasis` factorizations,
the task-space inertia of eq. 2.51, eq. 2.48 and eq. 5.7), with their status codes ``FUSED_*``.
:func:`rotated_pidc_kernel` runs :func:`rotated_pidc_into` (into given arrays; the fused tick
calls it directly with the pose task's Jacobian as the velocity selection it is).
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.controllers.pidc.contact import COUPLING_ATOL, RANK_RTOL
from primo.systems.numerics import compiled
from primo.systems.numerics.compiled import CHOLESKY_PIVOT_RTOL
from primo.systems.numerics.jit import njit

# ---------------------------------------------------------------------------------------------
# Fused float kernel of the PIDC tick (eqs. 2.47–2.51, 5.7) in rotated coordinates
# ---------------------------------------------------------------------------------------------
# The controller's float fast path (primo.systems.controllers.pidc.controller) runs the dense math
# of one tick — the FullRankConstraintBasis factorizations, the task-space inertia of eq. 2.51,
# eq. 2.48 and the projection of eq. 5.7 (pidc_torque_from_basis) — in one numba-compiled
# function instead of ~60 numpy calls. Same formulas and rank tests as the numpy kernels of
# pidc_projection and contact_nullspace (the compiled
# Householder QR with LAPACK's reflector convention, compact-WY Q, Cholesky and triangular
# solves of primo.systems.numerics.compiled); tests/test_pidc.py checks the tick against the
# generic path, tests/test_pidc_fast.py this kernel against the numpy kernels.


FUSED_OK = 0  # status codes of rotated_pidc_kernel
FUSED_NONFINITE = 1  # J_c has non-finite entries (ContactError)
FUSED_DEPENDENT = 2  # J_c has dependent rows (the caller takes the generic path)
FUSED_INERTIA = 3  # K = Q₂ᵀMQ₂ not positive definite (ContactError)
FUSED_TASK = 4  # the task-space inertia Λ_c is singular (ContactError)
FUSED_COUPLING = 5  # rank(B) < n_u (the caller takes the generic least-squares branch)


@njit
def _passive_correction(Q1, passive, tau_u, coefficient):
    """In place c ← c + B⁺y_u of eq. 5.7 (:func:`pidc_torque_from_basis`, numba).

    B = UᵀQ₁ (the passive rows of Q₁), y_u = Uᵀτ_u − B c, B⁺ = Q_t R_t⁻ᵀ from Bᵀ = Q_t R_t
    (Q_t applied as its reflectors).
    Returns False (c unchanged) when rank(B) < n_u (a pivot ≤ COUPLING_ATOL, or r < n_u).
    """
    n_u, m = passive.size, Q1.shape[1]
    if not n_u:
        return True
    if m < n_u:
        return False
    B = np.empty((n_u, m))
    buffer = np.zeros(2 * n_u + m)  # y_u, τ of the reflectors, w (one allocation)
    y_u, taub, w = buffer[:n_u], buffer[n_u : 2 * n_u], buffer[2 * n_u :]
    for r in range(n_u):
        B[r] = Q1[passive[r]]
        s = 0.0
        for j in range(m):
            s += B[r, j] * coefficient[j]
        y_u[r] = tau_u[passive[r]] - s  # y_u = Uᵀτ_u − B c
    compiled.householder_rows(B, taub)  # the columns of Bᵀ are the rows of B
    for j in range(n_u):
        if abs(B[j, j]) <= COUPLING_ATOL:
            return False
    compiled.solve_lower_into(B, y_u)  # z = R_t⁻ᵀ y_u (R_tᵀ is the lower part of B[:, :n_u])
    # Q_t z = H₀H₁⋯H_{n_u−1} [z; 0]: the reflectors applied to the vector (no Q_t formed;
    # H_j = I − τ_j v_j v_jᵀ, v_j = [0; 1; B[j, j + 1:]], LAPACK's convention as householder_q).
    w[:n_u] = y_u
    for j in range(n_u - 1, -1, -1):
        s = w[j]
        for i in range(j + 1, m):
            s += B[j, i] * w[i]
        s *= taub[j]
        w[j] -= s
        for i in range(j + 1, m):
            w[i] -= s * B[j, i]
    coefficient += w
    return True


@njit
def pidc_torque_kernel(J_c, passive, tau_u, tau_c, tau_out):
    """τ of eq. 5.7 for a full-row-rank J_c into ``tau_out`` (float, numba); a status code.

    The math of :func:`pidc_torque`'s unpivoted path: J_cᵀ = Q₁R (Householder, LAPACK's
    reflectors), c = Q₁ᵀ(τ_u − τ_c), the passive correction c + B⁺y_u
    (:func:`_passive_correction`), τ = τ_u − Q₁c. Returns ``FUSED_OK``, ``FUSED_NONFINITE``
    (J_c, τ_u or τ_c not finite), ``FUSED_DEPENDENT`` (a pivot of R ≤ RANK_RTOL·max: the
    caller takes the pivoted path) or ``FUSED_COUPLING`` (rank(B) < n_u: the least-squares
    branch); ``tau_out`` is written only for OK.
    """
    m, D = J_c.shape
    if not (np.isfinite(J_c).all() and np.isfinite(tau_u).all() and np.isfinite(tau_c).all()):
        return FUSED_NONFINITE
    if not (m and m <= D):
        return FUSED_DEPENDENT
    A, taus, d_min, d_max = compiled.qr_of_rows(J_c)
    if not d_min > RANK_RTOL * d_max:
        return FUSED_DEPENDENT
    Q1 = compiled.householder_q(A, taus, m)
    coefficient = Q1.T @ (tau_u - tau_c)
    if not _passive_correction(Q1, passive, tau_u, coefficient):
        return FUSED_COUPLING
    tau_out[:] = tau_u - Q1 @ coefficient
    return FUSED_OK


@njit
def rotated_pidc_kernel(
    M, h, J_c, Jdot_c_v, F_c, joint, tau_u_joint, J, rhs, wrench, use_wrench, tau_0, passive
):
    """τ and λ of one PIDC tick (eqs. 2.47, 2.48, 2.51, 5.7; float, numba).

    The math of :class:`FullRankConstraintBasis` and :func:`pidc_torque_from_basis` as used by
    the controller's fast tick: J_cᵀ = Q₁R, K = Q₂ᵀMQ₂ = LLᵀ, q̈₀ = −M_c⁻¹(N_c h − Ṅ_c q̇), the
    motion torque τ_u (``joint``: given; else the task law of eq. 2.51 with J, ``rhs`` =
    ẍ_cmd − J̇q̇, the impedance ``wrench`` when ``use_wrench`` and τ₀), ε = M q̈ (eq. 2.48) and
    τ = τ_u − Q₁(c + B⁺y_u) (eq. 5.7), λ = R⁻¹(Q₁ᵀτ − Q₁ᵀh − Q₁ᵀε).
    Computed by :func:`rotated_pidc_into` (J a dense matrix).

    Args:
        M: inertia (D × D) [kg·m²].
        h: bias C q̇ − τ_g (D) [N·m].
        J_c: full-row-rank constraint Jacobian (m × D).
        Jdot_c_v: its bias J̇_c q̇ (m).
        F_c: desired contact forces (m, rows of J_c) [N].
        joint: τ_u = ``tau_u_joint`` (joint motion); else the task law with J.
        tau_u_joint: the joint-motion torque (D) [N·m] (read when ``joint``).
        J: task Jacobian (k × D) (read unless ``joint``).
        rhs: ẍ_cmd − J̇q̇ (k).
        wrench: impedance wrench K x̃ + D x̃̇ (k), added to F when ``use_wrench``.
        use_wrench: the impedance law (eq. 5.17).
        tau_0: secondary torque τ₀ (D) [N·m].
        passive: indices of the passive coordinates (int array, may be empty).

    Returns:
        (status, τ (D), λ (m)); status is one of the ``FUSED_*`` codes (τ, λ valid for OK).
    """
    m, D = J_c.shape
    tau = np.zeros(D)
    lam = np.zeros(m)
    status = rotated_pidc_into(
        M, h, J_c, Jdot_c_v, F_c, joint, tau_u_joint, J, _NO_SELECTION, rhs, wrench,
        use_wrench, tau_0, passive, tau, lam,
    )  # fmt: skip
    if status:
        tau[:] = 0.0
        lam[:] = 0.0
    return status, tau, lam


_NO_SELECTION = np.zeros(0, dtype=np.int64)  # rotated_pidc_into: J is a dense matrix


@njit
def rotated_pidc_into(
    M, h, J_c, Jdot_c_v, F_c, joint, tau_u_joint, J, sel, rhs, wrench, use_wrench, tau_0,
    passive, tau, lam,
):  # fmt: skip
    """:func:`rotated_pidc_kernel`'s τ, λ written into ``tau``, ``lam``; returns the status.

    The same equations (2.47, 2.48, 2.51, 5.7) as explicit loops over the columns of the full
    Q = [Q₁ Q₂] (BLAS only for M Q₂ and Q₂ᵀMQ₂; one scratch array for the vectors, one for the
    small matrices; the solves in place).
    A non-empty ``sel`` (k velocity indices) says the task Jacobian is the selection
    J[r, sel[r]] = 1 (a free body's pose task: J Q = Q[sel], Jᵀg a scatter; J is not read) —
    exactly the products with that J, as adding zeros and multiplying by one are exact.
    ``tau``, ``lam`` are written only for ``FUSED_OK`` (partly otherwise).
    """
    m, D = J_c.shape
    for value in J_c.flat:  # (a loop: no temporary array)
        if not math.isfinite(value):
            return FUSED_NONFINITE
    A, taus, d_min, d_max = compiled.qr_of_rows(J_c)
    if not math.isfinite(d_max):
        return FUSED_NONFINITE
    if not (m and m <= D and d_min > RANK_RTOL * d_max):
        return FUSED_DEPENDENT
    n2 = D - m
    k = rhs.size
    Q = compiled.householder_q(A, taus, D)
    Q2 = np.ascontiguousarray(Q[:, m:])
    MQ2 = M @ Q2  # (BLAS: faster than loops for these two products)
    K = Q2.T @ MQ2  # Q₂ᵀMQ₂
    # One scratch array for the vectors, one (zeroed) for the small matrices.
    vectors = np.empty(5 * D + 3 * m + 2 * n2 + 2 * k)
    h_t, qdd0_t, tau_u_t = vectors[0:D], vectors[D : 2 * D], vectors[2 * D : 3 * D]
    qdd_t, work = vectors[3 * D : 4 * D], vectors[4 * D : 5 * D]
    o = 5 * D
    y1, eps_1 = vectors[o : o + m], vectors[o + m : o + 2 * m]
    coefficient = vectors[o + 2 * m : o + 3 * m]
    o += 3 * m
    reduced, s2 = vectors[o : o + n2], vectors[o + n2 : o + 2 * n2]
    o += 2 * n2
    F, Ps = vectors[o : o + k], vectors[o + k : o + 2 * k]
    matrices = np.zeros(n2 * n2 + 2 * k * k)
    L = matrices[: n2 * n2].reshape(n2, n2)
    inv_task = matrices[n2 * n2 : n2 * n2 + k * k].reshape(k, k)
    L_task = matrices[n2 * n2 + k * k :].reshape(k, k)
    if not compiled.cholesky_lower_into(K, L, CHOLESKY_PIVOT_RTOL):
        return FUSED_INERTIA
    _transpose_times(Q, h, h_t)  # h̃ = Qᵀh
    # q̈₀ = W_c τ_u + q̈₀ (eq. 2.47), rotated: q̈̃₀ = [−y₁; −K⁻¹(h̃₂ − M̃₂₁y₁)], y₁ = R⁻ᵀJ̇_c q̇.
    y1[:] = Jdot_c_v
    compiled.solve_lower_into(A, y1)  # R⁻ᵀ: Rᵀ is the lower part of A[:, :m]
    for i in range(D):  # work = Q₁y₁
        s = 0.0
        for j in range(m):
            s += Q[i, j] * y1[j]
        work[i] = s
    reduced[:] = h_t[m:]  # h̃₂ − (MQ₂)ᵀQ₁y₁
    for i in range(D):
        f = work[i]
        for b in range(n2):
            reduced[b] -= MQ2[i, b] * f
    compiled.cho_solve_into(L, reduced)
    for j in range(m):
        qdd0_t[j] = -y1[j]
    for b in range(n2):
        qdd0_t[m + b] = -reduced[b]
    if joint:
        tau[:] = tau_u_joint  # τ_u
        _transpose_times(Q, tau, tau_u_t)
    else:
        JQ = np.empty((k, D))
        if sel.size:
            for r in range(k):
                JQ[r] = Q[sel[r]]
        else:
            JQ[:] = 0.0
            for r in range(k):
                for c in range(D):
                    f = J[r, c]
                    for j in range(D):
                        JQ[r, j] += f * Q[c, j]
        Z = np.empty((n2, k))  # (J Q₂)ᵀ, then L⁻¹Q₂ᵀJᵀ
        for r in range(k):
            for b in range(n2):
                Z[b, r] = JQ[r, m + b]
        compiled.solve_lower_columns_into(L, Z)
        for b in range(n2):  # Λ_c⁻¹ = J W_c Jᵀ = ZᵀZ (lower triangle: all cholesky reads)
            for r in range(k):
                f = Z[b, r]
                for c in range(r + 1):
                    inv_task[r, c] += f * Z[b, c]
        if not compiled.cholesky_lower_into(inv_task, L_task, CHOLESKY_PIVOT_RTOL):
            return FUSED_TASK
        for r in range(k):  # F = Λ_c(ẍ_cmd − J̇q̇ − J Q q̈̃₀) (+ the wrench)
            s = 0.0
            for j in range(D):
                s += JQ[r, j] * qdd0_t[j]
            F[r] = rhs[r] - s
        compiled.cho_solve_into(L_task, F)
        if use_wrench:
            for r in range(k):
                F[r] += wrench[r]
        _transpose_times(Q, tau_0, tau_u_t)  # τ̃₀ (τ̃_u below)
        s2[:] = tau_u_t[m:]
        compiled.cho_solve_into(L, s2)  # K⁻¹τ̃₀₂
        for r in range(k):  # Λ_c J Q₂ K⁻¹τ̃₀₂ (Q₂ᵀJᵀ = L Z)
            s = 0.0
            for b in range(n2):
                s += JQ[r, m + b] * s2[b]
            Ps[r] = s
        compiled.cho_solve_into(L_task, Ps)
        for r in range(k):  # g = F − Λ_c J Q₂ K⁻¹τ̃₀₂; τ_u = Jᵀg + τ₀
            F[r] -= Ps[r]
        g = F
        tau[:] = tau_0
        if sel.size:
            for r in range(k):
                tau[sel[r]] += g[r]
        else:
            for r in range(k):
                f = g[r]
                for c in range(D):
                    tau[c] += J[r, c] * f
        for r in range(k):  # τ̃_u = τ̃₀ + (JQ)ᵀg
            f = g[r]
            for j in range(D):
                tau_u_t[j] += JQ[r, j] * f
    qdd_t[:] = qdd0_t
    reduced[:] = tau_u_t[m:]
    compiled.cho_solve_into(L, reduced)
    for b in range(n2):  # eq. 2.47
        qdd_t[m + b] += reduced[b]
    for i in range(D):  # work = Q q̈̃ = q̈
        s = 0.0
        for j in range(D):
            s += Q[i, j] * qdd_t[j]
        work[i] = s
    eps_1[:] = 0.0  # Q₁ᵀε, ε = M q̈ (eq. 2.48)
    for i in range(D):
        s = 0.0
        for c in range(D):
            s += M[i, c] * work[c]
        for j in range(m):
            eps_1[j] += Q[i, j] * s
    for i in range(m):  # Q₁ᵀ(τ_u − τ_c) = τ̃_u₁ − (R F_c + h̃₁ + Q₁ᵀε)
        rf = 0.0  # R F_c = Q₁ᵀJ_cᵀF_c
        for j in range(i, m):
            rf += A[j, i] * F_c[j]
        coefficient[i] = tau_u_t[i] - (rf + h_t[i] + eps_1[i])
    if not _passive_correction(Q[:, :m], passive, tau, coefficient):
        return FUSED_COUPLING
    for i in range(D):  # τ = τ_u − Q₁c
        s = 0.0
        for j in range(m):
            s += Q[i, j] * coefficient[j]
        tau[i] -= s
    for j in range(m):
        lam[j] = tau_u_t[j] - coefficient[j] - h_t[j] - eps_1[j]
    compiled.solve_lower_t_into(A, lam)  # R⁻¹(…)
    return FUSED_OK


@njit
def _transpose_times(Q, x, out):
    """In place out ← Qᵀx (Q square, a loop over its rows)."""
    out[:] = 0.0
    for i in range(Q.shape[0]):
        f = x[i]
        for j in range(Q.shape[1]):
            out[j] += Q[i, j] * f


# ---------------------------------------------------------------------------------------------
# Drake layer: contact sets on a RobotModel
# ---------------------------------------------------------------------------------------------
