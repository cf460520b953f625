"""The compiled task tick of the prioritized controllers on a kinematic-forest plant.

:func:`_forest_task_kernel` computes, in one numba call, M⁻¹ and every position/posture task's
J, J̇ q̇, x, x̃, x̃̇, Λ_i = (J_i M⁻¹ J_iᵀ)⁻¹ (sec. 2.1) and τ_i = J_iᵀ F_i with the PD (eq. 2.13)
or impedance (eq. 2.16) force at h = 0, from the forest's M and point rows; its
:func:`_forest_task_torques` does the tasks from M's Cholesky factor alone (triangular solves,
no M⁻¹: the fused tick, :mod:`primo.systems.controllers.dynghc.fused_tick`)
(:mod:`primo.systems.dynamics.kinematic_forest`). Used by
:class:`primo.systems.controllers.dynghc.prioritized._PrioritizedTaskControllerMixin`.
"""

from __future__ import annotations

import numpy as np

from primo.systems.numerics import compiled
from primo.systems.numerics.jit import jit

# Task kinds and laws of the compiled forest tick.
_POSITION, _POSTURE, _FULL_POSTURE = 0, 1, 2
_PD, _IMPEDANCE = 0, 1


@jit
def _forest_task_kernel(
    M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
    bound, degenerate_trace, M_inv, J_aug, Jdot_v, x, xdot, error, error_dot, torques, status,
):  # fmt: skip
    """The tasks of the float forest tick in one compiled call (writes the outputs).

    :func:`_forest_task_torques` (the task rows and torques, from M = C Cᵀ) and M⁻¹ = C⁻ᵀ C⁻¹
    into ``M_inv`` (the staged tick's accelerations and couplings use it). Returns False when M
    is not positive definite (nothing written but the stacks). ``references``: rows x_des,
    ẋ_des, ẍ_des (3 × H).
    """
    nv = M.shape[0]
    C = np.zeros((nv, nv))
    Yt = np.empty((nv, J_aug.shape[0]))
    if not _forest_task_torques(
        M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
        bound, degenerate_trace, C, Yt, J_aug, Jdot_v, x, xdot, error, error_dot, torques, status,
    ):  # fmt: skip
        return False
    M_inv[:, :] = compiled.spd_inverse_from_factor(C)
    return True


@jit
def _forest_task_torques(
    M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
    bound, degenerate_trace, C, Yt, J_aug, Jdot_v, x, xdot, error, error_dot, torques, status,
):  # fmt: skip
    """The task rows and torques of the float forest tick, by triangular solves (no M⁻¹).

    M = C Cᵀ (lower C into ``C``, zeros passed), the whitened rows Y = J_aug C⁻ᵀ as the
    columns of ``Yt`` = C⁻¹ J_augᵀ (nv × H; Y Yᵀ = J M⁻¹ Jᵀ), and per task i (rows
    starts[i]..starts[i+1] of the stacks): J, J̇ q̇, x from the forest's point rows (position)
    or the selection (posture), x̃, x̃̇, G_i = Y_i Y_iᵀ = J_i M⁻¹ J_iᵀ, Λ_i = G_i⁻¹ (sec. 2.1;
    Λ = M for a posture of all joints, whose G is M⁻¹) and τ_i = J_iᵀ F_i with eq. 2.13 / 2.16
    at h = 0 into column i of ``torques``. ``status[i]`` = 1 when tr G · tr G⁻¹ < ``bound``
    does not certify that G is full rank
    (:func:`primo.systems.controllers.dynghc.task_inertia._well_conditioned_inverse`): the
    caller computes that column by the exact
    :func:`primo.systems.controllers.dynghc.task_inertia.task_inertia_pinv`. Returns False when
    M is not positive definite (nothing written but the stacks). ``references``: rows x_des,
    ẋ_des, ẍ_des (3 × H). A task with tr G_i ≤ ``degenerate_trace`` (the controller's ε²:
    Alg. 2 may keep no row of it, (TI.1) of :mod:`primo.systems.controllers.dynghc.task_inertia`:
    Λ_i = 0; the certificate is relative and would invert it) gets ``status[i]`` = 1 too, so
    the exact route decides it. C and Yt are what the single-group kernel reuses
    (:func:`primo.systems.controllers.dynghc.single_group_kernel._single_group_factored`).
    """
    nv = M.shape[0]
    H = J_aug.shape[0]
    for r in range(H):
        k = rows[r]
        if kinds[_task_of(starts, r)] == _POSITION:
            t = 0.0
            for d in range(nv):
                J_aug[r, d] = J_P[k, d]
                t += J_P[k, d] * v[d]
            Jdot_v[r] = Jdot_v_P[k]
            x[r] = p_WP[k]
            xdot[r] = t
        else:
            for d in range(nv):
                J_aug[r, d] = 0.0
            J_aug[r, k] = 1.0
            Jdot_v[r] = 0.0
            x[r] = q[q_rows[r]]
            xdot[r] = v[k]
        error[r] = references[0, r] - x[r]
        error_dot[r] = references[1, r] - xdot[r]
    if not compiled.cholesky_lower_into(M, C, 0.0):
        return False
    Yt[:, :] = compiled.solve_lower_columns(C, J_aug.T)
    K = kinds.shape[0]
    scratch = np.empty(2 * H + 2 * H * H)  # one allocation: the commands, F, G_i, its factor
    command = scratch[:H]
    F = scratch[H : 2 * H]
    for i in range(K):
        s0, s1 = starts[i], starts[i + 1]
        m = s1 - s0
        for r in range(m):
            R = s0 + r
            if laws[i] == _PD:  # ẍ_cmd − J̇ q̇ (eq. 2.13's bracket, TaskState's order)
                command[R] = references[2, R] + kp[R] * error[R] + kd[R] * error_dot[R] - Jdot_v[R]
            else:  # ẍ_des − J̇ q̇ (eq. 2.16; K x̃ + D x̃̇ is added to F below)
                command[R] = references[2, R] - Jdot_v[R]
        status[i] = 0
        if kinds[i] == _FULL_POSTURE:
            trace_M = trace_M_inv = 0.0
            for a in range(nv):
                trace_M += M[a, a]
            for r in range(s0, s1):  # tr M⁻¹ = ‖C⁻¹‖²_F: the whitened unit rows
                for d in range(nv):
                    trace_M_inv += Yt[d, r] * Yt[d, r]
            if not trace_M * trace_M_inv < bound:
                status[i] = 1
                continue
            Lambda = M
        else:
            G = scratch[2 * H : 2 * H + m * m].reshape((m, m))
            trace_G = 0.0
            for a in range(m):
                for b in range(a + 1):
                    t = 0.0
                    for k in range(nv):
                        t += Yt[k, s0 + a] * Yt[k, s0 + b]
                    G[a, b] = t
                    G[b, a] = t
                trace_G += G[a, a]
            if trace_G <= degenerate_trace:  # (TI.1): Λ_i = 0 by the exact route
                status[i] = 1
                continue
            L = scratch[2 * H + m * m : 2 * H + 2 * m * m].reshape((m, m))
            L[:, :] = 0.0
            if not compiled.cholesky_lower_into(G, L, 0.0):
                status[i] = 1
                continue
            Lambda = compiled.spd_inverse_from_factor(L)
            trace_Lambda = 0.0
            for a in range(m):
                trace_Lambda += Lambda[a, a]
            if not trace_G * trace_Lambda < bound:
                status[i] = 1
                continue
        for a in range(m):
            t = 0.0
            for b in range(m):
                t += Lambda[a, b] * command[s0 + b]
            if laws[i] == _IMPEDANCE:
                t += kp[s0 + a] * error[s0 + a] + kd[s0 + a] * error_dot[s0 + a]
            F[s0 + a] = t
        for d in range(nv):
            t = 0.0
            for a in range(m):
                t += J_aug[s0 + a, d] * F[s0 + a]
            torques[d, i] = t
    return True


@jit
def _task_of(starts, r):
    """The task whose rows starts[i]..starts[i+1] hold stack row r."""
    i = 0
    while starts[i + 1] <= r:
        i += 1
    return i
