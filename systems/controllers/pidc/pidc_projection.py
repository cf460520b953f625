"""The underactuated PIDC projection (thesis eq. 5.7 with S of eq. 5.15; eq. 2.49 when actuated).

One job: τ of eq. 5.7 from the contact nullspace (:class:`PidcProjection`, scalar-generic) and
the per-tick kernel :func:`pidc_torque` (float fast paths through
:mod:`primo.systems.controllers.pidc.projection_kernels`, the same τ; tested). Conventions (the
passive mask S, the velocity order): :mod:`primo.systems.controllers.pidc.contact`; N_c:
:mod:`primo.systems.controllers.pidc.contact_nullspace`.

The PIDC projection from QR bases (eq. 5.7). Let J_cᵀ Π = [Q₁ Q₂] [R; 0] be a column-pivoted
QR with rank r, so I − N_c = Q₁Q₁ᵀ and N_c = Q₂Q₂ᵀ; let U select the passive coordinates
(I − S = UUᵀ) and B = UᵀQ₁ (n_u × r, singular values = cosines between the passive and the
wrench subspaces). Then ((I − S)(I − N_c))⁺ = (U B Q₁ᵀ)⁺ = Q₁ B⁺ Uᵀ, so the contact term of
eq. 5.7 is Q₁(I − B⁺B)Q₁ᵀ τ_c. The motion term (N_c S)⁺ N_c τ_u = (Q₂ᵀS)⁺ Q₂ᵀ τ_u is the
minimum-norm least-squares solution of Q₂ᵀ S τ = Q₂ᵀ τ_u; writing τ = Q₂a + Q₁w with Uᵀτ = 0
gives a = Q₂ᵀ(τ_u − UYYᵀUᵀN_cτ_u), w = −B⁺Uᵀ Q₂a, where Y spans null(Bᵀ) (the passive
directions that lie in the motion space: N_c U Y = U Y). Together, with n = N_cτ_u and its
passive part replaced by its projection onto range(B),

    y = n + Q₁Q₁ᵀτ_c,    τ = y − Q₁ B⁺ (Uᵀ y).

Only Q₁ (D × r) and a pivoted QR of the small B are needed; no D × D pseudoinverse is formed
and the rank decisions are explicit: r from |R_jj| of J_cᵀ relative to |R_00|, rank(B) from
B's pivots against an absolute tolerance (B's scale is 1 by construction). A generic SVD
``pinv`` cannot take these decisions: N_c S has structurally zero singular values (of order
1e-16 after rounding) whenever rank(B) < n_u, which numpy's default cutoff keeps. When B has
full row rank, (N_c S)⁺N_c τ_u = [I − Q₁B⁺Uᵀ]N_cτ_u and eq. 5.7 equals eq. 5.6.

Scalar-generic: every kernel takes float arrays (LAPACK fast path) or numpy object arrays of
AutoDiffXd (Householder loops; pivots and ranks decided on the float values, so both paths take
the same branch).
"""

from __future__ import annotations

import math

import numpy as np

from primo.systems.controllers.pidc.contact import COUPLING_ATOL, RANK_RTOL, ContactError
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.projection_kernels import (
    FUSED_COUPLING,
    FUSED_NONFINITE,
    FUSED_OK,
    pidc_torque_kernel,
)
from primo.systems.numerics import linalg
from primo.systems.numerics.linalg import range_basis, uniform_scalars


def actuated_mask(plant) -> np.ndarray:
    """S of eq. 5.15 as a boolean mask over the plant's velocities (rows of B that are nonzero)."""
    B = plant.MakeActuationMatrix()
    return np.any(B != 0.0, axis=1)


class PidcProjection:
    """The underactuated PIDC projection of eq. 5.7 (eq. 2.49 when everything is actuated).

    τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c, computed from Q₁ as in the
    module docstring: y = n + Q₁Q₁ᵀτ_c, τ = y − Q₁B⁺(Uᵀy), n = N_cτ_u with its passive part
    projected onto range(B), B = UᵀQ₁. B⁺ comes from a pivoted QR of Bᵀ (r × n_u):
    Bᵀ Π = Q_t R_t, so B = Π R_tᵀ Q_tᵀ and B⁺ = Q_t (R_tᵀ)⁺ Πᵀ (= Q_t R_t⁻ᵀ Πᵀ when exact).

    Args:
        nullspace: the contact nullspace of J_c (or J_c itself).
        actuated: S as a boolean mask (D), see :func:`actuated_mask`.
        coupling_atol: absolute pivot tolerance for the rank of B.

    Attributes:
        coupling_rank: rank of B; ``exact`` is True when it equals the number of passive
            joints (underactuation resolved exactly by the contacts; eq. 5.7 = eq. 5.6).
            Otherwise (fewer constraints than passive DOFs, thesis sec. 5.3.2 case 2) τ is the
            least-squares solution of eq. 5.7 and N_c τ ≠ N_c τ_u along the free passive
            directions.
    """

    def __init__(self, nullspace, actuated: np.ndarray, *, coupling_atol: float = COUPLING_ATOL):
        if not isinstance(nullspace, ContactNullspace):
            nullspace = ContactNullspace(nullspace)
        actuated = np.asarray(actuated, dtype=bool)
        if actuated.shape != (nullspace.D,):
            raise ContactError(
                f"PidcProjection: actuated mask has shape {actuated.shape}, need ({nullspace.D},)"
            )
        self.nullspace = nullspace
        self.actuated = actuated
        self.passive = np.flatnonzero(~actuated)
        self.B = nullspace.Q1[self.passive, :]  # n_u × r
        self._Bt = range_basis(self.B.T, rtol=None, atol=coupling_atol)
        self.coupling_rank = self._Bt.rank
        self.exact = self.coupling_rank == self.passive.size
        self._Qg = self._Rg = self._Qb = None
        if not self.exact and self.coupling_rank > 0:
            self._Qg, self._Rg = linalg.qr(uniform_scalars(self._Bt.R.T))  # R_tᵀ = Q_g R_g
            self._Qb = np.zeros_like(self._Qg)
            self._Qb[self._Bt.perm] = self._Qg  # orthonormal basis of range(B)

    def _B_pinv(self, z: np.ndarray) -> np.ndarray:
        bt = self._Bt
        if bt.rank == 0:
            return self.B[0] * 0.0  # B⁺ = 0 (m zeros of B's scalar type)
        zp = z[bt.perm]
        if self.exact:
            return bt.Q @ linalg.solve_triangular(
                bt.R_packed[:, : bt.rank], zp, lower=False, trans=True
            )
        return bt.Q @ linalg.solve_triangular(self._Rg, self._Qg.T @ zp, lower=False)

    def torque(self, tau_u: np.ndarray, tau_c: np.ndarray) -> np.ndarray:
        """τ of eq. 5.7 for motion torques τ_u and contact torques τ_c (both size D)."""
        Q1, u = self.nullspace.Q1, self.passive
        n = tau_u - Q1 @ (Q1.T @ tau_u)
        y = n + Q1 @ (Q1.T @ tau_c)
        if u.size == 0:
            return y
        if not self.exact:  # keep only the passive part of n that the contacts can balance
            n_u = n[u]
            kept = self._Qb @ (self._Qb.T @ n_u) if self._Qb is not None else n_u * 0.0
            y = np.array(y)
            y[u] = y[u] - n_u + kept
        return y - Q1 @ self._B_pinv(y[u])

    def motion_operator(self) -> np.ndarray:
        """(N_c S)⁺ N_c as a D × D matrix (columns: the motion term for unit τ_u)."""
        eye = np.eye(self.nullspace.D)
        zero = np.zeros(self.nullspace.D)
        return np.column_stack([self.torque(e, zero) for e in eye])

    def contact_operator(self) -> np.ndarray:
        """[I − ((I − S)(I − N_c))⁺](I − N_c) as a D × D matrix."""
        eye = np.eye(self.nullspace.D)
        zero = np.zeros(self.nullspace.D)
        return np.column_stack([self.torque(zero, e) for e in eye])


_PASSIVE_CACHE: dict[object, np.ndarray | slice] = {}  # mask bytes / (b"array", bytes)


def passive_array(actuated: np.ndarray) -> np.ndarray:
    """Indices of the passive coordinates as an int64 array (memoized; numba kernels)."""
    mask = np.asarray(actuated, dtype=bool)
    key = (b"array", mask.tobytes())
    index = _PASSIVE_CACHE.get(key)
    if index is None:
        index = _PASSIVE_CACHE[key] = np.flatnonzero(~mask).astype(np.int64)
    return index


def passive_index(actuated: np.ndarray) -> np.ndarray | slice:
    """Indices of the passive coordinates (I − S) of a mask, as a slice when contiguous.

    Memoized on the mask's bytes (the mask of a controller never changes); a slice makes the
    per-tick row selections views instead of fancy-index copies.
    """
    key = actuated.tobytes()
    index = _PASSIVE_CACHE.get(key)
    if index is None:
        passive = np.flatnonzero(~np.asarray(actuated, dtype=bool))
        index = passive
        if passive.size and np.array_equal(passive, np.arange(passive[0], passive[-1] + 1)):
            index = slice(int(passive[0]), int(passive[-1]) + 1)
        _PASSIVE_CACHE[key] = index
    return index


def pidc_torque_from_basis(Q1, passive, coefficient, tau_u):
    """τ = τ_u − Q₁(c + B⁺ y_u) of eq. 5.7 from an explicit basis Q₁ (float; module docstring).

    The fused float kernel shared by :func:`pidc_torque` and the controller
    (:class:`FullRankConstraintBasis`): with ``coefficient`` c = Q₁ᵀ(τ_u − τ_c), the passive
    part y_u = Uᵀ(N_cτ_u + (I − N_c)τ_c) = Uᵀτ_u − B c is mapped by B⁺ (B = UᵀQ₁, one QR of
    Bᵀ = Q_t R_t: B⁺ = Q_t R_t⁻ᵀ). Returns (τ, c + B⁺y_u), or ``None`` when rank(B) < n_u (the
    least-squares branch of :class:`PidcProjection`; the caller falls back to it).

    Args:
        Q1: orthonormal basis of range(J_cᵀ) (D × r), float.
        passive: passive coordinates (:func:`passive_index`; empty: fully actuated).
        coefficient: Q₁ᵀ(τ_u − τ_c) (r).
        tau_u: the motion torque (D).
    """
    r = Q1.shape[1]
    B = Q1[passive]  # n_u × r
    n_u = B.shape[0]
    if n_u:
        if r < n_u:
            return None
        y_u = tau_u[passive] - B @ coefficient
        qb, taub = linalg.householder_qr(B.T)  # Bᵀ = Q_t R_t (r × n_u)
        if np.abs(qb.diagonal()).min() <= COUPLING_ATOL:  # rank(B) < n_u
            return None
        z = linalg.solve_triangular(qb[:n_u], y_u, lower=False, trans=True)  # R_t⁻ᵀ y_u
        coefficient = coefficient + linalg.householder_q(qb, taub) @ z
    return tau_u - Q1 @ coefficient, coefficient


def pidc_torque(J_c: np.ndarray, actuated: np.ndarray, tau_u: np.ndarray, tau_c: np.ndarray):
    """τ of eq. 5.7 in one call: the per-tick kernel.

    Float inputs with an exactly resolved underactuation take a fused path: independent rows
    (such as :attr:`ContactKinematics.J_c_rows` or an absolute constraint) the numba
    :func:`pidc_torque_kernel` (unpivoted Householder QR of J_cᵀ, Q₁, the small QR of Bᵀ);
    dependent rows (eq. 2.36's J_c) the basis Q₁ of :func:`range_basis` (one column-pivoted
    LAPACK QR truncated at the rank) and :func:`pidc_torque_from_basis`. The other cases
    (rank(B) < n_u, AutoDiffXd) go through :class:`PidcProjection`; all give the same τ
    (tested).

    Raises:
        ContactError: non-finite J_c (any path) or non-finite τ_u, τ_c (fused path), or shapes
            that do not match.
    """
    J_c, tau_u, tau_c = np.asarray(J_c), np.asarray(tau_u), np.asarray(tau_c)
    if J_c.dtype == object or tau_u.dtype == object or tau_c.dtype == object:
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    m, D = J_c.shape
    if m == 0 or np.shape(actuated) != (D,):
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    if m <= D and tau_u.shape == (D,) and tau_c.shape == (D,):
        out = np.empty(D)
        status = pidc_torque_kernel(
            np.ascontiguousarray(J_c, dtype=float),
            passive_array(actuated),
            np.ascontiguousarray(tau_u, dtype=float),
            np.ascontiguousarray(tau_c, dtype=float),
            out,
        )
        if status == FUSED_OK:
            return out
        if status == FUSED_NONFINITE:
            if not math.isfinite(J_c.sum()):
                raise ContactError("pidc_torque: J_c has non-finite entries")
            raise ContactError("pidc_torque: non-finite τ_u or τ_c")
        if status == FUSED_COUPLING:
            return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    if not math.isfinite(J_c.sum()):
        raise ContactError("pidc_torque: J_c has non-finite entries")
    # Independent rows: the unpivoted QR; dependent rows (e.g. eq. 2.36): pivoted, truncated.
    basis = range_basis(J_c.T, rtol=RANK_RTOL)
    if basis.rank == 0:
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    Q1 = basis.Q
    solved = pidc_torque_from_basis(
        Q1, passive_index(np.asarray(actuated, dtype=bool)), Q1.T @ (tau_u - tau_c), tau_u
    )
    if solved is None:  # rank(B) < n_u: least-squares branch
        return PidcProjection(ContactNullspace(J_c), actuated).torque(tau_u, tau_c)
    result = solved[0]
    if not math.isfinite(result.sum()):
        raise ContactError("pidc_torque: non-finite τ_u or τ_c")
    return result
