"""The compiled single-group step of DynGHC's fast torque (eq. 4.26, Alg. 1) from whitened rows.

:func:`_single_group_factored` is the part of
:func:`primo.systems.controllers.dynghc.fast_torque._single_group_kernel` after the whitening
X = B C_M⁻ᵀ, so that the fused forest tick (:mod:`primo.systems.controllers.dynghc.fused_tick`)
can pass rows whitened by the Cholesky factor of M it already has (one factorization of M per
tick) and get the same bits as the staged tick.
"""

from __future__ import annotations

import numpy as np

from primo.systems.numerics import compiled
from primo.systems.numerics.jit import jit

__all__ = ["_single_group_factored"]


@jit
def _single_group_factored(J_s, T, Xt, A_t, eps2, pivot_rtol, tau_out) -> int:
    """Σ_i N'_i τ_i of one group (eq. 4.26, Alg. 1) from the whitened rows X of B = [J_s; τᵀ].

    ``Xt`` = Xᵀ (D × (m + K)) with X = B C_M⁻ᵀ (M = C_M C_Mᵀ, W = M⁻¹) or B (W = I):
    𝔊 = X Xᵀ + blockdiag(0, I) = C Cᵀ, the pivot test C_kk² > ε² + rtol ‖x_k‖² of every kept
    row (Alg. 2's ε), v = Σ_i a_i ∘ z_i from the factor's Zᵀ block, x = R⁻¹ v and
    τ = J_sᵀ x + Σ_i τ_i (into ``tau_out``). Returns 0 or 2 (a pivot failed). The fused tick
    passes rows whitened by its task stage's factor.
    """
    m, D = J_s.shape
    K = T.shape[1]
    n = m + K
    scratch = np.empty(2 * n * n + 2 * m)  # one allocation: 𝔊, its factor, ‖x_k‖², v
    G = scratch[: n * n].reshape((n, n))
    for a in range(n):
        for b in range(a + 1):
            t = 0.0
            for d in range(D):
                t += Xt[d, a] * Xt[d, b]
            G[a, b] = t
    for i in range(K):
        G[m + i, m + i] += 1.0
    norms2 = scratch[2 * n * n : 2 * n * n + m]
    for k in range(m):
        norms2[k] = G[k, k]
    C = scratch[n * n : 2 * n * n].reshape((n, n))  # lower Cholesky factor of 𝔊
    C[:, :] = 0.0
    if not compiled.cholesky_lower_into(G, C, 0.0):
        return 2
    for k in range(m):
        if C[k, k] * C[k, k] <= norms2[k] * pivot_rtol + eps2:
            return 2
    rhs = scratch[2 * n * n + m :]
    for j in range(m):  # −Σ_i a_i ∘ z_i (A_t holds −α)
        t = 0.0
        for i in range(K):
            t += A_t[i, j] * C[m + i, j]
        rhs[j] = t
    x = compiled.solve_lower_t(C[:m, :m], rhs)  # R x = v with R = C[:m, :m]ᵀ
    for d in range(D):
        t = 0.0
        for i in range(K):
            t += T[d, i]
        for k in range(m):
            t += J_s[k, d] * x[k]
        tau_out[d] = t
    return 0
