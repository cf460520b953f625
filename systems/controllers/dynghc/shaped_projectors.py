"""Shaped projectors: special orthonormal bases, task shaping and DLS (thesis sec. 4.1).

The shaped projector H' = B T Bᵀ of an orthonormal basis B (eq. 4.2), the SVD and QR bases of
Jᵀ (eqs. 4.5–4.12), the two task shapings of sec. 4.1.6, the shaped (weighted) range
projectors and task torques (eqs. 4.3, 4.16, 4.17) and damped least squares as a shaped
projector (eqs. 2.31, 4.14, 4.15). Conventions (J, W = L Lᵀ, ``eps``) as in
:mod:`primo.systems.controllers.dynghc.projectors`; the SVD-based kernels are float only
(:class:`FloatOnlyError`).

API (signatures):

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
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from primo.systems.controllers.dynghc.projectors import (
    DEFAULT_EPS,
    _is_float,
    range_projector,
    weighted_pinv,
)
from primo.systems.core.errors import PrimoError
from primo.systems.core.scalar import is_float_array
from primo.systems.numerics import linalg

__all__ = [
    "FloatOnlyError",
    "QrBasis",
    "SvdBasis",
    "acceleration_shaped_task_torque",
    "dls_nullspace",
    "dls_nullspace_qr",
    "dls_nullspace_svd",
    "qr_basis",
    "shaped_projector",
    "shaped_range_projector",
    "shaped_task_torque",
    "svd_basis",
    "task_shaping_direction",
    "task_shaping_svd",
]


class FloatOnlyError(PrimoError, TypeError):
    """A kernel without a scalar-generic path (SVD) received an object (AutoDiffXd) array."""


def _require_float(name: str, *arrays) -> None:
    if not _is_float(*arrays):
        raise FloatOnlyError(f"{name}: has no scalar-generic (AutoDiffXd) path (SVD); use floats")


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
    basis = linalg.range_basis(
        np.asarray(J, dtype=float).T, rtol=None, atol=tol, try_unpivoted=False
    )
    Q, R, rank = basis.Q, basis.R, basis.rank
    signs = np.where(np.diag(R) < 0, -1.0, 1.0)  # the thesis' positive diagonal
    return QrBasis(Q * signs, R * signs[:, None], basis.perm, rank)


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
    G = JW @ J.T + (z * z) * linalg.eye_like(H, J)
    return linalg.eye_like(J.shape[1], J) - J.T @ linalg.solve_spd(G, JW)


def _dls_whitened(J, W):
    J = np.asarray(J, dtype=float)
    L = None if W is None else linalg.cholesky(np.asarray(W, dtype=float))
    X = J.T if L is None else L.T @ J.T  # X = Lᵀ Jᵀ; App. B turns the weighted case orthogonal
    return L, X


def _unwhiten_conjugate(L, S):
    """(Lᵀ)⁻¹ S Lᵀ."""
    if L is None:
        return S
    return linalg.solve_triangular(L, S @ L.T, lower=True, trans=True)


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
