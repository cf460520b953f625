"""The compiled (numba) dense kernels: Householder QR of rows, Cholesky, solves, Jacobi eigen.

The float building blocks that primo's fused kernels (the PIDC tick in
:mod:`primo.systems.controllers.pidc.contact`, DynGHC's single group and forest tick in
:mod:`primo.systems.controllers.dynghc`, the grasp estimator in
:mod:`primo.systems.monitors.estimators`) call from inside compiled code, once. Outside compiled
code use :mod:`primo.systems.numerics.linalg` (LAPACK for floats, exact loops for AutoDiffXd):
these are the same algorithms, for small matrices where a LAPACK call's overhead dominates.

Conventions: L lower triangular (only its lower triangle is read); the Householder QR follows
LAPACK's dgeqr2/dlarfg reflector convention (R_jj = −sign(a_jj)‖x‖), so its Q and R equal
LAPACK's to rounding. All kernels take float64 arrays and are decorated with
:data:`primo.systems.numerics.jit.njit` (one cache that follows the sources).
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.numerics.jit import njit

# A Cholesky pivot d_j ≤ this · max_i K_ii: K singular to within roundoff, e.g. a task
# direction the contacts fix (Λ_c⁻¹ = J W_c Jᵀ loses rank).
CHOLESKY_PIVOT_RTOL = 1e-12


@njit
def householder_rows(A, taus):
    """In place: Householder QR of Aᵀ whose columns are the rows of A (k × n, k ≤ n).

    LAPACK's dgeqr2/dlarfg convention: afterwards A[j, :j] holds R[:j, j], A[j, j] = R_jj = β_j
    and A[j, j + 1:] the reflector v_j (v_j[j] = 1 implied), H_j = I − τ_j v_j v_jᵀ.

    Args:
        A: k × n, the rows to factorize (overwritten).
        taus: k, receives τ_j (0 for a row that needs no reflection).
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
def householder_q(A, taus, ncols):
    """The first ``ncols`` columns of Q = H₀H₁⋯H_{k−1} (n × ncols) from :func:`householder_rows`.

    Compact WY form Q = I − V T Vᵀ (T upper triangular, as LAPACK's dlarft).

    Args:
        A: the factorized rows of :func:`householder_rows` (k × n).
        taus: their τ_j (k).
        ncols: how many columns of Q (k for the range basis Q₁, n for the full Q).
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
def qr_of_rows(J):
    """(A, τ, min |R_jj|, max |R_jj|): :func:`householder_rows` of a copy of J (m × D).

    Args:
        J: the rows (m × D, m ≤ D), not modified.
    """
    m = J.shape[0]
    A = J.copy()
    taus = np.empty(m)
    householder_rows(A, taus)
    d_min, d_max = np.inf, 0.0
    for j in range(m):
        d = abs(A[j, j])
        d_min, d_max = min(d_min, d), max(d_max, d)
    return A, taus, d_min, d_max


@njit
def cholesky_lower_into(A, C, pivot_rtol) -> bool:
    """Lower C with A = C Cᵀ in place (A symmetric, its lower triangle read); False: singular.

    Singular: a pivot d_j ≤ 0, or d_j ≤ ``pivot_rtol`` · max_i A_ii, i.e. zero to within
    roundoff of A's scale (a pivot that is positive by roundoff alone would give a factor whose
    solves are ~1e16 times too large). ``pivot_rtol`` = 0 is the plain positivity test. C's
    strict upper triangle is not written (pass zeros); on False C is partly written.

    Args:
        A: n × n symmetric (lower triangle read).
        C: n × n output.
        pivot_rtol: relative pivot floor (:data:`CHOLESKY_PIVOT_RTOL` or 0).
    """
    n = A.shape[0]
    floor = 0.0
    if pivot_rtol > 0.0:
        scale = 0.0
        for j in range(n):
            scale = max(scale, A[j, j])
        floor = pivot_rtol * scale
    for j in range(n):
        d = A[j, j]
        for c in range(j):
            d -= C[j, c] * C[j, c]
        if not (d > 0.0 and d > floor):
            return False
        d = math.sqrt(d)
        C[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for c in range(j):
                s -= C[i, c] * C[j, c]
            C[i, j] = s / d
    return True


@njit
def cholesky_lower(K, pivot_rtol):
    """(L, ok): the lower Cholesky factor of K; ok False if K is singular.

    The pivot test is :func:`cholesky_lower_into`'s.

    Args:
        K: n × n symmetric (lower triangle read).
        pivot_rtol: relative pivot floor (:data:`CHOLESKY_PIVOT_RTOL` or 0).
    """
    L = np.zeros(K.shape)
    ok = cholesky_lower_into(K, L, pivot_rtol)
    return L, ok


@njit
def solve_lower_into(L, x):
    """In place x ← L⁻¹x (L lower triangular, x a vector; e.g. a row of X in X Lᵀ = B)."""
    n = L.shape[0]
    for i in range(n):
        for c in range(i):
            x[i] -= L[i, c] * x[c]
        x[i] /= L[i, i]


@njit
def solve_lower(L, b):
    """L⁻¹b (L lower triangular, b a vector)."""
    x = b.copy()
    solve_lower_into(L, x)
    return x


@njit
def solve_lower_columns(L, B):
    """L⁻¹B (L lower triangular, B a matrix)."""
    X = B.copy()
    solve_lower_columns_into(L, X)
    return X


@njit
def solve_lower_t(L, b):
    """L⁻ᵀb (L lower triangular; = R⁻¹b for the upper triangular R = Lᵀ)."""
    x = b.copy()
    solve_lower_t_into(L, x)
    return x


@njit
def solve_lower_columns_into(L, X):
    """In place X ← L⁻¹X (L lower triangular, X a matrix; :func:`solve_lower_columns`)."""
    n, k = X.shape
    for i in range(n):
        for c in range(i):
            f = L[i, c]
            for j in range(k):
                X[i, j] -= f * X[c, j]
        f = 1.0 / L[i, i]
        for j in range(k):
            X[i, j] *= f


@njit
def solve_lower_t_into(L, x):
    """In place x ← L⁻ᵀx (L lower triangular; :func:`solve_lower_t` without a copy)."""
    n = L.shape[0]
    for i in range(n - 1, -1, -1):
        for c in range(i + 1, n):
            x[i] -= L[c, i] * x[c]
        x[i] /= L[i, i]


@njit
def cho_solve_into(L, x):
    """In place x ← (LLᵀ)⁻¹x from the lower Cholesky factor L (:func:`cho_solve`, no copies)."""
    solve_lower_into(L, x)
    solve_lower_t_into(L, x)


@njit
def cho_solve(L, b):
    """(LLᵀ)⁻¹b from the lower Cholesky factor L."""
    return solve_lower_t(L, solve_lower(L, b))


@njit
def spd_inverse_from_factor(C):
    """(C Cᵀ)⁻¹ (symmetric) from the lower Cholesky factor C: C⁻ᵀ C⁻¹."""
    n = C.shape[0]
    C_inv = np.zeros((n, n))
    for j in range(n):
        C_inv[j, j] = 1.0 / C[j, j]
        for r in range(j + 1, n):
            t = 0.0
            for k in range(j, r):
                t -= C[r, k] * C_inv[k, j]
            C_inv[r, j] = t / C[r, r]
    inverse = np.empty((n, n))
    for a in range(n):
        for b in range(a + 1):
            t = 0.0
            for k in range(a, n):
                t += C_inv[k, a] * C_inv[k, b]
            inverse[a, b] = t
            inverse[b, a] = t
    return inverse


@njit
def symmetric_eigen_jacobi(A):
    """(eigenvalues, eigenvectors as columns) of a small symmetric matrix (cyclic Jacobi, numba).

    Rotations until the off-diagonal part is below 1e-15 of the Frobenius norm (≤ 30 sweeps;
    quadratic convergence, 4 × 4 needs ≈ 5). Eigenvalues in no particular order.

    Args:
        A: n × n symmetric (not modified).
    """
    n = A.shape[0]
    A = A.copy()
    V = np.eye(n)
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j] * A[i, j]
    tol = 1e-30 * max(scale, 1e-300)
    for _ in range(30):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if off <= tol:
            break
        for p in range(n):
            for q in range(p + 1, n):
                if A[p, q] == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * A[p, q])
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # A ← A J (columns p, q)
                    akp, akq = A[k, p], A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):  # A ← Jᵀ A (rows p, q)
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                for k in range(n):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq
    w = np.empty(n)
    for i in range(n):
        w[i] = A[i, i]
    return w, V
