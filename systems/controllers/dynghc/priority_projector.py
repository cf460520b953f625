"""The DynGHC priority matrix and thesis Alg. 1, literally (eqs. 4.25–4.28).

The priority matrix Ψ = [α_{i,j}] (eq. 4.25) and its check, the diagonal of A_i (eq. 4.27), the
row order of Alg. 1 (lines 3–5) and the W-weighted shaped projector N'_i of Alg. 1 / eq. 4.28
(:func:`dynghc_projector`, the reference and the AutoDiffXd path of
:class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque`). Conventions (J, W = L Lᵀ,
``eps``) as in :mod:`primo.systems.controllers.dynghc.projectors`.

API (signatures):

- ``priority_matrix_check(Psi, K) -> Psi`` (eq. 4.25; raises :class:`PriorityMatrixError`)
- ``priority_diagonal(alpha_row, task_dims)`` (eq. 4.27) and
  ``priority_sort_index(alpha_row, task_dims)`` (Alg. 1 lines 3–5)
- ``dynghc_projector(W, alpha_row, J_aug, task_dims, eps=DEFAULT_EPS) -> N'_i``: thesis Alg. 1 /
  eq. 4.28, literally

Sort order of Alg. 1 (lines 3–5): the rows of J_aug are sorted by descending α_{i,j} with a
*stable* sort, so ties keep the task order and, inside a task, the row order. Rows with
α_{i,j} = 0 come last and have A = 0, and Gram–Schmidt is sequential, so they change neither
the kept earlier columns nor Q A Qᵀ (the fast path drops them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS, modified_qr
from primo.systems.core.errors import PortSizeError, PrimoError
from primo.systems.core.scalar import values_of
from primo.systems.numerics import linalg

__all__ = [
    "PriorityMatrixError",
    "dynghc_projector",
    "priority_diagonal",
    "priority_matrix_check",
    "priority_sort_index",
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


def priority_port_check(system: str, port: str, values, K: int) -> np.ndarray:
    """The K × K priority matrix of a ``priorities`` port value (K² entries, row-major), checked.

    :func:`priority_matrix_check` with the system and port named in its error; the scalar type
    of ``values`` is kept (float or AutoDiffXd).

    Raises:
        PortSizeError: not K² entries.
        PriorityMatrixError: a NaN/inf or an entry outside [0, 1] (names system, port, entry).
    """
    Psi = np.asarray(values)
    if Psi.size != K * K:
        raise PortSizeError(system, port, K * K, Psi.size)
    try:
        return priority_matrix_check(Psi.reshape(K, K), K)
    except PriorityMatrixError as error:
        raise PriorityMatrixError(
            f"system {system!r}, port {port!r}: {error}",
            index=error.index,
            value=error.value,
        ) from None


def priority_diagonal(alpha_row, task_dims: Sequence[int]) -> np.ndarray:
    """The diagonal of A_i = blockdiag(α_{i,1} I_{m_1}, …, α_{i,K} I_{m_K}) (eq. 4.27)."""
    alpha_row = np.asarray(alpha_row)
    return np.repeat(alpha_row, np.asarray(task_dims, dtype=int))


def priority_sort_index(alpha_row, task_dims: Sequence[int]) -> np.ndarray:
    """Row order of Alg. 1 lines 3–5: descending α, stable (ties keep task, then row, order)."""
    values = values_of(np.asarray(alpha_row))
    return np.argsort(-np.repeat(values, np.asarray(task_dims, dtype=int)), kind="stable")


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
    object arrays (the reference and the AutoDiffXd path of
    :func:`primo.systems.controllers.dynghc.fast_torque.dynghc_combine`).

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
    L = linalg.cholesky(np.asarray(W)) if W is not None else linalg.eye_like(D, J_aug)
    Q, _, p, r = modified_qr(L.T @ J_s.T, eps)
    A_sr = A_s[p]
    inner = linalg.eye_like(D, J_aug)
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
