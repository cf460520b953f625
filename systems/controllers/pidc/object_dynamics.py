"""Grasped-object kernels: object model, object-space impedance, estimation (thesis sec. 5.3.1).

Conventions are those of :mod:`primo.systems.controllers.pidc.contact`: twists [v; ω], wrenches [f;
m], world frame,
object frame at the object's CoM, generalized coordinates in the plant's velocity order.

- Object model (eqs. 5.8–5.9): F_ext = M_o ẍ_o + h_o with M_o = diag(m_o I₃, I_o) and
  h_o = [−m_o g; ω × I_o ω], I_o = R_WO I_O R_WOᵀ (the world-frame inertia about the CoM).
  **Sign**: the thesis prints h_o = [m_o g; …] with g = [0, 0, −9.81]; with F_ext the wrench the
  fingers exert on the object (Newton: m ẍ = F_ext + m g) the gravity term is −m_o g, which is
  also Drake's sign (h = C v − τ_g, see :mod:`primo.systems.dynamics.model_terms`). Tested against
  Drake.
- System terms (eqs. 5.13–5.14): block-diagonal M and stacked h, robot first and the six
  virtual object joints last (eq. 5.10); :func:`replace_object_terms` writes M_o, h_o into a
  plant's M, h in Drake's [ω; v] order (online model update, thesis sec. 5.4.3).
- Mass-less object (thesis footnote 4): m_o = 0, I_o = 0 is valid; M is then singular and
  :func:`robot_block_inverse` inverts only the upper-left robot block. M_c (eq. 2.46) stays
  invertible while the object is held (no contact-consistent motion moves the object alone).
- Object Jacobian J_o = (G⁺)ᵀ J_ee (eq. 5.16) and its bias J̇_o q̇; object-space inertia
  Λ_o = (J_o M_c⁻¹ N_c J_oᵀ)⁻¹, nullspace N_o = I − J_oᵀ Λ_o J_o M_c⁻¹ N_c and the impedance
  wrench F_o (eq. 5.17); the motion torque τ_u = J_oᵀ F_o + N_o τ_0, τ_0 = −δ q̇ (eq. 5.16).
- Estimation (sec. 5.3.1, no external sensor): the object pose from the end-effector poses and
  the grasp-time relative transforms (rigid grasp), the object twist from the contact twists by
  least squares on G_aᵀ ẋ_o = J_a q̇, and a slip flag when ‖J_c q̇‖ exceeds a threshold.

All kernels are scalar-generic (float or AutoDiffXd object arrays).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.contact import (
    GRAVITY_W,
    ContactError,
    skew,
    thesis_to_drake_rows,
)
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.core.errors import PrimoError
from primo.systems.core.scalar import values_of
from primo.systems.numerics.jit import njit
from primo.systems.numerics.linalg import (
    LinAlgError,
    cho_solve,
    cholesky,
    full_column_rank_pinv,
    inv_spd,
    solve,
    uniform_scalars,
)


def _values(A) -> np.ndarray:
    """Float values of a float, AutoDiffXd or mixed object array."""
    return values_of(uniform_scalars(np.asarray(A)))


class ObjectModelError(PrimoError, ValueError):
    """An invalid object model: negative or non-finite mass, a non-physical inertia."""


# ---------------------------------------------------------------------------------------------
# Object model (eqs. 5.8–5.9) and system terms (eqs. 5.13–5.14)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectModel:
    """Mass [kg] and rotational inertia about the CoM in the object frame [kg·m²] (eq. 5.9).

    Validated on construction: mass finite and ≥ 0; inertia 3 × 3, finite, symmetric, principal
    moments ≥ 0 satisfying the triangle inequality (I₁ + I₂ ≥ I₃). ``mass = 0`` with a zero
    inertia is the mass-less object of thesis footnote 4.

    Raises:
        ObjectModelError: any of the above fails (names the offending value).
    """

    mass: float
    inertia_O: np.ndarray

    def __post_init__(self):
        mass = float(self.mass)
        if not np.isfinite(mass) or mass < 0:
            raise ObjectModelError(f"object mass must be finite and ≥ 0 kg, got {self.mass}")
        inertia = np.array(self.inertia_O, dtype=float)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise ObjectModelError(f"object inertia must be a finite 3×3 matrix, got {inertia}")
        scale = max(np.abs(inertia).max(), 1e-300)
        if np.abs(inertia - inertia.T).max() > 1e-9 * scale:
            raise ObjectModelError(f"object inertia is not symmetric: {inertia.tolist()}")
        moments = np.sort(np.linalg.eigvalsh(0.5 * (inertia + inertia.T)))
        tol = 1e-9 * scale
        if moments[0] < -tol or moments[0] + moments[1] < moments[2] - tol:
            raise ObjectModelError(
                f"object inertia is not physical: principal moments {moments.tolist()} "
                "(need ≥ 0 and I₁ + I₂ ≥ I₃)"
            )
        if mass == 0 and moments[2] > tol:
            raise ObjectModelError("a mass-less object must have zero inertia")
        object.__setattr__(self, "mass", mass)
        object.__setattr__(self, "inertia_O", 0.5 * (inertia + inertia.T))

    @property
    def massless(self) -> bool:
        """True for the mass-less object of thesis footnote 4."""
        return self.mass == 0.0

    @staticmethod
    def from_principal(mass: float, ixx: float, iyy: float, izz: float) -> ObjectModel:
        """An object with a diagonal inertia (e.g. :func:`primo.models.lwr_hand.hand_object`)."""
        return ObjectModel(mass, np.diag([ixx, iyy, izz]))


def object_inertia_matrix(model: ObjectModel, R_WO: np.ndarray) -> np.ndarray:
    """M_o = diag(m_o I₃, R_WO I_O R_WOᵀ) (6 × 6, [v; ω] order; eq. 5.9)."""
    R = np.asarray(R_WO)
    I_W = R @ model.inertia_O @ R.T
    zero = I_W * 0.0
    return np.block([[model.mass * np.eye(3) + zero, zero], [zero, I_W]])


def object_bias(model: ObjectModel, R_WO: np.ndarray, w_WO: np.ndarray, g_W=GRAVITY_W):
    """h_o = [−m_o g; ω × I_o ω] (6, [f; m]; eq. 5.9 with Drake's sign, see module docstring)."""
    R = np.asarray(R_WO)
    w = np.asarray(w_WO)
    I_W = R @ model.inertia_O @ R.T
    return np.concatenate([-model.mass * np.asarray(g_W) + w[:1] * 0.0, skew(w) @ (I_W @ w)])


def system_inertia(M_robot: np.ndarray, M_o: np.ndarray) -> np.ndarray:
    """M = diag(M_robot, M_o) (eq. 5.13; robot coordinates first, object last as in eq. 5.10)."""
    n = M_robot.shape[0]
    zero = np.asarray(M_robot)[:1, :1].sum() * 0.0
    top = np.concatenate([M_robot, np.zeros((n, 6)) + zero], axis=1)
    bottom = np.concatenate([np.zeros((6, n)) + zero, M_o], axis=1)
    return np.concatenate([top, bottom], axis=0)


def system_bias(h_robot: np.ndarray, h_o: np.ndarray) -> np.ndarray:
    """The stacked bias h = [h_robot; h_o] (eq. 5.14)."""
    return np.concatenate([h_robot, h_o])


def replace_object_terms(M, h, object_velocity_start: int, M_o, h_o):
    """M, h of a plant whose object is a free body, with the object block replaced by M_o, h_o.

    The free body's velocities in Drake are [ω_WO; v_WO] (a block of 6 starting at
    ``object_velocity_start``); M_o, h_o ([v; ω] order) are permuted accordingly. The object
    couples to nothing else (no joint), so its off-diagonal blocks are zero; they are checked.

    Raises:
        ContactError: the plant's object block is coupled to other coordinates.
    """
    M, h = np.array(M), np.array(h)
    block = slice(object_velocity_start, object_velocity_start + 6)
    others = np.ones(M.shape[0], dtype=bool)
    others[block] = False
    coupling = _values(M[block][:, others])
    if coupling is not None and coupling.size and np.abs(coupling).max() > 1e-9:
        raise ContactError("replace_object_terms: the object block of M is coupled to the robot")
    M[block, block] = thesis_to_drake_rows(thesis_to_drake_rows(M_o).T).T
    h[block] = thesis_to_drake_rows(h_o)
    return M, h


def replace_free_body_terms(M, h, object_velocity_start: int, model: ObjectModel, R_WO, w_WO):
    """In place, float: :func:`replace_object_terms` with M_o, h_o of ``model`` (eqs. 5.13–5.14).

    The per-tick form for an uncoupled free body (the caller checks that no joint attaches to
    it, so the off-diagonal blocks are structurally zero): writes Drake's [ω; v] block
    diag(I_W, m I₃) and h_o = [ω × I_W ω; −m g], I_W = R_WO I_O R_WOᵀ (eq. 5.9), into M and h
    without copies. Same values as replace_object_terms(object_inertia_matrix, object_bias)
    (tested).
    """
    free_body_terms_kernel(
        M, h, object_velocity_start, model.mass, model.inertia_O, R_WO, w_WO, GRAVITY_W
    )


@njit
def free_body_terms_kernel(M, h, s, mass, I_O, R_WO, w_WO, g_W):
    """The numba body of :func:`replace_free_body_terms` (in place; eq. 5.9)."""
    I_W = np.zeros((3, 3))  # R_WO I_O R_WOᵀ (loops: R_WO may be a strided view)
    for i in range(3):
        for j in range(3):
            for a in range(3):
                for b in range(3):
                    I_W[i, j] += R_WO[i, a] * I_O[a, b] * R_WO[j, b]
    M[s : s + 6, s : s + 6] = 0.0
    M[s : s + 3, s : s + 3] = I_W
    for i in range(3):
        M[s + 3 + i, s + 3 + i] = mass
    w0, w1, w2 = w_WO[0], w_WO[1], w_WO[2]
    i0 = I_W[0, 0] * w0 + I_W[0, 1] * w1 + I_W[0, 2] * w2
    i1 = I_W[1, 0] * w0 + I_W[1, 1] * w1 + I_W[1, 2] * w2
    i2 = I_W[2, 0] * w0 + I_W[2, 1] * w1 + I_W[2, 2] * w2
    h[s] = w1 * i2 - w2 * i1  # ω × I_W ω
    h[s + 1] = w2 * i0 - w0 * i2
    h[s + 2] = w0 * i1 - w1 * i0
    for i in range(3):
        h[s + 3 + i] = -mass * g_W[i]  # −m_o g


def robot_block_inverse(M: np.ndarray, robot_dofs: int) -> np.ndarray:
    """diag(M_r⁻¹, 0): the inverse of the upper-left robot block (thesis footnote 4).

    For a mass-less object M is singular; its robot block (the first ``robot_dofs`` rows and
    columns, eq. 5.13) is invertible.
    """
    D = M.shape[0]
    out = np.zeros((D, D), dtype=np.asarray(M).dtype)
    if out.dtype == object:
        out.fill(np.asarray(M).flat[0] * 0.0)
    out[:robot_dofs, :robot_dofs] = inv_spd(M[:robot_dofs, :robot_dofs])
    return out


# ---------------------------------------------------------------------------------------------
# Object Jacobian and object-space impedance (eqs. 5.16–5.17)
# ---------------------------------------------------------------------------------------------


def _grasp_pinv_transpose(G: np.ndarray) -> np.ndarray:
    """(G⁺)ᵀ = (GGᵀ)⁻¹G (6 × n) for G of full row rank 6, via QR of Gᵀ."""
    try:
        return full_column_rank_pinv(np.asarray(G).T, 1e-9)
    except LinAlgError:
        raise ContactError(
            "the grasp matrix G does not have rank 6: the object is not held "
            "(need ≥ 3 non-collinear point contacts, one full contact or the virtual contact)"
        ) from None


def object_jacobian(G: np.ndarray, J_ee: np.ndarray) -> np.ndarray:
    """J_o = (G⁺)ᵀ J_ee (6 × D, rows [v_o; ω_o]; eq. 5.16)."""
    return _grasp_pinv_transpose(G) @ J_ee


def object_jacobian_bias(G, G_dot, J_ee, Jdot_ee_v, v) -> np.ndarray:
    """J̇_o q̇ for J_o = (GGᵀ)⁻¹ G J_ee (used in eq. 5.17).

    d/dt[(GGᵀ)⁻¹G] = (GGᵀ)⁻¹[Ġ − (ĠGᵀ + GĠᵀ)(GGᵀ)⁻¹G].
    """
    P = _grasp_pinv_transpose(G)  # (GGᵀ)⁻¹G
    x = J_ee @ v
    GGt = G @ G.T
    rate = G_dot @ x - (G_dot @ G.T + G @ G_dot.T) @ (P @ x)
    return solve(GGt, rate) + P @ Jdot_ee_v


@dataclass
class ObjectImpedance:
    """Result of :func:`object_impedance` (eqs. 5.16–5.17).

    Attributes:
        tau_u: motion torque J_oᵀF_o + N_o τ_0 (D) [N·m].
        F_o: object wrench [f; m] (6) [N, N·m].
        Lambda_o: object-space inertia (6 × 6).
        N_o: dynamically consistent nullspace (D × D).
    """

    tau_u: np.ndarray
    F_o: np.ndarray
    Lambda_o: np.ndarray
    N_o: np.ndarray


def object_impedance(
    nullspace: ContactNullspace,
    M: np.ndarray,
    h: np.ndarray,
    J_o: np.ndarray,
    Jdot_o_v: np.ndarray,
    Ndot_c_v: np.ndarray,
    v: np.ndarray,
    *,
    a_ref: np.ndarray,
    x_err: np.ndarray,
    v_err: np.ndarray,
    K: np.ndarray,
    D: np.ndarray,
    delta: float,
) -> ObjectImpedance:
    """The object impedance motion torque τ_u of eqs. 5.16–5.17.

    F_o = Λ_o[ẍ_ref + J_o M_c⁻¹(N_c h − Ṅ_c q̇) − J̇_o q̇] + K x̃ + D x̃̇,
    Λ_o = (J_o M_c⁻¹N_c J_oᵀ)⁻¹, N_o = I − J_oᵀΛ_oJ_oM_c⁻¹N_c, τ_u = J_oᵀF_o − δ N_o q̇.

    With τ = PIDC(τ_u, τ_c) the object then follows ẍ_o = ẍ_ref + Λ_o⁻¹(K x̃ + D x̃̇) (eq. 2.47)
    and N_o τ_0 produces no object acceleration (tested against the constrained dynamics).

    Args:
        nullspace: N_c of the contact constraint.
        M: system inertia (eq. 5.13, or the plant's M with the virtual joints).
        h: system bias (eq. 5.14).
        J_o: object Jacobian (6 × D).
        Jdot_o_v: J̇_o q̇ (6).
        Ndot_c_v: Ṅ_c q̇ (:meth:`ContactNullspace.derivative_times_velocity`).
        v: generalized velocities q̇.
        a_ref: desired object acceleration ẍ_ref [m/s², rad/s²] ([v̇; ω̇]).
        x_err: x̃ = x_ref − x (:func:`pose_error`) [m, rad].
        v_err: x̃̇ = ẋ_ref − ẋ [m/s, rad/s].
        K: stiffness (6 × 6).
        D: damping (6 × 6).
        delta: joint-velocity damping gain δ ≥ 0 of τ_0 = −δ q̇ [N·m·s/rad].

    Raises:
        ContactError: δ < 0, or Λ_o⁻¹ singular (the object cannot move consistently).
    """
    if not delta >= 0:
        raise ContactError(f"object_impedance: damping delta must be ≥ 0, got {delta}")
    W = nullspace.weighted_inverse(M)  # M_c⁻¹N_c
    Lambda_inv = J_o @ W @ J_o.T
    Lambda_inv = 0.5 * (Lambda_inv + Lambda_inv.T)
    try:
        L = cholesky(Lambda_inv)
    except LinAlgError as error:
        raise ContactError(f"object-space inertia is singular ({error})") from None
    bias = nullspace.solve_constrained_inertia(M, nullspace.apply(h) - Ndot_c_v)
    inner = a_ref + J_o @ bias - Jdot_o_v
    F_o = cho_solve(L, inner) + K @ x_err + D @ v_err
    JoW = J_o @ W
    N_o = np.eye(J_o.shape[1]) - J_o.T @ cho_solve(L, JoW)
    tau_u = J_o.T @ F_o - delta * (N_o @ v)
    return ObjectImpedance(tau_u, F_o, cho_solve(L, np.eye(6)), N_o)


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector θ·axis of R (3 × 3) [rad], scalar-generic (θ < π)."""
    R = np.asarray(R)
    if R.dtype != object:  # float: the same formulas, compiled (per-tick speed)
        return rotation_vector_kernel(np.ascontiguousarray(R, dtype=float))
    vee = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    cos_theta = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    sin_theta = np.sqrt(np.dot(vee, vee))
    s = float(_values(np.array([sin_theta]))[0])
    if s < 1e-8:  # θ/sin θ → 1 (series); the derivative of the vee part stays exact
        return vee
    theta = np.arctan2(sin_theta, cos_theta)
    return (theta / sin_theta) * vee


@njit
def rotation_vector_kernel(R):
    """The float body of :func:`rotation_vector` (numba; θ < π)."""
    x, y, z = 0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]), 0.5 * (R[1, 0] - R[0, 1])
    out = np.array([x, y, z])
    sin_theta = math.sqrt(x * x + y * y + z * z)
    if sin_theta < 1e-8:
        return out
    theta = math.atan2(sin_theta, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0))
    return (theta / sin_theta) * out


def pose_error(p_ref, R_ref, p, R) -> np.ndarray:
    """x̃ = [p_ref − p; log(R_ref Rᵀ)] (6) [m, rad], the rotation error in world."""
    return np.concatenate([np.asarray(p_ref) - np.asarray(p), rotation_vector(R_ref @ R.T)])


# ---------------------------------------------------------------------------------------------
# Estimation under the rigid-grasp assumption (sec. 5.3.1)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspRecord:
    """The object pose relative to each contact frame, stored when the grasp is closed.

    Attributes:
        p_CO_C: per contact, the object CoM in contact frame C [m] (B × 3).
        R_CO: per contact, the object orientation in C (B × 3 × 3).
    """

    p_CO_C: np.ndarray
    R_CO: np.ndarray


def record_grasp(p_WC, R_WC, p_WO, R_WO) -> GraspRecord:
    """X_CO = X_WC⁻¹ X_WO per contact (B contacts), for :func:`estimate_object_pose`.

    Raises:
        ContactError: no contacts.
    """
    p_WC, R_WC = np.asarray(p_WC, dtype=float), np.asarray(R_WC, dtype=float)
    if p_WC.shape[0] == 0:
        raise ContactError("record_grasp: no contacts")
    p_CO = np.einsum("bji,bj->bi", R_WC, np.asarray(p_WO, dtype=float)[None, :] - p_WC)
    R_CO = np.einsum("bji,jk->bik", R_WC, np.asarray(R_WO, dtype=float))
    return GraspRecord(p_CO, R_CO)


def _polar_rotation(A: np.ndarray, iterations: int = 30) -> np.ndarray:
    """The rotation closest to A (polar factor), by Newton's R ← (R + R⁻ᵀ)/2 (scalar-generic)."""
    R = np.asarray(A)
    for _ in range(iterations):
        R_next = 0.5 * (R + solve(R.T, np.eye(3)))
        change = np.abs(_values(R_next - R)).max()
        R = R_next
        if change < 1e-15:
            break
    return R


def estimate_object_pose(p_WC, R_WC, grasp: GraspRecord):
    """Object pose (p_WO, R_WO) from the contact-frame poses, assuming the grasp is rigid.

    Each contact predicts X_WO = X_WC X_CO; the estimate is the mean position and the chordal
    mean rotation (the polar factor of Σ R_WC R_CO). No external sensor (thesis sec. 5.3.1).
    Assumes the contact *frames* move rigidly with the object (a rigid 6-D grasp); with point
    contacts whose fingertips may roll, their orientations carry no information (not handled).

    Raises:
        ContactError: the number of contacts differs from the record, or the rotations cancel.
    """
    p_WC, R_WC = np.asarray(p_WC), np.asarray(R_WC)
    if p_WC.shape[0] != grasp.p_CO_C.shape[0] or p_WC.shape[0] == 0:
        raise ContactError(
            f"estimate_object_pose: {p_WC.shape[0]} contacts, grasp recorded "
            f"{grasp.p_CO_C.shape[0]}"
        )
    B = p_WC.shape[0]
    p_sum = sum(p_WC[i] + R_WC[i] @ grasp.p_CO_C[i] for i in range(B))
    R_sum = sum(R_WC[i] @ grasp.R_CO[i] for i in range(B))
    if np.linalg.det(_values(R_sum)) <= 1e-6 * B**3:
        raise ContactError("estimate_object_pose: the contacts' orientation predictions cancel")
    return p_sum / B, _polar_rotation(R_sum / B)


def estimate_object_twist(G_a: np.ndarray, V_contacts: np.ndarray) -> np.ndarray:
    """Object twist [v_o; ω_o] solving G_aᵀ ẋ_o = V_c in least squares (rigid grasp).

    Args:
        G_a: grasp matrix of the physical contacts only (6 × n_c, no virtual contact).
        V_contacts: stacked contact twists J_a q̇ (n_c) in the same row layout.

    Raises:
        ContactError: G_a has rank < 6 (twist not observable from these contacts).
    """
    return _grasp_pinv_transpose(G_a) @ V_contacts


@dataclass(frozen=True)
class SlipReport:
    """Constraint-velocity check ‖J_c q̇‖ against a threshold (sec. 5.3.1).

    Attributes:
        constraint_velocity: ‖J_c q̇‖ [m/s, rad/s mixed as stacked].
        per_contact: ‖J_c q̇‖ of each contact's rows.
        slipping: per contact, above the threshold.
        any_slip: some contact slips.
    """

    constraint_velocity: float
    per_contact: np.ndarray
    slipping: np.ndarray
    any_slip: bool


def detect_slip(J_c: np.ndarray, v: np.ndarray, rows: Sequence[slice], threshold: float):
    """Slip flag: ‖(J_c q̇)_i‖ > threshold for contact i's rows (thesis: J_c q̇ ≠ 0).

    Raises:
        ContactError: a negative or non-finite threshold, or a non-finite J_c q̇.
    """
    if not (np.isfinite(threshold) and threshold >= 0):
        raise ContactError(f"detect_slip: threshold must be finite and ≥ 0, got {threshold}")
    rate = _values(np.asarray(J_c) @ np.asarray(v))
    if not np.all(np.isfinite(rate)):
        raise ContactError("detect_slip: non-finite constraint velocity")
    per = np.array([np.linalg.norm(rate[r]) for r in rows])
    slipping = per > threshold
    return SlipReport(float(np.linalg.norm(rate)), per, slipping, bool(np.any(slipping)))


__all__ = [
    "GraspRecord",
    "ObjectImpedance",
    "ObjectModel",
    "ObjectModelError",
    "SlipReport",
    "detect_slip",
    "estimate_object_pose",
    "estimate_object_twist",
    "free_body_terms_kernel",
    "object_bias",
    "object_impedance",
    "object_inertia_matrix",
    "object_jacobian",
    "object_jacobian_bias",
    "pose_error",
    "record_grasp",
    "replace_free_body_terms",
    "replace_object_terms",
    "robot_block_inverse",
    "rotation_vector",
    "rotation_vector_kernel",
    "system_bias",
    "system_inertia",
]
