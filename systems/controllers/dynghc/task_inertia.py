"""The task inertia of the prioritized controllers: Λ = (J M⁻¹ Jᵀ)⁻¹, or its pseudoinverse.

:func:`task_inertia_pinv` (thesis sec. 2.1; the rank-deficient case through J^{W,+} with
W = M⁻¹, App. B) and the full-rank certificate of the float tick
(:func:`_well_conditioned_inverse`), shared by the (Dyn)GHC and extended-SoT controllers, their
compiled forest tick and the shaped PIDC.

**A task Alg. 2 keeps no row of.** The full-rank test of :func:`task_inertia_pinv` is relative
(λ_min vs λ_max of the same G = J W Jᵀ), so it is blind to the size of G: a Jacobian that is
non-zero only at rounding level (J ≈ 1e-17, a point on a joint axis computed through an
inexact rotation) gives a well-conditioned G ≈ 1e-34 W that the test accepts, and Λ = G⁻¹ ≈
1e34. The scale that does not vanish with J is Alg. 2's own absolute ε (the
threshold on the residual norm of a column of X = Lᵀ Jᵀ, W = L Lᵀ, below which the projectors
and J^{W,+} drop a row). Every residual norm |R_kk| of X's QR is at most ‖X‖_F, and
‖X‖_F² = tr(J W Jᵀ), so

    tr(J W Jᵀ) ≤ ε²   ⇒   rank_ε(X) = 0 ,  J^{W,+} = 0 ,  Λ = 0  (no task force)      (TI.1)

with the relative threshold 1 of the scale ε² (decided on the float values). Λ = 0 is the value
the pseudo-inverse route of App. B, (J^{W,+})ᵀ W⁻¹ J^{W,+}, gives for such a task, and Alg. 1
with the same ε drops its rows from every projector, so the task is absent from the tick. A
task with tr(J W Jᵀ) > ε² takes the unchanged route, bit for bit (ε² = 1e-12 by default; a
point 1 cm from the one joint that moves it, of inertia 1 kg·m², has tr = 1e-4). The compiled
forest tick sends such a task to this function
(:func:`primo.systems.controllers.dynghc.forest_task_kernel._forest_task_torques`).

(TI.1) is applied where the caller asks for it (``floor=True``: the GHC, DynGHC and
extended-SoT ticks, whose J is a task's own Jacobian with W = M⁻¹). The shaped PIDC passes its
projected J̄ = J N_c with the completion W̃_c and no floor; it decides the same question first
with the scale of the unprojected J ((SP.4a) of
:mod:`primo.systems.controllers.pidc.shaped_pidc`), and its calls keep this function's route
before (TI.1). The compiled forest tick applies the same floor at the controller's ε.
"""

from __future__ import annotations

import numpy as np

from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS, weighted_pinv
from primo.systems.core.scalar import values_of
from primo.systems.numerics import linalg

__all__ = ["RANK_RTOL", "task_inertia_pinv"]


def _inv_spd(A: np.ndarray, what: str) -> np.ndarray:
    """A⁻¹ of a symmetric positive definite A (:func:`primo.systems.numerics.linalg.inv_spd`).

    Raises:
        LinAlgError: A is not positive definite (the message names ``what``).
    """
    try:
        return linalg.inv_spd(A)
    except linalg.LinAlgError:
        raise linalg.LinAlgError(f"{what} is not positive definite") from None


RANK_RTOL = 1e-9  # J M⁻¹ Jᵀ is rank deficient when λ_min ≤ RANK_RTOL λ_max (values)


# The trace bound below certifies λ_min > RANK_RTOL λ_max only with this margin, so that the
# rounding of G⁻¹ (relative ≈ cond(G) · 1e-16 ≤ 1e-7 here) cannot flip the decision.
_COND_MARGIN = 0.5


def _well_conditioned_inverse(G: np.ndarray) -> np.ndarray | None:
    """G⁻¹ of a float SPD G when cond(G) < RANK_RTOL⁻¹ is certain, else None (then decide exactly).

    Instead of the eigenvalues: λ_max ≤ tr G and λ_min⁻¹ ≤ tr G⁻¹, so tr G · tr G⁻¹ <
    _COND_MARGIN / RANK_RTOL implies the full-rank test λ_min > RANK_RTOL λ_max of
    :func:`task_inertia_pinv`. The inverse is the one that test would return (the same
    :func:`primo.systems.numerics.linalg.inv_spd` as :func:`_inv_spd`, bit for bit); None when
    the Cholesky fails or the bound does not certify (nearly rank-deficient tasks take the exact
    route).
    """
    try:
        inverse = linalg.inv_spd(G)
    except linalg.LinAlgError:
        return None
    if not G.trace() * inverse.trace() < _COND_MARGIN / RANK_RTOL:
        return None
    return inverse


def task_inertia_pinv(
    J: np.ndarray,
    M_inv: np.ndarray,
    M: np.ndarray | None = None,
    *,
    eps: float = DEFAULT_EPS,
    floor: bool = False,
) -> np.ndarray:
    """Task inertia Λ = (J M⁻¹ Jᵀ)⁻¹, or (J M⁻¹ Jᵀ)⁺ for a rank-deficient task (sec. 2.1).

    Some task points cannot move in every direction: the LWR's elbow (at A4) and the lwr11's
    shoulder (at j4) move on a sphere, so their 3-D position Jacobian has rank 2 everywhere.
    There Λ = (J^{W,+})ᵀ W⁻¹ J^{W,+} with W = M⁻¹ (= (J L Lᵀ Jᵀ)⁺ for W = L Lᵀ, App. B), the
    inertia of the reachable directions, with Alg. 2's rank threshold ``eps``; the unreachable
    error component gets no force. Full rank (λ_min > RANK_RTOL λ_max, decided on the values):
    the plain inverse. Float: a Cholesky solve certifies most full-rank tasks without the
    eigenvalues (:func:`_well_conditioned_inverse`, the same decision and the same inverse).
    With ``floor`` (the caller's J is a task's own Jacobian, W = M⁻¹): a task with tr(J M⁻¹ Jᵀ)
    ≤ ε² (Alg. 2 keeps none of its rows) gets Λ = 0 whatever its conditioning (module docstring,
    (TI.1)); without it the route before (TI.1).

    Args:
        J: the task Jacobian (m × D).
        M_inv: W = M⁻¹ (D × D).
        M: M, when the caller has it (else inverted from ``M_inv`` where needed).
        eps: Alg. 2's rank threshold ε.
        floor: apply (TI.1).
    """
    G = J @ M_inv @ J.T
    if G.dtype != object:
        if floor and G.trace() <= eps * eps:  # (TI.1); NaN is not ≤, and fails below as before
            return np.zeros(G.shape)
        inverse = _well_conditioned_inverse(G)
        if inverse is not None:
            return inverse
    values = values_of(G)
    if floor and values is not None and np.trace(values) <= eps * eps:  # (TI.1), AutoDiffXd
        return np.zeros(G.shape)
    eigenvalues = np.linalg.eigvalsh(values) if values is not None else np.ones(1)
    if eigenvalues[0] > RANK_RTOL * max(eigenvalues[-1], 0.0):
        return _inv_spd(G, "the task-space inverse inertia J M⁻¹ Jᵀ")
    pinv = weighted_pinv(J, M_inv, eps=eps)  # J^{M⁻¹,+} (D × m), rank by Alg. 2's ε
    M = linalg.inv_spd(M_inv) if M is None else M
    return pinv.T @ M @ pinv
