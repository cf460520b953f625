"""A numba "kinematic forest": M, h, point Jacobians and poses of revolute/prismatic trees.

One compiled call computes what a controller tick of a fixed-base (or free-object, or
floating-base) robot asks Drake for in ~15 separate calls: the joint-space mass matrix M(q),
the bias h(q, v) = C(q, v) v − τ_g(q) (thesis eq. 2.9), and for a set of points P fixed on
the bodies the translational Jacobians J_P (world frame, w.r.t. v), the bias accelerations
J̇_P v and the poses X_WP. The arrays are extracted once from a float ``MultibodyPlant``
(:meth:`KinematicForest.from_plant`); at run time the kernels do not call Drake.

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

The forest (what :meth:`KinematicForest.from_plant` accepts):

- joints of type ``revolute`` and ``prismatic`` (one DoF each, Drake's q and v: the angle
  [rad] / the translation [m] along the joint axis, q̇ = v) form trees rooted at the world;
- ``weld`` joints are composed away: a body welded to a moving body becomes part of that
  body's **node** (its spatial inertia is merged into the node's, its frame is a fixed offset
  in the node frame); a body welded (directly or through other welds) to the world is static
  and belongs to node 0, the world;
- free bodies (``quaternion_floating`` / ``rpy_floating`` joint to the world) with no other
  body attached: their six velocities are the caller's "free DoFs"
  (:attr:`KinematicForest.free_velocity_starts`): the kernels leave their rows/columns of M and
  h untouched and write zero Jacobian columns for them;
- a **floating base** (ANYmal's torso): a ``quaternion_floating`` or ``rpy_floating`` joint
  from the world frame to the body frame B of a body with bodies attached is a 6-DoF node
  (:data:`FLOATING` / :data:`RPY_FLOATING`, node frame N = B) with Drake's coordinates:
  q = [qw, qx, qy, qz, x, y, z] (R_WB of the quaternion normalized, as Drake's rotation of a
  non-unit quaternion) or [roll, pitch, yaw, x, y, z] (R_WB = Rz(yaw) Ry(pitch) Rx(roll)),
  p_WBo = (x, y, z), and v = [ω_WB; v_WBo], both in W (q̇ ≠ v; the kernels only use v). In
  the absolute coordinates below its 6 × 6 motion subspace is S = [[1, 0], [[p_WBo]ₓ, 1]]
  (v_Wo = v_WBo + p_WBo × ω) with Ṡ v = [0; v_WBo × ω]; its CRBA block is Sᵀ I^c S, the
  block coupling it with a DoF i below it (subspace S_i) is Sᵀ I^c_i S_i, its generalized force
  Sᵀ f = [n_Bo; f] (the moment about Bo). The base's tree is evaluated as if Bo were at Wo
  (M, h, J and J̇v do not depend on the base position; the tree's point positions are shifted
  back by p_WBo), so the rounding errors of the absolute coordinates (∝ m |p|²) do not grow
  with the distance from Wo. Its angular / translational joint damping (one coefficient
  each) is treated as the 1-DoF joints' damping. A floating joint with another
  parent frame (an offset frame on the world) or child frame than the body frame is refused;
- actuators' reflected rotor inertia ρ·g² (``JointActuator.calc_reflected_inertia``) is added
  exactly to M's diagonal, as Drake's ``CalcMassMatrix`` does;
- joint damping D: Drake's ``CalcBiasTerm`` (and therefore h of
  :mod:`primo.systems.dynamics.model_terms`)
  does not contain the damping force −D v, so a plant with damping ≠ 0 on a forest joint is
  refused unless ``include_damping=True`` is passed, which adds it exactly: h = C v − τ_g + D v
  (= Drake's ``CalcInverseDynamics`` at v̇ = 0 with the forces of
  ``CalcForceElementsContribution``: gravity and −D v; tested);
- the only force element allowed is the ``UniformGravityFieldElement``, enabled for every model
  instance; gravity g_W is ``plant.gravity_field().gravity_vector()`` [m/s²].

Anything else — a floating joint not between the world frame and a body frame,
ball/universal/planar/screw joints, reversed moving joints, kinematic loops, other force
elements — raises :class:`UnsupportedForestError` naming the joint, body or element.
Parameters (body inertias, frame offsets, damping, rotor inertias) are read from the context
passed to ``from_plant`` (by default the plant's default context) at extraction time; a later
change of a context parameter needs a new forest.

Node frames. A floating base's node frame is its body frame B. Each 1-DoF node has a frame
N: the joint's child frame M, rotated (fixed) so that its z axis is the joint axis, X_PN(q) =
X_PF' · Rz(q) (revolute) or X_PF' · [I | z q] (prismatic), where P is the parent node's frame
and F' Drake's parent-side joint frame F with the same rotation. N is **not** a Drake frame:
points and frames are converted with :meth:`KinematicForest.point` /
:meth:`KinematicForest.rotation` (or :meth:`KinematicForest.points`), which give p_NP [m] and
R_NF of a Drake frame F (the kernels call the node frame B: their arguments ``points_B`` =
p_BP and ``R_BF``; their ``X_WP_out`` is [R_WF | p_WP], the pose of F shifted to P, as
``frame.CalcPoseInWorld``).

Array layout (explicit arguments of the kernels; ``forest.arrays`` is the tuple of the first
four): ``nodes_i`` (n × 4 int64, columns :data:`PARENT`, :data:`JOINT_TYPE`, :data:`Q_INDEX`,
:data:`V_INDEX`; node 0 is the world, parents precede children; a floating base's Q_INDEX /
V_INDEX are its first position / velocity, its parent is 0), ``nodes_f`` (n ×
:data:`NODE_FLOAT_SIZE` float64: R_PF' row-major, p_PF' [m] (identity / zero, unused, for a
floating base), mass [kg], p_NNcm [m], central inertia I_Ncm_N [kg·m²] row-major, reflected
inertia, damping (a floating base's angular one), a floating base's translational damping),
``gravity_W`` (3) [m/s²] and a scratch array ``work`` (n × :data:`WORK_SIZE`). One ``work``
array must not be used by two threads at once (:meth:`KinematicForest.workspace` makes
another).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.contact import njit
from primo.systems.core.errors import ModelError

# ---------------------------------------------------------------------------------------------
# Array layout
# ---------------------------------------------------------------------------------------------
# Columns of nodes_i (int64).
PARENT = 0  # parent node (−1 for node 0, the world)
JOINT_TYPE = 1  # WORLD, REVOLUTE, PRISMATIC, FLOATING or RPY_FLOATING
Q_INDEX = 2  # index of the joint's (first) position in the plant's q (−1: none)
V_INDEX = 3  # index of the joint's (first) velocity in the plant's v (−1: none)
NODE_INT_SIZE = 4

WORLD = 0
REVOLUTE = 1
PRISMATIC = 2
FLOATING = 3  # 6-DoF base, Drake's quaternion_floating: q = [qw qx qy qz x y z], v = [ω_W; v_WBo]
RPY_FLOATING = 4  # 6-DoF base, Drake's rpy_floating: q = [roll pitch yaw x y z], v as FLOATING

# Columns of nodes_f (float64).
_R_PF = 0  # 9: R_PF', row-major (F': the joint's parent-side frame with z = joint axis)
_P_PF = 9  # 3: p_PoFo_P [m]
_MASS = 12  # node mass [kg] (the joint's child body and everything welded to it)
_COM = 13  # 3: p_NoNcm_N [m]
_I_CM = 16  # 9: I_Ncm_N, the central rotational inertia [kg·m²], row-major
_REFLECTED = 25  # reflected rotor inertia ρ·g² [kg·m²] (revolute) or [kg] (prismatic)
_DAMPING = 26  # viscous joint damping [N·m·s/rad] / [N·s/m] (0 unless include_damping);
#                a floating base's angular damping [N·m·s] (on ω)
_DAMPING_T = 27  # a floating base's translational damping [N·s/m] (on v_WBo)
NODE_FLOAT_SIZE = 28

# Columns of the scratch array (per node).
_W_R = 0  # 9: R_WN row-major
_W_P = 9  # 3: p_WNo [m] (in a floating base's tree: p_WNo − p_WBo, see _W_SHIFT)
_W_S = 12  # 6: motion subspace S = [ω; v_Wo] per unit joint rate, about Wo, in W (1-DoF)
_W_V = 18  # 6: spatial velocity V_WN = [ω_WN [rad/s]; v_Wo [m/s]]
_W_A = 24  # 6: spatial acceleration with q̈ = 0, base acceleration [0; −g_W]
_W_F = 30  # 6: RNEA force [n_Wo [N·m]; f [N]], then the subtree's
_W_IC = 36  # 13: (composite) spatial inertia about Wo in W: m, m·p_WoNcm, I_Wo (row-major)
_W_RF = 49  # 9: R_WF' row-major (temporary)
_W_TMP = 58  # 6: temporary spatial vector (I V in the RNEA, I^c S in the CRBA)
_W_X = 64  # 6: temporary motion vector (a column of a floating base's S in the CRBA)
_W_Y = 70  # 6: temporary (Sᵀ I^c S_a of a floating base in the CRBA)
_W_SHIFT = 76  # 3: a floating base's p_WBo [m] (its tree is computed with Bo at Wo)
WORK_SIZE = 79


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


# ---------------------------------------------------------------------------------------------
# Extraction from a MultibodyPlant
# ---------------------------------------------------------------------------------------------
class UnsupportedForestError(ModelError):
    """A plant (or a body/frame asked for) is outside what :class:`KinematicForest` models.

    Attributes:
        element: the name of the offending joint, body, frame or force element.
        reason: why it is not supported.
    """

    def __init__(self, element: str, reason: str):
        self.element = element
        self.reason = reason
        super().__init__(f"kinematic forest: {element}: {reason}")


FREE_JOINT_TYPES = ("quaternion_floating", "rpy_floating")
MOVING_JOINT_TYPES = {"revolute": REVOLUTE, "prismatic": PRISMATIC}
FLOATING_JOINT_TYPES = {"quaternion_floating": FLOATING, "rpy_floating": RPY_FLOATING}


@dataclass(frozen=True)
class ForestPoints:
    """Kernel arguments describing points fixed on forest bodies.

    Attributes:
        bodies: forest node of each point (int64, b).
        p_BP: p_NP, the point in its node frame (b × 3) [m] (the kernels' ``points_B``).
        R_BF: R_NF, the orientation of the point's Drake frame in the node frame (b × 3 × 3).
    """

    bodies: np.ndarray
    p_BP: np.ndarray
    R_BF: np.ndarray


@dataclass(frozen=True)
class ForestDynamics:
    """Outputs of :meth:`KinematicForest.dynamics` (see :func:`forest_dynamics_kernel`).

    Free-DoF rows/columns of M and h are 0 here (the kernel leaves them to the caller).
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    X_WP: np.ndarray


def _joint_name(joint) -> str:
    return f"joint {joint.name()!r} ({joint.type_name()})"


def _body_name(body) -> str:
    return f"body {body.name()!r}"


def _joint_damping(joint, context, include_damping: bool) -> np.ndarray:
    """The joint's damping vector (one entry per velocity); ≠ 0 needs ``include_damping``."""
    damping = np.asarray(joint.GetDampingVector(context), dtype=float)
    if np.any(damping != 0.0) and not include_damping:
        shown = f"{damping[0]:g}" if damping.size == 1 else str(damping.tolist())
        raise UnsupportedForestError(
            _joint_name(joint),
            f"damping {shown} ≠ 0 (Drake's bias term excludes it); pass include_damping=True "
            "to add D v to h",
        )
    return damping


def _inverse(X: np.ndarray) -> np.ndarray:
    """Inverse of a 4×4 rigid transform."""
    inverse = np.eye(4)
    inverse[:3, :3] = X[:3, :3].T
    inverse[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return inverse


class KinematicForest:
    """Revolute/prismatic trees on the world or a floating base, from a float MultibodyPlant.

    See the module docstring for what is supported, the node frames and the array layout.
    Build with :meth:`from_plant`; call the kernels as
    ``forest_dynamics_kernel(*forest.arrays, q, v, pts.bodies, pts.p_BP, pts.R_BF, M, h, J,
    Jdot_v, X_WP)`` with ``pts = forest.points(frames, offsets)``.

    Attributes:
        nq: the plant's number of positions.
        nv: the plant's number of velocities.
        free_velocity_starts: v index of each free body's six velocities (the caller's DoFs).
        free_position_starts: q index of each free body's positions.
        forest_velocities: v indices of the forest DoFs (in node order; a floating base's 6).
        floating_velocity_starts: v index of each floating base's six velocities [ω; v_WBo].
        floating_position_starts: q index of each floating base's positions (its pose:
            :func:`free_body_pose_kernel` for a quaternion base).
        nodes_i: int node table (n × NODE_INT_SIZE).
        nodes_f: float node table (n × NODE_FLOAT_SIZE).
        gravity_W: g_W (3) [m/s²].
        work: the forest's own scratch array (n × WORK_SIZE).
    """

    def __init__(
        self,
        *,
        nq: int,
        nv: int,
        nodes_i: np.ndarray,
        nodes_f: np.ndarray,
        gravity_W: np.ndarray,
        free_velocity_starts: list[int],
        free_position_starts: list[int],
        body_nodes: dict[int, int],
        X_NB: dict[int, np.ndarray],
        free_bodies: dict[int, str],
        plant,
        context,
    ):
        self.nq, self.nv = nq, nv
        self.nodes_i, self.nodes_f = nodes_i, nodes_f
        self.gravity_W = gravity_W
        self.free_velocity_starts = free_velocity_starts
        self.free_position_starts = free_position_starts
        self.forest_velocities = np.array(
            [
                nodes_i[k, V_INDEX] + d
                for k in range(1, len(nodes_i))
                for d in range(6 if nodes_i[k, JOINT_TYPE] >= FLOATING else 1)
            ],
            dtype=np.int64,
        )
        floating = [k for k in range(1, len(nodes_i)) if nodes_i[k, JOINT_TYPE] >= FLOATING]
        self.floating_velocity_starts = [int(nodes_i[k, V_INDEX]) for k in floating]
        self.floating_position_starts = [int(nodes_i[k, Q_INDEX]) for k in floating]
        self._body_nodes = body_nodes
        self._X_NB = X_NB  # body index → 4×4 pose of the Drake body frame in its node frame
        self._free_bodies = free_bodies
        self._plant, self._context = plant, context  # for frames' X_BF (context parameters)
        self.work = self.workspace()

    @property
    def num_nodes(self) -> int:
        """Number of nodes (the world node 0 included)."""
        return self.nodes_i.shape[0]

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(nodes_i, nodes_f, gravity_W, work): the kernels' first four arguments."""
        return self.nodes_i, self.nodes_f, self.gravity_W, self.work

    def workspace(self) -> np.ndarray:
        """A new scratch array for the kernels (one per thread)."""
        return np.zeros((self.num_nodes, WORK_SIZE))

    # -- extraction ---------------------------------------------------------------------------
    @staticmethod
    def from_plant(plant, context=None, *, include_damping: bool = False) -> KinematicForest:
        """Extracts the forest of a finalized float ``MultibodyPlant``.

        Args:
            plant: a finalized ``MultibodyPlant_[float]``.
            context: a context of ``plant`` whose parameters (inertias, frame offsets, damping,
                rotor inertias) are used; default: the plant's default context.
            include_damping: add the joints' viscous damping to h (h = C v − τ_g + D v);
                otherwise damping ≠ 0 on a forest joint is refused.

        Raises:
            UnsupportedForestError: naming the joint, body or force element outside the
                supported set (module docstring).
        """
        from pydrake.math import RigidTransform, RotationMatrix
        from pydrake.multibody.plant import MultibodyPlant_
        from pydrake.multibody.tree import (
            BodyIndex,
            ForceElementIndex,
            ModelInstanceIndex,
            UniformGravityFieldElement_,
        )

        if not isinstance(plant, MultibodyPlant_[float]):
            raise UnsupportedForestError(type(plant).__name__, "a float MultibodyPlant is required")
        if not plant.is_finalized():
            raise UnsupportedForestError("plant", "the plant must be finalized")
        if context is None:
            context = plant.CreateDefaultContext()
        for index in range(plant.num_force_elements()):
            element = plant.get_force_element(ForceElementIndex(index))
            if not isinstance(element, UniformGravityFieldElement_[float]):
                raise UnsupportedForestError(
                    f"force element {type(element).__name__}",
                    "only the uniform gravity field is supported",
                )
        gravity_field = plant.gravity_field()
        for index in range(plant.num_model_instances()):
            instance = ModelInstanceIndex(index)
            if not gravity_field.is_enabled(instance):
                raise UnsupportedForestError(
                    f"model instance {plant.GetModelInstanceName(instance)!r}",
                    "gravity disabled for a model instance is not supported",
                )
        gravity_W = np.array(gravity_field.gravity_vector(), dtype=float)

        world = plant.world_body().index()
        joints = [plant.get_joint(j) for j in plant.GetJointIndices()]
        incident: dict[int, list] = {}
        for joint in joints:
            for body in (joint.parent_body(), joint.child_body()):
                incident.setdefault(int(body.index()), []).append(joint)

        # Free bodies: a floating joint from the world to a body with nothing else attached
        # (the caller's DoFs); with bodies attached the joint is a FLOATING base node.
        free_bodies: dict[int, str] = {}
        free_velocity_starts: list[int] = []
        free_position_starts: list[int] = []
        floating_joints: set[int] = set()
        for joint in joints:
            if joint.type_name() not in FREE_JOINT_TYPES:
                continue
            child = joint.child_body()
            if joint.parent_body().index() != world:
                raise UnsupportedForestError(
                    _joint_name(joint), "a floating joint must connect a body to the world"
                )
            others = [j for j in incident[int(child.index())] if j.index() != joint.index()]
            if not others:
                free_bodies[int(child.index())] = child.name()
                free_velocity_starts.append(joint.velocity_start())
                free_position_starts.append(joint.position_start())
                continue
            if joint.frame_on_parent().index() != plant.world_frame().index():
                raise UnsupportedForestError(
                    _joint_name(joint),
                    f"floating base with its parent frame {joint.frame_on_parent().name()!r} "
                    "(only the world frame is supported)",
                )
            if joint.frame_on_child().index() != child.body_frame().index():
                raise UnsupportedForestError(
                    _joint_name(joint),
                    f"floating base with its child frame {joint.frame_on_child().name()!r} "
                    f"(only the body frame of {child.name()!r} is supported)",
                )
            floating_joints.add(int(joint.index()))
        for joint in joints:
            kind = joint.type_name()
            if kind not in FREE_JOINT_TYPES and kind not in MOVING_JOINT_TYPES and kind != "weld":
                raise UnsupportedForestError(
                    _joint_name(joint),
                    "unsupported joint type (supported: revolute, prismatic, weld, free bodies)",
                )

        def pose(frame) -> np.ndarray:
            return frame.CalcPoseInBodyFrame(context).GetAsMatrix4()

        # Breadth-first over the joint graph from the world: parents precede children.
        nodes_i_rows = [[-1, WORLD, -1, -1]]
        nodes_f_rows = [np.zeros(NODE_FLOAT_SIZE)]
        body_nodes = {int(world): 0}
        X_NB = {int(world): np.eye(4)}
        used_joints: set[int] = set()
        queue = [int(world)]
        while queue:
            body_index = queue.pop(0)
            for joint in incident.get(body_index, []):
                kind = joint.type_name()
                floating = int(joint.index()) in floating_joints
                if int(joint.index()) in used_joints or (kind in FREE_JOINT_TYPES and not floating):
                    continue
                used_joints.add(int(joint.index()))
                parent, child = int(joint.parent_body().index()), int(joint.child_body().index())
                outboard = child if parent == body_index else parent
                if outboard in body_nodes:
                    raise UnsupportedForestError(
                        _joint_name(joint), "closes a kinematic loop (not supported)"
                    )
                if floating:  # world → body frame (checked above): the node frame is B
                    row_f = np.zeros(NODE_FLOAT_SIZE)
                    row_f[_R_PF : _R_PF + 9] = np.eye(3).ravel()  # unused (F = W)
                    damping = _joint_damping(joint, context, include_damping)
                    if np.any(damping[:3] != damping[0]) or np.any(damping[3:] != damping[3]):
                        raise UnsupportedForestError(
                            _joint_name(joint),
                            f"damping {damping.tolist()}: only one angular and one "
                            "translational coefficient are supported",
                        )
                    row_f[_DAMPING] = damping[0]
                    row_f[_DAMPING_T] = damping[3]
                    body_nodes[outboard] = len(nodes_i_rows)
                    nodes_i_rows.append(
                        [
                            0,
                            FLOATING_JOINT_TYPES[kind],
                            joint.position_start(),
                            joint.velocity_start(),
                        ]
                    )
                    nodes_f_rows.append(row_f)
                    X_NB[outboard] = np.eye(4)
                    queue.append(outboard)
                    continue
                X_PF = pose(joint.frame_on_parent())
                X_CM = pose(joint.frame_on_child())
                if kind == "weld":
                    X_PC = X_PF @ joint.X_FM().GetAsMatrix4() @ _inverse(X_CM)
                    X_inboard_outboard = X_PC if parent == body_index else _inverse(X_PC)
                    body_nodes[outboard] = body_nodes[body_index]
                    X_NB[outboard] = X_NB[body_index] @ X_inboard_outboard
                    queue.append(outboard)
                    continue
                if parent != body_index:
                    raise UnsupportedForestError(
                        _joint_name(joint),
                        "its child body is closer to the world than its parent body "
                        "(reversed joint)",
                    )
                axis = joint.revolute_axis() if kind == "revolute" else joint.translation_axis()
                R_FFz = RotationMatrix.MakeFromOneVector(np.asarray(axis, float), 2)
                X_FFz = RigidTransform(R_FFz, np.zeros(3)).GetAsMatrix4()
                X_PnFz = X_NB[body_index] @ X_PF @ X_FFz  # parent node frame → F'
                row_f = np.zeros(NODE_FLOAT_SIZE)
                row_f[_R_PF : _R_PF + 9] = X_PnFz[:3, :3].ravel()
                row_f[_P_PF : _P_PF + 3] = X_PnFz[:3, 3]
                row_f[_DAMPING] = _joint_damping(joint, context, include_damping)[0]
                body_nodes[outboard] = len(nodes_i_rows)
                nodes_i_rows.append(
                    [
                        body_nodes[body_index],
                        MOVING_JOINT_TYPES[kind],
                        joint.position_start(),
                        joint.velocity_start(),
                    ]
                )
                nodes_f_rows.append(row_f)
                # X_NC = X_MN⁻¹ X_CM⁻¹ with X_MN = X_FF' (N is M rotated like F').
                X_NB[outboard] = _inverse(X_FFz) @ _inverse(X_CM)
                queue.append(outboard)
        for index in range(plant.num_bodies()):
            if index not in body_nodes and index not in free_bodies:
                body = plant.get_body(BodyIndex(index))
                raise UnsupportedForestError(_body_name(body), "not connected to the world")

        nodes_i = np.array(nodes_i_rows, dtype=np.int64)
        nodes_f = np.array(nodes_f_rows, dtype=float)
        # Merge the spatial inertias of each node's bodies: m, center of mass and central
        # inertia in the node frame (parallel-axis theorem).
        members: dict[int, list[tuple[float, np.ndarray, np.ndarray]]] = {}
        for index, node in body_nodes.items():
            if node == 0:
                continue
            body = plant.get_body(BodyIndex(index))
            M_BBo_B = body.CalcSpatialInertiaInBodyFrame(context)
            mass = float(M_BBo_B.get_mass())
            p_BoBcm_B = np.asarray(M_BBo_B.get_com(), float)
            I_Bo_B = M_BBo_B.CalcRotationalInertia().CopyToFullMatrix3()
            I_Bcm_B = I_Bo_B - mass * (
                p_BoBcm_B @ p_BoBcm_B * np.eye(3) - np.outer(p_BoBcm_B, p_BoBcm_B)
            )
            X = X_NB[index]
            R_NB = X[:3, :3]
            members.setdefault(node, []).append(
                (mass, X[:3, :3] @ p_BoBcm_B + X[:3, 3], R_NB @ I_Bcm_B @ R_NB.T)
            )
        for node, parts in members.items():
            mass = sum(m for m, _, _ in parts)
            com = sum(m * c for m, c, _ in parts) / mass if mass > 0 else np.zeros(3)
            I_cm = np.zeros((3, 3))
            for m, c, I_c in parts:
                d = c - com
                I_cm += I_c + m * (d @ d * np.eye(3) - np.outer(d, d))
            nodes_f[node, _MASS] = mass
            nodes_f[node, _COM : _COM + 3] = com
            nodes_f[node, _I_CM : _I_CM + 9] = I_cm.ravel()

        joint_nodes = {int(nodes_i[k, V_INDEX]): k for k in range(1, len(nodes_i))}
        for actuator_index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(actuator_index)
            reflected = float(actuator.calc_reflected_inertia(context))
            if reflected == 0.0:
                continue
            joint = actuator.joint()
            if joint.type_name() not in MOVING_JOINT_TYPES:
                raise UnsupportedForestError(
                    f"actuator {actuator.name()!r}",
                    f"reflected inertia on {_joint_name(joint)} is not supported",
                )
            nodes_f[joint_nodes[joint.velocity_start()], _REFLECTED] += reflected

        return KinematicForest(
            nq=plant.num_positions(),
            nv=plant.num_velocities(),
            nodes_i=nodes_i,
            nodes_f=nodes_f,
            gravity_W=gravity_W,
            free_velocity_starts=free_velocity_starts,
            free_position_starts=free_position_starts,
            body_nodes=body_nodes,
            X_NB=X_NB,
            free_bodies=free_bodies,
            plant=plant,
            context=context,
        )

    # -- bodies, frames and points ------------------------------------------------------------
    def body_index(self, body) -> int:
        """The forest node of a Drake ``body`` (its welded-to moving ancestor's; 0 if static).

        Raises:
            UnsupportedForestError: ``body`` is a free body (its motion is the caller's) or a
                body of another plant.
        """
        if body.GetParentPlant() is not self._plant:
            raise UnsupportedForestError(_body_name(body), "is a body of another plant")
        index = int(body.index())
        if index in self._free_bodies:
            raise UnsupportedForestError(
                _body_name(body), "is a free body; its DoFs are not part of the forest"
            )
        return self._body_nodes[index]

    def _X_NF(self, frame) -> tuple[int, np.ndarray]:
        body = frame.body()
        node = self.body_index(body)
        X_BF = frame.CalcPoseInBodyFrame(self._context).GetAsMatrix4()
        return node, self._X_NB[int(body.index())] @ X_BF

    def point(self, frame, p_FoP_F=(0.0, 0.0, 0.0)) -> tuple[int, np.ndarray]:
        """(node, p_NP [m]): the point P at ``p_FoP_F`` in the Drake ``frame`` F.

        Works for body frames, fixed offset frames and frames of welded bodies; a frame on a
        world-static body gives node 0 (P is then fixed in the world).
        """
        node, X_NF = self._X_NF(frame)
        p_NP = X_NF[:3, :3] @ np.asarray(p_FoP_F, dtype=float).reshape(3) + X_NF[:3, 3]
        return node, p_NP

    def rotation(self, frame) -> tuple[int, np.ndarray]:
        """(node, R_NF): the orientation of the Drake ``frame`` F in its node frame N."""
        node, X_NF = self._X_NF(frame)
        return node, X_NF[:3, :3].copy()

    def points(self, frames: Sequence, offsets: Sequence | None = None) -> ForestPoints:
        """The kernels' point arguments for ``frames`` and points ``offsets`` (p_FoP_F) [m].

        ``offsets`` defaults to the frames' origins.
        """
        if offsets is None:
            offsets = [(0.0, 0.0, 0.0)] * len(frames)
        if len(offsets) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(offsets)} offsets")
        b = len(frames)
        bodies = np.zeros(b, dtype=np.int64)
        p_BP = np.zeros((b, 3))
        R_BF = np.zeros((b, 3, 3))
        for k, (frame, offset) in enumerate(zip(frames, offsets)):
            bodies[k], p_BP[k] = self.point(frame, offset)
            R_BF[k] = self.rotation(frame)[1]
        return ForestPoints(bodies, p_BP, R_BF)

    # -- convenience wrappers (allocate their outputs; the hot path calls a kernel) -----------
    def _check_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        if q.shape != (self.nq,) or v.shape != (self.nv,):
            raise ValueError(
                f"kinematic forest: q must have shape ({self.nq},) and v ({self.nv},); got "
                f"{q.shape} and {v.shape}"
            )
        return q, v

    def dynamics(self, q, v, points: ForestPoints) -> ForestDynamics:
        """M, h, J, J̇v and X_WP at (q, v) by :func:`forest_dynamics_kernel`."""
        q, v = self._check_state(q, v)
        b = len(points.bodies)
        out = ForestDynamics(
            M=np.zeros((self.nv, self.nv)),
            h=np.zeros(self.nv),
            J=np.zeros((3 * b, self.nv)),
            Jdot_v=np.zeros(3 * b),
            X_WP=np.zeros((b, 3, 4)),
        )
        forest_dynamics_kernel(
            *self.arrays,
            q,
            v,
            points.bodies,
            points.p_BP,
            points.R_BF,
            out.M,
            out.h,
            out.J,
            out.Jdot_v,
            out.X_WP,
        )
        return out

    def kinematics(self, q, v, points: ForestPoints) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_WP (b × 3) [m], v_WP (b × 3) [m/s], R_WF (b × 3 × 3)) by forest_points_kernel."""
        q, v = self._check_state(q, v)
        b = len(points.bodies)
        p_WP, v_WP, R_WF = np.zeros((b, 3)), np.zeros((b, 3)), np.zeros((b, 3, 3))
        forest_points_kernel(
            *self.arrays, q, v, points.bodies, points.p_BP, points.R_BF, p_WP, v_WP, R_WF
        )
        return p_WP, v_WP, R_WF
