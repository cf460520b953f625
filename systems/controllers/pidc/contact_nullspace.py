"""The orthogonal contact nullspace N_c, the constrained inertia M_c and Ṅ_c (eqs. 2.42–2.47).

One job: the contact nullspace of a constraint Jacobian J_c from a pivoted QR of J_cᵀ
(:class:`ContactNullspace`, any rank) or, for independent rows, in rotated coordinates
(:class:`FullRankConstraintBasis`, the controller's float tick). Conventions (row order, signs,
frames): :mod:`primo.systems.controllers.pidc.contact`.

Scalar-generic: every kernel takes float arrays (LAPACK fast path) or numpy object arrays of
AutoDiffXd (Householder loops; pivots and ranks decided on the float values, so both paths take
the same branch).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import blas

from primo.systems.controllers.pidc.contact import RANK_RTOL, ContactError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics import linalg
from primo.systems.numerics.linalg import range_basis, uniform_scalars

_dtrmv = blas.dtrmv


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


def _same_entries(M: np.ndarray, kept: np.ndarray) -> bool:
    """Whether M still holds the entries of ``kept`` (its copy): floats equal, objects the same."""
    if M.shape != kept.shape or M.dtype != kept.dtype:
        return False
    if M.dtype != object:
        return bool(np.array_equal(M, kept))
    return all(a is b for a, b in zip(M.flat, kept.flat))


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
        self._N = None  # N_c, formed once (:meth:`matrix` hands out copies)
        self._kept = None  # (M, a copy of its entries, W_c) of the last weighted_inverse

    def apply(self, x: np.ndarray) -> np.ndarray:
        """N_c x = x − Q₁(Q₁ᵀx) without forming N_c."""
        return x - self.Q1 @ (self.Q1.T @ x)

    def _projector(self) -> np.ndarray:
        """N_c = I − Q₁Q₁ᵀ, formed on the first call and kept (read by this class only)."""
        if self._N is None:
            self._N = np.eye(self.D) - self.Q1 @ self.Q1.T
        return self._N

    def matrix(self) -> np.ndarray:
        """N_c = I − Q₁Q₁ᵀ (D × D, symmetric, idempotent; a new array on every call)."""
        return self._projector().copy()

    def constrained_inertia(self, M: np.ndarray) -> np.ndarray:
        """M_c = N_c M + I − N_c (eq. 2.46), invertible when no motion direction is mass-less."""
        N = self._projector()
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

        The result is kept: a second call with the same M (the same array object with the same
        entries: float values, or the same AutoDiffXd objects) returns the same read-only array
        without recomputing it (a tick's (SC.1), (SP.1) and (SP.2) share one W_c; the same
        arithmetic, so the same bits as a recomputation).

        Raises:
            ContactError: M is singular on the motion space (e.g. a mass-less free object).
        """
        kept = self._kept
        if kept is not None and M is kept[0] and _same_entries(M, kept[1]):
            return kept[2]
        N = self._projector()
        complement = np.eye(self.D) - N  # I − N_c, once for K and W_c (the same bits as twice)
        K = N @ M @ N + complement
        K = 0.5 * (K + K.T)
        try:
            K_inv = linalg.inv_spd(K)
        except linalg.LinAlgError as error:
            raise ContactError(
                "the inertia is singular on the contact-consistent motion space "
                f"(mass-less object not held?): {error}"
            ) from None
        W = K_inv - complement
        if isinstance(M, np.ndarray):
            W.flags.writeable = False  # shared by the callers of this nullspace: never modified
            self._kept = (M, M.copy(), W)
        return W

    def constraint_pinv_transpose(self) -> np.ndarray:
        """X = (J_cᵀ)⁺ (m × D), from the pivoted QR (full-rank factorization)."""
        return self.basis.pinv_apply(np.eye(self.D))

    def derivative(self, J_c_dot: np.ndarray) -> np.ndarray:
        """Ṅ_c = −[N_c J̇_cᵀ X + Xᵀ J̇_c N_c], X = (J_cᵀ)⁺ (constant rank; used in eq. 2.43)."""
        X = self.constraint_pinv_transpose()
        N = self._projector()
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
        qr_, tau = linalg.householder_qr(J_c.T)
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
        self.Q = linalg.householder_q(full, tau, overwrite=True)
        self.Q1 = self.Q[:, :m]
        self.R = qr_[:m]  # upper triangle = R (LAPACK reflectors below the diagonal)
        self.rank = m
        self.basis = self  # ContactNullspace.basis.pinv_apply compatibility
        self.Mt = self.L = None

    def set_inertia(self, M: np.ndarray) -> None:
        """M̃ = QᵀMQ and the Cholesky factor L of K = Q₂ᵀMQ₂ (lower triangle read)."""
        m = self.m
        self.Mt = self.Q.T @ M @ self.Q
        L, info = linalg.cholesky_info(self.Mt[m:, m:], clean=False)
        if info != 0:
            raise ContactError(
                "the inertia is singular on the contact-consistent motion space "
                "(mass-less object not held?)"
            )
        self.L = L

    def solve_reduced(self, y2: np.ndarray) -> np.ndarray:
        """K⁻¹y₂ (the motion-space block of M_c⁻¹)."""
        return linalg.cho_solve(self.L, y2)

    def solve_R(self, b: np.ndarray, *, trans: bool = False) -> np.ndarray:
        """R⁻¹b (``trans``: R⁻ᵀb)."""
        return linalg.solve_triangular(self.R, b, lower=False, trans=trans)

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
        Y = linalg.solve_triangular(self.L, Q2.T)
        return Y.T @ Y


# ---------------------------------------------------------------------------------------------
# PIDC projection (eq. 5.7)
# ---------------------------------------------------------------------------------------------
