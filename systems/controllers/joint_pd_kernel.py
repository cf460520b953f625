"""The float tick of the eq. 2.12 joint PD on a kinematic forest, in one compiled call.

:func:`joint_pd_forest_kernel` evaluates thesis eq. 2.12,

    τ = M(q) (q̈_des + K (q_des − q) + D (q̇_des − q̇)) + h(q, q̇),

with M and h = C q̇ − τ_g (eq. 2.9) from
:func:`primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` (it calls that kernel; it
copies no dynamics), and writes the actuation u = Bᵀ τ (B a 0/1 selection). It is the hot path
of :data:`primo.systems.controllers.joint_pd.InverseDynamicsPdController` for a float plant the
forest models; the controller chooses it at construction (``model_terms_reason()``).

Status (the caller runs the generic tick on anything but :data:`JOINT_PD_OK`, which raises
primo's error naming the port): :data:`JOINT_PD_NONFINITE_STATE` for a non-finite state or
reference, :data:`JOINT_PD_NONFINITE_TORQUE` after the work (then the plan's u holds garbage and
must not be used).

Everything the kernel needs but the state and the references — the forest's tables, the gains,
the actuated indices, its scratch and u — is one plan array (:func:`pack_joint_pd_plan`), built
once by the controller: the tick allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.numerics.jit import njit

JOINT_PD_OK = 0
JOINT_PD_NONFINITE_STATE = 1
JOINT_PD_NONFINITE_TORQUE = 2

__all__ = [
    "JOINT_PD_NONFINITE_STATE",
    "JOINT_PD_NONFINITE_TORQUE",
    "JOINT_PD_OK",
    "joint_pd_forest_kernel",
    "pack_joint_pd_plan",
]


_HEADER = 6  # ints: nodes, int / float node-table widths, nv, nu, the forest's scratch width


def pack_joint_pd_plan(forest, gains, actuated_v) -> np.ndarray:
    """The kernel's constant arguments, its scratch and its output u in one float64 array.

    One array instead of eight arguments and about a dozen per-tick allocations (each numba
    argument costs its own type check, each array ≈ 35 ns). Layout: [n (the count of int64
    words); the n int64 words (their bits, read back by ``view``): the header (nodes, node-
    table int / float widths, nv, nu, the forest's scratch width), the int node table, the
    actuated v indices; the float node table; g_W (3); the gains K, D (2 × nv); the forest's
    scratch (a private copy); the tick's scratch q, v, M, h, a_cmd; u (nu)]. Every scratch entry
    is written by a tick before it is read (tests/test_joint_pd.py poisons them).

    Args:
        forest: the :class:`~primo.systems.dynamics.kinematic_forest.KinematicForest` (fixed
            base, nq = nv, no free bodies).
        gains: rows K [1/s²] and D [1/s] (2 × nv).
        actuated_v: the v index of each actuator (nu).

    Returns:
        The plan; its last nu entries are the actuation u [N·m] a tick with status
        :data:`JOINT_PD_OK` writes.
    """
    nodes_i = np.ascontiguousarray(forest.nodes_i, dtype=np.int64)
    nodes_f = np.ascontiguousarray(forest.nodes_f, dtype=float)
    gains = np.ascontiguousarray(gains, dtype=float)
    nv, nu = gains.shape[1], np.size(actuated_v)
    work = forest.workspace()
    header = [*nodes_i.shape, nodes_f.shape[1], nv, nu, work.shape[1]]
    ints = np.concatenate([header, nodes_i.ravel(), np.ravel(actuated_v)]).astype(np.int64)
    scratch = np.zeros(4 * nv + nv * nv + nu)
    floats = [nodes_f.ravel(), np.asarray(forest.gravity_W, dtype=float), gains.ravel()]
    head = [float(ints.size)]
    return np.concatenate([head, ints.view(np.float64), *floats, work.ravel(), scratch])


@njit
def joint_pd_forest_kernel(plan, x, q_des, v_des, a_des) -> int:
    """The actuation u = Bᵀ (M a_cmd + h), a_cmd = q̈_des + K (q_des − q) + D (q̇_des − q̇) (eq. 2.12).

    Args:
        plan: :func:`pack_joint_pd_plan`'s array: the forest's tables, the gains, the actuated
            v indices, the scratch (overwritten) and u (nu) [N·m] (its end), written when the
            status is :data:`JOINT_PD_OK`.
        x: the state [q; v] (nq + nv) [rad; rad/s] (read only: may be a view of the port).
        q_des: the position reference (nv) [rad] (read only).
        v_des: the velocity reference q̇_des (nv) [rad/s] (read only).
        a_des: the acceleration reference q̈_des (nv) [rad/s²] (read only).

    Returns:
        :data:`JOINT_PD_OK`, :data:`JOINT_PD_NONFINITE_STATE` (the state or a reference),
        or :data:`JOINT_PD_NONFINITE_TORQUE`.
    """
    n_ints = int(plan[0])
    ints = plan[1 : 1 + n_ints].view(np.int64)
    n_nodes, width, node_floats = ints[0], ints[1], ints[2]
    nv, nu, work_width = ints[3], ints[4], ints[5]
    nodes_i = ints[_HEADER : _HEADER + n_nodes * width].reshape((n_nodes, width))
    actuated_v = ints[_HEADER + n_nodes * width : _HEADER + n_nodes * width + nu]
    f = 1 + n_ints
    nodes_f = plan[f : f + n_nodes * node_floats].reshape((n_nodes, node_floats))
    f += n_nodes * node_floats
    gravity_W = plan[f : f + 3]
    gains = plan[f + 3 : f + 3 + 2 * nv].reshape((2, nv))
    f += 3 + 2 * nv
    work = plan[f : f + n_nodes * work_width].reshape((n_nodes, work_width))
    f += n_nodes * work_width
    q = plan[f : f + nv]  # own copies: x may be a read-only view of the port's value
    v = plan[f + nv : f + 2 * nv]
    M = plan[f + 2 * nv : f + 2 * nv + nv * nv].reshape((nv, nv))
    f += 2 * nv + nv * nv
    h = plan[f : f + nv]
    a_cmd = plan[f + nv : f + 2 * nv]
    u_out = plan[f + 2 * nv : f + 2 * nv + nu]
    for k in range(nv):
        q[k] = x[k]
        v[k] = x[nv + k]
        if not (math.isfinite(q[k]) and math.isfinite(v[k])):
            return JOINT_PD_NONFINITE_STATE
    M[:, :] = 0.0
    h[:] = 0.0
    none = plan[0:0]  # the kernel's point outputs: no points
    forest_dynamics_kernel(
        nodes_i,
        nodes_f,
        gravity_W,
        work,
        q,
        v,
        ints[0:0],
        none.reshape((0, 3)),
        none.reshape((0, 3, 3)),
        M,
        h,
        none.reshape((0, nv)),
        none,
        none.reshape((0, 3, 4)),
    )
    for j in range(nv):
        if not (math.isfinite(q_des[j]) and math.isfinite(v_des[j]) and math.isfinite(a_des[j])):
            return JOINT_PD_NONFINITE_STATE
        a_cmd[j] = a_des[j] + gains[0, j] * (q_des[j] - q[j]) + gains[1, j] * (v_des[j] - v[j])
    for k in range(nu):
        i = actuated_v[k]
        t = 0.0
        for j in range(nv):
            t += M[i, j] * a_cmd[j]
        t += h[i]
        if not math.isfinite(t):
            return JOINT_PD_NONFINITE_TORQUE
        u_out[k] = t
    return JOINT_PD_OK
