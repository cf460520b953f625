"""Contact conventions, the contact error and the grasp kernels (thesis sec. 2.3 and ch. 5).

One job: the conventions every contact module follows, :class:`ContactError`, and the grasp
matrix (eqs. 2.33–2.35, 5.11) with the end-effector and constraint Jacobians (eqs. 2.36, 2.37,
5.12, sec. 5.5.1) and their rates. The other numerical kernels of contact situations live
beside it in the package :mod:`primo.systems.controllers.pidc`:

- the orthogonal contact nullspace N_c with M_c and Ṅ_c (eqs. 2.42–2.47):
  :mod:`primo.systems.controllers.pidc.contact_nullspace`;
- the underactuated PIDC projection (eq. 5.7 with S of eq. 5.15):
  :mod:`primo.systems.controllers.pidc.pidc_projection`, its fused numba kernels
  :mod:`primo.systems.controllers.pidc.projection_kernels`;
- contact sets on a RobotModel: :mod:`primo.systems.controllers.pidc.contact_set`;
- the heuristic contact forces and friction-cone margins (secs. 5.4.1, 5.5.1):
  :mod:`primo.systems.controllers.pidc.contact_forces`;
- object-related terms (M_o, h_o, J_o, impedance, estimation):
  :mod:`primo.systems.controllers.pidc.object_dynamics`.

Conventions (used by every contact module of this package and by
:mod:`primo.systems.controllers.pidc.object_dynamics`):

- **Twist and wrench order: the thesis's**, twist ``[v; ω]`` and wrench ``[f; m]`` (the order in
  which eq. 2.33 is written: G_i maps a contact wrench [f_i; m_i] to the object wrench
  [f_o; m_o] = [R_i f_i; S(r_i) R_i f_i + R_i m_i]). Drake's spatial Jacobians and spatial
  velocities use ``[ω; v]``; :func:`drake_to_thesis_rows` / :func:`thesis_to_drake_rows` swap
  the two 3-row blocks (the same permutation converts Drake's quaternion-floating-joint
  velocities [ω_WB; v_WB] to the thesis's virtual object joints ẋ_o = [v_o; ω_o]).
- **Contact wrench sign: eq. 2.9**, τ = M q̈ + h + J_cᵀ F_c — F_c is the wrench the robot exerts
  *on* the environment / object at the contact. A finger squeezing an object pushes toward it, a
  foot pushing down has f_z < 0.
- **Frames**: contact quantities are expressed in world-aligned contact frames (R_i = I in
  eq. 2.33) unless a caller passes rotations to :func:`partial_grasp_matrix`. The nullspace N_c
  does not depend on this choice (J_ee's rows and G's columns rotate together).
- **Generalized coordinates**: Drake's velocity order of the plant, unchanged. For ``lwr_hand``
  it is v = [q̇_arm0 (7), …, q̇_arm3 (7), ω_WO (3), v_WO (3)] — the thesis's eq. 5.10 order
  (arms first, the six virtual object joints last), except that the object block is Drake's
  [ω; v]. For ``anymal`` it is v = [ω_WB, v_WB (floating base, 6), legs (12)]: the passive
  joints come first. S (eq. 5.15) is never formed as a matrix: it is the boolean mask
  ``actuated`` over the velocity coordinates (:func:`actuated_mask`, from the plant's actuation
  matrix B), S = diag(actuated); for ``lwr_hand`` actuated = [True×28, False×6] which is exactly
  eq. 5.15, for ``anymal`` [False×6, True×12].
- **Constraint Jacobian**: *relative* (eq. 2.36, J_c = (I − G⁺G) J_ee, with the virtual object
  contact I₆ of eqs. 5.11–5.12 when the object has virtual joints) or *absolute* (J_c = J_ee,
  sec. 5.5.1, the quadruped's stacked foot Jacobians). Point contacts (feet, fingertips holding
  no moment) contribute 3 rows (positions only), full contacts 6 rows [v; ω].

Scalar-generic: every kernel takes float arrays (LAPACK fast path) or numpy object arrays of
AutoDiffXd (Householder loops; pivots and ranks decided on the float values, so both paths take
the same branch).

Errors: :class:`ContactError` (a :class:`~primo.systems.core.errors.PrimoError` and ``ValueError``)
for inconsistent contact input: wrong shapes, non-finite matrices, an empty contact set where
one is required, an unobservable object, a singular object-space inertia. Unknown frame names
raise :class:`~primo.systems.core.errors.UnknownNameError`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.systems.core.errors import PrimoError
from primo.systems.numerics import linalg

RANK_RTOL = 1e-9  # |R_jj| / |R_00| below this: a structurally zero direction of J_cᵀ
COUPLING_ATOL = 1e-9  # pivot of B = UᵀQ₁ (entries are cosines, scale 1) below this: rank drop
GRAVITY_W = np.array([0.0, 0.0, -9.81])  # [m/s²] thesis eq. 5.9


class ContactError(PrimoError, ValueError):
    """Inconsistent contact input (shape, non-finite value, empty set, unobservable object)."""


# ---------------------------------------------------------------------------------------------
# Conventions: row order, skew matrix
# ---------------------------------------------------------------------------------------------


def drake_to_thesis_rows(A: np.ndarray) -> np.ndarray:
    """Reorders Drake's spatial rows [ω; v] (or [α; a], [m; f]) to the thesis's [v; ω]."""
    A = np.asarray(A)
    return np.concatenate([A[3:6], A[0:3]], axis=0)


def thesis_to_drake_rows(A: np.ndarray) -> np.ndarray:
    """Reorders the thesis's [v; ω] (or [f; m]) rows to Drake's [ω; v] (the inverse swap)."""
    return drake_to_thesis_rows(A)  # the swap is an involution


def skew(r: np.ndarray) -> np.ndarray:
    """S(r) (3 × 3) with S(r) x = r × x (thesis eq. 2.34)."""
    r = np.asarray(r)
    zero = r[0] * 0.0
    return np.array([[zero, -r[2], r[1]], [r[2], zero, -r[0]], [-r[1], r[0], zero]])


# ---------------------------------------------------------------------------------------------
# Grasp matrix and Jacobians
# ---------------------------------------------------------------------------------------------


def partial_grasp_matrix(r_OC_W: np.ndarray, R_WC: np.ndarray | None = None, *, point=False):
    """Partial grasp matrix G_i of one contact (thesis eq. 2.33).

    G_i = [[R_i, 0], [S(r_i) R_i, R_i]] maps the contact wrench [f_i; m_i] (in contact frame
    C_i) to the wrench [f; m] it exerts about the object CoM, in world. For a point contact
    (``point=True``) only the force columns are kept: G_i = [[R_i], [S(r_i) R_i]] (6 × 3).

    Args:
        r_OC_W: r_i, from the object CoM to the contact point, in world [m] (the virtual stick).
        R_WC: rotation of the contact frame in world; ``None`` for world-aligned (R_i = I).
        point: point contact (3 columns) instead of a full 6-D contact.
    """
    r = np.asarray(r_OC_W)
    if r.shape != (3,):
        raise ContactError(f"partial_grasp_matrix: r must have shape (3,), got {r.shape}")
    R = np.eye(3) if R_WC is None else np.asarray(R_WC)
    SR = skew(r) @ R
    if point:
        return np.concatenate([R, SR], axis=0)
    zero = R * 0.0
    return np.block([[R, zero], [SR, R]])


def grasp_matrix(partials: Sequence[np.ndarray], *, virtual_object: bool = False) -> np.ndarray:
    """G = [G_1, …, G_B] (eq. 2.35), with the virtual object contact I₆ appended (eq. 5.11)."""
    blocks = list(partials)
    if virtual_object:
        blocks.append(np.eye(6))
    if not blocks:
        raise ContactError("grasp_matrix: no contacts (and no virtual object contact)")
    for i, block in enumerate(blocks):
        if np.shape(block)[0] != 6:
            raise ContactError(f"grasp_matrix: block {i} has {np.shape(block)[0]} rows, not 6")
    return np.concatenate(blocks, axis=1)


def end_effector_jacobian(jacobians: Sequence[np.ndarray]) -> np.ndarray:
    """J_ee, the stacked contact Jacobians over all generalized velocities (eqs. 2.37, 5.12).

    Each entry is the full-width (n × D) Jacobian of one contact in thesis row order. Because
    arm i's fingertip depends only on arm i's joints, the stack *is* the block-diagonal matrix
    of eq. 2.37; with the object frame's Jacobian appended (rows [v_o; ω_o], the identity on
    the virtual joints up to Drake's [ω; v] order) it is eq. 5.12. For a floating base the
    blocks share the base columns, which the stack also handles.
    """
    blocks = list(jacobians)
    if not blocks:
        raise ContactError("end_effector_jacobian: no contact Jacobians")
    widths = {np.shape(b)[1] for b in blocks}
    if len(widths) != 1:
        raise ContactError(f"end_effector_jacobian: Jacobians of different widths {widths}")
    return np.concatenate(blocks, axis=0)


def relative_constraint_jacobian(G: np.ndarray, J_ee: np.ndarray) -> np.ndarray:
    """J_c = (I − Gᵀ(GGᵀ)⁻¹G) J_ee (thesis eq. 2.36), the relative (internal) constraint.

    Rank deficient by construction (rank ≤ rows − 6); :class:`ContactNullspace` handles that.

    Raises:
        ContactError: shapes do not match or G does not have full row rank 6.
    """
    G, J_ee = np.asarray(G), np.asarray(J_ee)
    if G.shape[0] != 6 or G.shape[1] != J_ee.shape[0]:
        raise ContactError(f"relative_constraint_jacobian: G {G.shape} and J_ee {J_ee.shape}")
    GT_pinv = _full_column_rank_pinv(G.T, "G")  # (Gᵀ)⁺ = (GGᵀ)⁻¹G
    return J_ee - G.T @ (GT_pinv @ J_ee)


def grasp_nullspace_projector(G: np.ndarray) -> np.ndarray:
    """I − Gᵀ(GGᵀ)⁻¹G (sec. 2.3.1), onto the internal wrenches (G F_c = 0)."""
    G = np.asarray(G)
    return np.eye(G.shape[1]) - G.T @ _full_column_rank_pinv(G.T, "G")


def _full_column_rank_pinv(A: np.ndarray, name: str) -> np.ndarray:
    """A⁺ = R⁻¹Qᵀ for A = QR with full column rank (raises ContactError otherwise)."""
    try:
        return linalg.full_column_rank_pinv(A, RANK_RTOL)
    except linalg.LinAlgError as error:
        raise ContactError(f"{name} {error}") from None


def grasp_matrix_rate(r_dot_OC_W: Sequence[np.ndarray], points: Sequence[bool], virtual: bool):
    """Ġ for world-aligned contact frames: Ġ_i = [[0, 0], [S(ṙ_i), 0]] (time derivative of 2.33).

    Args:
        r_dot_OC_W: ṙ_i = ṗ_C − ṗ_O per contact [m/s].
        points: per contact, True for a point contact (3 columns).
        virtual: append the (constant) virtual object contact, a 6 × 6 zero block.
    """
    blocks = []
    for r_dot, point in zip(r_dot_OC_W, points):
        S = skew(np.asarray(r_dot))
        zero = S * 0.0
        blocks.append(
            np.concatenate([zero, S], axis=0) if point else np.block([[zero, zero], [S, zero]])
        )
    if virtual:
        blocks.append(np.zeros((6, 6)))
    return np.concatenate(blocks, axis=1)


def relative_constraint_bias(G, G_dot, J_ee, Jdot_ee_v, v) -> np.ndarray:
    """J̇_c v for the relative constraint J_c = P J_ee, P = I − G⁺G (d/dt of eq. 2.36 · v).

    Uses Ṗ = −[P Ġᵀ A⁺ + A⁺ᵀ Ġ P] with A⁺ = (Gᵀ)⁺ = (GGᵀ)⁻¹G (derivative of an orthogonal
    projector of constant rank).
    """
    A_pinv = _full_column_rank_pinv(np.asarray(G).T, "G")
    x = J_ee @ v
    Px = x - G.T @ (A_pinv @ x)

    def P(y):
        return y - G.T @ (A_pinv @ y)

    P_dot_x = -(P(G_dot.T @ (A_pinv @ x)) + A_pinv.T @ (G_dot @ Px))
    return P_dot_x + P(Jdot_ee_v)


# ---------------------------------------------------------------------------------------------
# Contact nullspace, constrained inertia, Ṅ_c
# ---------------------------------------------------------------------------------------------
