"""DynGHC's float torque on a kinematic forest in ONE compiled call (eqs. 2.9, 2.13/2.16, 4.26).

:func:`dynghc_fused_torque_kernel` is the ``torque`` output of
:data:`primo.systems.controllers.dynghc.controller.DynGhcController` for the common float case —
a kinematic-forest plant, position and posture tasks, a priority matrix Ψ whose rows form one
group (a strict stack: :class:`~primo.systems.controllers.dynghc.fast_torque.DynGhcTorque`'s
single-group route) — without the Python glue between the stages. It copies no math: it calls,
in the order of the staged forest tick
(:meth:`~primo.systems.controllers.dynghc.prioritized._PrioritizedTaskControllerMixin._forest_tick`),

1. :func:`~primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` (M, h of eq. 2.9 and the
   position tasks' J, J̇ q̇, x),
2. :func:`~primo.systems.controllers.dynghc.forest_task_kernel._forest_task_torques` (M = C Cᵀ,
   the whitened rows J_aug C⁻ᵀ and the task torques τ_i = J_iᵀ F_i of eqs. 2.13 / 2.16 with
   their Λ_i; the staged tick's ``_forest_task_kernel`` calls it too and adds M⁻¹),
3. :func:`~primo.systems.controllers.dynghc.single_group_kernel._single_group_factored`
   (Σ_i N'_i τ_i of eq. 4.26 with the shaped projectors of Alg. 1, exact to rounding), on rows
   whitened by that same C (one Cholesky factor of M per tick, no M⁻¹): the staged tick's
   ``_single_group_kernel`` factors M again and whitens the same rows by the same forward
   substitution, so the two ticks agree to rounding (tests/test_dynghc_fused.py: 1e-12),

and writes u = Bᵀ (h + Σ_i N'_i τ_i). Any tick it cannot finish exactly as the staged tick would —
a non-finite state, M not positive definite, a task inertia not certified full rank (the staged
tick then takes the exact pseudo-inverse), a pivot test that sends the group to the LAPACK /
exact ε-skipping route, a non-finite torque — returns a nonzero status, and the controller runs
the staged tick for it (which computes those branches or raises primo's error). The other
outputs (errors, accelerations, couplings) keep the staged tick's cache entry.
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.controllers.dynghc.forest_task_kernel import _forest_task_torques
from primo.systems.controllers.dynghc.single_group_kernel import _single_group_factored
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.numerics import compiled
from primo.systems.numerics.jit import jit

FUSED_OK = 0  # anything else: the controller runs the staged tick for this state

__all__ = ["FUSED_OK", "dynghc_fused_torque_kernel", "pack_fused_tables", "pack_single_group"]


# ints: nodes, int / float node-table widths, points b, stacked rows H, tasks K, actuators nu,
# the forest's scratch width
_I_HEADER = 8
_F_HEADER = 4  # floats: the trace bound, ε², the pivot rtol, weighted (1: W = M⁻¹, 0: W = I)


def pack_fused_tables(forest, points, tables, *, pivot_rtol, weighted, actuated_v):
    """The kernel's constant arguments, its scratch and its output in one float64 array.

    One array instead of 22 arguments: each argument of a numba call costs its own type check
    (≈ 45 ns), which at this tick's size is a sixth of the kernel. Layout: [n; the n int64
    words of the int tables (their bits, read back by ``view``); the floats; the forest's
    scratch (a private copy, overwritten by each tick); u].

    Args:
        forest: the :class:`~primo.systems.dynamics.kinematic_forest.KinematicForest`.
        points: its :class:`~primo.systems.dynamics.kinematic_forest.ForestPoints` of the
            position tasks.
        tables: the controller's forest task tables (rows, q_rows, kinds, laws, starts, kp,
            kd, bound, the (TI.1) trace floor ε², which is also Alg. 2's ε² in the kernel).
        pivot_rtol: the single-group kernel's relative pivot threshold.
        weighted: W = M⁻¹ (DynGHC) when True, else W = I (GHC).
        actuated_v: the v index of each actuator (nu).

    Returns:
        (packed, u): the kernel's argument ``packed`` and the view of its last nu entries,
        where a tick with status :data:`FUSED_OK` writes the actuation.
    """
    # The tables' last entry is (TI.1)'s trace floor: the controller's ε², one number for both.
    rows, q_rows, kinds, laws, starts, kp, kd, bound, eps2 = tables
    nodes_i = np.ascontiguousarray(forest.nodes_i, dtype=np.int64)
    nodes_f = np.ascontiguousarray(forest.nodes_f, dtype=float)
    work = forest.workspace()
    header = [*nodes_i.shape, nodes_f.shape[1], points.bodies.size, rows.size, kinds.size]
    ints = np.concatenate(
        [
            np.asarray(header + [np.size(actuated_v), work.shape[1]], dtype=np.int64),
            nodes_i.ravel(),
            points.bodies,
            rows,
            q_rows,
            kinds,
            laws,
            starts,
            actuated_v,
        ]
    ).astype(np.int64)
    floats = np.concatenate(
        [
            [float(bound), float(eps2), float(pivot_rtol), 1.0 if weighted else 0.0],
            nodes_f.ravel(),
            forest.gravity_W,
            points.p_BP.ravel(),
            points.R_BF.ravel(),
            kp,
            kd,
        ]
    ).astype(float)
    nu = np.size(actuated_v)
    head = [float(ints.size)]
    packed = np.concatenate([head, ints.view(np.float64), floats, work.ravel(), np.zeros(nu)])
    return packed, packed[packed.size - nu :]


def pack_single_group(rows, A_t) -> np.ndarray:
    """The single group's rows (m) and −α (K × m) as the kernel's ``single``: [m; rows; A_t]."""
    return np.concatenate([[float(rows.size)], np.asarray(rows, dtype=float), np.ravel(A_t)])


@jit
def dynghc_fused_torque_kernel(packed, x, references, single):
    """The actuation u = Bᵀ (h + Σ_i N'_i τ_i) of a forest tick with one priority group.

    Eqs. 2.9, 2.13 / 2.16, 4.26 with Alg. 1 (module docstring).

    Args:
        packed: :func:`pack_fused_tables`'s array: the constant ints (the forest's node table,
            the points' nodes, the task tables, the actuated velocities), floats (bound, ε²,
            pivot rtol, weighting; the forest's float node table and gravity, the points, the
            gains), the forest's scratch (overwritten) and the actuation u (nu) [N·m], written
            when the status is :data:`FUSED_OK`.
        x: the state [q; v] (nq + nv), nq = nv (read only: may be a view of the port).
        references: rows x_des, ẋ_des, ẍ_des of the stacked tasks (3 × H), finite.
        single: :func:`pack_single_group`'s [m; the rows of J_aug of the single group in Alg.
            1's order; −α of each task for each of those rows (K × m)].

    Returns:
        :data:`FUSED_OK`, or a nonzero status (1 non-finite state, 2 M not positive definite,
        3 a task inertia not certified, 4 the single-group kernel declined, 5 non-finite u).
    """
    n_ints = int(packed[0])
    packed_i = packed[1 : 1 + n_ints].view(np.int64)
    packed_f = packed[1 + n_ints :]
    n_nodes, width, node_floats = packed_i[0], packed_i[1], packed_i[2]
    b, H, K, nu = packed_i[3], packed_i[4], packed_i[5], packed_i[6]
    work_width = packed_i[7]
    o = _I_HEADER
    nodes_i = packed_i[o : o + n_nodes * width].reshape((n_nodes, width))
    o += n_nodes * width
    bodies = packed_i[o : o + b]
    o += b
    rows = packed_i[o : o + H]
    q_rows = packed_i[o + H : o + 2 * H]
    o += 2 * H
    kinds = packed_i[o : o + K]
    laws = packed_i[o + K : o + 2 * K]
    starts = packed_i[o + 2 * K : o + 3 * K + 1]
    o += 3 * K + 1
    actuated_v = packed_i[o : o + nu]
    bound, eps2, pivot_rtol = packed_f[0], packed_f[1], packed_f[2]
    weighted = packed_f[3] != 0.0
    f = _F_HEADER
    nodes_f = packed_f[f : f + n_nodes * node_floats].reshape((n_nodes, node_floats))
    f += n_nodes * node_floats
    gravity_W = packed_f[f : f + 3]
    f += 3
    p_BP = packed_f[f : f + 3 * b].reshape((b, 3))
    f += 3 * b
    R_BF = packed_f[f : f + 9 * b].reshape((b, 3, 3))
    f += 9 * b
    kp = packed_f[f : f + H]
    kd = packed_f[f + H : f + 2 * H]
    f += 2 * H
    work = packed_f[f : f + n_nodes * work_width].reshape((n_nodes, work_width))
    u_out = packed_f[f + n_nodes * work_width : f + n_nodes * work_width + nu]
    m = int(single[0])  # single[1 : 1 + m]: the group's rows (exact integers)
    A_t = single[1 + m : 1 + m + K * m].reshape((K, m))

    nv = x.shape[0] // 2
    # every float array of the tick in one allocation (≈ 35 ns saved per array)
    buf = np.empty(4 * nv + 2 * nv * nv + 3 * b * (nv + 2) + 12 * b + (2 * H + 2 * m + 2 * K) * nv
                   + 5 * H)  # fmt: skip
    q = buf[0:nv]  # own copies: x may be a read-only view of the port's value
    v = buf[nv : 2 * nv]
    o = 2 * nv
    for k in range(nv):
        q[k] = x[k]
        v[k] = x[nv + k]
        if not (math.isfinite(q[k]) and math.isfinite(v[k])):
            return 1
    M = buf[o : o + nv * nv].reshape((nv, nv))
    h = buf[o + nv * nv : o + nv * nv + nv]
    M[:, :] = 0.0
    h[:] = 0.0
    o += nv * nv + nv
    J_P = buf[o : o + 3 * b * nv].reshape((3 * b, nv))
    o += 3 * b * nv
    Jdot_v_P = buf[o : o + 3 * b]
    o += 3 * b
    X_WP = buf[o : o + 12 * b].reshape((b, 3, 4))
    o += 12 * b
    forest_dynamics_kernel(
        nodes_i, nodes_f, gravity_W, work, q, v, bodies, p_BP, R_BF, M, h, J_P, Jdot_v_P, X_WP
    )
    C = buf[o : o + nv * nv].reshape((nv, nv))  # M = C Cᵀ, shared by both stages below
    C[:, :] = 0.0
    o += nv * nv
    Yt = buf[o : o + H * nv].reshape((nv, H))  # C⁻¹ J_augᵀ: the whitened rows as columns
    o += H * nv
    J_aug = buf[o : o + H * nv].reshape((H, nv))
    o += H * nv
    p_WP = buf[o : o + 3 * b]
    for j in range(b):
        for r in range(3):
            p_WP[3 * j + r] = X_WP[j, r, 3]
    o += 3 * b
    Jdot_v = buf[o : o + H]
    x_task = buf[o + H : o + 2 * H]
    xdot = buf[o + 2 * H : o + 3 * H]
    error = buf[o + 3 * H : o + 4 * H]
    error_dot = buf[o + 4 * H : o + 5 * H]
    o += 5 * H
    torques = buf[o : o + nv * K].reshape((nv, K))
    o += nv * K
    status = np.empty(K, dtype=np.int64)
    if not _forest_task_torques(
        M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
        bound, eps2, C, Yt, J_aug, Jdot_v, x_task, xdot, error, error_dot, torques, status,
    ):  # fmt: skip
        return 2
    for i in range(K):
        if status[i] != 0:
            return 3
    J_s = buf[o : o + m * nv].reshape((m, nv))
    o += m * nv
    Xt = buf[o : o + (m + K) * nv].reshape((nv, m + K))  # C⁻¹ [J_s; τᵀ]ᵀ (W = M⁻¹) or [J_s; τᵀ]ᵀ
    o += (m + K) * nv
    T_w = compiled.solve_lower_columns(C, torques) if weighted else torques
    for d in range(nv):
        for r in range(m):
            row = int(single[1 + r])
            J_s[r, d] = J_aug[row, d]
            Xt[d, r] = Yt[d, row] if weighted else J_s[r, d]
        for i in range(K):
            Xt[d, m + i] = T_w[d, i]
    tau = buf[o : o + nv]
    if _single_group_factored(J_s, torques, Xt, A_t, eps2, pivot_rtol, tau) != 0:
        return 4
    for k in range(nu):
        i = actuated_v[k]
        u = h[i] + tau[i]
        if not math.isfinite(u):
            return 5
        u_out[k] = u
    return FUSED_OK
