"""DynGHC's control-loop fast path: τ = Σ_i N'_i τ_i without forming N'_i (eq. 4.26).

:class:`DynGhcTorque` computes the prioritized sum of eq. 4.26 with the projectors of thesis
Alg. 1 / eq. 4.28 exactly to rounding (the same rows kept, Alg. 2's ε test), for the float
control tick; object (AutoDiffXd) inputs take the literal Alg. 1 of
:func:`primo.systems.controllers.dynghc.priority_projector.dynghc_projector`. Conventions (J,
W = L Lᵀ, ``eps``) as in :mod:`primo.systems.controllers.dynghc.projectors`.

API (signatures):

- ``DynGhcTorque(task_dims, num_velocities, *, eps, pivot_rtol)``: the control-loop fast path,
  ``__call__(Psi, jacobians, torques, *, M=None, W=None) -> τ = Σ N'_i τ_i`` (eq. 4.26); with
  ``M`` the weighting is W = M⁻¹ (DynGHC), with ``W`` that matrix, with neither W = I (GHC)
- ``dynghc_combine(Psi, jacobians, torques, *, M=None, W=None, eps) -> τ``: the same as a function

Rows with α_{i,j} = 0 come last in Alg. 1's stable sort and have A = 0; Gram–Schmidt is
sequential, so they change neither the kept earlier columns nor Q A Qᵀ: the fast path drops
them.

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

from primo.systems.controllers.dynghc.priority_projector import (
    _dynghc_combine_generic,
    priority_matrix_check,
)
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS, _is_float, _stack
from primo.systems.controllers.dynghc.single_group_kernel import _single_group_factored
from primo.systems.numerics import compiled, linalg
from primo.systems.numerics.jit import jit

DEFAULT_PIVOT_RTOL = 1e-6  # fast path: pivots below this fraction of ‖x‖² take the exact route

__all__ = [
    "DEFAULT_PIVOT_RTOL",
    "DynGhcTorque",
    "dynghc_combine",
]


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
def _single_group_kernel(J_s, T, M, A_t, eps2, pivot_rtol, tau_out) -> int:
    """:meth:`DynGhcTorque._fast_single` in one compiled call (float, W = M⁻¹ or W = I).

    The same steps and tests: M = C_M C_Mᵀ, the whitened rows X = B C_M⁻ᵀ of B = [J_s; τᵀ]
    (an empty M: W = I, X = B), then :func:`_single_group_factored`. Returns 0, or 1 (M not
    positive definite) / 2 (a pivot failed): the caller then takes the LAPACK route.
    """
    m, D = J_s.shape
    K = T.shape[1]
    n = m + K
    Bt = np.empty((D, n))  # Bᵀ
    for d in range(D):
        for k in range(m):
            Bt[d, k] = J_s[k, d]
        for i in range(K):
            Bt[d, m + i] = T[d, i]
    if M.shape[0] == 0:
        return _single_group_factored(J_s, T, Bt, A_t, eps2, pivot_rtol, tau_out)
    C_M = np.zeros((D, D))  # lower Cholesky factor of M
    if not compiled.cholesky_lower_into(M, C_M, 0.0):
        return 1
    Xt = compiled.solve_lower_columns(C_M, Bt)  # Xᵀ = C_M⁻¹ Bᵀ: X C_Mᵀ = B
    return _single_group_factored(J_s, T, Xt, A_t, eps2, pivot_rtol, tau_out)


class DynGhcTorque:
    """Fast Σ_i N'_i τ_i of DynGHC (eq. 4.26 with Alg. 1, eq. 4.28) for the control loop.

    Exact to rounding with the literal Alg. 1/2 (same rows kept, the same ε test); N'_i is never
    formed. See the module docstring for the route and
    :func:`primo.systems.controllers.dynghc.priority_projector.dynghc_projector` for the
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
        self._single_of = self._single = None  # single_group's memo (for self._last)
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

    def _plan_and_weights(self, Psi: np.ndarray) -> tuple:
        """(plan, (A, Aᵀ of the single group or None)) of a float Ψ (memo of the last Ψ)."""
        K = self.K
        key = Psi.tobytes() if Psi.dtype == np.float64 else None
        if key is not None and key == self._last_psi and Psi.shape == (K, K):
            return self._last
        rows = Psi.tolist() if Psi.shape == (K, K) else None
        if rows is None or not all(0.0 <= x <= 1.0 for r in rows for x in r):
            priority_matrix_check(Psi, K)  # raises, naming the bad entry
        plan = self._plan(self._orders(rows))
        self._psi_ext[:, :K] = Psi
        A = -self._psi_ext[plan.a_task, plan.a_block]  # (ng, m, K): −α_i of each slot
        # one group: Aᵀ (K × m) in the layout of the factor's Z block
        A = (A, np.ascontiguousarray(A[0].T) if plan.single is not None else None)
        self._last_psi, self._last = key, (plan, A)
        return self._last

    def single_group(self, Psi) -> tuple[np.ndarray, np.ndarray] | None:
        """(rows, Aᵀ) of the compiled single-group route for Ψ, or None when it does not apply.

        rows: the rows of J_aug the group keeps, in Alg. 1's order (int64, m); Aᵀ: −α of each
        task for each row (K × m) — the arguments of :func:`_single_group_kernel` (used by the
        fused forest tick, :mod:`primo.systems.controllers.dynghc.fused_tick`). None: several
        groups, every α = 0, or D above the compiled kernel's limit.

        Raises:
            PriorityMatrixError: bad Ψ.
        """
        Psi = np.asarray(Psi)
        if Psi.dtype != np.float64 or self.D > _COMPILED_MAX_D:
            return None
        last = self._plan_and_weights(Psi)
        if last is self._single_of:  # the same Ψ as the last call: the same arguments
            return self._single
        plan, A = last
        single = None
        if plan.single is not None and plan.groups:
            rows = plan.single[0]
            if isinstance(rows, slice):
                rows = np.arange(rows.start, rows.stop)
            single = (np.ascontiguousarray(rows, dtype=np.int64), A[1])
        self._single_of, self._single = last, single
        return single

    def _fast(self, Psi, J, T, M, W) -> np.ndarray:
        plan, A = self._plan_and_weights(Psi)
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
            U, info = linalg.cholesky_info(M, lower=False)  # M = Uᵀ U, W = M⁻¹ = U⁻¹ U⁻ᵀ
            if info != 0:
                raise linalg.LinAlgError("DynGhcTorque: the inertia M is not positive definite")
            L = linalg.triangular_inverse(U, lower=False)  # L = U⁻¹: W = L Lᵀ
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
        factor, info = linalg.cholesky_info(gram.T, lower=False, overwrite=True, clean=False)
        lower = factor.T  # C-order view: Rᵀ in [:m, :m], Zᵀ in [m:, :m]
        pivots = lower.reshape(-1).take(diag) if info == 0 else None
        if pivots is None or self._pivots_fail(pivots, norms2):
            tau = T.sum(axis=1)
            return tau - self._unwhiten(self._exact_group(plan, 0, J, T, U, W, Psi), U, W)
        rhs = plan.rhs[0]
        np.einsum("km,km->m", A_t, lower[m:, :m], out=rhs[:m])  # −Σ_i a_i ∘ z_i
        x = linalg.solve_triangular(factor, rhs, lower=False)  # Lᵀ x = [v; 0]: x = [R⁻¹ v; 0]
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
            _, info = linalg.cholesky_info(stack[g].T, lower=False, overwrite=True, clean=False)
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
                coefficients[g * m : (g + 1) * m] = linalg.solve_triangular(
                    stack[g].T, rhs[g], lower=False
                )[:m]
        # Σ_i τ_i − Σ_g J_pᵀ R⁻¹ v_g in one product over the gathered rows of [J; τᵀ; 0].
        tau = buf.take(plan.slots, axis=0).T @ coefficients
        if correction is not None:
            tau = tau - self._unwhiten(correction, U, W)
        return tau

    def _whitened(self, J, T, U, W) -> np.ndarray:
        """[X; (Lᵀτ)ᵀ] = [J; τᵀ] L with W = L Lᵀ (L = U⁻¹ for W = M⁻¹; L = I for W = I)."""
        rows = np.vstack([J, T.T])
        if U is not None:
            return linalg.solve_triangular(U, rows.T, lower=False, trans=True).T
        if W is not None:
            return rows @ linalg.cholesky(W)
        return rows

    def _unwhiten(self, correction: np.ndarray, U, W) -> np.ndarray:
        """(Lᵀ)⁻¹ y: Uᵀ y (W = M⁻¹), L⁻ᵀ y (W), y (W = I)."""
        if U is not None:
            return U.T @ correction
        if W is not None:
            return linalg.solve_triangular(linalg.cholesky(W), correction, lower=True, trans=True)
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
        c, info = linalg.cholesky_info(rest[:, :take].T @ rest[:, :take], lower=False)
        f = info - 1 if info > 0 else take
        d = np.diag(c)[:f] ** 2
        ok = d > np.maximum(eps * eps, rtol * norms2[pos : pos + f])
        k = int(np.argmin(ok)) if not ok.all() else f
        if k:
            Qk, _ = linalg.qr(rest[:, :k])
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
