"""Compiled kernels of the kinematic forest: M, h, point Jacobians, biases and poses.

One job: the numba kernels of one controller tick on a
:class:`~primo.systems.dynamics.kinematic_forest.KinematicForest`: :func:`forest_dynamics_kernel`
(M(q), h(q, v) = C(q, v) v − τ_g(q) of thesis eq. 2.9, J_P, J̇_P v and X_WP),
:func:`forest_points_kernel` (positions, velocities and orientations of points) and
:func:`free_body_pose_kernel` (a free body's pose from its q). Their array arguments are laid out
as in :mod:`primo.systems.dynamics.forest_layout`; the post-passes on what the dynamics kernel
leaves in its scratch array are :mod:`primo.systems.dynamics.forest_post_passes`.

Algorithms (Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008):

- forward kinematics and velocities along each tree (ch. 4/5);
- h by the recursive Newton–Euler algorithm with q̈ = 0 and the base acceleration −g (ch. 5.3,
  Table 5.1: the fictitious upward acceleration of the world accounts for gravity);
- M by the composite-rigid-body algorithm (ch. 6.2, Table 6.2), filling only the
  (node, ancestor) pairs: DoFs of different trees (e.g. two arms) do not couple, their entries
  are written as 0.

All spatial quantities are Plücker coordinates **about the world origin Wo, expressed in W**
(Featherstone's "absolute coordinates", sec. 2.9): motion vectors [ω; v_Wo], force vectors
[n_Wo; f], so composite inertias add without transforms and the motion subspace of a joint is
S = [z_W; p_WJ × z_W] (revolute about the unit axis z_W through the point p_WJ) or [0; z_W]
(prismatic along z_W). A body point P at p_WP then has v_WP = v_Wo + ω × p_WP and, with the
spatial acceleration [ω̇; a_Wo] of the body, the classical acceleration
a_WP = a_Wo + ω̇ × p_WP + ω × v_WP.

"""

from __future__ import annotations

import math

from primo.systems.dynamics.forest_layout import (
    _COM,
    _DAMPING,
    _DAMPING_T,
    _I_CM,
    _MASS,
    _P_PF,
    _R_PF,
    _REFLECTED,
    _W_A,
    _W_F,
    _W_IC,
    _W_P,
    _W_R,
    _W_RF,
    _W_S,
    _W_SHIFT,
    _W_TMP,
    _W_V,
    _W_X,
    _W_Y,
    FLOATING,
    JOINT_TYPE,
    PARENT,
    Q_INDEX,
    REVOLUTE,
    V_INDEX,
    WORK_SIZE,
)
from primo.systems.numerics.jit import njit


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------
@njit
def _quaternion_rotation(w, x, y, z):
    """R (9, row-major) of the quaternion (w, x, y, z) normalized (Drake's RotationMatrix(q)).

    R = 1 + 2/|q|² (w [v]ₓ + [v]ₓ²) with v = (x, y, z); no check (|q| > 0 is the caller's).
    """
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return (
        1.0 - s * (y * y + z * z),
        s * (x * y - w * z),
        s * (x * z + w * y),
        s * (x * y + w * z),
        1.0 - s * (x * x + z * z),
        s * (y * z - w * x),
        s * (x * z - w * y),
        s * (y * z + w * x),
        1.0 - s * (x * x + y * y),
    )


@njit
def _rpy_rotation(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll) (9, row-major), Drake's ``RollPitchYaw`` rotation."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )


@njit
def _floating_kinematics(nodes_i, q, v, work, i):
    """R_WB and V = [ω; v_WBo + p × ω] of a floating base i (its parent: the world), p = 0.

    The base's 6 × 6 motion subspace S = [[1, 0], [[p]ₓ, 1]] (about Wo, in W) maps Drake's
    v = [ω_WB; v_WBo] (both in W) to the spatial velocity; it is not stored (the kernels
    build its columns from p = work[i, _W_P:]). The base's tree is computed with Bo at Wo
    (p = 0; p_WBo is kept in work[i, _W_SHIFT:] and added to the tree's point positions):
    M, h, J and J̇v do not depend on the base position, and the rounding errors of the
    absolute coordinates (∝ m |p|²) then do not grow with the distance from Wo.
    """
    qs = nodes_i[i, Q_INDEX]
    vs = nodes_i[i, V_INDEX]
    if nodes_i[i, JOINT_TYPE] == FLOATING:
        R = _quaternion_rotation(q[qs], q[qs + 1], q[qs + 2], q[qs + 3])
        o = qs + 4
    else:  # RPY_FLOATING
        R = _rpy_rotation(q[qs], q[qs + 1], q[qs + 2])
        o = qs + 3
    for k in range(9):
        work[i, _W_R + k] = R[k]
    for k in range(3):
        work[i, _W_SHIFT + k] = q[o + k]
        work[i, _W_P + k] = 0.0
    for k in range(6):
        work[i, _W_S + k] = 0.0
        work[i, _W_V + k] = v[vs + k]  # p = 0: v_Wo = v_WBo


@njit
def _add_tree_shift(nodes_i, work, k, out, o):
    """out[o:o + 3] += p_WBo of the floating base at the root of node k's tree (if any)."""
    r = k
    while r > 0 and nodes_i[r, PARENT] > 0:
        r = nodes_i[r, PARENT]
    if r > 0 and nodes_i[r, JOINT_TYPE] >= FLOATING:
        for c in range(3):
            out[o + c] += work[r, _W_SHIFT + c]


@njit
def _floating_transpose_into(F, o, x0, x1, x2, out, k):
    """out[k:k + 6] = Sᵀ F[o:o + 6] for a floating base at p = x: [n − x × f; f].

    The moment of the force [n_Wo; f] about Bo, then the force (the base's generalized force).
    """
    f0, f1, f2 = F[o + 3], F[o + 4], F[o + 5]
    out[k] = F[o] - (x1 * f2 - x2 * f1)
    out[k + 1] = F[o + 1] - (x2 * f0 - x0 * f2)
    out[k + 2] = F[o + 2] - (x0 * f1 - x1 * f0)
    out[k + 3] = f0
    out[k + 4] = f1
    out[k + 5] = f2


@njit
def _num_dofs(nodes_i, i):
    """Velocities of node i: 6 for a floating base, else 1."""
    return 6 if nodes_i[i, JOINT_TYPE] >= FLOATING else 1


@njit
def _forward_kinematics(nodes_i, nodes_f, q, v, work):
    """Poses, motion subspaces and spatial velocities of every node (in ``work``)."""
    n = nodes_i.shape[0]
    for k in range(WORK_SIZE):
        work[0, k] = 0.0
    work[0, _W_R] = 1.0
    work[0, _W_R + 4] = 1.0
    work[0, _W_R + 8] = 1.0
    for i in range(1, n):
        if nodes_i[i, JOINT_TYPE] >= FLOATING:
            _floating_kinematics(nodes_i, q, v, work, i)
            continue
        p = nodes_i[i, PARENT]
        # R_WF' = R_WP R_PF', p_WF = p_WP + R_WP p_PF
        for r in range(3):
            for c in range(3):
                work[i, _W_RF + 3 * r + c] = (
                    work[p, _W_R + 3 * r] * nodes_f[i, _R_PF + c]
                    + work[p, _W_R + 3 * r + 1] * nodes_f[i, _R_PF + 3 + c]
                    + work[p, _W_R + 3 * r + 2] * nodes_f[i, _R_PF + 6 + c]
                )
            work[i, _W_P + r] = (
                work[p, _W_P + r]
                + work[p, _W_R + 3 * r] * nodes_f[i, _P_PF]
                + work[p, _W_R + 3 * r + 1] * nodes_f[i, _P_PF + 1]
                + work[p, _W_R + 3 * r + 2] * nodes_f[i, _P_PF + 2]
            )
        qi = q[nodes_i[i, Q_INDEX]]
        qd = v[nodes_i[i, V_INDEX]]
        z0 = work[i, _W_RF + 2]  # joint axis z_W (the third column of R_WF')
        z1 = work[i, _W_RF + 5]
        z2 = work[i, _W_RF + 8]
        if nodes_i[i, JOINT_TYPE] == REVOLUTE:
            cq = math.cos(qi)
            sq = math.sin(qi)
            for r in range(3):  # R_WN = R_WF' Rz(q)
                a = work[i, _W_RF + 3 * r]
                b = work[i, _W_RF + 3 * r + 1]
                work[i, _W_R + 3 * r] = cq * a + sq * b
                work[i, _W_R + 3 * r + 1] = cq * b - sq * a
                work[i, _W_R + 3 * r + 2] = work[i, _W_RF + 3 * r + 2]
            x0 = work[i, _W_P]  # the axis passes through No = Fo
            x1 = work[i, _W_P + 1]
            x2 = work[i, _W_P + 2]
            work[i, _W_S] = z0
            work[i, _W_S + 1] = z1
            work[i, _W_S + 2] = z2
            work[i, _W_S + 3] = x1 * z2 - x2 * z1  # p_WNo × z_W
            work[i, _W_S + 4] = x2 * z0 - x0 * z2
            work[i, _W_S + 5] = x0 * z1 - x1 * z0
        else:  # PRISMATIC: R_WN = R_WF', p_WNo = p_WFo + z_W q
            for k in range(9):
                work[i, _W_R + k] = work[i, _W_RF + k]
            work[i, _W_P] += z0 * qi
            work[i, _W_P + 1] += z1 * qi
            work[i, _W_P + 2] += z2 * qi
            work[i, _W_S] = 0.0
            work[i, _W_S + 1] = 0.0
            work[i, _W_S + 2] = 0.0
            work[i, _W_S + 3] = z0
            work[i, _W_S + 4] = z1
            work[i, _W_S + 5] = z2
        for k in range(6):
            work[i, _W_V + k] = work[p, _W_V + k] + work[i, _W_S + k] * qd


@njit
def _cross_into(a0, a1, a2, b0, b1, b2, out, k):
    """out[k:k + 3] += a × b."""
    out[k] += a1 * b2 - a2 * b1
    out[k + 1] += a2 * b0 - a0 * b2
    out[k + 2] += a0 * b1 - a1 * b0


@njit
def _dot6(x, i, y, j):
    """x[i:i + 6] · y[j:j + 6]."""
    return (
        x[i] * y[j]
        + x[i + 1] * y[j + 1]
        + x[i + 2] * y[j + 2]
        + x[i + 3] * y[j + 3]
        + x[i + 4] * y[j + 4]
        + x[i + 5] * y[j + 5]
    )


@njit
def _inertia_times(row, k, x, out, o):
    """out[o:o + 6] = I x for the spatial inertia row[k:k + 13] = (m, h = m c, Ī) about Wo.

    I [ω; u] = [Ī ω + h × u; m u − h × ω] (Featherstone eq. 2.63 with c = h / m).
    """
    m = row[k]
    h0, h1, h2 = row[k + 1], row[k + 2], row[k + 3]
    w0, w1, w2, u0, u1, u2 = x[0], x[1], x[2], x[3], x[4], x[5]
    for r in range(3):
        out[o + r] = row[k + 4 + 3 * r] * w0 + row[k + 5 + 3 * r] * w1 + row[k + 6 + 3 * r] * w2
    out[o] += h1 * u2 - h2 * u1
    out[o + 1] += h2 * u0 - h0 * u2
    out[o + 2] += h0 * u1 - h1 * u0
    out[o + 3] = m * u0 - (h1 * w2 - h2 * w1)
    out[o + 4] = m * u1 - (h2 * w0 - h0 * w2)
    out[o + 5] = m * u2 - (h0 * w1 - h1 * w0)


@njit
def _point_pose(work, k, p_BP, R_BF, p_WP_out, R_WF_out):
    """p_WP = p_WB + R_WB p_BP and R_WF = R_WB R_BF of a point on node k (after the kinematics)."""
    for r in range(3):
        p_WP_out[r] = (
            work[k, _W_P + r]
            + work[k, _W_R + 3 * r] * p_BP[0]
            + work[k, _W_R + 3 * r + 1] * p_BP[1]
            + work[k, _W_R + 3 * r + 2] * p_BP[2]
        )
        for col in range(3):
            R_WF_out[r, col] = (
                work[k, _W_R + 3 * r] * R_BF[0, col]
                + work[k, _W_R + 3 * r + 1] * R_BF[1, col]
                + work[k, _W_R + 3 * r + 2] * R_BF[2, col]
            )


@njit
def _floating_mass_block(work, i, vi, M_out):
    """M[vi:vi + 6, vi:vi + 6] = Sᵀ I^c S of floating base i (I^c: its composite inertia).

    Column a: F = I^c S_a (S_a = [e_a; p × e_a] for ω, [0; e_a] for v_WBo, p = work[i, _W_P:],
    0 in the shifted tree), then Sᵀ F; the lower triangle is mirrored (exactly symmetric).
    """
    x0, x1, x2 = work[i, _W_P], work[i, _W_P + 1], work[i, _W_P + 2]
    for a in range(6):
        for k in range(6):
            work[i, _W_X + k] = 0.0
        work[i, _W_X + a] = 1.0
        if a < 3:
            _cross_into(
                x0, x1, x2, work[i, _W_X], work[i, _W_X + 1], work[i, _W_X + 2], work[i], _W_X + 3
            )
        _inertia_times(work[i], _W_IC, work[i, _W_X : _W_X + 6], work[i], _W_TMP)
        _floating_transpose_into(work[i], _W_TMP, x0, x1, x2, work[i], _W_Y)
        for c in range(a, 6):
            M_out[vi + c, vi + a] = work[i, _W_Y + c]
            M_out[vi + a, vi + c] = work[i, _W_Y + c]


@njit
def forest_dynamics_kernel(
    nodes_i,
    nodes_f,
    gravity_W,
    work,
    q,
    v,
    point_bodies,
    points_B,
    R_BF,
    M_out,
    h_out,
    J_out,
    Jdot_v_out,
    X_WP_out,
):
    """M, h, point Jacobians, J̇v and poses of the forest in one call (writes the ``*_out``).

    CRBA for M and RNEA (q̈ = 0, gravity as base acceleration) for h = C(q, v) v − τ_g(q)
    (+ D v when the forest was built with ``include_damping``), Featherstone (2008) ch. 5/6; see
    the module docstring. Only the forest DoFs' entries are written: rows/columns of the free
    DoFs of M and h are left untouched, Jacobian columns of free DoFs are set to 0. No input
    checks (hot path): shapes must be as below, ``q``/``v`` finite.

    Args:
        nodes_i: int node table (n × 4), :attr:`KinematicForest.nodes_i`.
        nodes_f: float node table (n × NODE_FLOAT_SIZE), :attr:`KinematicForest.nodes_f`.
        gravity_W: g_W (3) [m/s²].
        work: scratch (n × WORK_SIZE), overwritten.
        q: the plant's positions (nq) [rad, m] (free bodies' entries ignored; a floating
            base's quaternion must be nonzero — :func:`free_body_pose_kernel` checks it).
        v: the plant's velocities (nv) [rad/s, m/s].
        point_bodies: forest node of each point (int64, b).
        points_B: p_NP of each point in its node frame (b × 3) [m].
        R_BF: R_NF, the orientation of each point's frame F in the node frame (b × 3 × 3).
        M_out: mass matrix (nv × nv) [kg·m², kg·m, kg].
        h_out: bias C v − τ_g (nv) [N·m, N].
        J_out: translational Jacobians J_WP (3b × nv), rows 3k..3k+2 for point k [m/rad, 1].
        Jdot_v_out: J̇_WP v (3b) [m/s²], the acceleration of each point when v̇ = 0.
        X_WP_out: [R_WF | p_WP] of each point (b × 3 × 4) [1, m].
    """
    n = nodes_i.shape[0]
    nv = M_out.shape[0]
    _forward_kinematics(nodes_i, nodes_f, q, v, work)
    work[0, _W_A + 3] = -gravity_W[0]  # base acceleration −g (Featherstone sec. 5.3)
    work[0, _W_A + 4] = -gravity_W[1]
    work[0, _W_A + 5] = -gravity_W[2]
    # Forward pass of the RNEA: A_i = A_p + V_i ×ₘ S_i q̇_i, f_i = I_i A_i + V_i ×* I_i V_i.
    for i in range(1, n):
        p = nodes_i[i, PARENT]
        vi = nodes_i[i, V_INDEX]
        w0, w1, w2 = work[i, _W_V], work[i, _W_V + 1], work[i, _W_V + 2]
        u0, u1, u2 = work[i, _W_V + 3], work[i, _W_V + 4], work[i, _W_V + 5]
        for k in range(6):
            work[i, _W_A + k] = work[p, _W_A + k]
        if nodes_i[i, JOINT_TYPE] >= FLOATING:
            # Ṡ v = [0; v_WBo × ω] (S depends on p_WBo, ṗ_WBo = v_WBo); V ×ₘ S v = V ×ₘ V = 0.
            # Check: the base origin's bias acceleration a_Wo + ω̇ × p + ω × v_WBo is 0.
            _cross_into(v[vi + 3], v[vi + 4], v[vi + 5], w0, w1, w2, work[i], _W_A + 3)
        else:
            qd = v[vi]
            s0, s1, s2 = work[i, _W_S] * qd, work[i, _W_S + 1] * qd, work[i, _W_S + 2] * qd
            t0, t1, t2 = work[i, _W_S + 3] * qd, work[i, _W_S + 4] * qd, work[i, _W_S + 5] * qd
            _cross_into(w0, w1, w2, s0, s1, s2, work[i], _W_A)
            _cross_into(w0, w1, w2, t0, t1, t2, work[i], _W_A + 3)
            _cross_into(u0, u1, u2, s0, s1, s2, work[i], _W_A + 3)
        # Spatial inertia about Wo in W: c_W = p_WNo + R_WN c_N, Ī = R I_cm Rᵀ + m(|c|²1 − ccᵀ).
        m = nodes_f[i, _MASS]
        base = _W_IC
        work[i, base] = m
        for r in range(3):
            work[i, base + 1 + r] = m * (
                work[i, _W_P + r]
                + work[i, _W_R + 3 * r] * nodes_f[i, _COM]
                + work[i, _W_R + 3 * r + 1] * nodes_f[i, _COM + 1]
                + work[i, _W_R + 3 * r + 2] * nodes_f[i, _COM + 2]
            )
        c0, c1, c2 = work[i, base + 1], work[i, base + 2], work[i, base + 3]  # m c
        cc = (c0 * c0 + c1 * c1 + c2 * c2) / m if m > 0.0 else 0.0  # m |c|²
        for r in range(3):
            # RI[r, :] = (R_WN I_cm)[r, :]
            ri0 = (
                work[i, _W_R + 3 * r] * nodes_f[i, _I_CM]
                + work[i, _W_R + 3 * r + 1] * nodes_f[i, _I_CM + 3]
                + work[i, _W_R + 3 * r + 2] * nodes_f[i, _I_CM + 6]
            )
            ri1 = (
                work[i, _W_R + 3 * r] * nodes_f[i, _I_CM + 1]
                + work[i, _W_R + 3 * r + 1] * nodes_f[i, _I_CM + 4]
                + work[i, _W_R + 3 * r + 2] * nodes_f[i, _I_CM + 7]
            )
            ri2 = (
                work[i, _W_R + 3 * r] * nodes_f[i, _I_CM + 2]
                + work[i, _W_R + 3 * r + 1] * nodes_f[i, _I_CM + 5]
                + work[i, _W_R + 3 * r + 2] * nodes_f[i, _I_CM + 8]
            )
            for col in range(3):
                value = (
                    ri0 * work[i, _W_R + 3 * col]
                    + ri1 * work[i, _W_R + 3 * col + 1]
                    + ri2 * work[i, _W_R + 3 * col + 2]
                )
                if m > 0.0:
                    value -= work[i, base + 1 + r] * work[i, base + 1 + col] / m
                if r == col:
                    value += cc
                work[i, base + 4 + 3 * r + col] = value
        # f_i = I A_i + V_i ×* (I V_i), [ω; u] ×* [n; f] = [ω × n + u × f; ω × f]
        _inertia_times(work[i], base, work[i, _W_A : _W_A + 6], work[i], _W_F)
        _inertia_times(work[i], base, work[i, _W_V : _W_V + 6], work[i], _W_TMP)
        n0, n1, n2 = work[i, _W_TMP], work[i, _W_TMP + 1], work[i, _W_TMP + 2]
        f0, f1, f2 = work[i, _W_TMP + 3], work[i, _W_TMP + 4], work[i, _W_TMP + 5]
        _cross_into(w0, w1, w2, n0, n1, n2, work[i], _W_F)
        _cross_into(u0, u1, u2, f0, f1, f2, work[i], _W_F)
        _cross_into(w0, w1, w2, f0, f1, f2, work[i], _W_F + 3)
    # Backward pass: τ_i = S_iᵀ f_i, f_p += f_i; composite inertias I^c_p += I^c_i (CRBA).
    for i in range(n - 1, 0, -1):
        p = nodes_i[i, PARENT]
        vi = nodes_i[i, V_INDEX]
        if nodes_i[i, JOINT_TYPE] >= FLOATING:
            x0, x1, x2 = work[i, _W_P], work[i, _W_P + 1], work[i, _W_P + 2]
            _floating_transpose_into(work[i], _W_F, x0, x1, x2, h_out, vi)
            for k in range(3):
                h_out[vi + k] += nodes_f[i, _DAMPING] * v[vi + k]
                h_out[vi + 3 + k] += nodes_f[i, _DAMPING_T] * v[vi + 3 + k]
        else:
            h_out[vi] = _dot6(work[i], _W_S, work[i], _W_F) + nodes_f[i, _DAMPING] * v[vi]
        if p > 0:
            for k in range(6):
                work[p, _W_F + k] += work[i, _W_F + k]
            for k in range(13):
                work[p, _W_IC + k] += work[i, _W_IC + k]
    # CRBA: M_ii = S_iᵀ I^c_i S_i, M_ij = M_ji = S_jᵀ I^c_i S_i for every ancestor j of i.
    for i in range(1, n):
        vi = nodes_i[i, V_INDEX]
        for j in range(1, n):
            M_out[vi, nodes_i[j, V_INDEX]] = 0.0
    has_floating = False
    for j in range(1, n):  # a floating base's other five rows and columns
        if nodes_i[j, JOINT_TYPE] < FLOATING:
            continue
        has_floating = True
        vj = nodes_i[j, V_INDEX]
        for i in range(1, n):
            vi = nodes_i[i, V_INDEX]
            for a in range(_num_dofs(nodes_i, i)):
                for c in range(1, 6):
                    M_out[vj + c, vi + a] = 0.0
                    M_out[vi + a, vj + c] = 0.0
    for i in range(1, n):
        vi = nodes_i[i, V_INDEX]
        if nodes_i[i, JOINT_TYPE] >= FLOATING:
            _floating_mass_block(work, i, vi, M_out)
            continue  # a floating base's parent is the world: no ancestors
        F = work[i, _W_TMP : _W_TMP + 6]
        _inertia_times(work[i], _W_IC, work[i, _W_S : _W_S + 6], F, 0)
        M_out[vi, vi] = _dot6(work[i], _W_S, F, 0) + nodes_f[i, _REFLECTED]
        j = nodes_i[i, PARENT]
        while j > 0:
            vj = nodes_i[j, V_INDEX]
            if nodes_i[j, JOINT_TYPE] >= FLOATING:  # the 6 × 1 block S_jᵀ F
                x0, x1, x2 = work[j, _W_P], work[j, _W_P + 1], work[j, _W_P + 2]
                _floating_transpose_into(F, 0, x0, x1, x2, work[i], _W_Y)
                for c in range(6):
                    M_out[vi, vj + c] = work[i, _W_Y + c]
                    M_out[vj + c, vi] = work[i, _W_Y + c]
            else:
                value = _dot6(work[j], _W_S, F, 0)
                M_out[vi, vj] = value
                M_out[vj, vi] = value
            j = nodes_i[j, PARENT]
    # Points: X_WP, J_WP (columns of the ancestors' DoFs), J̇v = a_WP with v̇ = 0.
    for b in range(point_bodies.shape[0]):
        k = point_bodies[b]
        _point_pose(work, k, points_B[b], R_BF[b], X_WP_out[b, :, 3], X_WP_out[b, :, :3])
        for r in range(3):
            for col in range(nv):
                J_out[3 * b + r, col] = 0.0
        x0, x1, x2 = X_WP_out[b, 0, 3], X_WP_out[b, 1, 3], X_WP_out[b, 2, 3]
        j = k
        while j > 0:
            vj = nodes_i[j, V_INDEX]
            if nodes_i[j, JOINT_TYPE] >= FLOATING:
                # v_WP = v_WBo + ω × r with r = p_WP − p_WBo: columns [−[r]ₓ | 1].
                r0 = x0 - work[j, _W_P]
                r1 = x1 - work[j, _W_P + 1]
                r2 = x2 - work[j, _W_P + 2]
                J_out[3 * b, vj + 1] = r2
                J_out[3 * b, vj + 2] = -r1
                J_out[3 * b + 1, vj] = -r2
                J_out[3 * b + 1, vj + 2] = r0
                J_out[3 * b + 2, vj] = r1
                J_out[3 * b + 2, vj + 1] = -r0
                J_out[3 * b, vj + 3] = 1.0
                J_out[3 * b + 1, vj + 4] = 1.0
                J_out[3 * b + 2, vj + 5] = 1.0
            else:
                a0, a1, a2 = work[j, _W_S], work[j, _W_S + 1], work[j, _W_S + 2]
                J_out[3 * b, vj] = work[j, _W_S + 3] + a1 * x2 - a2 * x1
                J_out[3 * b + 1, vj] = work[j, _W_S + 4] + a2 * x0 - a0 * x2
                J_out[3 * b + 2, vj] = work[j, _W_S + 5] + a0 * x1 - a1 * x0
            j = nodes_i[j, PARENT]
        # a_WP = a_Wo + ω̇ × p + ω × v_WP with the bias acceleration A − [0; −g] of the body.
        w0, w1, w2 = work[k, _W_V], work[k, _W_V + 1], work[k, _W_V + 2]
        vp0 = work[k, _W_V + 3] + w1 * x2 - w2 * x1
        vp1 = work[k, _W_V + 4] + w2 * x0 - w0 * x2
        vp2 = work[k, _W_V + 5] + w0 * x1 - w1 * x0
        e0, e1, e2 = work[k, _W_A], work[k, _W_A + 1], work[k, _W_A + 2]
        Jdot_v_out[3 * b] = (
            work[k, _W_A + 3] + gravity_W[0] + e1 * x2 - e2 * x1 + w1 * vp2 - w2 * vp1
        )
        Jdot_v_out[3 * b + 1] = (
            work[k, _W_A + 4] + gravity_W[1] + e2 * x0 - e0 * x2 + w2 * vp0 - w0 * vp2
        )
        Jdot_v_out[3 * b + 2] = (
            work[k, _W_A + 5] + gravity_W[2] + e0 * x1 - e1 * x0 + w0 * vp1 - w1 * vp0
        )
        if has_floating:
            _add_tree_shift(nodes_i, work, k, X_WP_out[b, :, 3], 0)


@njit
def forest_points_kernel(
    nodes_i,
    nodes_f,
    gravity_W,
    work,
    q,
    v,
    point_bodies,
    points_B,
    R_BF,
    p_WP_out,
    v_WP_out,
    R_WF_out,
):
    """Positions, velocities and orientations of points fixed on forest bodies (writes ``*_out``).

    Forward kinematics and velocities only (Featherstone 2008, ch. 4/5), for the object-state
    estimator; arguments as :func:`forest_dynamics_kernel` (``gravity_W`` unused, for the same
    ``*forest.arrays`` call). Outputs: ``p_WP_out`` (b × 3) [m], ``v_WP_out`` (b × 3) [m/s]
    (v_WP = J_WP v, free DoFs excluded), ``R_WF_out`` (b × 3 × 3).
    """
    _forward_kinematics(nodes_i, nodes_f, q, v, work)
    has_floating = False
    for i in range(1, nodes_i.shape[0]):
        has_floating = has_floating or nodes_i[i, JOINT_TYPE] >= FLOATING
    for b in range(point_bodies.shape[0]):
        k = point_bodies[b]
        _point_pose(work, k, points_B[b], R_BF[b], p_WP_out[b], R_WF_out[b])
        x0, x1, x2 = p_WP_out[b, 0], p_WP_out[b, 1], p_WP_out[b, 2]
        w0, w1, w2 = work[k, _W_V], work[k, _W_V + 1], work[k, _W_V + 2]
        v_WP_out[b, 0] = work[k, _W_V + 3] + w1 * x2 - w2 * x1
        v_WP_out[b, 1] = work[k, _W_V + 4] + w2 * x0 - w0 * x2
        v_WP_out[b, 2] = work[k, _W_V + 5] + w0 * x1 - w1 * x0
        if has_floating:
            _add_tree_shift(nodes_i, work, k, p_WP_out[b], 0)


@njit
def free_body_pose_kernel(q, q_start, X_out):
    """[R_WB | p_WB] (3 × 4) of a quaternion free body from its q (w, x, y, z, p) (numba).

    For Drake's ``quaternion_floating`` joint between the world frame and the body frame (a
    free body or a :data:`FLOATING` base, the same R_WB as the dynamics kernel): the
    quaternion normalized, as Drake's rotation matrix of a non-unit quaternion. Returns 1 (X_out
    not written) for a (numerically) zero or non-finite quaternion, else 0.
    """
    w, x, y, z = q[q_start], q[q_start + 1], q[q_start + 2], q[q_start + 3]
    norm2 = w * w + x * x + y * y + z * z
    if not (norm2 > 1e-18 and norm2 < 1e300):
        return 1
    R = _quaternion_rotation(w, x, y, z)
    for i in range(3):
        for j in range(3):
            X_out[i, j] = R[3 * i + j]
        X_out[i, 3] = q[q_start + 4 + i]
    return 0
