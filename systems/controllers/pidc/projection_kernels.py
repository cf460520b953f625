"""Fused float numba kernels of the PIDC tick (thesis eqs. 2.47–2.51, 5.7) in rotated coordinates.

One job: the compiled float fast path of the PIDC projection: :func:`pidc_torque_kernel` (τ of
eq. 5.7 from an unpivoted Householder QR of J_cᵀ, used by
:func:`~primo.systems.controllers.pidc.pidc_projection.pidc_torque`) and
:func:`rotated_pidc_kernel` (one whole tick: the
:class:`~primo.systems.controllers.pidc.contact_nullspace.FullRankConstraintBasis` factorizations,
the task-space inertia of eq. 2.51, eq. 2.48 and eq. 5.7), with their status codes ``FUSED_*``.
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
    for r in range(n_u):
        B[r] = Q1[passive[r]]
    y_u = tau_u[passive] - B @ coefficient
    taub = np.empty(n_u)
    compiled.householder_rows(B, taub)  # the columns of Bᵀ are the rows of B
    for j in range(n_u):
        if abs(B[j, j]) <= COUPLING_ATOL:
            return False
    z = compiled.solve_lower(B, y_u)  # R_t⁻ᵀ y_u (R_tᵀ is the lower part of B[:, :n_u])
    # Q_t z = H₀H₁⋯H_{n_u−1} [z; 0]: the reflectors applied to the vector (no Q_t formed;
    # H_j = I − τ_j v_j v_jᵀ, v_j = [0; 1; B[j, j + 1:]], LAPACK's convention as householder_q).
    w = np.zeros(m)
    w[:n_u] = z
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
    for value in J_c.flat:  # (a loop: no temporary array)
        if not math.isfinite(value):
            return FUSED_NONFINITE, tau, lam
    A, taus, d_min, d_max = compiled.qr_of_rows(J_c)
    if not math.isfinite(d_max):
        return FUSED_NONFINITE, tau, lam
    if not (m and m <= D and d_min > RANK_RTOL * d_max):
        return FUSED_DEPENDENT, tau, lam
    Q = compiled.householder_q(A, taus, D)
    Q1 = np.ascontiguousarray(Q[:, :m])
    Q2 = np.ascontiguousarray(Q[:, m:])
    MQ2 = M @ Q2
    K = Q2.T @ MQ2  # Q₂ᵀMQ₂
    L, ok = compiled.cholesky_lower(K, CHOLESKY_PIVOT_RTOL)
    if not ok:
        return FUSED_INERTIA, tau, lam
    # q̈₀ = W_c τ_u + q̈₀ (eq. 2.47), rotated: q̈̃₀ = [−y₁; −K⁻¹(h̃₂ − M̃₂₁y₁)], y₁ = R⁻ᵀJ̇_c q̇.
    h_t = Q.T @ h
    y1 = compiled.solve_lower(A, Jdot_c_v)  # R⁻ᵀ: Rᵀ is the lower part of A[:, :m]
    qdd0_t = np.empty(D)
    qdd0_t[:m] = -y1
    qdd0_t[m:] = -compiled.cho_solve(L, h_t[m:] - MQ2.T @ (Q1 @ y1))
    if joint:
        tau_u = tau_u_joint.copy()
        tau_u_t = Q.T @ tau_u
    else:
        JQ = J @ Q
        P = np.ascontiguousarray(JQ[:, m:])  # J Q₂
        Z = compiled.solve_lower_columns(L, np.ascontiguousarray(P.T))  # L⁻¹Q₂ᵀJᵀ
        L_task, ok = compiled.cholesky_lower(Z.T @ Z, CHOLESKY_PIVOT_RTOL)  # Λ_c⁻¹ = J W_c Jᵀ
        if not ok:
            return FUSED_TASK, tau, lam
        F = compiled.cho_solve(L_task, rhs - JQ @ qdd0_t)
        if use_wrench:
            F = F + wrench
        tau_0_t = Q.T @ tau_0
        g = F - compiled.cho_solve(L_task, P @ compiled.cho_solve(L, tau_0_t[m:]))  # τ_u = Jᵀg + τ₀
        tau_u = tau_0 + J.T @ g
        tau_u_t = tau_0_t + JQ.T @ g
    qdd_t = qdd0_t.copy()
    qdd_t[m:] += compiled.cho_solve(L, tau_u_t[m:])  # eq. 2.47
    eps_1 = Q1.T @ (M @ (Q @ qdd_t))  # Q₁ᵀε, ε = M q̈ (eq. 2.48)
    RF = np.zeros(m)  # R F_c = Q₁ᵀJ_cᵀF_c
    for i in range(m):
        for j in range(i, m):
            RF[i] += A[j, i] * F_c[j]
    coefficient = tau_u_t[:m] - (RF + h_t[:m] + eps_1)  # Q₁ᵀ(τ_u − τ_c)
    if not _passive_correction(Q1, passive, tau_u, coefficient):
        return FUSED_COUPLING, tau, lam
    tau = tau_u - Q1 @ coefficient
    lam = compiled.solve_lower_t(A, tau_u_t[:m] - coefficient - h_t[:m] - eps_1)  # R⁻¹(…)
    return FUSED_OK, tau, lam


# ---------------------------------------------------------------------------------------------
# Drake layer: contact sets on a RobotModel
# ---------------------------------------------------------------------------------------------
