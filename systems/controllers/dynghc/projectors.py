"""Projector-family kernels: weighted pseudoinverses, (shaped) range/nullspace projectors, DynGHC.

One module for every projection the controllers of thesis ch. 2.2 and ch. 4 use. Each function
cites its equation; every kernel a controller calls has a float path (LAPACK) and a
scalar-generic path (numpy object arrays of ``AutoDiffXd``) with the value-dependent decisions
(rank, ε tests, sort orders) taken on the float values
(:func:`primo.systems.core.scalar.values_of`).

Conventions: J ∈ R^{H×D} (H task rows, D joints); W ∈ R^{D×D} symmetric positive definite with
the Cholesky factor W = L Lᵀ (App. B); ``W=None`` means W = I (orthogonal projectors). Rank
decisions use an absolute threshold ``eps`` on the Gram–Schmidt residual norm ‖(I − Q Qᵀ) x‖ of
a column x of X = Lᵀ Jᵀ (thesis Alg. 2, "ε"); its unit is that of the rows of J L.

API (signatures):

- ``weighted_pinv(J, W=None, *, eps=DEFAULT_EPS) -> J^{W,+}`` (eq. 2.4, B.1, B.2)
- ``range_projector(J, W=None, *, kind="torque", eps) -> H`` (eqs. 2.17, 2.23, 2.24, B.3, B.4)
- ``nullspace_projector(J, W=None, *, kind="torque", eps) -> N = I − H`` (eqs. 2.18, 2.23–2.26)
- ``successive_nullspaces(jacobians, W=None, *, eps) -> [N_1..N_K]`` (eq. 2.28)
- ``augmented_nullspaces(jacobians, W=None, *, eps) -> [N_1..N_K]`` (eq. 2.29)
- ``shaped_augmented_nullspaces(jacobians, shapings, W=None, *, eps) -> [N'_1..N'_K]``
  (eq. 4.24, extended SoT)
- ``svd_basis(J, *, tol) -> SvdBasis(V, s, U, rank)`` (eqs. 4.5–4.8), float only
- ``qr_basis(J, *, tol) -> QrBasis(Q, R, perm, rank)`` (eqs. 4.9–4.12), float only
- ``shaped_projector(B, T) -> H' = B T Bᵀ`` (eq. 4.2)
- ``task_shaping_svd(J, a) -> T = U A Uᵀ`` (sec. 4.1.6, singular-value shaping), float only
- ``task_shaping_direction(a) -> T = A`` (sec. 4.1.6, task-direction shaping)
- ``shaped_range_projector(J, T, W=None, *, shaping="wrench", eps) -> H'``
  (eq. 4.3 iii, 4.16; ``shaping="acceleration"``: eq. 4.17)
- ``shaped_task_torque(J, T, F, W=None, *, eps) -> τ = H^W Jᵀ T F`` (eqs. 4.3, 4.16)
- ``acceleration_shaped_task_torque(J, M, T, xdd) -> τ = H^{M⁻¹} Jᵀ (J M⁻¹ Jᵀ)⁻¹ T ẍ`` (eq. 4.17)
- ``dls_nullspace(J, z, W=None) -> N_DLS`` (eq. 2.31, Z = z² I)
- ``dls_nullspace_svd(J, z, W=None)`` / ``dls_nullspace_qr(J, z, W=None)``: the same operator as
  the shaped projectors I − V A Vᵀ (eq. 4.14) and I − Q A Qᵀ (eq. 4.15), float only
- ``modified_qr(X, eps=DEFAULT_EPS) -> (Q, R, p, r)``: thesis Alg. 2, literally
- ``priority_matrix_check(Psi, K) -> Psi`` (eq. 4.25; raises :class:`PriorityMatrixError`)
- ``priority_diagonal(alpha_row, task_dims)`` (eq. 4.27) and
  ``priority_sort_index(alpha_row, task_dims)`` (Alg. 1 lines 3–5)
- ``dynghc_projector(W, alpha_row, J_aug, task_dims, eps=DEFAULT_EPS) -> N'_i``: thesis Alg. 1 /
  eq. 4.28, literally (the reference and the AutoDiffXd path)
- ``DynGhcTorque(task_dims, num_velocities, *, eps, pivot_rtol)``: the control-loop fast path,
  ``__call__(Psi, jacobians, torques, *, M=None, W=None) -> τ = Σ N'_i τ_i`` (eq. 4.26); with
  ``M`` the weighting is W = M⁻¹ (DynGHC), with ``W`` that matrix, with neither W = I (GHC)
- ``dynghc_combine(Psi, jacobians, torques, *, M=None, W=None, eps) -> τ``: the same as a function

Sort order of Alg. 1 (lines 3–5): the rows of J_aug are sorted by descending α_{i,j} with a
*stable* sort, so ties keep the task order and, inside a task, the row order. Rows with
α_{i,j} = 0 come last and have A = 0, and Gram–Schmidt is sequential, so they change neither
the kept earlier columns nor Q A Qᵀ: the fast path drops them.

Fast path (``DynGhcTorque``), derivation. With X = Lᵀ J_sᵀ and Q = X_p R⁻¹ on the kept rows p
(R upper triangular, Rᵀ R = X_pᵀ X_p = J_p W J_pᵀ, the Cholesky factor of the permuted Gram
matrix), (Lᵀ)⁻¹ Q = J_pᵀ R⁻¹ and Qᵀ Lᵀ τ = R⁻ᵀ J_p W τ, so

    N'_i τ_i = τ_i − (Lᵀ)⁻¹ Q A Qᵀ Lᵀ τ_i = τ_i − J_pᵀ R⁻¹ A_isr R⁻ᵀ J_p W τ_i .

The Cholesky pivot of a row is the squared Gram–Schmidt residual norm, R_ii² = ‖(I − Q Qᵀ) x‖²,
so Alg. 2's test R_ii > ε is the pivot test d_i > ε², and the rows it skips are the rows an
ε-skipping Cholesky of the sorted Gram matrix skips. Route per tick (W = M⁻¹ with M = Uᵀ U):
``dpotrf`` + ``dtrtri`` of M (L = U⁻¹, W = L Lᵀ), then the Gram matrix B W Bᵀ = (B L)(B L)ᵀ of
the rows B it needs (a ``dpotrs``-based B (M⁻¹ Bᵀ) was measured slower: dtrsm with many
right-hand sides), + I on the τ block. *One group* (every task's α > 0 row list is a prefix of
one list: a strict Ψ in stack order): B = [J_s; τᵀ] itself (m + K rows, a slice of J when the
rows are contiguous), one in-place ``dpotrf`` of [[G_s, Y_s], [Y_sᵀ, Tᵀ W T + I]] (Y_s = J_s W
T): its top-right block is Z = R⁻ᵀ J_s W T, and its trailing Schur complement Tᵀ L (I − Q Qᵀ) Lᵀ
T + I ⪰ I never fails; v = Σ_i a_i ∘ z_i (one ``einsum``); one ``dtrtrs`` with the full factor,
[R, Z; 0, ·] x = [v; 0] ⇒ x = [R⁻¹ v; 0]; τ = Bᵀ [R⁻¹ v; 1]. *Several groups* (a generic soft Ψ
has K): the Gram matrix 𝔊 of all rows [J; τᵀ; 0], each group's principal submatrix gathered from
it, one ``dpotrf`` and one ``dtrtrs`` per group, τ = Σ τ_i − Σ_g J_pᵀ w_g (one gathered
product). The leading block of a Cholesky factor is the factor of the leading block, so tasks
whose row lists are prefixes of one list share it. Plans (orders, groups, gather indices,
buffers) are cached by the sort orders; A is recomputed only when Ψ changes. N'_i is never
formed. (numpy's batched ``np.linalg.cholesky`` over the stack of groups was measured: slower
than the loop of ``dpotrf`` calls at these sizes, ~20 µs for one 22 × 22 matrix against ~5 µs,
and it raises on the first non-PD group, so it is not used.)

Rank deficiency in the fast path: a group is accepted only if every pivot satisfies
d_k > ε² + ``pivot_rtol`` · ‖x_k‖² (no row skipped, none nearly dependent: the Cholesky of a
Gram matrix loses half the digits on nearly dependent rows, √u ‖x‖ ≈ 1.5e-8 ‖x‖). Otherwise
that group goes to an exact ε-skipping route: blocked — residual vectors of the remaining rows
(classical Gram–Schmidt, reorthogonalized), ``dpotrf`` of their Gram matrix for the leading rows
that pass, the first failing row decided from its own residual norm against ε (Alg. 2's test,
accurate to u ‖x‖), then again for the rest; it stops once r = D (the surplus rows). Plain
``dpotrf`` cannot skip rows and LAPACK's pivoted ``dpstrf`` reorders by pivot size, which is not
Alg. 2's order, so neither is usable alone.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from primo.systems.core.errors import PrimoError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics import linalg
from primo.systems.numerics.jit import jit

DEFAULT_EPS = 1e-6  # Alg. 2's ε: absolute threshold on the residual norm of a column of Lᵀ Jᵀ
DEFAULT_PIVOT_RTOL = 1e-6  # fast path: pivots below this fraction of ‖x‖² take the exact route

__all__ = [
    "DEFAULT_EPS",
    "DynGhcTorque",
    "FloatOnlyError",
    "PriorityMatrixError",
    "QrBasis",
    "SvdBasis",
    "acceleration_shaped_task_torque",
    "augmented_nullspaces",
    "dls_nullspace",
    "dls_nullspace_qr",
    "dls_nullspace_svd",
    "dynghc_combine",
    "dynghc_projector",
    "modified_qr",
    "nullspace_projector",
    "priority_diagonal",
    "priority_matrix_check",
    "priority_sort_index",
    "qr_basis",
    "range_projector",
    "shaped_augmented_nullspaces",
    "shaped_projector",
    "shaped_range_projector",
    "shaped_task_torque",
    "successive_nullspaces",
    "svd_basis",
    "task_shaping_direction",
    "task_shaping_svd",
    "weighted_pinv",
]


class PriorityMatrixError(PrimoError, ValueError):
    """A priority matrix Ψ (eq. 4.25) has the wrong shape or an entry outside [0, 1] / NaN.

    Attributes:
        index: the (i, j) of the first bad entry, or ``None`` for a shape error.
        value: that entry (or the shape).
    """

    def __init__(self, message: str, *, index=None, value=None):
        self.index, self.value = index, value
        super().__init__(message)


class FloatOnlyError(PrimoError, TypeError):
    """A kernel without a scalar-generic path (SVD) received an object (AutoDiffXd) array."""


# ---------------------------------------------------------------------------------------------
# small helpers


def _value(x) -> float:
    """The float value of a float or AutoDiffXd scalar."""
    return float(x) if isinstance(x, (float, int, np.floating)) else float(x.value())


def _eye_like(n: int, template: np.ndarray) -> np.ndarray:
    if is_float_array(template):
        return np.eye(n)
    return linalg._object_eye(n, template)  # noqa: SLF001 - the shared object identity


def _is_float(*arrays) -> bool:
    return all(a is None or is_float_array(a) for a in arrays)


def _require_float(name: str, *arrays) -> None:
    if not _is_float(*arrays):
        raise FloatOnlyError(f"{name}: has no scalar-generic (AutoDiffXd) path (SVD); use floats")


def _weight_factor(W, D: int):
    """Lower Cholesky factor L of W = L Lᵀ (App. B), or ``None`` for W = I."""
    if W is None:
        return None
    W = np.asarray(W)
    if W.shape != (D, D):
        raise ValueError(f"weighting W must be {D}×{D}, got {W.shape}")
    return linalg.cholesky(W)


def _whiten(L, Jt: np.ndarray) -> np.ndarray:
    """X = Lᵀ Jᵀ (or Jᵀ for W = I)."""
    return Jt if L is None else L.T @ Jt


def _unwhiten_left(L, Y: np.ndarray) -> np.ndarray:
    """(Lᵀ)⁻¹ Y."""
    return Y if L is None else linalg.solve_triangular(L, Y, lower=True, trans=True)


def _range_basis(X: np.ndarray, eps: float) -> np.ndarray:
    """Orthonormal basis Q (D × r) of range(X), rank by the residual-norm threshold ε.

    Floats: column-pivoted Householder QR (rank = number of |R_ii| > ε); objects: Alg. 2.
    Only the span is used, so the column order does not matter.
    """
    if is_float_array(X):
        if X.shape[1] == 0:
            return np.zeros((X.shape[0], 0))
        Q, R, _ = scipy.linalg.qr(X, mode="economic", pivoting=True, check_finite=False)
        rank = int(np.count_nonzero(np.abs(np.diag(R)) > eps))
        return Q[:, :rank]
    return modified_qr(X, eps)[0]


# ---------------------------------------------------------------------------------------------
# weighted pseudoinverse and projectors (eqs. 2.4, 2.17–2.29, App. B)


def weighted_pinv(J: np.ndarray, W: np.ndarray | None = None, *, eps: float = DEFAULT_EPS):
    """W-weighted pseudoinverse J^{W,+} = W Jᵀ (J W Jᵀ)⁻¹ = L (J L)⁺ (eqs. 2.4, B.1, B.2).

    Computed through the Cholesky factor: with X = Lᵀ Jᵀ = Q C (Q an orthonormal basis of
    range(X), C = Qᵀ X of full row rank), (J L)⁺ = (Xᵀ)⁺ = Q (C Cᵀ)⁻¹ C, which is also the
    Moore–Penrose inverse for a rank-deficient J (rank by ``eps``). ``W=None``: J⁺.

    Returns:
        J^{W,+} (D × H).
    """
    J = np.asarray(J)
    L = _weight_factor(W, J.shape[1])
    X = _whiten(L, J.T)
    Q = _range_basis(X, eps)
    if Q.shape[1] == 0:
        return np.zeros((J.shape[1], J.shape[0])) * (X.flat[0] * 0.0 if X.size else 0.0)
    C = Q.T @ X
    pinv_X_t = Q @ linalg.solve_spd(C @ C.T, C)  # (Xᵀ)⁺ = (J L)⁺
    return pinv_X_t if L is None else L @ pinv_X_t


def range_projector(
    J: np.ndarray, W: np.ndarray | None = None, *, kind: str = "torque", eps: float = DEFAULT_EPS
) -> np.ndarray:
    """Projector onto the range: orthogonal (W = I, eq. 2.17) or W-weighted (eqs. 2.23, 2.24).

    ``kind="torque"``: H^W_τ = Jᵀ (J^{W,+})ᵀ = Jᵀ (J W Jᵀ)⁻¹ J W = (Lᵀ)⁻¹ Q Qᵀ Lᵀ (eqs. 2.24,
    B.3, B.4), H^W_τ Jᵀ = Jᵀ (eq. 2.26). ``kind="velocity"``: H^W_q̇ = J^{W,+} J = W Jᵀ (J W Jᵀ)⁻¹ J
    (eq. 2.23) = (H^W_τ)ᵀ. Q is an orthonormal basis of range(Lᵀ Jᵀ); rank by ``eps``.
    """
    J = np.asarray(J)
    D = J.shape[1]
    L = _weight_factor(W, D)
    Q = _range_basis(_whiten(L, J.T), eps)
    QQt = Q @ Q.T if Q.shape[1] else np.zeros((D, D))
    H = QQt if L is None else _unwhiten_left(L, QQt @ L.T)
    if kind == "torque":
        return H
    if kind == "velocity":
        return H.T
    raise ValueError(f"range_projector: kind must be 'torque' or 'velocity', got {kind!r}")


def nullspace_projector(
    J: np.ndarray, W: np.ndarray | None = None, *, kind: str = "torque", eps: float = DEFAULT_EPS
) -> np.ndarray:
    """Nullspace projector N = I − H (eq. 2.18; weighted/oblique N^W = I − H^W, sec. 2.2.2).

    With W = M⁻¹ and ``kind="torque"`` the dynamically consistent nullspace (N^W Jᵀ = 0, eq. 2.25).
    """
    H = range_projector(J, W, kind=kind, eps=eps)
    return _eye_like(H.shape[0], H) - H


def _stack(jacobians: Sequence[np.ndarray]) -> np.ndarray:
    arrays = [np.asarray(J) for J in jacobians]
    if any(not is_float_array(a) for a in arrays):
        return np.vstack([np.array(a, dtype=object) for a in arrays])
    return np.vstack(arrays)


def successive_nullspaces(
    jacobians: Sequence[np.ndarray], W: np.ndarray | None = None, *, eps: float = DEFAULT_EPS
) -> list[np.ndarray]:
    """Successive nullspaces N_1 = I, N_i = N_{i−1} [I − J_{i−1}ᵀ (J_{i−1}^{W,+})ᵀ] (eq. 2.28).

    Not idempotent in general (thesis sec. 2.2.3).
    """
    D = np.asarray(jacobians[0]).shape[1]
    N = _eye_like(D, np.asarray(jacobians[0]))
    result = [N]
    for J in jacobians[:-1]:
        N = N @ nullspace_projector(J, W, eps=eps)
        result.append(N)
    return result


def augmented_nullspaces(
    jacobians: Sequence[np.ndarray], W: np.ndarray | None = None, *, eps: float = DEFAULT_EPS
) -> list[np.ndarray]:
    """Augmented nullspaces N_1 = I, N_i = I − J_aug,iᵀ (J_aug,i^{W,+})ᵀ (eq. 2.29).

    J_aug,i stacks J_1 … J_{i−1}; idempotent. With W = M⁻¹ the dynamically consistent SoT.
    """
    D = np.asarray(jacobians[0]).shape[1]
    result = [_eye_like(D, np.asarray(jacobians[0]))]
    for i in range(1, len(jacobians)):
        result.append(nullspace_projector(_stack(jacobians[:i]), W, eps=eps))
    return result


def shaped_augmented_nullspaces(
    jacobians: Sequence[np.ndarray],
    shapings: Sequence[np.ndarray],
    W: np.ndarray | None = None,
    *,
    eps: float = DEFAULT_EPS,
) -> list[np.ndarray]:
    """Shaped augmented nullspaces of the extended SoT (eq. 4.24), weighted as in sec. 4.1.8.

    N'_1 = I, N'_i = I − J_aug,iᵀ blockdiag(T_1 … T_{i−1}) (J_aug,i^{W,+})ᵀ; T_j = I gives
    eq. 2.29.
    """
    D = np.asarray(jacobians[0]).shape[1]
    result = [_eye_like(D, np.asarray(jacobians[0]))]
    for i in range(1, len(jacobians)):
        J = _stack(jacobians[:i])
        T = linalg.block_diag(shapings[:i])
        result.append(_eye_like(D, J) - J.T @ T @ weighted_pinv(J, W, eps=eps).T)
    return result


# ---------------------------------------------------------------------------------------------
# special orthonormal bases and shaping (eqs. 4.2–4.17)


class SvdBasis(NamedTuple):
    """Jᵀ = V_{1:r} [S 0] Uᵀ (eq. 4.5): V (D × r), s (r, descending), U (H × H), rank r."""

    V: np.ndarray
    s: np.ndarray
    U: np.ndarray
    rank: int


class QrBasis(NamedTuple):
    """Jᵀ = Q_{1:r} [R 0] Pᵀ (eq. 4.9): Q (D × r), R (r × H), perm (Jᵀ[:, perm] = Q R), rank r.

    R is upper trapezoidal with a positive, non-increasing diagonal (column pivoting).
    """

    Q: np.ndarray
    R: np.ndarray
    perm: np.ndarray
    rank: int


def svd_basis(J: np.ndarray, *, tol: float = DEFAULT_EPS) -> SvdBasis:
    """SVD of the Jacobian transpose Jᵀ = V [S 0] Uᵀ (eq. 4.5); rank = #{s > tol}.

    J⁺ = V_{1:r} S⁻¹ U_{1:r}ᵀ (eq. 4.7) and H = V_{1:r} V_{1:r}ᵀ (eq. 4.8). Float only.
    """
    _require_float("svd_basis", J)
    J = np.asarray(J, dtype=float)
    U, s, Vh = np.linalg.svd(J, full_matrices=True)
    rank = int(np.count_nonzero(s > tol))
    return SvdBasis(Vh[:rank].T, s[:rank], U, rank)


def qr_basis(J: np.ndarray, *, tol: float = DEFAULT_EPS) -> QrBasis:
    """Column-pivoted QR of Jᵀ, Jᵀ P = Q R (eq. 4.9); rank = #{|R_ii| > tol}.

    J⁺ = Q_{1:r} (Rᵀ)⁻¹ Pᵀ for full rank (eq. 4.11) and H = Q_{1:r} Q_{1:r}ᵀ (eq. 4.12). Float only.
    """
    _require_float("qr_basis", J)
    Jt = np.asarray(J, dtype=float).T
    Q, R, perm = scipy.linalg.qr(Jt, mode="economic", pivoting=True, check_finite=False)
    rank = int(np.count_nonzero(np.abs(np.diag(R)) > tol))
    signs = np.where(np.diag(R)[:rank] < 0, -1.0, 1.0)  # the thesis' positive diagonal
    return QrBasis(Q[:, :rank] * signs, R[:rank] * signs[:, None], perm, rank)


def shaped_projector(B: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Shaped projector H' = B T Bᵀ for an orthonormal basis B (eq. 4.2); N' = I − H'.

    Idempotent when T is; eigenvalues of T (in [0, 1]) scale the directions B O.
    """
    B, T = np.asarray(B), np.asarray(T)
    return B @ T @ B.T


def task_shaping_svd(J: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Singular-value shaping T = U A Uᵀ, A = diag(a) in the left singular vectors (sec. 4.1.6).

    ``a`` has H entries in [0, 1], ordered as the singular values (descending). Float only.
    """
    _require_float("task_shaping_svd", J, a)
    U = svd_basis(J).U
    return U @ np.diag(np.asarray(a, dtype=float)) @ U.T


def task_shaping_direction(a: np.ndarray) -> np.ndarray:
    """Task-direction shaping T = I A I = diag(a) (sec. 4.1.6, QRD basis): scales task rows."""
    a = np.asarray(a)
    if is_float_array(a):
        return np.diag(a)
    T = np.zeros((a.size, a.size), dtype=object)
    T.fill(a.flat[0] * 0.0)
    for k in range(a.size):
        T[k, k] = a[k]
    return T


def shaped_range_projector(
    J: np.ndarray,
    T: np.ndarray,
    W: np.ndarray | None = None,
    *,
    shaping: str = "wrench",
    eps: float = DEFAULT_EPS,
) -> np.ndarray:
    """Shaped (weighted) range projector of an operational-space task (eqs. 4.3 iii, 4.16, 4.17).

    ``shaping="wrench"``: H' = Jᵀ T (J^{W,+})ᵀ (= Jᵀ T (J W Jᵀ)⁻¹ J W, eq. 4.16; W = I: eq. 4.3).
    ``shaping="acceleration"``: H' = Jᵀ (J W Jᵀ)⁻¹ T J W (eq. 4.17 with W = M⁻¹); needs J of full
    row rank.

    Raises:
        LinAlgError: ``shaping="acceleration"`` and J W Jᵀ is singular.
    """
    J, T = np.asarray(J), np.asarray(T)
    if shaping == "wrench":
        return J.T @ T @ weighted_pinv(J, W, eps=eps).T
    if shaping == "acceleration":
        JW = J if W is None else J @ np.asarray(W)
        return J.T @ linalg.solve_spd(JW @ J.T, T @ JW)
    raise ValueError(
        f"shaped_range_projector: shaping must be 'wrench' or 'acceleration': {shaping}"
    )


def shaped_task_torque(
    J: np.ndarray,
    T: np.ndarray,
    F: np.ndarray,
    W: np.ndarray | None = None,
    *,
    eps: float = DEFAULT_EPS,
) -> np.ndarray:
    """Shaped operational-space task τ = H^W Jᵀ T F [N·m] (eqs. 4.3, 4.16).

    Computed as written (H^W Jᵀ = Jᵀ by eq. 2.26, so τ = Jᵀ T F = H' Jᵀ F: the three
    interpretations of sec. 4.1.3).
    """
    J, T, F = np.asarray(J), np.asarray(T), np.asarray(F)
    return range_projector(J, W, eps=eps) @ (J.T @ (T @ F))


def acceleration_shaped_task_torque(
    J: np.ndarray, M: np.ndarray, T: np.ndarray, xdd: np.ndarray
) -> np.ndarray:
    """Acceleration-shaped task τ = H^{M⁻¹} Jᵀ (J M⁻¹ Jᵀ)⁻¹ T ẍ [N·m] (eq. 4.17).

    Its effect on the task's own acceleration is J M⁻¹ τ = T ẍ (eq. 4.31). Needs J of full row
    rank.
    """
    J, M, T, xdd = np.asarray(J), np.asarray(M), np.asarray(T), np.asarray(xdd)
    Minv_Jt = linalg.solve_spd(M, J.T)
    Lambda_T_xdd = linalg.solve_spd(J @ Minv_Jt, T @ xdd)  # (J M⁻¹ Jᵀ)⁻¹ T ẍ
    return range_projector(J, linalg.inv_spd(M)) @ (J.T @ Lambda_T_xdd)


# ---------------------------------------------------------------------------------------------
# damped least squares as a shaped projector (eqs. 2.31, 4.14, 4.15, App. A/B)


def dls_nullspace(J: np.ndarray, z: float, W: np.ndarray | None = None) -> np.ndarray:
    """Damped-least-squares operator N_DLS = I − Jᵀ (J W Jᵀ + z² I)⁻¹ J W (eq. 2.31, Z = z² I)."""
    J = np.asarray(J)
    JW = J if W is None else J @ np.asarray(W)
    H = J.shape[0]
    G = JW @ J.T + (z * z) * _eye_like(H, J)
    return _eye_like(J.shape[1], J) - J.T @ linalg.solve_spd(G, JW)


def _dls_whitened(J, W):
    J = np.asarray(J, dtype=float)
    L = None if W is None else np.linalg.cholesky(np.asarray(W, dtype=float))
    X = J.T if L is None else L.T @ J.T  # X = Lᵀ Jᵀ; App. B turns the weighted case orthogonal
    return L, X


def _unwhiten_conjugate(L, S):
    """(Lᵀ)⁻¹ S Lᵀ."""
    if L is None:
        return S
    return scipy.linalg.solve_triangular(L, S @ L.T, lower=True, trans=1)


def dls_nullspace_svd(J: np.ndarray, z: float, W: np.ndarray | None = None) -> np.ndarray:
    """DLS as an SVD-shaped projector N' = I − V A Vᵀ, A⁻¹ = (S (1/z²) Sᵀ)⁻¹ + I (eq. 4.14).

    Hence a_k = s_k² / (s_k² + z²) on the singular vectors. Weighted via App. B (SVD of Lᵀ Jᵀ,
    N' = (Lᵀ)⁻¹ (I − V A Vᵀ) Lᵀ). Float only.
    """
    _require_float("dls_nullspace_svd", J, W)
    L, X = _dls_whitened(J, W)
    basis = svd_basis(X.T, tol=0.0)
    S = basis.s
    A_inv = np.diag(1.0 / (S * S / (z * z))) + np.eye(basis.rank)  # (S (1/z²) Sᵀ)⁻¹ + I
    A = np.linalg.inv(A_inv)
    V = basis.V
    return _unwhiten_conjugate(L, np.eye(X.shape[0]) - V @ A @ V.T)


def dls_nullspace_qr(J: np.ndarray, z: float, W: np.ndarray | None = None) -> np.ndarray:
    """DLS as a QR-shaped projector N' = I − Q A Qᵀ, A⁻¹ = (R (1/z²) Rᵀ)⁻¹ + I (eq. 4.15).

    R (r × H) from the pivoted QR of Jᵀ (eq. 4.9); A is a full r × r matrix here. Weighted via
    App. B. Float only.
    """
    _require_float("dls_nullspace_qr", J, W)
    L, X = _dls_whitened(J, W)
    basis = qr_basis(X.T, tol=0.0)
    R = basis.R
    A_inv = np.linalg.inv(R @ R.T / (z * z)) + np.eye(basis.rank)
    A = np.linalg.inv(A_inv)
    Q = basis.Q
    return _unwhiten_conjugate(L, np.eye(X.shape[0]) - Q @ A @ Q.T)


# ---------------------------------------------------------------------------------------------
# DynGHC: priority matrix, Alg. 2, Alg. 1 (eqs. 4.25–4.28)


def priority_matrix_check(Psi, K: int) -> np.ndarray:
    """Validates a priority matrix Ψ = [α_{i,j}] ∈ [0, 1]^{K×K} (eq. 4.25) and returns it.

    Row i holds task i's priorities: α_{i,j} = 1 projects task i into the nullspace of task j
    (j strictly higher), α_{i,j} = 0 leaves it unaffected (j strictly lower), α_{i,i} = 1
    removes task i.

    Raises:
        PriorityMatrixError: wrong shape, a NaN/inf or an entry outside [0, 1] (names it).
    """
    Psi = np.asarray(Psi)
    if Psi.shape != (K, K):
        raise PriorityMatrixError(
            f"priority matrix Psi must be {K}×{K} (one row and column per task), got shape "
            f"{Psi.shape}",
            value=Psi.shape,
        )
    values = values_of(Psi) if Psi.dtype == object else np.asarray(Psi, dtype=float)
    bad = ~(np.isfinite(values) & (values >= 0.0) & (values <= 1.0))
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise PriorityMatrixError(
            f"priority matrix Psi[{i}, {j}] = {float(values[i, j])!r} is not in [0, 1] "
            f"(alpha_{{{i},{j}}}; {int(bad.sum())} bad entr{'y' if bad.sum() == 1 else 'ies'})",
            index=(i, j),
            value=float(values[i, j]),
        )
    return Psi


def priority_diagonal(alpha_row, task_dims: Sequence[int]) -> np.ndarray:
    """The diagonal of A_i = blockdiag(α_{i,1} I_{m_1}, …, α_{i,K} I_{m_K}) (eq. 4.27)."""
    alpha_row = np.asarray(alpha_row)
    return np.repeat(alpha_row, np.asarray(task_dims, dtype=int))


def priority_sort_index(alpha_row, task_dims: Sequence[int]) -> np.ndarray:
    """Row order of Alg. 1 lines 3–5: descending α, stable (ties keep task, then row, order)."""
    values = values_of(np.asarray(alpha_row))
    return np.argsort(-np.repeat(values, np.asarray(task_dims, dtype=int)), kind="stable")


def modified_qr(X: np.ndarray, eps: float = DEFAULT_EPS):
    """Thesis Alg. 2, literally: Gram–Schmidt on the columns of X that skips dependent columns.

    A column whose residual norm R[i, i] is ≤ ``eps`` is skipped; the loop stops once r = n
    (= number of rows of X; the surplus columns). Line 10's R[j, i] ← Q[:, i]ᵀ X[:, k] is read as
    Q[:, j]ᵀ X[:, k] (the Gram–Schmidt coefficient; R's off-diagonal is not used by Alg. 1).
    Float or object (AutoDiffXd) arrays; the ε test is on the value.

    Returns:
        (Q, R, p, r): Q (n × r) orthonormal, R (r × r) upper triangular with X[:, p] = Q R,
        p (r,) the kept column indices, r the rank.
    """
    X = np.asarray(X)
    n, m = X.shape
    scalar_zero = X.flat[0] * 0.0 if X.size else 0.0
    Q = np.zeros((n, n), dtype=X.dtype if is_float_array(X) else object)
    R = np.zeros((n, n), dtype=Q.dtype)
    if Q.dtype == object:
        Q.fill(scalar_zero)
        R.fill(scalar_zero)
    p = np.zeros(n, dtype=int)
    i = 0
    for k in range(m):
        if i >= n:
            break
        q = np.array(X[:, k], copy=True)
        for j in range(i):
            R[j, i] = Q[:, j] @ X[:, k]
            q = q - Q[:, j] * (q @ Q[:, j])
        norm = np.sqrt(q @ q)
        R[i, i] = norm
        if _value(norm) > eps:
            Q[:, i] = q / norm
            p[i] = k
            i += 1
    return Q[:, :i], R[:i, :i], p[:i], i


def dynghc_projector(
    W: np.ndarray | None,
    alpha_row,
    J_aug: np.ndarray,
    task_dims: Sequence[int],
    eps: float = DEFAULT_EPS,
) -> np.ndarray:
    """Thesis Alg. 1: the W-weighted shaped projector N'_i = (Lᵀ)⁻¹ (I − Q_i A_isr Q_iᵀ) Lᵀ (4.28).

    Literal: A_i from α_{i,·} (eq. 4.27), stable descending sort of A_i and J_aug's rows,
    W = L Lᵀ, Alg. 2 on X = Lᵀ J_augsᵀ, A_isr = A_is[p]. ``W=None`` is W = I (GHC). Float or
    object arrays (the reference and the AutoDiffXd path of :func:`dynghc_combine`).

    Args:
        W: weighting (D × D SPD): M⁻¹ for DynGHC, ``None``/I for GHC.
        alpha_row: row i of Ψ (K entries in [0, 1]).
        J_aug: stacked Jacobians [J_1; …; J_K] (H × D).
        task_dims: m_1 … m_K (sum H).
        eps: Alg. 2's ε.
    """
    J_aug = np.asarray(J_aug)
    D = J_aug.shape[1]
    index = priority_sort_index(alpha_row, task_dims)
    A_s = priority_diagonal(alpha_row, task_dims)[index]
    J_s = J_aug[index]
    L = linalg.cholesky(np.asarray(W)) if W is not None else _eye_like(D, J_aug)
    Q, _, p, r = modified_qr(L.T @ J_s.T, eps)
    A_sr = A_s[p]
    inner = _eye_like(D, J_aug)
    if r:
        inner = inner - (Q * A_sr) @ Q.T
    return linalg.solve_triangular(L, inner @ L.T, lower=True, trans=True)


def _dynghc_combine_generic(Psi, J_aug, T, task_dims, W, eps) -> np.ndarray:
    """Σ_i N'_i τ_i by the literal Alg. 1 per task (object arrays: the AutoDiffXd path)."""
    total = None
    for i in range(len(task_dims)):
        N = dynghc_projector(W, Psi[i], J_aug, task_dims, eps)
        term = N @ T[:, i]
        total = term if total is None else total + term
    return total


class _Plan(NamedTuple):
    """Per-sort-order bookkeeping of the fast path (cached by the orders)."""

    groups: list  # per group: (rows (all candidates, sorted), their blocks, member tasks)
    m: int  # candidate slots per group (≤ D)
    gather: np.ndarray  # flat indices into the per-tick Gram matrix 𝔊, (ng, (m + K)²)
    pad: np.ndarray | None  # flat indices (into the gathered stack) of padding pivots
    diag: np.ndarray  # flat indices into the stack of the pivots, (ng·m,)
    g_kk: np.ndarray  # flat indices into 𝔊 of each slot's ‖x_k‖², (ng·m,)
    slots: np.ndarray  # rows of [J; τᵀ; 0] per slot (zero row: padding), then the K τ rows
    coefficients: np.ndarray  # (ng·m + K,): −R⁻¹ v per slot (written per tick), then ones
    a_task: np.ndarray  # (ng, m, K) task index for the A gather
    a_block: np.ndarray  # (ng, m, K) block index (K = the zero column: padding, non-members)
    rhs: np.ndarray  # (ng, m + K) right-hand sides [v_g; 0] of the triangular solves
    single: tuple | None  # one group: (J rows (slice or indices), B (m+K, D), diag, τ diag)


# Largest D for :func:`_single_group_kernel`: its loops beat the overhead of the LAPACK calls
# at primo bench dynghc's D = 7, 18, 34 (strict Ψ, interleaved with the LAPACK route in one
# process: 31 → 8, 41 → 16, 61 → 32 µs); its unblocked O(D³) Cholesky of M would lose to
# LAPACK's for large D.
_COMPILED_MAX_D = 40


@jit
def cholesky_lower_into(A, C) -> bool:
    """Lower C with A = C Cᵀ in place (A symmetric, its lower triangle read); False: not PD.

    The compiled kernels' one Cholesky (plain ``jit``: the float tick of DynGHC and the
    single-group shaped projection); the PIDC kernels keep theirs in
    ``primo.systems.controllers.pidc.contact``,
    compiled with fastmath and a scale-relative pivot test.
    """
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= C[j, k] * C[j, k]
        if not s > 0.0:
            return False
        c = np.sqrt(s)
        C[j, j] = c
        for r in range(j + 1, n):
            t = A[r, j]
            for k in range(j):
                t -= C[r, k] * C[j, k]
            C[r, j] = t / c
    return True


@jit
def _single_group_kernel(J_s, T, M, A_t, eps2, pivot_rtol, tau_out) -> int:
    """:meth:`DynGhcTorque._fast_single` in one compiled call (float, W = M⁻¹ or W = I).

    The same steps and tests: M = C_M C_Mᵀ, the whitened rows X = B C_M⁻ᵀ of B = [J_s; τᵀ]
    (X Xᵀ = B M⁻¹ Bᵀ; an empty M: W = I, X = B), 𝔊 = X Xᵀ + blockdiag(0, I) = C Cᵀ, the pivot
    test C_kk² > ε² + rtol ‖x_k‖² of every kept row (Alg. 2's ε), v = Σ_i a_i ∘ z_i from the
    factor's Zᵀ block, x = R⁻¹ v by back substitution and τ = J_sᵀ x + Σ_i τ_i (writes
    ``tau_out``). Returns 0, or 1 (M not positive definite) / 2 (a pivot failed): the caller
    then takes the LAPACK route, which raises or runs the exact ε-skipping group.
    """
    m, D = J_s.shape
    K = T.shape[1]
    n = m + K
    X = np.empty((n, D))
    for k in range(m):
        for d in range(D):
            X[k, d] = J_s[k, d]
    for i in range(K):
        for d in range(D):
            X[m + i, d] = T[d, i]
    if M.shape[0] > 0:
        C_M = np.zeros((D, D))  # lower Cholesky factor of M
        if not cholesky_lower_into(M, C_M):
            return 1
        for row in range(n):  # X Cᵀ_M = B: forward substitution per row
            for j in range(D):
                t = X[row, j]
                for k in range(j):
                    t -= C_M[j, k] * X[row, k]
                X[row, j] = t / C_M[j, j]
    G = np.empty((n, n))
    for a in range(n):
        for b in range(a + 1):
            t = 0.0
            for d in range(D):
                t += X[a, d] * X[b, d]
            G[a, b] = t
    for i in range(K):
        G[m + i, m + i] += 1.0
    norms2 = np.empty(m)
    for k in range(m):
        norms2[k] = G[k, k]
    C = np.zeros((n, n))  # lower Cholesky factor of 𝔊 (its lower triangle)
    if not cholesky_lower_into(G, C):
        return 2
    for k in range(m):
        if C[k, k] * C[k, k] <= norms2[k] * pivot_rtol + eps2:
            return 2
    x = np.empty(m)
    for j in range(m):  # −Σ_i a_i ∘ z_i (A_t holds −α)
        t = 0.0
        for i in range(K):
            t += A_t[i, j] * C[m + i, j]
        x[j] = t
    for j in range(m - 1, -1, -1):  # R x = v with R = C[:m, :m]ᵀ
        t = x[j]
        for k in range(j + 1, m):
            t -= C[k, j] * x[k]
        x[j] = t / C[j, j]
    for d in range(D):
        t = 0.0
        for i in range(K):
            t += T[d, i]
        for k in range(m):
            t += J_s[k, d] * x[k]
        tau_out[d] = t
    return 0


class DynGhcTorque:
    """Fast Σ_i N'_i τ_i of DynGHC (eq. 4.26 with Alg. 1, eq. 4.28) for the control loop.

    Exact to rounding with the literal Alg. 1/2 (same rows kept, the same ε test); N'_i is never
    formed. See the module docstring for the route and :func:`dynghc_projector` for the
    reference. Float inputs take the fast path; object (AutoDiffXd) inputs the literal algorithm.

    Args:
        task_dims: m_1 … m_K, the row counts of the K task Jacobians.
        num_velocities: D.
        eps: Alg. 2's ε (absolute, on the residual norm of a column of Lᵀ J_augᵀ).
        pivot_rtol: pivots d_k ≤ pivot_rtol · ‖x_k‖² (nearly dependent rows, where the Cholesky
            of a Gram matrix is inaccurate) send their group to the exact route.
    """

    _PLAN_CACHE_SIZE = 256

    def __init__(
        self,
        task_dims: Sequence[int],
        num_velocities: int,
        *,
        eps: float = DEFAULT_EPS,
        pivot_rtol: float = DEFAULT_PIVOT_RTOL,
    ):
        self.task_dims = tuple(int(m) for m in task_dims)
        if not self.task_dims or min(self.task_dims) < 1:
            raise ValueError(f"DynGhcTorque: task dimensions must be ≥ 1, got {self.task_dims}")
        self.K = len(self.task_dims)
        self.D = int(num_velocities)
        self.H = sum(self.task_dims)
        self.eps = float(eps)
        self.pivot_rtol = float(pivot_rtol)
        self._eps2 = self.eps * self.eps
        self._row_block = np.repeat(np.arange(self.K), self.task_dims)
        self._block_rows = np.split(np.arange(self.H), np.cumsum(self.task_dims)[:-1])
        H, K = self.H, self.K
        # Rows [J_aug; τᵀ; 0]: the whitened copy gives X = J L, the whitened torques, a zero row.
        self._rows = np.zeros((H + K + 1, self.D))
        n = H + K + 1
        self._trailing_diag = (H + np.arange(K)) * (n + 1)  # 𝔊's τ-block diagonal
        self._pad_value = max(1.0, 4.0 * self._eps2)  # padding pivots pass every test
        self._psi_ext = np.zeros((K, K + 1))
        self._no_weighting = np.zeros((0, 0))  # M of the compiled kernel for W = I
        self._plans: OrderedDict = OrderedDict()
        self._last_psi: bytes | None = None
        self._last = None  # (plan, A) for _last_psi
        self.fallbacks = 0  # groups that took the exact ε-skipping route (diagnostics)

    # -- plan --------------------------------------------------------------------------------

    def _orders(self, rows: list) -> tuple:
        """Per task, the blocks with α > 0 in Alg. 1's order (Python's sort is stable)."""
        K = self.K
        return tuple(
            tuple(sorted((j for j in range(K) if r[j] > 0.0), key=r.__getitem__, reverse=True))
            for r in rows
        )

    def _plan(self, orders: tuple) -> _Plan:
        plan = self._plans.get(orders)
        if plan is not None:
            self._plans.move_to_end(orders)
            return plan
        plan = self._make_plan(orders)
        self._plans[orders] = plan
        if len(self._plans) > self._PLAN_CACHE_SIZE:
            self._plans.popitem(last=False)
        return plan

    def _make_plan(self, orders: tuple) -> _Plan:
        # A task whose block order is a prefix of a longer one shares its factorization.
        group_orders: list[tuple] = []
        for o in sorted((o for o in set(orders) if o), key=len, reverse=True):
            if not any(g[: len(o)] == o for g in group_orders):
                group_orders.append(o)
        H, D, K = self.H, self.D, self.K
        n_all = H + K + 1
        groups, m = [], 1
        for o in group_orders:
            rows = np.concatenate([self._block_rows[b] for b in o])
            groups.append((rows, self._row_block[rows], []))
            m = max(m, min(rows.size, D))
        for i, o in enumerate(orders):
            if o:
                g = next(k for k, go in enumerate(group_orders) if go[: len(o)] == o)
                groups[g][2].append(i)
        ng, size = len(groups), m + K
        gather = np.empty((ng, size * size), dtype=np.intp)
        g_kk = np.empty((ng, m), dtype=np.intp)
        slots_all = np.full((ng, m), H + K, dtype=np.intp)
        a_task = np.zeros((ng, m, K), dtype=np.intp)
        a_block = np.full((ng, m, K), K, dtype=np.intp)
        pad = []
        for g, (rows, blocks, tasks) in enumerate(groups):
            take = min(rows.size, D)
            slots_all[g, :take] = rows[:take]
            index = np.concatenate([slots_all[g], H + np.arange(K)])
            gather[g] = (index[:, None] * n_all + index[None, :]).ravel()
            g_kk[g] = slots_all[g] * (n_all + 1)
            pad.extend(g * size * size + j * (size + 1) for j in range(take, m))
            for i in tasks:
                a_task[g, :take, i] = i
                a_block[g, :take, i] = blocks[:take]
        single = None
        if ng == 1:  # one group (a strict Ψ): the Gram matrix of its own rows, no gather
            take = min(groups[0][0].size, D)
            rows = slots_all[0, :take]
            contiguous = bool(np.array_equal(rows, np.arange(rows[0], rows[0] + take)))
            single = (
                slice(int(rows[0]), int(rows[0]) + take) if contiguous else rows,
                np.zeros((take + K, D)),
                np.arange(take) * (take + K + 1),
                (take + np.arange(K)) * (take + K + 1),
            )
        return _Plan(
            groups=groups,
            m=m,
            gather=gather,
            pad=np.asarray(pad, dtype=np.intp) if pad else None,
            diag=(np.arange(ng)[:, None] * size * size + np.arange(m) * (size + 1)).ravel(),
            g_kk=g_kk.ravel(),
            slots=np.concatenate([slots_all.ravel(), H + np.arange(K)]),
            coefficients=np.concatenate([np.zeros(ng * m), np.ones(K)]),
            a_task=a_task,
            a_block=a_block,
            rhs=np.zeros((ng, size)),
            single=single,
        )

    # -- evaluation --------------------------------------------------------------------------

    def __call__(self, Psi, jacobians, torques, *, M=None, W=None) -> np.ndarray:
        """τ = Σ_i N'_i τ_i [N·m] (eq. 4.26).

        Args:
            Psi: K × K priority matrix (eq. 4.25), rows = tasks.
            jacobians: the K task Jacobians (m_i × D each) or their stack J_aug (H × D).
            torques: the K task torques τ_i (D each) or a D × K matrix of them.
            M: joint-space inertia; the weighting is then W = M⁻¹ (DynGHC).
            W: an SPD weighting instead of M⁻¹; with neither, W = I (GHC).

        Raises:
            PriorityMatrixError: bad Ψ. ValueError: wrong sizes or both M and W.
            LinAlgError: M (or W) is not positive definite.
        """
        if M is not None and W is not None:
            raise ValueError(
                "DynGhcTorque: give the inertia M (W = M⁻¹) or a weighting W, not both"
            )
        H, D, K = self.H, self.D, self.K
        J = jacobians if isinstance(jacobians, np.ndarray) else _stack(jacobians)
        T = torques if isinstance(torques, np.ndarray) else np.column_stack(torques)
        if J.shape != (H, D) or T.shape != (D, K):
            raise ValueError(
                f"DynGhcTorque: expected J_aug {H}×{D} and torques {D}×{K}, got {J.shape}, "
                f"{T.shape}"
            )
        Psi = np.asarray(Psi)
        if object in (Psi.dtype, J.dtype, T.dtype) or not _is_float(M, W):
            priority_matrix_check(Psi, K)
            Wg = linalg.inv_spd(np.asarray(M)) if M is not None else W
            return _dynghc_combine_generic(Psi, J, T, self.task_dims, Wg, self.eps)
        return self._fast(Psi, J, T, M, W)

    def _fast(self, Psi, J, T, M, W) -> np.ndarray:
        K = self.K
        key = Psi.tobytes() if Psi.dtype == np.float64 else None
        if key is not None and key == self._last_psi and Psi.shape == (K, K):
            plan, A = self._last
        else:
            rows = Psi.tolist() if Psi.shape == (K, K) else None
            if rows is None or not all(0.0 <= x <= 1.0 for r in rows for x in r):
                priority_matrix_check(Psi, K)  # raises, naming the bad entry
            plan = self._plan(self._orders(rows))
            self._psi_ext[:, :K] = Psi
            A = -self._psi_ext[plan.a_task, plan.a_block]  # (ng, m, K): −α_i of each slot
            # one group: Aᵀ (K × m) in the layout of the factor's Z block
            A = (A, np.ascontiguousarray(A[0].T) if plan.single is not None else None)
            self._last_psi, self._last = key, (plan, A)
        if not plan.groups:  # every α is 0: N'_i = I
            return T.sum(axis=1)
        if plan.single is not None and W is None and self.D <= _COMPILED_MAX_D:
            # the compiled single group (else, or when it declines, LAPACK's route below)
            tau = np.empty(self.D)
            M_or_none = self._no_weighting if M is None else M
            if not _single_group_kernel(
                J[plan.single[0]], T, M_or_none, A[1], self._eps2, self.pivot_rtol, tau
            ):
                return tau
        U = L = None
        if M is not None:
            U, info = lapack.dpotrf(M, lower=0, clean=1)  # M = Uᵀ U, W = M⁻¹ = U⁻¹ U⁻ᵀ
            if info == 0:
                L, info = lapack.dtrtri(U, lower=0)  # L = U⁻¹: W = L Lᵀ
            if info != 0:
                raise linalg.LinAlgError("DynGhcTorque: the inertia M is not positive definite")
        elif W is not None:
            W = np.asarray(W, dtype=float)
            L = linalg.cholesky(W)
        if plan.single is not None:
            return self._fast_single(plan, A[1], Psi, J, T, U, W, L)
        return self._fast_groups(plan, A[0], Psi, J, T, U, W, L)

    @staticmethod
    def _gram(B: np.ndarray, L) -> np.ndarray:
        """B W Bᵀ = X Xᵀ with X = B L (L = None: W = I)."""
        X = B if L is None else B @ L
        # Xᵀ copied: numpy's X @ X.T takes the syrk route, slower at these sizes (as is a
        # dpotrs-based B (M⁻¹ Bᵀ), whose dtrsm is slow for many right-hand sides)
        return X @ X.T.copy()

    def _fast_single(self, plan: _Plan, A_t, Psi, J, T, U, W, L) -> np.ndarray:
        """One group (every task's α > 0 order is a prefix of one list, e.g. a strict stack).

        B = [J_s; τᵀ] (m + K rows), 𝔊 = B W Bᵀ + blockdiag(0, I) factored in place; its lower
        factor is [[Rᵀ, 0], [Zᵀ, ·]]; v = Σ_i a_i ∘ z_i; [R, Z; 0, ·] x = [v; 0] gives
        x = [R⁻¹ v; 0]; τ = Bᵀ [R⁻¹ v; 1].
        """
        rows, B, diag, tau_diag = plan.single
        m = B.shape[0] - self.K
        if isinstance(rows, slice):
            B[:m] = J[rows]
        else:
            np.take(J, rows, axis=0, out=B[:m])
        B[m:] = T.T
        gram = self._gram(B, L)
        gram_flat = gram.reshape(-1)
        gram_flat[tau_diag] += 1.0
        norms2 = gram_flat.take(diag)  # ‖x_k‖² before the in-place factorization
        factor, info = lapack.dpotrf(gram.T, lower=0, clean=0, overwrite_a=1)
        lower = factor.T  # C-order view: Rᵀ in [:m, :m], Zᵀ in [m:, :m]
        pivots = lower.reshape(-1).take(diag) if info == 0 else None
        if pivots is None or self._pivots_fail(pivots, norms2):
            tau = T.sum(axis=1)
            return tau - self._unwhiten(self._exact_group(plan, 0, J, T, U, W, Psi), U, W)
        rhs = plan.rhs[0]
        np.einsum("km,km->m", A_t, lower[m:, :m], out=rhs[:m])  # −Σ_i a_i ∘ z_i
        x, info = lapack.dtrtrs(factor, rhs, lower=0)  # Lᵀ x = [v; 0]: x = [R⁻¹ v; 0]
        x[m:] = 1.0
        return B.T @ x

    def _pivots_fail(self, pivots: np.ndarray, norms2: np.ndarray) -> bool:
        """Some d_k = R_kk² ≤ ε² + rtol ‖x_k‖² (a cheap bound first, then per pivot)."""
        smallest = float(pivots.min())
        if smallest * smallest > self._eps2 + self.pivot_rtol * float(norms2.max()):
            return False
        return bool((pivots * pivots <= norms2 * self.pivot_rtol + self._eps2).any())

    def _fast_groups(self, plan: _Plan, A, Psi, J, T, U, W, L) -> np.ndarray:
        """Several groups: one Gram matrix 𝔊 of [J; τᵀ; 0], a gathered principal block each."""
        H, K = self.H, self.K
        buf = self._rows
        buf[:H] = J
        buf[H:-1] = T.T
        # 𝔊 = [J; τᵀ; 0] W [J; τᵀ; 0]ᵀ + I on the τ block: each group factors the principal
        # submatrix [[G_s, Y_s], [Y_sᵀ, TᵀWT + I]] (Y_s = J_s W T); the top-right block of its
        # factor is Z = R⁻ᵀ J_s W T, and the trailing Schur complement Tᵀ L (I − Q Qᵀ) Lᵀ T + I ≻ 0.
        gram = self._gram(buf, L)
        gram.ravel()[self._trailing_diag] += 1.0
        m = plan.m
        size = m + K
        stack = gram.ravel().take(plan.gather).reshape(-1, size, size)
        if plan.pad is not None:
            stack.ravel()[plan.pad] = self._pad_value
        norms2 = gram.ravel().take(plan.g_kk)
        exact = []
        for g in range(len(plan.groups)):
            _, info = lapack.dpotrf(stack[g].T, lower=0, clean=0, overwrite_a=1)
            if info != 0:
                exact.append(g)
        # stack[g] holds Rᵀ in its lower triangle: pivots on the diagonal, Z in [m:, :m]ᵀ.
        # Pivots d_k = R_kk² must pass d_k > ε² + rtol ‖x_k‖² (⇒ Alg. 2's R_kk > ε, and not
        # nearly dependent); rows in between go to the exact route, which applies R_kk > ε.
        pivots = stack.ravel().take(plan.diag)
        if not exact and self._pivots_fail(pivots, norms2) or exact:
            failed = pivots * pivots <= norms2 * self.pivot_rtol + self._eps2
            exact = sorted(set(exact) | {int(k) // m for k in np.flatnonzero(failed)})
        rhs = plan.rhs
        np.einsum("gkm,gmk->gm", stack[:, m:, :m], A, out=rhs[:, :m])  # −Σ_i a_i ∘ z_i
        coefficients = plan.coefficients
        correction = None
        for g in range(len(plan.groups)):
            if exact and g in exact:
                coefficients[g * m : (g + 1) * m] = 0.0
                term = self._exact_group(plan, g, J, T, U, W, Psi)
                correction = term if correction is None else correction + term
            else:  # [R, Z; 0, ·] x = [v; 0] has x = [R⁻¹ v; 0]: the full factor, no copy
                coefficients[g * m : (g + 1) * m] = lapack.dtrtrs(stack[g].T, rhs[g], lower=0)[0][
                    :m
                ]
        # Σ_i τ_i − Σ_g J_pᵀ R⁻¹ v_g in one product over the gathered rows of [J; τᵀ; 0].
        tau = buf.take(plan.slots, axis=0).T @ coefficients
        if correction is not None:
            tau = tau - self._unwhiten(correction, U, W)
        return tau

    def _whitened(self, J, T, U, W) -> np.ndarray:
        """[X; (Lᵀτ)ᵀ] = [J; τᵀ] L with W = L Lᵀ (L = U⁻¹ for W = M⁻¹; L = I for W = I)."""
        rows = np.vstack([J, T.T])
        if U is not None:
            return scipy.linalg.solve_triangular(U, rows.T, lower=False, trans=1).T
        if W is not None:
            return rows @ linalg.cholesky(W)
        return rows

    def _unwhiten(self, correction: np.ndarray, U, W) -> np.ndarray:
        """(Lᵀ)⁻¹ y: Uᵀ y (W = M⁻¹), L⁻ᵀ y (W), y (W = I)."""
        if U is not None:
            return U.T @ correction
        if W is not None:
            return scipy.linalg.solve_triangular(
                linalg.cholesky(W), correction, lower=True, trans=1, check_finite=False
            )
        return correction

    def _exact_group(self, plan: _Plan, g: int, J, T, U, W, Psi) -> np.ndarray:
        """Σ_{i ∈ g} Q (a_i ∘ Qᵀ Lᵀ τ_i) (whitened) by the exact ε-skipping route (rank)."""
        self.fallbacks += 1
        H = self.H
        X = self._whitened(J, T, U, W)
        rows, blocks, tasks = plan.groups[g]
        kept, Q = _eps_skipping_basis(X[rows].T, self.eps, self.D, self.pivot_rtol)
        Psi = np.asarray(Psi, dtype=float)
        total = np.zeros(self.D)
        for i in tasks:
            a = Psi[i, blocks[kept]]
            total += Q @ (a * (Q.T @ X[H + i]))
        return total


def _eps_skipping_basis(Vc: np.ndarray, eps: float, D: int, rtol: float):
    """Alg. 2's row selection on the whitened columns Vc (D × n, sorted), blocked and exact.

    Residual vectors of the remaining columns w.r.t. the kept basis (classical Gram–Schmidt,
    twice), ``dpotrf`` of their Gram matrix accepts the leading columns whose pivots pass
    d > max(ε², rtol ‖x‖²); the first column that does not is decided by its own residual norm
    > ε (the test of Alg. 2). Stops at r = D.

    Returns:
        (kept positions (array), Q (D × r) orthonormal).
    """
    n = Vc.shape[1]
    norms2 = np.einsum("ij,ij->j", Vc, Vc)
    kept: list[int] = []
    Q = np.zeros((D, 0))
    pos = 0
    while pos < n and len(kept) < D:
        rest = Vc[:, pos:]
        if kept:
            rest = rest - Q @ (Q.T @ rest)
            rest = rest - Q @ (Q.T @ rest)
        take = min(n - pos, D - len(kept))
        c, info = lapack.dpotrf(rest[:, :take].T @ rest[:, :take], lower=0, clean=1)
        f = info - 1 if info > 0 else take
        d = np.diag(c)[:f] ** 2
        ok = d > np.maximum(eps * eps, rtol * norms2[pos : pos + f])
        k = int(np.argmin(ok)) if not ok.all() else f
        if k:
            Qk, _ = np.linalg.qr(rest[:, :k])
            Q = np.hstack([Q, Qk])
            kept.extend(range(pos, pos + k))
        pos += k
        if k == take or pos >= n:
            continue
        residual = rest[:, k]
        if k:
            residual = residual - Qk @ (Qk.T @ residual)
            residual = residual - Qk @ (Qk.T @ residual)
        if kept:  # reorthogonalize against everything kept so far
            residual = residual - Q @ (Q.T @ residual)
        norm = float(np.linalg.norm(residual))
        if norm > eps:
            Q = np.hstack([Q, (residual / norm)[:, None]])
            kept.append(pos)
        pos += 1
    return np.asarray(kept, dtype=np.intp), Q


def dynghc_combine(
    Psi,
    jacobians,
    torques,
    *,
    M: np.ndarray | None = None,
    W: np.ndarray | None = None,
    eps: float = DEFAULT_EPS,
) -> np.ndarray:
    """τ = Σ_i N'_i τ_i with the DynGHC projectors (eq. 4.26, Alg. 1); W = M⁻¹, W, or I.

    A one-shot wrapper of :class:`DynGhcTorque` (a controller keeps one instance: it caches the
    sort-order plans). ``jacobians`` is a list of the K task Jacobians.
    """
    dims = [np.asarray(J).shape[0] for J in jacobians]
    D = np.asarray(jacobians[0]).shape[1]
    return DynGhcTorque(dims, D, eps=eps)(Psi, jacobians, torques, M=M, W=W)
