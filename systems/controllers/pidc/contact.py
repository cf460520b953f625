"""Contact and grasp kernels and the PIDC projection (thesis sec. 2.3 and ch. 5).

One place for the numerical kernels of contact situations: the grasp matrix (eqs. 2.33–2.35,
5.11), the end-effector and constraint Jacobians (eqs. 2.36, 2.37, 5.12, sec. 5.5.1), the
orthogonal contact nullspace N_c with M_c and Ṅ_c (eqs. 2.42–2.47), the underactuated PIDC
projection (eq. 5.7 with S of eq. 5.15), the heuristic contact forces and friction-cone margins
(secs. 5.4.1, 5.5.1). Object-related terms (M_o, h_o, J_o, impedance, estimation) live in
:mod:`primo.systems.controllers.pidc.object_dynamics`.

Conventions (used by every function here and in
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

The PIDC projection from QR bases (eq. 5.7). Let J_cᵀ Π = [Q₁ Q₂] [R; 0] be a column-pivoted
QR with rank r, so I − N_c = Q₁Q₁ᵀ and N_c = Q₂Q₂ᵀ; let U select the passive coordinates
(I − S = UUᵀ) and B = UᵀQ₁ (n_u × r, singular values = cosines between the passive and the
wrench subspaces). Then ((I − S)(I − N_c))⁺ = (U B Q₁ᵀ)⁺ = Q₁ B⁺ Uᵀ, so the contact term of
eq. 5.7 is Q₁(I − B⁺B)Q₁ᵀ τ_c. The motion term (N_c S)⁺ N_c τ_u = (Q₂ᵀS)⁺ Q₂ᵀ τ_u is the
minimum-norm least-squares solution of Q₂ᵀ S τ = Q₂ᵀ τ_u; writing τ = Q₂a + Q₁w with Uᵀτ = 0
gives a = Q₂ᵀ(τ_u − UYYᵀUᵀN_cτ_u), w = −B⁺Uᵀ Q₂a, where Y spans null(Bᵀ) (the passive
directions that lie in the motion space: N_c U Y = U Y). Together, with n = N_cτ_u and its
passive part replaced by its projection onto range(B),

    y = n + Q₁Q₁ᵀτ_c,    τ = y − Q₁ B⁺ (Uᵀ y).

Only Q₁ (D × r) and a pivoted QR of the small B are needed; no D × D pseudoinverse is formed
and the rank decisions are explicit: r from |R_jj| of J_cᵀ relative to |R_00|, rank(B) from
B's pivots against an absolute tolerance (B's scale is 1 by construction). A generic SVD
``pinv`` cannot take these decisions: N_c S has structurally zero singular values (of order
1e-16 after rounding) whenever rank(B) < n_u, which numpy's default cutoff keeps. When B has
full row rank, (N_c S)⁺N_c τ_u = [I − Q₁B⁺Uᵀ]N_cτ_u and eq. 5.7 equals eq. 5.6.

Scalar-generic: every kernel takes float arrays (LAPACK fast path) or numpy object arrays of
AutoDiffXd (Householder loops; pivots and ranks decided on the float values, so both paths take
the same branch).

Errors: :class:`ContactError` (a :class:`~primo.systems.core.errors.PrimoError` and ``ValueError``)
for
inconsistent contact input: wrong shapes, non-finite matrices, an empty contact set where one
is required, an unobservable object, a singular object-space inertia. Unknown frame names
raise :class:`~primo.systems.core.errors.UnknownNameError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from scipy.linalg import blas, lapack

from primo.systems.core.errors import PrimoError, UnknownNameError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics.linalg import qr as generic_qr
from primo.systems.numerics.linalg import solve_triangular

RANK_RTOL = 1e-9  # |R_jj| / |R_00| below this: a structurally zero direction of J_cᵀ
COUPLING_ATOL = 1e-9  # pivot of B = UᵀQ₁ (entries are cosines, scale 1) below this: rank drop
# A Cholesky pivot d_j ≤ this · max_i K_ii: K singular to within roundoff, e.g. a task
# direction the contacts fix (Λ_c⁻¹ = J W_c Jᵀ loses rank).
CHOLESKY_PIVOT_RTOL = 1e-12
GRAVITY_W = np.array([0.0, 0.0, -9.81])  # [m/s²] thesis eq. 5.9
_dgeqrf, _dorgqr, _dtrtrs, _dpotrf, _dpotrs = (
    lapack.dgeqrf,
    lapack.dorgqr,
    lapack.dtrtrs,
    lapack.dpotrf,
    lapack.dpotrs,
)
_dtrmv = blas.dtrmv


class ContactError(PrimoError, ValueError):
    """Inconsistent contact input (shape, non-finite value, empty set, unobservable object)."""


def uniform_scalars(A: np.ndarray) -> np.ndarray:
    """An object array whose entries are all AutoDiffXd (floats promoted), else A unchanged.

    Object arrays often mix floats (np.eye, zeros) with AutoDiffXd entries;
    :func:`primo.systems.core.scalar.values_of` and :func:`primo.systems.numerics.linalg.qr` look at
    the first entry's
    type only, so the generic paths promote the floats first.
    """
    A = np.asarray(A)
    if A.dtype != object or A.size == 0:
        return A
    flat = A.ravel()
    if all(isinstance(a, AutoDiffXd) for a in flat):
        return A
    if not any(isinstance(a, AutoDiffXd) for a in flat):
        return A.astype(float)
    out = np.empty(A.shape, dtype=object)
    out.ravel()[:] = [a if isinstance(a, AutoDiffXd) else AutoDiffXd(float(a)) for a in flat]
    return out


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
    Q, R = generic_qr(uniform_scalars(A))
    d = np.abs(np.diag(values_of(R)))
    if d.size and d.min() <= RANK_RTOL * max(d.max(), 1e-300):
        raise ContactError(f"{name} does not have full rank {A.shape[1]} (|R_jj| = {d})")
    return solve_triangular(R, Q.T, lower=False)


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
# Rank-revealing QR (a generic helper; could move next to the ch. 4 projectors)
# ---------------------------------------------------------------------------------------------


def _tri_solve(R: np.ndarray, B: np.ndarray, *, trans: bool = False) -> np.ndarray:
    """Solves op(R) X = B for upper-triangular R (only R's upper triangle is read)."""
    if is_float_array(R) and is_float_array(B):
        X, info = lapack.dtrtrs(R, B, lower=0, trans=1 if trans else 0)
        if info != 0:
            raise ContactError(f"triangular solve failed (LAPACK info {info}): singular R")
        return X
    R = np.triu(np.asarray(R))
    return solve_triangular(R, B, lower=False, trans=trans)


def _orthonormal_qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reduced QR (unpivoted) of a full-column-rank A; float path via LAPACK, R packed upper."""
    A = uniform_scalars(A)
    if is_float_array(A):
        qr_, tau, _, _ = lapack.dgeqrf(A)
        k = min(A.shape)
        Q, _, _ = lapack.dorgqr(qr_[:, :k], tau[:k])
        return Q, qr_[:k, :]
    return generic_qr(A)


class RangeBasis:
    """A Π = Q R with Q (m × rank) an orthonormal basis of range(A), R (rank × n), Π = perm.

    ``A[:, perm] ≈ Q @ R`` (the trailing rows of a pivoted QR dropped at ``rank``).

    Attributes:
        Q: orthonormal basis of range(A) (m × rank).
        R_packed: rank × n; its upper triangle is R (the float path leaves LAPACK's
            reflectors below the diagonal; use :attr:`R` for a clean copy).
        perm: column permutation Π as indices.
        rank: numerical rank.
        shape: (m, n) of A.
    """

    def __init__(self, Q, R_packed, perm, rank, shape):
        self.Q, self.R_packed, self.perm, self.rank, self.shape = Q, R_packed, perm, rank, shape

    @property
    def R(self) -> np.ndarray:
        """The upper-trapezoidal R (rank × n)."""
        return np.triu(self.R_packed)

    def pinv_apply(self, Z: np.ndarray) -> np.ndarray:
        """A⁺ Z via the full-rank factorization A = Q (R Πᵀ): A⁺ = Π R⁺ Qᵀ."""
        n = self.shape[1]
        Z = np.asarray(Z)
        QtZ = self.Q.T @ Z
        if self.rank == n:  # R square upper triangular: R⁺ = R⁻¹
            X = _tri_solve(self.R_packed, QtZ)
        else:  # R full row rank: R⁺ = Qg Rg⁻ᵀ with Rᵀ = Qg Rg
            Qg, Rg = _orthonormal_qr(self.R.T)
            X = Qg @ _tri_solve(Rg, QtZ, trans=True)
        out = np.zeros((n,) + Z.shape[1:], dtype=X.dtype)
        out[self.perm] = X
        return out


def range_basis(
    A: np.ndarray, *, rtol: float | None = RANK_RTOL, atol: float = 0.0, try_unpivoted=True
) -> RangeBasis:
    """Householder QR of A truncated at its numerical rank (column pivoting when needed).

    The rank is the number of pivots with |R_jj| > max(rtol·|R_00|, atol) (|R_jj| of a pivoted
    QR is the norm of the chosen remaining column, non-increasing). With ``try_unpivoted`` a
    tall A (m ≥ n) is first factorized without pivoting; if every |R_jj| passes the same test
    against max |R_jj| the columns are independent and that factorization is used (perm = id,
    rank = n), otherwise the pivoted QR decides the rank. Float arrays use LAPACK (dgeqrf,
    dgeqp3, dorgqr); object arrays (AutoDiffXd) the same algorithms in loops, pivots and tests
    on the values, so both paths take the same branch. A generic helper; it could move to a
    shared module (e.g. ``primo.systems.numerics.linalg``).
    """
    A = uniform_scalars(A)
    m, n = A.shape
    rtol = 0.0 if rtol is None else rtol
    floats = is_float_array(A)
    if m == 0 or n == 0:
        dtype = float if floats else object
        return RangeBasis(np.zeros((m, 0), dtype), np.zeros((0, n), dtype), np.arange(n), 0, (m, n))
    if try_unpivoted and m >= n:
        if floats:
            qr_, tau, _, _ = lapack.dgeqrf(A)
            d = np.abs(qr_.diagonal())
        else:
            Q, R = generic_qr(A)
            d = np.abs(np.diag(values_of(R)))
        if d.min() > max(rtol * d.max(), atol):
            if floats:
                Q, _, _ = lapack.dorgqr(qr_, tau)
                R = qr_[:n, :]
            return RangeBasis(Q, R, np.arange(n), n, (m, n))
    if floats:
        qr_, jpvt, tau, _, _ = lapack.dgeqp3(A)
        d = np.abs(qr_.diagonal())
        threshold = max(rtol * d[0], atol)
        failing = np.flatnonzero(d <= threshold)
        rank = int(failing[0]) if failing.size else d.size
        if rank == 0:
            Q = np.zeros((m, 0))
        else:
            Q, _, _ = lapack.dorgqr(qr_[:, :rank], tau[:rank])
        return RangeBasis(Q, qr_[:rank, :], jpvt - 1, rank, (m, n))
    return _householder_pivoted(A, rtol, atol)


def _householder_pivoted(A: np.ndarray, rtol: float, atol: float) -> RangeBasis:
    m, n = A.shape
    R = np.array(A, dtype=object)
    perm = np.arange(n)
    reflectors = []
    threshold = None
    for j in range(min(m, n)):
        norms = np.sum(values_of(R[j:, j:]) ** 2, axis=0)
        p = j + int(np.argmax(norms))
        norm_p = float(np.sqrt(norms[p - j]))
        if threshold is None:
            threshold = max(rtol * norm_p, atol)
        if norm_p <= threshold:
            break
        if p != j:
            R[:, [j, p]] = R[:, [p, j]]
            perm[[j, p]] = perm[[p, j]]
        x = R[j:, j]
        sign = 1.0 if values_of(x[:1])[0] >= 0 else -1.0
        v = np.array(x, dtype=object)
        v[0] = v[0] + sign * np.sqrt(np.dot(x, x))
        beta = 2.0 / np.dot(v, v)
        R[j:, j:] = R[j:, j:] - np.outer(v, beta * (v @ R[j:, j:]))
        reflectors.append((j, v, beta))
    rank = len(reflectors)
    zero = A.flat[0] * 0.0
    Q = np.empty((m, rank), dtype=object)
    Q.fill(zero)
    for i in range(rank):
        Q[i, i] = zero + 1.0
    for j, v, beta in reversed(reflectors):
        Q[j:, :] = Q[j:, :] - np.outer(v, beta * (v @ Q[j:, :]))
    R_top = R[:rank, :]
    for i in range(rank):  # exact zeros below the diagonal (they hold rounding residue)
        R_top[i, :i] = zero
    return RangeBasis(Q, R_top, perm, rank, (m, n))


# ---------------------------------------------------------------------------------------------
# Contact nullspace, constrained inertia, Ṅ_c
# ---------------------------------------------------------------------------------------------


def _check_finite(name: str, A: np.ndarray) -> None:
    if is_float_array(A):
        if np.isfinite(np.sum(A)):  # one reduction; a NaN/inf anywhere makes the sum non-finite
            return
        values = A
    else:
        values = values_of(A)
    if values is not None and not np.all(np.isfinite(values)):
        raise ContactError(
            f"{name} has non-finite entries at {np.argwhere(~np.isfinite(values)).tolist()[:6]}"
        )


class ContactNullspace:
    """The orthogonal contact nullspace of J_c from a pivoted QR of J_cᵀ (eqs. 2.42–2.47).

    I − N_c = Q₁Q₁ᵀ (the constrained / wrench space), N_c = I − Q₁Q₁ᵀ (the motion space).
    An empty J_c (0 rows, no contact) gives N_c = I.

    Args:
        J_c: constraint Jacobian (m × D), any rank (eq. 2.36 is rank deficient).
        rtol: relative rank tolerance on the pivots of J_cᵀ.

    Raises:
        ContactError: J_c is not a 2-D array or has non-finite entries.
    """

    def __init__(self, J_c: np.ndarray, *, rtol: float = RANK_RTOL):
        J_c = uniform_scalars(J_c)
        if J_c.ndim != 2:
            raise ContactError(f"ContactNullspace: J_c must be 2-D, got shape {J_c.shape}")
        _check_finite("J_c", J_c)
        self.J_c = J_c
        self.D = J_c.shape[1]
        self.basis = range_basis(J_c.T, rtol=rtol)
        self.Q1 = self.basis.Q  # D × r, orthonormal basis of range(J_cᵀ)
        self.rank = self.basis.rank

    def apply(self, x: np.ndarray) -> np.ndarray:
        """N_c x = x − Q₁(Q₁ᵀx) without forming N_c."""
        return x - self.Q1 @ (self.Q1.T @ x)

    def matrix(self) -> np.ndarray:
        """N_c = I − Q₁Q₁ᵀ (D × D, symmetric, idempotent)."""
        return np.eye(self.D) - self.Q1 @ self.Q1.T

    def constrained_inertia(self, M: np.ndarray) -> np.ndarray:
        """M_c = N_c M + I − N_c (eq. 2.46), invertible when no motion direction is mass-less."""
        N = self.matrix()
        return N @ M + np.eye(self.D) - N

    def solve_constrained_inertia(self, M: np.ndarray, y: np.ndarray) -> np.ndarray:
        """M_c⁻¹ y via the reduced inertia Q₂ᵀMQ₂ (no D × D solve).

        M_c x = y splits into (I − N_c)x = (I − N_c)y and N_c M x = N_c y; with
        x = Q₁Q₁ᵀy + z, z ∈ range(N_c): z = W (y − M Q₁Q₁ᵀy), W = M_c⁻¹N_c (see
        :meth:`weighted_inverse`).
        """
        x1 = self.Q1 @ (self.Q1.T @ y)
        return x1 + self.weighted_inverse(M) @ (y - M @ x1)

    def weighted_inverse(self, M: np.ndarray) -> np.ndarray:
        """W_c = M_c⁻¹N_c = N_c(N_c M N_c + I − N_c)⁻¹N_c (symmetric PSD; eqs. 2.47, 5.17).

        Computed as Q₂(Q₂ᵀMQ₂)⁻¹Q₂ᵀ = (N_cMN_c + I − N_c)⁻¹ − (I − N_c) without a basis Q₂:
        N_c M N_c + I − N_c is SPD when M is positive on the motion space (true for a grasped
        mass-less object, thesis footnote 4).

        Raises:
            ContactError: M is singular on the motion space (e.g. a mass-less free object).
        """
        from primo.systems.numerics.linalg import LinAlgError, inv_spd

        N = self.matrix()
        K = N @ M @ N + (np.eye(self.D) - N)
        K = 0.5 * (K + K.T)
        try:
            K_inv = inv_spd(K)
        except LinAlgError as error:
            raise ContactError(
                "the inertia is singular on the contact-consistent motion space "
                f"(mass-less object not held?): {error}"
            ) from None
        return K_inv - (np.eye(self.D) - N)

    def constraint_pinv_transpose(self) -> np.ndarray:
        """X = (J_cᵀ)⁺ (m × D), from the pivoted QR (full-rank factorization)."""
        return self.basis.pinv_apply(np.eye(self.D))

    def derivative(self, J_c_dot: np.ndarray) -> np.ndarray:
        """Ṅ_c = −[N_c J̇_cᵀ X + Xᵀ J̇_c N_c], X = (J_cᵀ)⁺ (constant rank; used in eq. 2.43)."""
        X = self.constraint_pinv_transpose()
        N = self.matrix()
        T1 = N @ (J_c_dot.T @ X)
        return -(T1 + T1.T)

    def derivative_times_velocity(self, Jdot_c_v: np.ndarray) -> np.ndarray:
        """Ṅ_c q̇ on the constraint (J_c q̇ = 0): −Xᵀ(J̇_c q̇) (the term N_cJ̇_cᵀXq̇ vanishes).

        X q̇ = R⁺Q₁ᵀq̇ = 0 when q̇ ∈ null(J_c), so only J̇_c q̇ (Drake's bias term) is needed.
        Off the constraint use :meth:`derivative` with the full J̇_c.
        """
        X = self.constraint_pinv_transpose()
        return -(X.T @ Jdot_c_v)


class FullRankConstraintBasis:
    """Float kernel of a full-row-rank J_c (m × D): J_cᵀ = Q₁R, Q = [Q₁ Q₂] orthogonal.

    The fast path of the PIDC tick (eqs. 2.42–2.48): I − N_c = Q₁Q₁ᵀ, N_c = Q₂Q₂ᵀ, and in the
    rotated coordinates x̃ = Qᵀx (x̃₁ = Q₁ᵀx, x̃₂ = Q₂ᵀx) with M̃ = QᵀMQ and the reduced inertia
    K = M̃₂₂ = Q₂ᵀMQ₂ = LLᵀ on the motion space:

    - M_c⁻¹y = Q₁ỹ₁ + Q₂K⁻¹(ỹ₂ − M̃₂₁ỹ₁) (eq. 2.46;
      :meth:`ContactNullspace.solve_constrained_inertia`),
    - W_c = M_c⁻¹N_c = Q₂K⁻¹Q₂ᵀ (eq. 2.47; :meth:`ContactNullspace.weighted_inverse`),
    - Ṅ_c q̇ = −Q₁R⁻ᵀJ̇_c q̇ on the constraint, (J_cᵀ)⁺ = R⁻¹Q₁ᵀ.

    No D × D inverse is formed: one QR of J_cᵀ, one Cholesky of K ((D − m) × (D − m)). The same
    results as :class:`ContactNullspace` (tested). Construct, check ``full_rank`` (False: the
    rows are dependent, use :class:`ContactNullspace`), then :meth:`set_inertia`.

    Raises:
        ContactError: non-finite J_c; :meth:`set_inertia`: M singular on the motion space.
    """

    def __init__(self, J_c: np.ndarray):
        m, D = J_c.shape
        qr_, tau, _, _ = _dgeqrf(J_c.T)
        d = np.abs(qr_.diagonal())
        d_max = d.max() if m else 0.0
        if not math.isfinite(d_max):
            raise ContactError("J_c has non-finite entries")
        self.m, self.D = m, D
        self.full_rank = bool(m and m <= D and d.min() > RANK_RTOL * d_max)
        if not self.full_rank:
            return
        full = np.zeros((D, D), order="F")
        full[:, :m] = qr_
        self.Q, _, _ = _dorgqr(full, tau, overwrite_a=1)
        self.Q1 = self.Q[:, :m]
        self.R = qr_[:m]  # upper triangle = R (LAPACK reflectors below the diagonal)
        self.rank = m
        self.basis = self  # ContactNullspace.basis.pinv_apply compatibility
        self.Mt = self.L = None

    def set_inertia(self, M: np.ndarray) -> None:
        """M̃ = QᵀMQ and the Cholesky factor L of K = Q₂ᵀMQ₂ (lower triangle read)."""
        m = self.m
        self.Mt = self.Q.T @ M @ self.Q
        L, info = _dpotrf(self.Mt[m:, m:], lower=1, clean=0)
        if info != 0:
            raise ContactError(
                "the inertia is singular on the contact-consistent motion space "
                "(mass-less object not held?)"
            )
        self.L = L

    def solve_reduced(self, y2: np.ndarray) -> np.ndarray:
        """K⁻¹y₂ (the motion-space block of M_c⁻¹)."""
        return _dpotrs(self.L, y2, lower=1)[0]

    def solve_R(self, b: np.ndarray, *, trans: bool = False) -> np.ndarray:
        """R⁻¹b (``trans``: R⁻ᵀb)."""
        return _dtrtrs(self.R, b, lower=0, trans=1 if trans else 0)[0]

    def R_times(self, x: np.ndarray) -> np.ndarray:
        """R x (= Q₁ᵀJ_cᵀx)."""
        return _dtrmv(self.R, x, lower=0)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """N_c x."""
        return x - self.Q1 @ (self.Q1.T @ x)

    def pinv_apply(self, z: np.ndarray) -> np.ndarray:
        """(J_cᵀ)⁺ z = R⁻¹Q₁ᵀz."""
        return self.solve_R(self.Q1.T @ z)

    def derivative_times_velocity(self, Jdot_c_v: np.ndarray) -> np.ndarray:
        """Ṅ_c q̇ = −Q₁R⁻ᵀ J̇_c q̇ on the constraint (as ContactNullspace's)."""
        return -(self.Q1 @ self.solve_R(Jdot_c_v, trans=True))

    def weighted_inverse(self, M: np.ndarray) -> np.ndarray:
        """W_c = M_c⁻¹N_c = Q₂K⁻¹Q₂ᵀ (D × D; for tests and the generic motion laws)."""
        self.set_inertia(M)
        Q2 = self.Q[:, self.m :]
        Y = _dtrtrs(self.L, Q2.T, lower=1)[0]
        return Y.T @ Y


# ---------------------------------------------------------------------------------------------
# PIDC projection (eq. 5.7)
# ---------------------------------------------------------------------------------------------


def actuated_mask(plant) -> np.ndarray:
    """S of eq. 5.15 as a boolean mask over the plant's velocities (rows of B that are nonzero)."""
    B = plant.MakeActuationMatrix()
    return np.any(B != 0.0, axis=1)


class PidcProjection:
    """The underactuated PIDC projection of eq. 5.7 (eq. 2.49 when everything is actuated).

    τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c, computed from Q₁ as in the
    module docstring: y = n + Q₁Q₁ᵀτ_c, τ = y − Q₁B⁺(Uᵀy), n = N_cτ_u with its passive part
    projected onto range(B), B = UᵀQ₁. B⁺ comes from a pivoted QR of Bᵀ (r × n_u):
    Bᵀ Π = Q_t R_t, so B = Π R_tᵀ Q_tᵀ and B⁺ = Q_t (R_tᵀ)⁺ Πᵀ (= Q_t R_t⁻ᵀ Πᵀ when exact).

    Args:
        nullspace: the contact nullspace of J_c (or J_c itself).
        actuated: S as a boolean mask (D), see :func:`actuated_mask`.
        coupling_atol: absolute pivot tolerance for the rank of B.

    Attributes:
        coupling_rank: rank of B; ``exact`` is True when it equals the number of passive
            joints (underactuation resolved exactly by the contacts; eq. 5.7 = eq. 5.6).
            Otherwise (fewer constraints than passive DOFs, thesis sec. 5.3.2 case 2) τ is the
            least-squares solution of eq. 5.7 and N_c τ ≠ N_c τ_u along the free passive
            directions.
    """

    def __init__(self, nullspace, actuated: np.ndarray, *, coupling_atol: float = COUPLING_ATOL):
        if not isinstance(nullspace, ContactNullspace):
            nullspace = ContactNullspace(nullspace)
        actuated = np.asarray(actuated, dtype=bool)
        if actuated.shape != (nullspace.D,):
            raise ContactError(
                f"PidcProjection: actuated mask has shape {actuated.shape}, need ({nullspace.D},)"
            )
        self.nullspace = nullspace
        self.actuated = actuated
        self.passive = np.flatnonzero(~actuated)
        self.B = nullspace.Q1[self.passive, :]  # n_u × r
        self._Bt = range_basis(self.B.T, rtol=None, atol=coupling_atol)
        self.coupling_rank = self._Bt.rank
        self.exact = self.coupling_rank == self.passive.size
        self._Qg = self._Rg = self._Qb = None
        if not self.exact and self.coupling_rank > 0:
            self._Qg, self._Rg = _orthonormal_qr(self._Bt.R.T)  # R_tᵀ = Q_g R_g
            self._Qb = np.zeros_like(self._Qg)
            self._Qb[self._Bt.perm] = self._Qg  # orthonormal basis of range(B)

    def _B_pinv(self, z: np.ndarray) -> np.ndarray:
        bt = self._Bt
        if bt.rank == 0:
            return self.B[0] * 0.0  # B⁺ = 0 (m zeros of B's scalar type)
        zp = z[bt.perm]
        if self.exact:
            return bt.Q @ _tri_solve(bt.R_packed[:, : bt.rank], zp, trans=True)
        return bt.Q @ _tri_solve(self._Rg, self._Qg.T @ zp)

    def torque(self, tau_u: np.ndarray, tau_c: np.ndarray) -> np.ndarray:
        """τ of eq. 5.7 for motion torques τ_u and contact torques τ_c (both size D)."""
        Q1, u = self.nullspace.Q1, self.passive
        n = tau_u - Q1 @ (Q1.T @ tau_u)
        y = n + Q1 @ (Q1.T @ tau_c)
        if u.size == 0:
            return y
        if not self.exact:  # keep only the passive part of n that the contacts can balance
            n_u = n[u]
            kept = self._Qb @ (self._Qb.T @ n_u) if self._Qb is not None else n_u * 0.0
            y = np.array(y)
            y[u] = y[u] - n_u + kept
        return y - Q1 @ self._B_pinv(y[u])

    def motion_operator(self) -> np.ndarray:
        """(N_c S)⁺ N_c as a D × D matrix (columns: the motion term for unit τ_u)."""
        eye = np.eye(self.nullspace.D)
        zero = np.zeros(self.nullspace.D)
        return np.column_stack([self.torque(e, zero) for e in eye])

    def contact_operator(self) -> np.ndarray:
        """[I − ((I − S)(I − N_c))⁺](I − N_c) as a D × D matrix."""
        eye = np.eye(self.nullspace.D)
        zero = np.zeros(self.nullspace.D)
        return np.column_stack([self.torque(zero, e) for e in eye])


_PASSIVE_CACHE: dict[object, np.ndarray | slice] = {}  # mask bytes / (b"array", bytes)


def passive_array(actuated: np.ndarray) -> np.ndarray:
    """Indices of the passive coordinates as an int64 array (memoized; numba kernels)."""
    mask = np.asarray(actuated, dtype=bool)
    key = (b"array", mask.tobytes())
    index = _PASSIVE_CACHE.get(key)
    if index is None:
        index = _PASSIVE_CACHE[key] = np.flatnonzero(~mask).astype(np.int64)
    return index


def passive_index(actuated: np.ndarray) -> np.ndarray | slice:
    """Indices of the passive coordinates (I − S) of a mask, as a slice when contiguous.

    Memoized on the mask's bytes (the mask of a controller never changes); a slice makes the
    per-tick row selections views instead of fancy-index copies.
    """
    key = actuated.tobytes()
    index = _PASSIVE_CACHE.get(key)
    if index is None:
        passive = np.flatnonzero(~np.asarray(actuated, dtype=bool))
        index = passive
        if passive.size and np.array_equal(passive, np.arange(passive[0], passive[-1] + 1)):
            index = slice(int(passive[0]), int(passive[-1]) + 1)
        _PASSIVE_CACHE[key] = index
    return index


def pidc_torque_from_basis(Q1, passive, coefficient, tau_u):
    """τ = τ_u − Q₁(c + B⁺ y_u) of eq. 5.7 from an explicit basis Q₁ (float; module docstring).

    The fused float kernel shared by :func:`pidc_torque` and the controller
    (:class:`FullRankConstraintBasis`): with ``coefficient`` c = Q₁ᵀ(τ_u − τ_c), the passive
    part y_u = Uᵀ(N_cτ_u + (I − N_c)τ_c) = Uᵀτ_u − B c is mapped by B⁺ (B = UᵀQ₁, one QR of
    Bᵀ = Q_t R_t: B⁺ = Q_t R_t⁻ᵀ). Returns (τ, c + B⁺y_u), or ``None`` when rank(B) < n_u (the
    least-squares branch of :class:`PidcProjection`; the caller falls back to it).

    Args:
        Q1: orthonormal basis of range(J_cᵀ) (D × r), float.
        passive: passive coordinates (:func:`passive_index`; empty: fully actuated).
        coefficient: Q₁ᵀ(τ_u − τ_c) (r).
        tau_u: the motion torque (D).
    """
    r = Q1.shape[1]
    B = Q1[passive]  # n_u × r
    n_u = B.shape[0]
    if n_u:
        if r < n_u:
            return None
        y_u = tau_u[passive] - B @ coefficient
        qb, taub, _, _ = _dgeqrf(B.T)  # Bᵀ = Q_t R_t (r × n_u)
        if np.abs(qb.diagonal()).min() <= COUPLING_ATOL:  # rank(B) < n_u
            return None
        z, _ = _dtrtrs(qb[:n_u], y_u, lower=0, trans=1)  # R_t⁻ᵀ y_u (pivots > atol)
        Q_t, _, _ = _dorgqr(qb, taub)
        coefficient = coefficient + Q_t @ z
    return tau_u - Q1 @ coefficient, coefficient


def pidc_torque(J_c: np.ndarray, actuated: np.ndarray, tau_u: np.ndarray, tau_c: np.ndarray):
    """τ of eq. 5.7 in one call: the per-tick kernel.

    Float inputs with an exactly resolved underactuation take a fused path: independent rows
    (such as :attr:`ContactKinematics.J_c_rows` or an absolute constraint) the numba
    :func:`pidc_torque_kernel` (unpivoted Householder QR of J_cᵀ, Q₁, the small QR of Bᵀ);
    dependent rows (eq. 2.36's J_c) one column-pivoted LAPACK QR truncated at the rank, the
    basis Q₁ of its first r reflectors, and :func:`pidc_torque_from_basis`. The other cases
    (rank(B) < n_u, AutoDiffXd) go through :class:`PidcProjection`; all give the same τ
    (tested).

    Raises:
        ContactError: non-finite J_c (any path) or non-finite τ_u, τ_c (fused path), or shapes
            that do not match.
    """
    J_c, tau_u, tau_c = np.asarray(J_c), np.asarray(tau_u), np.asarray(tau_c)
    if J_c.dtype == object or tau_u.dtype == object or tau_c.dtype == object:
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    m, D = J_c.shape
    if m == 0 or np.shape(actuated) != (D,):
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    if HAVE_NUMBA and m <= D and tau_u.shape == (D,) and tau_c.shape == (D,):
        out = np.empty(D)
        status = pidc_torque_kernel(
            np.ascontiguousarray(J_c, dtype=float),
            passive_array(actuated),
            np.ascontiguousarray(tau_u, dtype=float),
            np.ascontiguousarray(tau_c, dtype=float),
            out,
        )
        if status == FUSED_OK:
            return out
        if status == FUSED_NONFINITE:
            if not math.isfinite(J_c.sum()):
                raise ContactError("pidc_torque: J_c has non-finite entries")
            raise ContactError("pidc_torque: non-finite τ_u or τ_c")
        if status == FUSED_COUPLING:
            return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    qr_ = None
    if m <= D:  # try without pivoting: independent rows need no rank decision
        qr_, tau, _, _ = _dgeqrf(J_c.T)
        d = np.abs(qr_.diagonal())
        d_max = d.max()
        if not math.isfinite(d_max):
            raise ContactError("pidc_torque: J_c has non-finite entries")
        if d.min() <= RANK_RTOL * d_max:
            qr_ = None
    if qr_ is None:  # dependent rows (e.g. eq. 2.36): pivoted QR, rank as in range_basis
        qr_, _, tau, _, _ = lapack.dgeqp3(J_c.T)
        d = np.abs(qr_.diagonal())
        if not np.all(np.isfinite(d)):
            raise ContactError("pidc_torque: J_c has non-finite entries")
        failing = np.flatnonzero(d <= RANK_RTOL * d[0])
        m = int(failing[0]) if failing.size else d.size  # the rank r
        if m == 0:
            return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
        qr_, tau = qr_[:, :m], tau[:m]
    Q1, _, _ = _dorgqr(qr_, tau)
    solved = pidc_torque_from_basis(
        Q1, passive_index(np.asarray(actuated, dtype=bool)), Q1.T @ (tau_u - tau_c), tau_u
    )
    if solved is None:  # rank(B) < n_u: least-squares branch
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    result = solved[0]
    if not math.isfinite(result.sum()):
        raise ContactError("pidc_torque: non-finite τ_u or τ_c")
    return result


# ---------------------------------------------------------------------------------------------
# Fused float kernel of the PIDC tick (eqs. 2.47–2.51, 5.7) in rotated coordinates
# ---------------------------------------------------------------------------------------------
# The controller's float fast path (primo.systems.controllers.pidc.controller) runs the dense math
# of one tick — the
# FullRankConstraintBasis factorizations, the task-space inertia of eq. 2.51, eq. 2.48 and the
# projection of eq. 5.7 (pidc_torque_from_basis) — in one numba-compiled function instead of
# ~60 numpy calls. Same formulas and rank tests as the numpy kernels above (Householder QR with
# LAPACK's reflector convention, compact-WY Q, Cholesky); tests/test_pidc.py checks the tick
# against the generic path, tests/test_pidc_fast.py this kernel against the numpy kernels.

from primo.systems.numerics.jit import njit  # noqa: E402 - numba is required; its cache follows the sources

HAVE_NUMBA = True  # kept for callers that test it


FUSED_OK = 0  # status codes of rotated_pidc_kernel
FUSED_NONFINITE = 1  # J_c has non-finite entries (ContactError)
FUSED_DEPENDENT = 2  # J_c has dependent rows (the caller takes the generic path)
FUSED_INERTIA = 3  # K = Q₂ᵀMQ₂ not positive definite (ContactError)
FUSED_TASK = 4  # the task-space inertia Λ_c is singular (ContactError)
FUSED_COUPLING = 5  # rank(B) < n_u (the caller takes the generic least-squares branch)


@njit
def _householder_rows(A, taus):
    """In place: Householder QR of Aᵀ whose columns are the rows of A (k × n, k ≤ n).

    LAPACK's dgeqr2/dlarfg convention: afterwards A[j, :j] holds R[:j, j], A[j, j] = R_jj = β_j
    and A[j, j + 1:] the reflector v_j (v_j[j] = 1 implied), H_j = I − τ_j v_j v_jᵀ.
    """
    k, n = A.shape
    v = np.empty(n)  # the reflector (a separate array: no aliasing in the update loops)
    for j in range(k):
        alpha = A[j, j]
        xnorm = 0.0
        for i in range(j + 1, n):
            xnorm += A[j, i] * A[j, i]
        xnorm = math.sqrt(xnorm)
        if xnorm == 0.0:
            taus[j] = 0.0
            continue
        beta = -math.copysign(math.hypot(alpha, xnorm), alpha)
        tau = (beta - alpha) / beta
        taus[j] = tau
        scale = 1.0 / (alpha - beta)
        for i in range(j + 1, n):
            v[i] = A[j, i] * scale
            A[j, i] = v[i]
        A[j, j] = beta
        for c in range(j + 1, k):  # apply H_j to the later columns
            column = A[c]
            s = column[j]
            for i in range(j + 1, n):
                s += v[i] * column[i]
            s *= tau
            column[j] -= s
            for i in range(j + 1, n):
                column[i] -= s * v[i]


@njit
def _householder_q(A, taus, ncols):
    """The first ``ncols`` columns of Q = H₀H₁⋯H_{k−1} (n × ncols) from :func:`_householder_rows`.

    Compact WY form Q = I − V T Vᵀ (T upper triangular, as LAPACK's dlarft).
    """
    k, n = A.shape
    V = np.zeros((n, k))
    for j in range(k):
        V[j, j] = 1.0
        for i in range(j + 1, n):
            V[i, j] = A[j, i]
    VtV = V.T @ V
    T = np.zeros((k, k))
    for j in range(k):
        T[j, j] = taus[j]
        for r in range(j):  # T[:j, j] = −τ_j T[:j, :j] Vᵀ[:j] v_j
            s = 0.0
            for c in range(r, j):
                s += T[r, c] * VtV[c, j]
            T[r, j] = -taus[j] * s
    W = (T @ V[:ncols].T).T  # (V T Vᵀ)[:, :ncols] = V (T V[:ncols]ᵀ)
    Q = -(V @ W.T)
    for i in range(ncols):
        Q[i, i] += 1.0
    return Q


@njit
def _cholesky_lower(K):
    """(L, ok): the lower Cholesky factor of K (lower triangle read), ok False if K is singular.

    Singular: a pivot d_j ≤ :data:`CHOLESKY_PIVOT_RTOL` · max_i K_ii, i.e. zero to within
    roundoff of K's scale (a pivot that is positive by roundoff alone would give a factor whose
    solves are ~1e16 times too large: e.g. a task direction the contacts fix, whose row of
    Λ_c⁻¹ is ~1e-32).
    """
    n = K.shape[0]
    L = np.zeros((n, n))
    scale = 0.0
    for j in range(n):
        scale = max(scale, K[j, j])
    for j in range(n):
        d = K[j, j]
        for c in range(j):
            d -= L[j, c] * L[j, c]
        if not (d > 0.0 and d > CHOLESKY_PIVOT_RTOL * scale):
            return L, False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            s = K[i, j]
            for c in range(j):
                s -= L[i, c] * L[j, c]
            L[i, j] = s / d
    return L, True


@njit
def _solve_lower(L, b):
    """L⁻¹b (L lower triangular, b a vector)."""
    x = b.copy()
    n = L.shape[0]
    for i in range(n):
        for c in range(i):
            x[i] -= L[i, c] * x[c]
        x[i] /= L[i, i]
    return x


@njit
def _solve_lower_columns(L, B):
    """L⁻¹B (L lower triangular, B a matrix)."""
    X = B.copy()
    n, k = B.shape
    for i in range(n):
        for c in range(i):
            f = L[i, c]
            for j in range(k):
                X[i, j] -= f * X[c, j]
        f = 1.0 / L[i, i]
        for j in range(k):
            X[i, j] *= f
    return X


@njit
def _solve_lower_t(L, b):
    """L⁻ᵀb (L lower triangular)."""
    x = b.copy()
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        for c in range(i + 1, n):
            x[i] -= L[c, i] * x[c]
        x[i] /= L[i, i]
    return x


@njit
def _cho_solve(L, b):
    """(LLᵀ)⁻¹b."""
    return _solve_lower_t(L, _solve_lower(L, b))


@njit
def _r_solve(A, b):
    """R⁻¹b for the R of :func:`_householder_rows`: R = Lᵀ with L the lower part of A[:, :k]."""
    return _solve_lower_t(A, b)


@njit
def _r_solve_t(A, b):
    """R⁻ᵀb for the R of :func:`_householder_rows` (= L⁻¹b, L the lower part of A[:, :k])."""
    return _solve_lower(A, b)


@njit
def _qr_of_rows(J_c):
    """(A, τ, min |R_jj|, max |R_jj|): :func:`_householder_rows` of a copy of J_c (m × D)."""
    m = J_c.shape[0]
    A = J_c.copy()
    taus = np.empty(m)
    _householder_rows(A, taus)
    d_min, d_max = np.inf, 0.0
    for j in range(m):
        d = abs(A[j, j])
        d_min, d_max = min(d_min, d), max(d_max, d)
    return A, taus, d_min, d_max


@njit
def _passive_correction(Q1, passive, tau_u, coefficient):
    """In place c ← c + B⁺y_u of eq. 5.7 (:func:`pidc_torque_from_basis`, numba).

    B = UᵀQ₁ (the passive rows of Q₁), y_u = Uᵀτ_u − B c, B⁺ = Q_t R_t⁻ᵀ from Bᵀ = Q_t R_t.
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
    _householder_rows(B, taub)  # the columns of Bᵀ are the rows of B
    for j in range(n_u):
        if abs(B[j, j]) <= COUPLING_ATOL:
            return False
    z = _r_solve_t(B, y_u)  # R_t⁻ᵀ y_u
    coefficient += _householder_q(B, taub, n_u) @ z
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
    A, taus, d_min, d_max = _qr_of_rows(J_c)
    if not d_min > RANK_RTOL * d_max:
        return FUSED_DEPENDENT
    Q1 = _householder_q(A, taus, m)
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
    if not np.isfinite(J_c).all():
        return FUSED_NONFINITE, tau, lam
    A, taus, d_min, d_max = _qr_of_rows(J_c)
    if not math.isfinite(d_max):
        return FUSED_NONFINITE, tau, lam
    if not (m and m <= D and d_min > RANK_RTOL * d_max):
        return FUSED_DEPENDENT, tau, lam
    Q = _householder_q(A, taus, D)
    Q1 = np.ascontiguousarray(Q[:, :m])
    Q2 = np.ascontiguousarray(Q[:, m:])
    MQ2 = M @ Q2
    K = Q2.T @ MQ2  # Q₂ᵀMQ₂
    L, ok = _cholesky_lower(K)
    if not ok:
        return FUSED_INERTIA, tau, lam
    # q̈₀ = W_c τ_u + q̈₀ (eq. 2.47), rotated: q̈̃₀ = [−y₁; −K⁻¹(h̃₂ − M̃₂₁y₁)], y₁ = R⁻ᵀJ̇_c q̇.
    h_t = Q.T @ h
    y1 = _r_solve_t(A, Jdot_c_v)
    qdd0_t = np.empty(D)
    qdd0_t[:m] = -y1
    qdd0_t[m:] = -_cho_solve(L, h_t[m:] - MQ2.T @ (Q1 @ y1))
    if joint:
        tau_u = tau_u_joint.copy()
        tau_u_t = Q.T @ tau_u
    else:
        JQ = J @ Q
        P = np.ascontiguousarray(JQ[:, m:])  # J Q₂
        Z = _solve_lower_columns(L, np.ascontiguousarray(P.T))  # L⁻¹Q₂ᵀJᵀ
        L_task, ok = _cholesky_lower(Z.T @ Z)  # Λ_c⁻¹ = J W_c Jᵀ
        if not ok:
            return FUSED_TASK, tau, lam
        F = _cho_solve(L_task, rhs - JQ @ qdd0_t)
        if use_wrench:
            F = F + wrench
        tau_0_t = Q.T @ tau_0
        g = F - _cho_solve(L_task, P @ _cho_solve(L, tau_0_t[m:]))  # τ_u = Jᵀg + τ₀
        tau_u = tau_0 + J.T @ g
        tau_u_t = tau_0_t + JQ.T @ g
    qdd_t = qdd0_t.copy()
    qdd_t[m:] += _cho_solve(L, tau_u_t[m:])  # eq. 2.47
    eps_1 = Q1.T @ (M @ (Q @ qdd_t))  # Q₁ᵀε, ε = M q̈ (eq. 2.48)
    RF = np.zeros(m)  # R F_c = Q₁ᵀJ_cᵀF_c
    for i in range(m):
        for j in range(i, m):
            RF[i] += A[j, i] * F_c[j]
    coefficient = tau_u_t[:m] - (RF + h_t[:m] + eps_1)  # Q₁ᵀ(τ_u − τ_c)
    if not _passive_correction(Q1, passive, tau_u, coefficient):
        return FUSED_COUPLING, tau, lam
    tau = tau_u - Q1 @ coefficient
    lam = _r_solve(A, tau_u_t[:m] - coefficient - h_t[:m] - eps_1)
    return FUSED_OK, tau, lam


# ---------------------------------------------------------------------------------------------
# Drake layer: contact sets on a RobotModel
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactPoint:
    """One contact: a named task frame of the model and its kind.

    Attributes:
        frame: task-frame name of the :class:`primo.models.registry.RobotModel` (e.g.
            ``"arm0.fingertip"``, ``"LF_FOOT"``).
        kind: ``"point"`` (3 rows: position only, forces only) or ``"full"`` (6 rows [v; ω],
            wrench [f; m]).
    """

    frame: str
    kind: str = "point"


@dataclass
class ContactKinematics:
    """Contact quantities at one state (thesis row order; world-aligned contact frames).

    Attributes:
        J_ee: stacked contact Jacobians (eq. 2.37; eq. 5.12 with the object rows last).
        Jdot_ee_v: J̇_ee q̇.
        J_c: constraint Jacobian (eq. 2.36 relative or J_ee absolute).
        Jdot_c_v: J̇_c q̇.
        J_c_rows: a full-row-rank constraint Jacobian with the same nullspace as J_c, or
            ``None``. With the virtual object contact, null(G) is spanned by Z = [I; −G_a]
            (G = [G_a, I₆]), so range(J_cᵀ) = range(J_eeᵀZ) and J_c_rows = J_a − G_aᵀ J_O: the
            contact twists relative to the object (rigid-grasp velocity error). Cheaper to
            factorize (no rank decision) than eq. 2.36's rank-deficient J_c.
        Jdot_c_rows_v: d/dt(J_c_rows) q̇, or ``None``.
        G: grasp matrix (eq. 2.35/5.11) or ``None`` (absolute mode without an object).
        G_dot: Ġ or ``None``.
        p_WC: contact positions (B × 3) [m]; p_WO: object CoM position (3) or ``None``.
        rows: per contact, the row slice of J_ee.
    """

    J_ee: np.ndarray
    Jdot_ee_v: np.ndarray
    J_c: np.ndarray
    Jdot_c_v: np.ndarray
    J_c_rows: np.ndarray | None
    Jdot_c_rows_v: np.ndarray | None
    G: np.ndarray | None
    G_dot: np.ndarray | None
    p_WC: np.ndarray
    p_WO: np.ndarray | None
    rows: list[slice]


class ContactSet:
    """A set of contacts on a model: evaluates J_ee, G, J_c and their rates via ModelTerms.

    Args:
        model: the :class:`primo.models.registry.RobotModel` (for the frame names).
        contacts: the contacts (at least one unless ``allow_empty``).
        mode: ``"relative"`` (eq. 2.36, needs ``object_frame``) or ``"absolute"`` (sec. 5.5.1).
        object_frame: task-frame name of the object (CoM frame), e.g. ``"object"``.
        virtual_object: append the virtual object contact (eqs. 5.11–5.12); for a model whose
            object is a free body with six virtual joints (``lwr_hand``).
        allow_empty: accept an empty set (flight phase; J_c has 0 rows, N_c = I).

    Raises:
        ContactError: empty set (without ``allow_empty``), unknown kind, relative without object.
        UnknownNameError: an unknown frame name (lists the valid ones).
    """

    def __init__(
        self,
        model,
        contacts: Sequence[ContactPoint],
        *,
        mode: str = "absolute",
        object_frame: str | None = None,
        virtual_object: bool = False,
        allow_empty: bool = False,
    ):
        self.contacts = list(contacts)
        if not self.contacts and not allow_empty:
            raise ContactError("ContactSet: empty contact set (pass allow_empty=True for flight)")
        if mode not in ("relative", "absolute"):
            raise UnknownNameError("contact mode", mode, ["relative", "absolute"])
        for contact in self.contacts:
            if contact.kind not in ("point", "full"):
                raise UnknownNameError("contact kind", contact.kind, ["point", "full"])
        if mode == "relative" and object_frame is None:
            raise ContactError("ContactSet: the relative constraint (eq. 2.36) needs object_frame")
        if virtual_object and object_frame is None:
            raise ContactError(
                "ContactSet: the virtual object contact (eq. 5.11) needs object_frame"
            )
        self.mode = mode
        self.virtual_object = virtual_object
        self.frames = [model.frame(contact.frame) for contact in self.contacts]
        self.object_frame = model.frame(object_frame) if object_frame is not None else None
        self.nv = model.plant.num_velocities()
        self.points = [contact.kind == "point" for contact in self.contacts]

    def evaluate(self, terms) -> ContactKinematics:
        """All contact quantities at the state of ``terms`` (a :class:`ModelTerms`)."""
        v = terms.v()
        J_blocks, bias_blocks, rows, p_WC = [], [], [], []
        start = 0
        for frame, point in zip(self.frames, self.points):
            if point:
                J = terms.jacobian_translational(frame)
                bias = terms.jdot_v_translational(frame)
            else:
                J = drake_to_thesis_rows(terms.jacobian_spatial(frame))
                bias = drake_to_thesis_rows(terms.jdot_v_spatial(frame))
            J_blocks.append(J)
            bias_blocks.append(bias)
            rows.append(slice(start, start + J.shape[0]))
            start += J.shape[0]
            p_WC.append(terms.position(frame))
        p_WO = J_O = None
        if self.object_frame is not None:
            p_WO = terms.position(self.object_frame)
            J_O = drake_to_thesis_rows(terms.jacobian_spatial(self.object_frame))
            if self.virtual_object:
                J_blocks.append(J_O)
                bias_blocks.append(drake_to_thesis_rows(terms.jdot_v_spatial(self.object_frame)))
                rows.append(slice(start, start + 6))
        if J_blocks:
            J_ee = end_effector_jacobian(J_blocks)
            Jdot_ee_v = np.concatenate(bias_blocks)
        else:
            J_ee = np.zeros((0, self.nv), dtype=np.asarray(v).dtype)
            Jdot_ee_v = np.zeros(0, dtype=np.asarray(v).dtype)
        p_WC = np.array(p_WC).reshape(-1, 3)
        G = G_dot = None
        if self.object_frame is not None and (self.contacts or self.virtual_object):
            G = grasp_matrix(
                [partial_grasp_matrix(p - p_WO, point=pt) for p, pt in zip(p_WC, self.points)],
                virtual_object=self.virtual_object,
            )
            v_O = J_O[:3] @ v
            r_dot = [J_blocks[i][:3] @ v - v_O for i in range(len(self.contacts))]
            G_dot = grasp_matrix_rate(r_dot, self.points, self.virtual_object)
        J_rows = Jdot_rows_v = None
        if self.mode == "relative" and G is not None:
            J_c = relative_constraint_jacobian(G, J_ee)
            Jdot_c_v = relative_constraint_bias(G, G_dot, J_ee, Jdot_ee_v, v)
            if self.virtual_object:
                n_a = J_ee.shape[0] - 6
                G_a, G_a_dot = G[:, :n_a], G_dot[:, :n_a]
                J_rows = J_ee[:n_a] - G_a.T @ J_ee[n_a:]
                Jdot_rows_v = (
                    Jdot_ee_v[:n_a] - G_a_dot.T @ (J_ee[n_a:] @ v) - G_a.T @ Jdot_ee_v[n_a:]
                )
        else:
            J_c, Jdot_c_v = J_ee, Jdot_ee_v
        return ContactKinematics(
            J_ee, Jdot_ee_v, J_c, Jdot_c_v, J_rows, Jdot_rows_v, G, G_dot, p_WC, p_WO, rows
        )


# ---------------------------------------------------------------------------------------------
# Contact forces: heuristics and friction-cone margins
# ---------------------------------------------------------------------------------------------


def centroid_contact_forces(p_WC: np.ndarray, magnitudes) -> np.ndarray:
    """Forces [N] (B × 3) toward the centroid of all contacts, of the given magnitudes.

    The thesis's grasp heuristic (sec. 5.4.1): "contact forces are heuristically chosen such
    that they point towards the center of all contacts and contact torques are not applied".

    Raises:
        ContactError: no contacts, a negative magnitude or a contact at the centroid.
    """
    p_WC = np.asarray(p_WC, dtype=float).reshape(-1, 3)
    n = p_WC.shape[0]
    if n == 0:
        raise ContactError("centroid_contact_forces: no contacts")
    f = _magnitudes(magnitudes, n, "centroid_contact_forces")
    d = p_WC.sum(axis=0) / n - p_WC
    length = np.sqrt((d * d).sum(axis=1))
    if length.min() < 1e-9:
        raise ContactError("centroid_contact_forces: a contact coincides with the centroid")
    return f[:, None] * d / length[:, None]


def _magnitudes(magnitudes, n: int, name: str) -> np.ndarray:
    """Force magnitudes as an n-vector, finite and ≥ 0 (raises ContactError)."""
    f = np.asarray(magnitudes, dtype=float)
    if f.shape != (n,):
        f = np.broadcast_to(f, (n,))
    if n and not (f.min() >= 0 and math.isfinite(f.sum())):
        raise ContactError(f"{name}: magnitudes must be finite and ≥ 0, got {f}")
    return f


def pushing_contact_forces(normals_W: np.ndarray, magnitudes) -> np.ndarray:
    """Forces [N] (B × 3) pushing into each surface, F_i = −f_i n_i (feet push down, sec. 5.5.2).

    ``normals_W`` are the outward unit normals of the contacted surfaces (ground: +z).
    """
    n = np.asarray(normals_W, dtype=float).reshape(-1, 3)
    f = _magnitudes(magnitudes, n.shape[0], "pushing_contact_forces")
    return -f[:, None] * _unit_rows(n, "normals_W")


def _unit_rows(n: np.ndarray, name: str) -> np.ndarray:
    length = np.sqrt((n * n).sum(axis=1))
    if length.size and not (length.min() >= 1e-12 and math.isfinite(length.sum())):
        raise ContactError(f"{name}: zero or non-finite normal")
    return n / length[:, None]


@njit
def cone_margin(f0, f1, f2, n0, n1, n2, mu):
    """(f_n, ‖f_t‖, μ f_n − ‖f_t‖) of a force F on a surface with unit outward normal n [N].

    f_n = −n·F (> 0: pushing into the surface), f_t = F + f_n n; the one formula of
    :func:`friction_cone_margins` and the controller's compiled diagnostics (numba).
    """
    fn_signed = f0 * n0 + f1 * n1 + f2 * n2
    t0, t1, t2 = f0 - fn_signed * n0, f1 - fn_signed * n1, f2 - fn_signed * n2
    tangential = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    return -fn_signed, tangential, mu * -fn_signed - tangential


@dataclass(frozen=True)
class FrictionReport:
    """Friction-cone check of desired contact forces.

    Attributes:
        normal_force: f_n = −n·F per contact [N] (> 0: pushing into the surface).
        tangential_force: ‖F − (n·F) n‖ per contact [N].
        margin: μ f_n − ‖f_t‖ per contact [N] (≥ 0 inside the cone).
        inside: per contact, margin ≥ 0 and f_n > 0.
        all_inside: every contact inside its cone.
    """

    normal_force: np.ndarray
    tangential_force: np.ndarray
    margin: np.ndarray
    inside: np.ndarray
    all_inside: bool


def friction_cone_margins(forces_W: np.ndarray, normals_W: np.ndarray, mu) -> FrictionReport:
    """Margins of forces the robot exerts on surfaces with outward normals n and friction μ.

    A force is inside the (Coulomb) cone when it pushes into the surface (f_n = −n·F > 0) and
    ‖f_t‖ ≤ μ f_n; the margin μ f_n − ‖f_t‖ [N] is reported per contact (negative: outside,
    flagged in ``inside``). For the hand use the object's surface normals at the contacts.

    Raises:
        ContactError: shape mismatch, μ < 0, or a non-finite force.
    """
    F = np.asarray(forces_W, dtype=float).reshape(-1, 3)
    n = _unit_rows(np.asarray(normals_W, dtype=float).reshape(-1, 3), "normals_W")
    if n.shape != F.shape:
        raise ContactError(f"friction_cone_margins: forces {F.shape} vs normals {n.shape}")
    if not math.isfinite(F.sum()):
        raise ContactError("friction_cone_margins: non-finite force")
    mu = np.asarray(mu, dtype=float)
    if mu.shape != (F.shape[0],):
        mu = np.broadcast_to(mu, (F.shape[0],))
    if mu.size and mu.min() < 0:
        raise ContactError(f"friction_cone_margins: negative friction coefficient {mu}")
    normal, tangential, margin = np.empty(F.shape[0]), np.empty(F.shape[0]), np.empty(F.shape[0])
    for i in range(F.shape[0]):
        normal[i], tangential[i], margin[i] = cone_margin(
            F[i, 0], F[i, 1], F[i, 2], n[i, 0], n[i, 1], n[i, 2], float(mu[i])
        )
    inside = (margin >= 0) & (normal > 0)
    return FrictionReport(normal, tangential, margin, inside, bool(inside.all()))


__all__ = [
    "ContactError",
    "ContactKinematics",
    "cone_margin",
    "ContactNullspace",
    "ContactPoint",
    "ContactSet",
    "FUSED_COUPLING",
    "FUSED_DEPENDENT",
    "FUSED_INERTIA",
    "FUSED_NONFINITE",
    "FUSED_OK",
    "FUSED_TASK",
    "CHOLESKY_PIVOT_RTOL",
    "FrictionReport",
    "FullRankConstraintBasis",
    "GRAVITY_W",
    "HAVE_NUMBA",
    "PidcProjection",
    "RangeBasis",
    "actuated_mask",
    "centroid_contact_forces",
    "drake_to_thesis_rows",
    "end_effector_jacobian",
    "friction_cone_margins",
    "grasp_matrix",
    "grasp_matrix_rate",
    "grasp_nullspace_projector",
    "partial_grasp_matrix",
    "passive_array",
    "passive_index",
    "pidc_torque",
    "pidc_torque_from_basis",
    "pushing_contact_forces",
    "range_basis",
    "relative_constraint_bias",
    "relative_constraint_jacobian",
    "rotated_pidc_kernel",
    "skew",
    "thesis_to_drake_rows",
    "uniform_scalars",
]
