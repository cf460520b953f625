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
2. :func:`~primo.systems.controllers.dynghc.forest_task_kernel._forest_task_kernel` (M⁻¹ and the
   task torques τ_i = J_iᵀ F_i of eqs. 2.13 / 2.16 with their Λ_i),
3. :func:`~primo.systems.controllers.dynghc.fast_torque._single_group_kernel` (Σ_i N'_i τ_i of
   eq. 4.26 with the shaped projectors of Alg. 1, exact to rounding),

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

from primo.systems.controllers.dynghc.fast_torque import _single_group_kernel
from primo.systems.controllers.dynghc.forest_task_kernel import _forest_task_kernel
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.numerics.jit import jit

FUSED_OK = 0  # anything else: the controller runs the staged tick for this state

__all__ = ["FUSED_OK", "dynghc_fused_torque_kernel", "pack_fused_tables"]


# ints: nodes, int / float node-table widths, points b, stacked rows H, tasks K, actuators nu
_I_HEADER = 7
_F_HEADER = 4  # floats: the trace bound, ε², the pivot rtol, weighted (1: W = M⁻¹, 0: W = I)


def pack_fused_tables(forest, points, tables, *, eps2, pivot_rtol, weighted, actuated_v):
    """The kernel's constant arguments packed in two flat arrays (ints, floats).

    One int64 and one float64 array instead of 20 arguments: each argument of a numba call
    costs its own type check (≈ 45 ns), which at this tick's size is a sixth of the kernel.

    Args:
        forest: the :class:`~primo.systems.dynamics.kinematic_forest.KinematicForest`.
        points: its :class:`~primo.systems.dynamics.kinematic_forest.ForestPoints` of the
            position tasks.
        tables: the controller's forest task tables (rows, q_rows, kinds, laws, starts, kp,
            kd, bound).
        eps2: Alg. 2's ε².
        pivot_rtol: the single-group kernel's relative pivot threshold.
        weighted: W = M⁻¹ (DynGHC) when True, else W = I (GHC).
        actuated_v: the v index of each actuator (nu).

    Returns:
        (ints, floats), the arguments ``packed_i``, ``packed_f`` of the kernel.
    """
    rows, q_rows, kinds, laws, starts, kp, kd, bound = tables
    nodes_i = np.ascontiguousarray(forest.nodes_i, dtype=np.int64)
    nodes_f = np.ascontiguousarray(forest.nodes_f, dtype=float)
    header = [*nodes_i.shape, nodes_f.shape[1], points.bodies.size, rows.size, kinds.size]
    ints = np.concatenate(
        [
            np.asarray(header + [np.size(actuated_v)], dtype=np.int64),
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
    return ints, floats


@jit
def dynghc_fused_torque_kernel(packed_i, packed_f, work, x, references, single_rows, A_t, u_out):
    """The actuation u = Bᵀ (h + Σ_i N'_i τ_i) of a forest tick with one priority group.

    Eqs. 2.9, 2.13 / 2.16, 4.26 with Alg. 1 (module docstring).

    Args:
        packed_i: the constant ints of :func:`pack_fused_tables` (the forest's node table, the
            points' nodes, the task tables, the actuated velocities).
        packed_f: its constant floats (bound, ε², pivot rtol, weighting; the forest's float
            node table and gravity, the points, the gains).
        work: the forest's scratch array (overwritten).
        x: the state [q; v] (nq + nv), nq = nv (read only: may be a view of the port).
        references: rows x_des, ẋ_des, ẍ_des of the stacked tasks (3 × H), finite.
        single_rows: the rows of J_aug of the single group (m), in Alg. 1's order.
        A_t: −α of each task for each of those rows (K × m).
        u_out: the actuation (nu) [N·m], written when the status is :data:`FUSED_OK`.

    Returns:
        :data:`FUSED_OK`, or a nonzero status (1 non-finite state, 2 M not positive definite,
        3 a task inertia not certified, 4 the single-group kernel declined, 5 non-finite u).
    """
    n_nodes, width, node_floats = packed_i[0], packed_i[1], packed_i[2]
    b, H, K, nu = packed_i[3], packed_i[4], packed_i[5], packed_i[6]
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

    nv = x.shape[0] // 2
    q = np.empty(nv)  # own copies: x may be a read-only view of the port's value
    v = np.empty(nv)
    for k in range(nv):
        q[k] = x[k]
        v[k] = x[nv + k]
        if not (math.isfinite(q[k]) and math.isfinite(v[k])):
            return 1
    M = np.zeros((nv, nv))
    h = np.zeros(nv)
    J_P = np.empty((3 * b, nv))
    Jdot_v_P = np.empty(3 * b)
    X_WP = np.empty((b, 3, 4))
    forest_dynamics_kernel(
        nodes_i, nodes_f, gravity_W, work, q, v, bodies, p_BP, R_BF, M, h, J_P, Jdot_v_P, X_WP
    )
    p_WP = np.empty(3 * b)
    for j in range(b):
        for r in range(3):
            p_WP[3 * j + r] = X_WP[j, r, 3]
    M_inv = np.empty((nv, nv))
    J_aug = np.empty((H, nv))
    Jdot_v = np.empty(H)
    x_task = np.empty(H)
    xdot = np.empty(H)
    error = np.empty(H)
    error_dot = np.empty(H)
    torques = np.empty((nv, K))
    status = np.empty(K, dtype=np.int64)
    if not _forest_task_kernel(
        M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
        bound, M_inv, J_aug, Jdot_v, x_task, xdot, error, error_dot, torques, status,
    ):  # fmt: skip
        return 2
    for i in range(K):
        if status[i] != 0:
            return 3
    m = single_rows.shape[0]
    J_s = np.empty((m, nv))
    for r in range(m):
        for d in range(nv):
            J_s[r, d] = J_aug[single_rows[r], d]
    tau = np.empty(nv)
    weighting = M if weighted else np.zeros((0, 0))
    if _single_group_kernel(J_s, torques, weighting, A_t, eps2, pivot_rtol, tau) != 0:
        return 4
    for k in range(nu):
        i = actuated_v[k]
        u = h[i] + tau[i]
        if not math.isfinite(u):
            return 5
        u_out[k] = u
    return FUSED_OK
