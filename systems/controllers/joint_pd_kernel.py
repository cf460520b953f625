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
reference, :data:`JOINT_PD_NONFINITE_TORQUE` after the work (then ``u_out`` holds garbage and
must not be used).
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
]


@njit
def joint_pd_forest_kernel(
    nodes_i, nodes_f, gravity_W, work, x, q_des, v_des, a_des, gains, actuated_v, u_out
) -> int:
    """The actuation u = Bᵀ (M a_cmd + h), a_cmd = q̈_des + K (q_des − q) + D (q̇_des − q̇) (eq. 2.12).

    Args:
        nodes_i: the forest's int node table (:attr:`KinematicForest.arrays`: a fixed-base
            forest with nq = nv and no free bodies).
        nodes_f: its float node table.
        gravity_W: g_W (3) [m/s²].
        work: its scratch array (overwritten).
        x: the state [q; v] (nq + nv) [rad; rad/s] (read only: may be a view of the port).
        q_des: the position reference (nv) [rad] (read only).
        v_des: the velocity reference q̇_des (nv) [rad/s] (read only).
        a_des: the acceleration reference q̈_des (nv) [rad/s²] (read only).
        gains: rows K [1/s²] and D [1/s] (2 × nv).
        actuated_v: the v index of each actuator (nu, int64).
        u_out: the actuation u (nu) [N·m], written.

    Returns:
        :data:`JOINT_PD_OK`, :data:`JOINT_PD_NONFINITE_STATE` (the state or a reference),
        or :data:`JOINT_PD_NONFINITE_TORQUE`.
    """
    nv = gains.shape[1]
    q = np.empty(nv)  # own copies: x may be a read-only view of the port's value
    v = np.empty(nv)
    for k in range(nv):
        q[k] = x[k]
        v[k] = x[nv + k]
        if not (math.isfinite(q[k]) and math.isfinite(v[k])):
            return JOINT_PD_NONFINITE_STATE
    M = np.zeros((nv, nv))
    h = np.zeros(nv)
    forest_dynamics_kernel(
        nodes_i,
        nodes_f,
        gravity_W,
        work,
        q,
        v,
        np.zeros(0, dtype=np.int64),
        np.zeros((0, 3)),
        np.zeros((0, 3, 3)),
        M,
        h,
        np.zeros((0, nv)),
        np.zeros(0),
        np.zeros((0, 3, 4)),
    )
    a_cmd = np.empty(nv)
    for j in range(nv):
        if not (math.isfinite(q_des[j]) and math.isfinite(v_des[j]) and math.isfinite(a_des[j])):
            return JOINT_PD_NONFINITE_STATE
        a_cmd[j] = a_des[j] + gains[0, j] * (q_des[j] - q[j]) + gains[1, j] * (v_des[j] - v[j])
    for k in range(actuated_v.shape[0]):
        i = actuated_v[k]
        t = 0.0
        for j in range(nv):
            t += M[i, j] * a_cmd[j]
        t += h[i]
        if not math.isfinite(t):
            return JOINT_PD_NONFINITE_TORQUE
        u_out[k] = t
    return JOINT_PD_OK
