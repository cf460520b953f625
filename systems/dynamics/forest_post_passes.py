"""Post-passes of the kinematic forest: the gravity-torque Jacobian and centroidal momentum.

One job: two compiled kernels that read what
:func:`primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` leaves in its scratch array
(layout: :mod:`primo.systems.dynamics.forest_layout`) for a fixed-base forest: the gravity-torque
Jacobian ∂g/∂q (:func:`forest_gravity_jacobian_kernel`) and the centroidal momentum matrix with
the CoM (:func:`forest_centroidal_kernel`), for the soft-priority objectives ME, LM and AM
(thesis sec. 3.2). Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008, sec. 2.13.
"""

from __future__ import annotations

from primo.systems.dynamics.forest_kernels import _inertia_times
from primo.systems.dynamics.forest_layout import (
    _COM,
    _MASS,
    _W_IC,
    _W_P,
    _W_S,
    _W_TMP,
    FLOATING,
    JOINT_TYPE,
    PARENT,
    REVOLUTE,
    V_INDEX,
)
from primo.systems.numerics.jit import njit


@njit
def forest_gravity_jacobian_kernel(nodes_i, gravity_W, work, H_out):
    """∂g/∂q (nv × nv) of the gravity compensation g = −τ_g(q), after the dynamics kernel.

    Reads what :func:`~primo.systems.dynamics.forest_kernels.forest_dynamics_kernel`
    leaves in ``work`` for its q (any v): the motion
    subspaces S_i, node origins p_WNo and the composite inertias (m^c_i, h^c_i = Σ m_b p_b
    over node i's subtree). g_i = −S_iᵀ [h^c_i × g_W; m^c_i g_W] = −g_Wᵀ (a_i × w_i) for a
    revolute joint (axis a_i through o_i = p_WNo, w_i = h^c_i − m^c_i o_i, the mass-weighted
    subtree CoM lever) and −m^c_i z_iᵀ g_W (constant) for a prismatic one. Moving q_j rigidly
    moves the subtree of j, so ∂h^c_i/∂q_j = d_j = a_j × w_j (revolute j) or m^c_j z_j
    (prismatic j) for every j in the subtree of i, and

        H_ij = ∂g_i/∂q_j = −g_Wᵀ (a_i × d_j),

    = −[(g_W·a_j)(a_i·w_j) − (g_W·w_j)(a_i·a_j)] for revolute j (a × (b × c) = b(a·c) −
    c(a·b)); H is the Hessian of the potential V (g = ∂V/∂q), symmetric, zero between
    branches. The soft-priority ME objective (thesis sec. 3.2) descends ½‖g‖² along −Hᵀ g.
    Writes the forest DoFs' block of ``H_out``; forests with a floating base are not
    supported (its rows are not written; :meth:`KinematicForest.gravity_jacobian` refuses).
    """
    n = nodes_i.shape[0]
    g0, g1, g2 = gravity_W[0], gravity_W[1], gravity_W[2]
    for j in range(1, n):
        if nodes_i[j, JOINT_TYPE] >= FLOATING:
            continue
        vj = nodes_i[j, V_INDEX]
        for i in range(1, n):
            if nodes_i[i, JOINT_TYPE] < FLOATING:
                H_out[nodes_i[i, V_INDEX], vj] = 0.0
    for j in range(1, n):
        kind = nodes_i[j, JOINT_TYPE]
        if kind >= FLOATING:
            continue
        vj = nodes_i[j, V_INDEX]
        m = work[j, _W_IC]
        a0, a1, a2 = work[j, _W_S], work[j, _W_S + 1], work[j, _W_S + 2]
        w0 = w1 = w2 = ga = gw = d0 = d1 = d2 = 0.0
        if kind == REVOLUTE:
            w0 = work[j, _W_IC + 1] - m * work[j, _W_P]
            w1 = work[j, _W_IC + 2] - m * work[j, _W_P + 1]
            w2 = work[j, _W_IC + 3] - m * work[j, _W_P + 2]
            ga = g0 * a0 + g1 * a1 + g2 * a2
            gw = g0 * w0 + g1 * w1 + g2 * w2
        else:  # PRISMATIC: d_j = m^c_j z_j
            d0, d1, d2 = m * work[j, _W_S + 3], m * work[j, _W_S + 4], m * work[j, _W_S + 5]
        i = j
        while i > 0:  # j's ancestors (and j): the pairs with j in i's subtree
            if nodes_i[i, JOINT_TYPE] == REVOLUTE:
                b0, b1, b2 = work[i, _W_S], work[i, _W_S + 1], work[i, _W_S + 2]
                if kind == REVOLUTE:
                    aw = b0 * w0 + b1 * w1 + b2 * w2
                    aa = b0 * a0 + b1 * a1 + b2 * a2
                    value = -(ga * aw - gw * aa)
                else:
                    value = -(
                        g0 * (b1 * d2 - b2 * d1)
                        + g1 * (b2 * d0 - b0 * d2)
                        + g2 * (b0 * d1 - b1 * d0)
                    )
                vi = nodes_i[i, V_INDEX]
                H_out[vi, vj] = value
                H_out[vj, vi] = value
            i = nodes_i[i, PARENT]


@njit
def forest_centroidal_kernel(nodes_i, nodes_f, work, A_out, p_WC_out):
    """Centroidal momentum matrix A_G (6 × nv), [k_C; l] = A_G v, and the CoM p_WC [m].

    After :func:`~primo.systems.dynamics.forest_kernels.forest_dynamics_kernel` (its
    composite inertias I^c_i about Wo in ``work``):
    column i of a 1-DoF node is the subtree's spatial momentum per unit rate, I^c_i S_i =
    [k_Wo; l] (Featherstone 2008, sec. 2.13), moved to the CoM C: [k_Wo − p_WC × l; l]; so
    the rows 3..5 are m J_com (the linear momentum l = m ċ) and the rows 0..2 the angular
    momentum about C. p_WC counts every forest body with mass, the world-static ones (node 0)
    too; free bodies (the caller's DoFs) are not counted.
    The soft-priority LM / AM objectives (thesis sec. 3.2) damp l and k_C. Writes the 1-DoF
    nodes' columns of ``A_out``; forests with a floating base are not supported (the
    Python wrapper refuses them).
    """
    n = nodes_i.shape[0]
    mass = nodes_f[0, _MASS]
    c0 = mass * nodes_f[0, _COM]
    c1 = mass * nodes_f[0, _COM + 1]
    c2 = mass * nodes_f[0, _COM + 2]
    for i in range(1, n):
        if nodes_i[i, PARENT] == 0:  # a tree's composite inertia holds its whole subtree
            mass += work[i, _W_IC]
            c0 += work[i, _W_IC + 1]
            c1 += work[i, _W_IC + 2]
            c2 += work[i, _W_IC + 3]
    p0, p1, p2 = c0 / mass, c1 / mass, c2 / mass
    p_WC_out[0], p_WC_out[1], p_WC_out[2] = p0, p1, p2
    for i in range(1, n):
        if nodes_i[i, JOINT_TYPE] >= FLOATING:
            continue
        vi = nodes_i[i, V_INDEX]
        _inertia_times(work[i], _W_IC, work[i, _W_S : _W_S + 6], work[i], _W_TMP)
        l0, l1, l2 = work[i, _W_TMP + 3], work[i, _W_TMP + 4], work[i, _W_TMP + 5]
        A_out[0, vi] = work[i, _W_TMP] - (p1 * l2 - p2 * l1)
        A_out[1, vi] = work[i, _W_TMP + 1] - (p2 * l0 - p0 * l2)
        A_out[2, vi] = work[i, _W_TMP + 2] - (p0 * l1 - p1 * l0)
        A_out[3, vi] = l0
        A_out[4, vi] = l1
        A_out[5, vi] = l2


# ---------------------------------------------------------------------------------------------
# Extraction from a MultibodyPlant
