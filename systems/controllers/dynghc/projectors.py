"""Weighted pseudoinverses, range/nullspace projectors and the Stack-of-Tasks nullspaces.

The projector kernels of thesis ch. 2.2 (eqs. 2.4, 2.17–2.29, App. B), the shaped augmented
nullspaces of the extended SoT (eq. 4.24) and thesis Alg. 2 (:func:`modified_qr`, the
rank-revealing Gram–Schmidt every rank decision follows). Each function cites its equation;
every kernel a controller calls has a float path (LAPACK) and a scalar-generic path (numpy
object arrays of ``AutoDiffXd``) with the value-dependent decisions (rank, ε tests) taken on
the float values (:func:`primo.systems.core.scalar.values_of`).

Conventions (shared by :mod:`primo.systems.controllers.dynghc.shaped_projectors`,
:mod:`primo.systems.controllers.dynghc.priority_projector` and
:mod:`primo.systems.controllers.dynghc.fast_torque`): J ∈ R^{H×D} (H task rows, D joints);
W ∈ R^{D×D} symmetric positive definite with the Cholesky factor W = L Lᵀ (App. B); ``W=None``
means W = I (orthogonal projectors). Rank decisions use an absolute threshold ``eps`` on the
Gram–Schmidt residual norm ‖(I − Q Qᵀ) x‖ of a column x of X = Lᵀ Jᵀ (thesis Alg. 2, "ε"); its
unit is that of the rows of J L.

API (signatures):

- ``weighted_pinv(J, W=None, *, eps=DEFAULT_EPS) -> J^{W,+}`` (eq. 2.4, B.1, B.2)
- ``range_projector(J, W=None, *, kind="torque", eps) -> H`` (eqs. 2.17, 2.23, 2.24, B.3, B.4)
- ``nullspace_projector(J, W=None, *, kind="torque", eps) -> N = I − H`` (eqs. 2.18, 2.23–2.26)
- ``successive_nullspaces(jacobians, W=None, *, eps) -> [N_1..N_K]`` (eq. 2.28)
- ``augmented_nullspaces(jacobians, W=None, *, eps) -> [N_1..N_K]`` (eq. 2.29)
- ``shaped_augmented_nullspaces(jacobians, shapings, W=None, *, eps) -> [N'_1..N'_K]``
  (eq. 4.24, extended SoT)
- ``modified_qr(X, eps=DEFAULT_EPS) -> (Q, R, p, r)``: thesis Alg. 2, literally
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.systems.core.scalar import is_float_array
from primo.systems.numerics import linalg

DEFAULT_EPS = 1e-6  # Alg. 2's ε: absolute threshold on the residual norm of a column of Lᵀ Jᵀ

__all__ = [
    "DEFAULT_EPS",
    "augmented_nullspaces",
    "modified_qr",
    "nullspace_projector",
    "range_projector",
    "shaped_augmented_nullspaces",
    "successive_nullspaces",
    "weighted_pinv",
]


# ---------------------------------------------------------------------------------------------
# small helpers


def _value(x) -> float:
    """The float value of a float or AutoDiffXd scalar."""
    return float(x) if isinstance(x, (float, int, np.floating)) else float(x.value())


def _is_float(*arrays) -> bool:
    return all(a is None or is_float_array(a) for a in arrays)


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

    Floats: column-pivoted Householder QR (:func:`primo.systems.numerics.linalg.range_basis`,
    rank = number of |R_ii| > ε); objects: Alg. 2. Only the span is used, so the column order
    does not matter.
    """
    if is_float_array(X):
        return linalg.range_basis(X, rtol=None, atol=eps, try_unpivoted=False).Q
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
    return linalg.eye_like(H.shape[0], H) - H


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
    N = linalg.eye_like(D, np.asarray(jacobians[0]))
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
    result = [linalg.eye_like(D, np.asarray(jacobians[0]))]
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
    result = [linalg.eye_like(D, np.asarray(jacobians[0]))]
    for i in range(1, len(jacobians)):
        J = _stack(jacobians[:i])
        T = linalg.block_diag(shapings[:i])
        result.append(linalg.eye_like(D, J) - J.T @ T @ weighted_pinv(J, W, eps=eps).T)
    return result


# ---------------------------------------------------------------------------------------------
# Alg. 2 (the rank decisions of every projector here and of Alg. 1)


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
