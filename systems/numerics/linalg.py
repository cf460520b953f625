"""Scalar-generic dense linear algebra: LAPACK for floats, exact loops for AutoDiffXd.

Controllers must run under ``AutoDiffXd`` for Drake's ``Linearize`` (controller contract in
:mod:`primo.systems.controllers.interface`). numpy object arrays of AutoDiffXd support ``@`` but not
LAPACK, so
every factorization the controllers use lives here once, with two paths:

- float arrays → numpy/scipy LAPACK (the fast path of the control loop);
- object arrays (AutoDiffXd, Expression) → plain loop implementations of the same algorithm,
  which propagate derivatives exactly (no finite differences).

Decisions that depend on values (pivot order, rank thresholds) are taken on the float values
(:func:`primo.systems.core.scalar.values_of`) so both paths take the same branch.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from primo.systems.core.errors import PrimoError
from primo.systems.core.scalar import is_float_array, values_of


class LinAlgError(PrimoError, ArithmeticError):
    """A factorization failed (matrix not positive definite, singular system)."""


def _object_eye(n: int, template: np.ndarray) -> np.ndarray:
    zero = template.flat[0] * 0.0
    out = np.empty((n, n), dtype=object)
    out.fill(zero)
    for i in range(n):
        out[i, i] = zero + 1.0
    return out


def cholesky(A: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor L with A = L Lᵀ (A symmetric positive definite).

    Raises:
        LinAlgError: A is not positive definite (a pivot ≤ 0).
    """
    A = np.asarray(A)
    if is_float_array(A):
        # Direct LAPACK: numpy's wrapper costs ~10 µs per call on the small matrices here.
        L, info = lapack.dpotrf(A, lower=1, clean=1)
        if info != 0:
            raise LinAlgError(f"cholesky: matrix is not positive definite (LAPACK info {info})")
        return L
    n = A.shape[0]
    L = np.array(A * 0.0, dtype=object)
    for j in range(n):
        s = A[j, j] - np.dot(L[j, :j], L[j, :j]) if j else A[j, j]
        if values_of(np.array([s]))[0] <= 0.0:
            raise LinAlgError(f"cholesky: pivot {j} is not positive")
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = A[i, j] - np.dot(L[i, :j], L[j, :j]) if j else A[i, j]
            L[i, j] = t / L[j, j]
    return L


def solve_triangular(
    L: np.ndarray, B: np.ndarray, *, lower: bool = True, trans: bool = False
) -> np.ndarray:
    """Solves op(L) X = B for triangular L (op = transpose when ``trans``)."""
    L, B = np.asarray(L), np.asarray(B)
    if is_float_array(L) and is_float_array(B):
        return scipy.linalg.solve_triangular(
            L, B, lower=lower, trans=1 if trans else 0, check_finite=False
        )
    if trans:
        L, lower = L.T, not lower
    vector = B.ndim == 1
    X = np.array(B.reshape(B.shape[0], -1), dtype=object)
    n = L.shape[0]
    order = range(n) if lower else range(n - 1, -1, -1)
    for i in order:
        others = slice(0, i) if lower else slice(i + 1, n)
        X[i] = (X[i] - L[i, others] @ X[others]) / L[i, i]
    return X.reshape(-1) if vector else X


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solves (L Lᵀ) X = B given the lower Cholesky factor L."""
    if is_float_array(L) and is_float_array(B):
        X, info = lapack.dpotrs(L, B, lower=1)
        if info != 0:
            raise LinAlgError(f"cho_solve: LAPACK info {info}")
        return X
    return solve_triangular(L, solve_triangular(L, B, lower=True), lower=True, trans=True)


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solves A X = B for symmetric positive definite A (e.g. M v̇ = τ) via Cholesky."""
    return cho_solve(cholesky(A), B)


def inv_spd(A: np.ndarray) -> np.ndarray:
    """A⁻¹ for symmetric positive definite A (e.g. M⁻¹)."""
    A = np.asarray(A)
    L = cholesky(A)
    eye = np.eye(A.shape[0]) if is_float_array(A) else _object_eye(A.shape[0], A)
    return cho_solve(L, eye)


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solves A X = B for a square nonsingular A (LU with partial pivoting on the values).

    Raises:
        LinAlgError: A is singular to working precision.
    """
    A, B = np.asarray(A), np.asarray(B)
    if is_float_array(A) and is_float_array(B):
        try:
            return np.linalg.solve(A, B)
        except np.linalg.LinAlgError as error:
            raise LinAlgError(f"solve: {error}") from None
    n = A.shape[0]
    U = np.array(A, dtype=object)
    vector = B.ndim == 1
    X = np.array(B.reshape(n, -1), dtype=object)
    scale = np.max(np.abs(values_of(A))) if n else 1.0
    for k in range(n):
        pivot = k + int(np.argmax(np.abs(values_of(U[k:, k]))))
        if abs(values_of(np.array([U[pivot, k]]))[0]) <= 1e-14 * max(scale, 1e-300):
            raise LinAlgError(f"solve: matrix is singular (column {k})")
        if pivot != k:
            U[[k, pivot]] = U[[pivot, k]]
            X[[k, pivot]] = X[[pivot, k]]
        for i in range(k + 1, n):
            factor = U[i, k] / U[k, k]
            U[i, k:] = U[i, k:] - factor * U[k, k:]
            X[i] = X[i] - factor * X[k]
    X = solve_triangular(U, X, lower=False)
    return X.reshape(-1) if vector else X


def qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reduced QR, A = Q R with Q (m × k) orthonormal columns, R (k × n), k = min(m, n).

    The object path is Householder with the reflector signs chosen from the values, so it
    matches LAPACK's factorization (up to the sign convention, which both fix as R_ii's
    sign = −sign(a_ii) of the reflected column).
    """
    A = np.asarray(A)
    if is_float_array(A):
        return np.linalg.qr(A, mode="reduced")
    m, n = A.shape
    k = min(m, n)
    R = np.array(A, dtype=object)
    Q = _object_eye(m, A)
    for j in range(k):
        x = R[j:, j]
        xv = values_of(x)
        if np.linalg.norm(xv) == 0.0:  # nothing to reflect (and √0 would give inf derivatives)
            continue
        norm_x = np.sqrt(np.dot(x, x))
        sign = 1.0 if xv[0] >= 0 else -1.0
        v = np.array(x, dtype=object)
        v[0] = v[0] + sign * norm_x
        vv = np.dot(v, v)
        # Apply H = I − 2 v vᵀ / (vᵀv) to R (rows j:) and accumulate Q = Q H.
        R[j:, :] = R[j:, :] - np.outer(v, (2.0 / vv) * (v @ R[j:, :]))
        Q[:, j:] = Q[:, j:] - np.outer(Q[:, j:] @ v, (2.0 / vv) * v)
    return Q[:, :k], R[:k, :]


def block_diag(blocks) -> np.ndarray:
    """blockdiag(B_1 … B_n) of square blocks, float (scipy) or object (AutoDiffXd) entries."""
    arrays = [np.asarray(b) for b in blocks]
    if all(a.dtype != object for a in arrays):
        return scipy.linalg.block_diag(*[a.astype(float) for a in arrays])
    sizes = [a.shape[0] for a in arrays]
    out = np.zeros((sum(sizes), sum(sizes)), dtype=object)
    start = 0
    for a, n in zip(arrays, sizes):
        out[start : start + n, start : start + n] = a
        start += n
    return out


def norm(x: np.ndarray):
    """‖x‖ for float or AutoDiffXd vectors; at x = 0 the derivatives are 0 (√ would give NaN)."""
    x = np.asarray(x)
    if x.dtype != object:
        return float(np.sqrt(x @ x))
    values = values_of(x)
    if values is not None and not np.any(values):
        return x[0] * 0.0
    return np.sqrt(x @ x)
