"""Scalar-generic dense linear algebra: LAPACK for floats, exact loops for AutoDiffXd.

Controllers must run under ``AutoDiffXd`` for Drake's ``Linearize`` (controller contract in
:mod:`primo.systems.controllers.interface`). numpy object arrays of AutoDiffXd support ``@`` but
not LAPACK, so every factorization the controllers use lives here once, with two paths:

- float arrays → LAPACK (scipy's wrappers called directly: the fast path of the control loop);
- object arrays (AutoDiffXd, Expression) → plain loop implementations of the same algorithm,
  which propagate derivatives exactly (no finite differences).

The third path, compiled loops for the fused numba kernels, is
:mod:`primo.systems.numerics.compiled` (the same algorithms).

Decisions that depend on values (pivot order, rank thresholds) are taken on the float values
(:func:`primo.systems.core.scalar.values_of`) so both paths take the same branch.

Building blocks: Cholesky (:func:`cholesky`, :func:`cholesky_info`), triangular solves and
inverses (:func:`solve_triangular`, :func:`triangular_inverse`), SPD solves and inverses
(:func:`cho_solve`, :func:`solve_spd`, :func:`inv_spd`), LU (:func:`solve`), Householder QR
(:func:`qr`, the packed LAPACK factors :func:`householder_qr` / :func:`householder_q`) and the
rank-revealing helpers built on it (:func:`range_basis` → :class:`RangeBasis`,
:func:`pivoted_rank`, :func:`full_column_rank_pinv`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from pydrake.autodiffutils import AutoDiffXd
from scipy.linalg import lapack

from primo.systems.core.errors import PrimoError
from primo.systems.core.scalar import is_float_array, values_of

_dpotrf, _dpotrs, _dtrtrs, _dtrtri = lapack.dpotrf, lapack.dpotrs, lapack.dtrtrs, lapack.dtrtri
_dgeqrf, _dgeqp3, _dorgqr = lapack.dgeqrf, lapack.dgeqp3, lapack.dorgqr


class LinAlgError(PrimoError, ArithmeticError):
    """A factorization failed (matrix not positive definite, singular system)."""


def _object_eye(n: int, template: np.ndarray) -> np.ndarray:
    zero = template.flat[0] * 0.0
    out = np.empty((n, n), dtype=object)
    out.fill(zero)
    for i in range(n):
        out[i, i] = zero + 1.0
    return out


_EYES: dict[int, np.ndarray] = {}  # read-only float identities (one per size)


def eye(n: int) -> np.ndarray:
    """A read-only n × n float identity, allocated once per size (LAPACK copies its inputs)."""
    out = _EYES.get(n)
    if out is None:
        out = _EYES[n] = np.eye(n)
        out.flags.writeable = False
    return out


def eye_like(n: int, template: np.ndarray) -> np.ndarray:
    """The n × n identity in the scalar type of ``template`` (float, or AutoDiffXd objects)."""
    if is_float_array(template):
        return np.eye(n)
    return _object_eye(n, template)


def uniform_scalars(A: np.ndarray) -> np.ndarray:
    """An object array whose entries are all AutoDiffXd (floats promoted), else A unchanged.

    Object arrays often mix floats (np.eye, zeros) with AutoDiffXd entries;
    :func:`primo.systems.core.scalar.values_of` and :func:`qr` look at the first entry's type
    only, so the generic paths promote the floats first. All-float object arrays become float.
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


def cholesky_info(A: np.ndarray, *, lower: bool = True, overwrite: bool = False, clean=True):
    """(factor, info): LAPACK's dpotrf of a float A, without raising (info > 0: not PD).

    For the control loop's own decisions on a failed factorization; ``overwrite`` factors a
    Fortran-ordered A in place, ``clean=False`` leaves the other triangle as it was.

    Args:
        A: float symmetric matrix (the ``lower`` triangle is read).
        lower: L with A = L Lᵀ (else U with A = Uᵀ U).
        overwrite: allow LAPACK to factor A in place.
        clean: zero the other triangle of the factor.
    """
    return _dpotrf(A, lower=1 if lower else 0, clean=1 if clean else 0, overwrite_a=int(overwrite))


def cholesky(A: np.ndarray, *, pivot_rtol: float = 0.0) -> np.ndarray:
    """Lower Cholesky factor L with A = L Lᵀ (A symmetric positive definite).

    Args:
        A: symmetric matrix (its lower triangle is read), float or AutoDiffXd objects.
        pivot_rtol: also refuse a pivot d_j = L_jj² ≤ pivot_rtol · max_i A_ii (zero to within
            roundoff; :data:`primo.systems.numerics.compiled.CHOLESKY_PIVOT_RTOL`, the test of
            the compiled :func:`primo.systems.numerics.compiled.cholesky_lower_into`).

    Raises:
        LinAlgError: A is not positive definite (a pivot ≤ 0, or below the ``pivot_rtol`` floor).
    """
    A = np.asarray(A)
    if is_float_array(A):
        # Direct LAPACK: numpy's wrapper costs ~10 µs per call on the small matrices here.
        L, info = _dpotrf(A, lower=1, clean=1)
        if info != 0:
            raise LinAlgError(f"cholesky: matrix is not positive definite (LAPACK info {info})")
    else:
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
    if pivot_rtol > 0.0 and A.size:
        pivots = values_of(np.diag(L)) ** 2
        if np.any(pivots <= pivot_rtol * np.max(values_of(np.diag(A)))):
            raise LinAlgError("cholesky: a pivot is zero to within roundoff")
    return L


def solve_triangular(
    L: np.ndarray, B: np.ndarray, *, lower: bool = True, trans: bool = False
) -> np.ndarray:
    """Solves op(L) X = B for triangular L (op = transpose when ``trans``).

    Only the ``lower`` (else upper) triangle of L is read, so a packed LAPACK factor (reflectors
    in the other triangle) may be passed. Floats: LAPACK's dtrtrs (scipy's ``solve_triangular``
    calls the same routine, ~10× slower per call at these sizes).

    Raises:
        LinAlgError: a zero on the diagonal (float path).
    """
    L, B = np.asarray(L), np.asarray(B)
    if is_float_array(L) and is_float_array(B):
        if B.size == 0:
            return np.zeros(B.shape)
        X, info = _dtrtrs(L, B, lower=1 if lower else 0, trans=1 if trans else 0)
        if info != 0:
            raise LinAlgError(f"solve_triangular: singular triangular matrix (LAPACK info {info})")
        return X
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


def triangular_inverse(T: np.ndarray, *, lower: bool = True) -> np.ndarray:
    """T⁻¹ of a float triangular T (LAPACK dtrtri; only the ``lower`` or upper triangle read).

    Raises:
        LinAlgError: a zero on the diagonal.
    """
    inverse, info = _dtrtri(T, lower=1 if lower else 0)
    if info != 0:
        raise LinAlgError(f"triangular_inverse: singular triangular matrix (LAPACK info {info})")
    return inverse


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solves (L Lᵀ) X = B given the lower Cholesky factor L."""
    if is_float_array(L) and is_float_array(B):
        X, info = _dpotrs(L, B, lower=1)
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
    identity = eye(A.shape[0]) if is_float_array(A) else _object_eye(A.shape[0], A)
    return cho_solve(L, identity)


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
        if A.size == 0:
            return np.linalg.qr(A, mode="reduced")
        packed, tau = householder_qr(A)
        k = min(A.shape)
        return householder_q(packed[:, :k], tau[:k]), np.triu(packed[:k, :])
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


def householder_qr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(packed, τ): LAPACK's dgeqrf of a float A (m × n): R in the upper triangle, reflectors below.

    Args:
        A: float matrix (not modified).
    """
    packed, tau, _, _ = _dgeqrf(A)
    return packed, tau


def householder_q(packed: np.ndarray, tau: np.ndarray, *, overwrite: bool = False) -> np.ndarray:
    """Q (m × k) = H₀⋯H_{k−1} from the first k reflectors of :func:`householder_qr` (dorgqr).

    Args:
        packed: the first k columns of the packed factor (m × k; pad with zero columns for more
            columns of Q, e.g. the full m × m Q).
        tau: the k reflector scalars.
        overwrite: allow LAPACK to form Q in ``packed`` (Fortran order).
    """
    Q, _, _ = _dorgqr(packed, tau, overwrite_a=int(overwrite))
    return Q


def pivoted_rank(d: np.ndarray, threshold: float) -> int:
    """The rank of a column-pivoted QR: the pivots |R_jj| (non-increasing) before the first ≤ it.

    Args:
        d: |R_jj| in pivot order.
        threshold: the largest value that counts as zero.
    """
    failing = np.flatnonzero(d <= threshold)
    return int(failing[0]) if failing.size else d.size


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
            X = solve_triangular(self.R_packed, QtZ, lower=False)
        else:  # R full row rank: R⁺ = Qg Rg⁻ᵀ with Rᵀ = Qg Rg
            Qg, Rg = qr(uniform_scalars(self.R.T))
            X = Qg @ solve_triangular(Rg, QtZ, lower=False, trans=True)
        out = np.zeros((n,) + Z.shape[1:], dtype=X.dtype)
        out[self.perm] = X
        return out


def range_basis(
    A: np.ndarray, *, rtol: float | None = 1e-9, atol: float = 0.0, try_unpivoted=True
) -> RangeBasis:
    """Householder QR of A truncated at its numerical rank (column pivoting when needed).

    The rank is the number of pivots with |R_jj| > max(rtol·|R_00|, atol) (|R_jj| of a pivoted
    QR is the norm of the chosen remaining column, non-increasing). With ``try_unpivoted`` a
    tall A (m ≥ n) is first factorized without pivoting; if every |R_jj| passes the same test
    against max |R_jj| the columns are independent and that factorization is used (perm = id,
    rank = n), otherwise the pivoted QR decides the rank. Float arrays use LAPACK (dgeqrf,
    dgeqp3, dorgqr); object arrays (AutoDiffXd) the same algorithms in loops, pivots and tests
    on the values, so both paths take the same branch.

    Args:
        A: m × n, float or AutoDiffXd objects (mixed entries are promoted).
        rtol: relative pivot tolerance (``None``: 0).
        atol: absolute pivot tolerance.
        try_unpivoted: try the unpivoted QR first (tall A).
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
            packed, tau = householder_qr(A)
            d = np.abs(packed.diagonal())
        else:
            Q, R = qr(A)
            d = np.abs(np.diag(values_of(R)))
        if d.min() > max(rtol * d.max(), atol):
            if floats:
                Q = householder_q(packed, tau)
                R = packed[:n, :]
            return RangeBasis(Q, R, np.arange(n), n, (m, n))
    if floats:
        packed, jpvt, tau, _, _ = _dgeqp3(A)
        d = np.abs(packed.diagonal())
        rank = pivoted_rank(d, max(rtol * d[0], atol))
        Q = np.zeros((m, 0)) if rank == 0 else householder_q(packed[:, :rank], tau[:rank])
        return RangeBasis(Q, packed[:rank, :], jpvt - 1, rank, (m, n))
    return _householder_pivoted(A, rtol, atol)


def _householder_pivoted(A: np.ndarray, rtol: float, atol: float) -> RangeBasis:
    """The object path of :func:`range_basis`'s pivoted QR (LAPACK dgeqp3's pivoting rule)."""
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


def full_column_rank_pinv(A: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """A⁺ = R⁻¹Qᵀ for A = QR (unpivoted) of full column rank.

    Args:
        A: m × n (m ≥ n), float or AutoDiffXd objects.
        rtol: a pivot |R_jj| ≤ rtol · max |R_jj| means rank < n.

    Raises:
        LinAlgError: A does not have full column rank (the message lists |R_jj|).
    """
    Q, R = qr(uniform_scalars(A))
    d = np.abs(np.diag(values_of(R)))
    if d.size and d.min() <= rtol * max(d.max(), 1e-300):
        raise LinAlgError(f"does not have full rank {np.shape(A)[1]} (|R_jj| = {d})")
    return solve_triangular(R, Q.T, lower=False)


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
