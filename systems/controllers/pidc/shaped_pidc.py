"""Ψ-shaped DynGHC task hierarchy inside the contact-consistent, actuated-only space of PIDC.

Thesis ch. 6, "Future Directions", item 2: fuse the projection shaping of ch. 4 (DynGHC,
eqs. 4.25–4.31, Alg. 1/2) with the projector that resolves underactuation in ch. 5 (PIDC,
eq. 5.7). This module is the numerical kernel of that fusion; it is a pure function of the
model terms (its LeafSystem:
:mod:`primo.systems.controllers.pidc.shaped_controller`; float and AutoDiffXd inputs) built from
the existing kernels: the contact nullspace and M_c
of :class:`primo.systems.controllers.pidc.contact_nullspace.ContactNullspace`, the shaped projectors
of :class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque`, the task inertia of
:func:`primo.systems.controllers.dynghc.task_inertia.task_inertia_pinv` and the eq. 5.7
projection of
:func:`primo.systems.controllers.pidc.pidc_projection.pidc_torque`.

**Setting and conventions** (those of :mod:`primo.systems.controllers.pidc.contact`). D generalized
velocities; the
actuated joints S = diag(``actuated``) (eqs. 5.1, 5.15; passive/virtual joints False); the
rigid contact constraint J_c q̇ = 0, J_c q̈ + J̇_c q̇ = 0 (eq. 2.32) with J_c ∈ R^{m×D} of any
rank (m = 0: no contact); the thesis's sign of the contact wrench (eq. 2.9),

    S τ = M q̈ + h + J_cᵀ F_c ,                                                        (SP.0)

F_c being the wrench the robot exerts on the environment (a foot pushing down has f_z < 0).
A KKT solver written as M q̈ + h = Sᵀτ + J_cᵀλ has λ = −F_c. The projector is the thesis's
orthogonal N_c = I − J_c⁺J_c (eqs. 2.42–2.43; "P" in issue 16), the constrained inertia
M_c = N_c M + I − N_c (eq. 2.46) and the constrained equation of motion is eq. 2.47,
q̈ = M_c⁻¹(N_c(τ − h) + Ṅ_c q̇); Ṅ_c q̇ = −(J_cᵀ)⁺ᵀ J̇_c q̇ holds on the constraint
(J_c q̇ = 0,
:meth:`~primo.systems.controllers.pidc.contact_nullspace.ContactNullspace.derivative_times_velocity`).

**Derivation.** Write eq. 2.47 with the weighting W_c of sec. 2.3.3 (last paragraph) and
eq. 5.17,

    W_c = M_c⁻¹ N_c = N_c (N_c M N_c + I − N_c)⁻¹ N_c       (symmetric PSD, rank D − r),  (SP.1)
    q̈ = W_c (τ − h) + q̈_b ,    q̈_b = M_c⁻¹ Ṅ_c q̇ ,                                     (SP.2)

so that a task i with Jacobian J_i (m_i × D) accelerates as (eq. 2.50 with h kept in τ)

    ẍ_i = J_i q̈ + J̇_i q̇ = J_i W_c (τ − h) + J_i q̈_b + J̇_i q̇ .                         (SP.3)

Task torques: eq. 2.51 per task, with the compensation h outside the prioritized sum as in
:mod:`primo.systems.controllers.dynghc.prioritized` (the thesis adds gravity compensation once in
joint space, sec. 3.2),

    τ_i = J_iᵀ Λ_{c,i} (ẍ_cmd,i − J̇_i q̇ − J_i q̈_b) ,   Λ_{c,i} = (J_i W_c J_iᵀ)⁻¹ ,       (SP.4)

with ẍ_cmd,i the commanded task acceleration (reference plus feedback, eq. 2.13); a
rank-deficient task gets the pseudoinverse inertia of
:func:`primo.systems.controllers.dynghc.task_inertia.task_inertia_pinv`
(e.g. a task row inside range(J_cᵀ), which the constraint fixes: that row gets no force, the
others stay exact; PIDC's Cholesky of Λ_c⁻¹ instead accepts the rounding-level pivot).

A level *every* row of which the contacts fix (a position task on an active contact point:
J_i N_c = 0) needs a scale from outside Λ_{c,i}⁻¹ = J_i W_c J_iᵀ: computed, J̄_i = fl(J_i N_c)
is O(u ‖J_i‖) (u the unit roundoff), so Λ_{c,i}⁻¹ is a well-conditioned matrix of eigenvalues
O(u² ‖J_i‖² ‖W̃_c‖) ≈ 1e-32 that the relative rank test of ``task_inertia_pinv`` (λ_min vs
λ_max of the same matrix) accepts and inverts (τ_i ≈ 1e32). A scale that does not vanish with
the projection: W_c = N_c W_c N_c gives, for every unit y,

    yᵀ J_i W_c J_iᵀ y ≤ ‖N_c J_iᵀ y‖² ‖W_c‖₂ ≤ ‖J_i‖_F² tr W_c =: s_i ,

and the level is fixed by the contacts when the whole of its inverse inertia is below the
relative rank tolerance RANK_RTOL (1e-9, the one of ``task_inertia_pinv``) of that bound:

    tr(J_i W_c J_iᵀ) ≤ RANK_RTOL · ‖J_i‖_F² tr W_c   ⇒   Λ_{c,i} = 0 ,  τ_i = 0 .        (SP.4a)

(tr ≥ λ_max: every direction of the level is then below RANK_RTOL s_i; decided on the float
values.) A level that fails (SP.4a) has λ_max(Λ_{c,i}⁻¹) > RANK_RTOL s_i / m_i, so its rows in
range(J_cᵀ) (λ = O(u² s_i)) fail the relative test and get no force through Alg. 2's ε, as
above; such ticks are unchanged bit for bit. The level's rounding-level J̄_i stays in (SP.6),
where Alg. 2's absolute ε drops it (its residual norms are O(u ‖J_i‖ ‖L̃‖)), so the other
levels see the hierarchy without it.

Shaped projectors. Alg. 1 (line 6) needs a symmetric *positive definite* W = L Lᵀ, and W_c is
singular on the constrained space range(J_cᵀ). Complete it there with the identity,

    W̃_c = W_c + (I − N_c) = (N_c M N_c + I − N_c)⁻¹   (SPD when M is positive on range(N_c)),
                                                                                       (SP.5)
and give Alg. 1 the Jacobians projected onto the motion space,

    J̄_i = J_i N_c ,  J̄_aug = [J̄_1; …; J̄_K] .                                             (SP.6)

Because N_c W_c = W_c and N_c (I − N_c) = 0,

    J̄_i W̃_c = J_i W_c ,    J̄_i W̃_c J̄_jᵀ = J_i W_c J_jᵀ ,                                 (SP.7)

so the Gram matrix that Alg. 1/2 factor, hence Q_i, the ε rank decisions and the kept rows,
depend only on the constrained dynamics; the completion is invisible. The shaped projectors
are eq. 4.28 with this pair (Ψ and A_i of eqs. 4.25, 4.27 unchanged),

    N'_{c,i} = (L̃ᵀ)⁻¹ (I − Q_i A_isr Q_iᵀ) L̃ᵀ ,   W̃_c = L̃ L̃ᵀ ,  Alg. 2 on X = L̃ᵀ J̄_augsᵀ ,  (SP.8)

and the motion torque is eq. 4.26 inside PIDC's τ_u:

    τ_u = h + Σ_i N'_{c,i} τ_i .                                                        (SP.9)

Dynamic consistency in the constrained space (eq. 4.29 → 4.30/4.31 with M⁻¹ → W_c). The
acceleration the term N'_{c,i}τ_i induces in task j is, by (SP.2), (SP.7), (SP.8),

    ẍ_{i→j} = J_j W_c N'_{c,i} τ_i = (L̃ᵀJ̄_jᵀ)ᵀ (I − Q_i A_isr Q_iᵀ) L̃ᵀ τ_i .             (SP.10)

If task j's rows come first in row i's sort (α_{i,j} the largest entry of row i) and are all
kept, the first columns of Q_i span L̃ᵀJ̄_jᵀ and the others are orthogonal to it, so
ẍ_{i→j} = (1 − α_{i,j}) J_j W_c τ_i: zero for a strict α_{i,j} = 1 (eq. 4.30), scaled by
1 − α for a soft priority (eq. 4.31 with T = α I). Hence, for a strict hierarchy with task 1
on top (α_{1,·} = 0, α_{i,1} = 1 for i > 1), (SP.3), (SP.4), (SP.9) give

    ẍ_1 = J_1 W_c τ_1 + J_1 q̈_b + J̇_1 q̇ = ẍ_cmd,1   exactly,                              (SP.11)

and the lower tasks act only in task 1's constraint-consistent, dynamically consistent
nullspace (J_c Δq̈ = 0 and J_1 Δq̈ = 0 for their share Δq̈ = W_c Σ_{i>1} N'_{c,i} τ_i).

Contact wrench and actuation (eqs. 2.48, 5.7, unchanged):

    ε = M q̈ = M (W_c (τ_u − h) + q̈_b) ,   τ_c = J_cᵀ F_c,des + h + ε ,                    (SP.12)
    τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺] (I − N_c) τ_c .                    (SP.13)

What is achieved. When the contacts resolve the underactuation exactly (rank B = n_u with
B = UᵀQ₁ of :class:`primo.systems.controllers.pidc.pidc_projection.PidcProjection`; eq. 5.7 = eq.
5.6), τ = N_cτ_u +
(I − N_c)(τ_c + τ_s) with (I − S)τ = 0. Then N_cτ = N_cτ_u, so the constrained motion of
(SP.0) is exactly (SP.2) with τ_u: the projection onto the actuated joints does not disturb the
shaped hierarchy, and (SP.10)–(SP.11) hold for the robot. The contact wrench satisfies
J_cᵀF_c = J_cᵀF_c,des + (I − N_c)τ_s with Q₁ᵀ(I − N_c)τ_s ∈ range(Bᵀ), i.e.

    fᵀ J_c J_cᵀ (F_c − F_c,des) = 0   for every f with (I − S) J_cᵀ f = 0 :              (SP.14)

F_c is controlled along the *internal* wrenches, those that exert no generalized force on the
passive coordinates (a grasp's squeezing forces, a quadruped's foot forces that cancel on the
base); the rest of F_c is whatever carries the passive bodies (eq. 5.2's τ_s). Fully actuated
(S = I): J_cᵀF_c = J_cᵀF_c,des, F_c = F_c,des for a full-row-rank J_c. With fewer constraints
than passive DOFs (rank B < n_u, thesis sec. 5.3.2 case 2) eq. 5.7 is a least-squares solution
and N_cτ ≠ N_cτ_u along the free passive directions: the hierarchy is then not exact.

Limits (tested). (A) K = 1, Ψ = 0: N'_{c,1} = I and τ_u = h + τ_1 is eq. 2.51 with PIDC's
secondary torque τ_0 = h (``PidcConfig.nullspace_bias``, zero posture gains, δ = 0): τ is the
PIDC tick (:func:`primo.systems.controllers.pidc.projection_kernels.rotated_pidc_kernel`). With a
strict second task, τ equals the
PIDC tick with τ_0 = h + τ_2 (the dynamically consistent nullspace N_t of eq. 2.51 / 5.16 equals
N'_{c,2} on the motion space). (B) No contact (m = 0) and S = I: N_c = I, W̃_c = M⁻¹, q̈_b = 0,
I − N_c = 0, so τ = h + Σ N'_i τ_i is DynGHC (eq. 4.26,
:class:`primo.systems.controllers.dynghc.controller.DynGhcController`).

**New vs the thesis.** The thesis has DynGHC in free space (W = M⁻¹, ch. 4), PIDC with one
task and the dynamically consistent nullspace of weighting W_c (eqs. 2.51, 5.16–5.17; sec.
2.3.3 notes that several prioritized objectives are possible with W_c), the analytic
underactuated projection (eq. 5.7), and names their fusion as future work (ch. 6, item 2). New
here: the SPD completion (SP.5) that lets Alg. 1/2 run on the singular W_c with the projected
Jacobians (SP.6) and its invariance (SP.7); the motion torque (SP.9); the constrained coupling
(SP.10) and the exact top task (SP.11); the statement (SP.14) of which contact wrench PIDC
controls under underactuation. Not here: contact switching (the discontinuity of N_c, sec.
5.3.2) and learned Ψ (ch. 3).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from primo.systems.controllers.dynghc.fast_torque import DynGhcTorque
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS
from primo.systems.controllers.dynghc.task_inertia import RANK_RTOL, task_inertia_pinv
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.pidc_projection import pidc_torque
from primo.systems.core.scalar import values_of

__all__ = [
    "ShapedPidcTick",
    "ShapedPidcTorque",
    "TaskAcceleration",
    "shaped_pidc_torque",
]


def _as_float(a) -> np.ndarray:
    """``a`` as a float array (the float tick's LAPACK paths)."""
    return np.asarray(a, dtype=float)


def _fixed_by_contacts(J, J_bar, W_tilde, trace_W_c: float) -> bool:
    """Whether the contacts fix every row of a level: (SP.4a), on the float values.

    Args:
        J: the level's Jacobian J_i (m_i × D).
        J_bar: its projection J_i N_c (SP.6).
        W_tilde: the completion W̃_c (SP.5); J̄_i W̃_c J̄_iᵀ = J_i W_c J_iᵀ (SP.7).
        trace_W_c: tr W_c of (SP.1).
    """
    if J.dtype == object or J_bar.dtype == object or W_tilde.dtype == object:
        J, J_bar, W_tilde = values_of(J), values_of(J_bar), values_of(W_tilde)
    inverse_inertia = float(((J_bar @ W_tilde) * J_bar).sum())  # tr(J_i W_c J_iᵀ)
    return inverse_inertia <= RANK_RTOL * float((J * J).sum()) * trace_W_c


def _check_nullspace(nullspace: ContactNullspace, J_c: np.ndarray) -> None:
    """Raises ContactError unless ``nullspace`` was built from J_c's values (the float values)."""
    if not isinstance(nullspace, ContactNullspace):
        raise ContactError(
            "ShapedPidcTorque: nullspace must be a ContactNullspace, got "
            f"{type(nullspace).__name__}"
        )
    built = nullspace.J_c
    same = built.shape == J_c.shape and bool(np.array_equal(values_of(built), values_of(J_c)))
    if not same:
        raise ContactError(
            f"ShapedPidcTorque: the nullspace passed was built from another J_c (shape "
            f"{built.shape}, this tick's {J_c.shape}, or different entries)"
        )


class TaskAcceleration(NamedTuple):
    """One motion task of the hierarchy: ẍ = J q̈ + J̇ q̇ should equal ``xdd_cmd``.

    Attributes:
        J: task Jacobian J_i (m_i × D).
        Jdot_v: its bias acceleration J̇_i q̇ (m_i) [m/s², rad/s²].
        xdd_cmd: the commanded task acceleration ẍ_cmd,i (reference + feedback, eq. 2.13).
    """

    J: np.ndarray
    Jdot_v: np.ndarray
    xdd_cmd: np.ndarray


class ShapedPidcTick(NamedTuple):
    """What one evaluation of :class:`ShapedPidcTorque` computes.

    Attributes:
        tau: generalized forces τ of (SP.13) (D) [N·m]; zero on the passive coordinates when
            the underactuation is resolved exactly.
        tau_u: the motion torque τ_u of (SP.9) (D) [N·m].
        tau_c: the contact torque τ_c of (SP.12) (D) [N·m].
        qdd: the constrained acceleration (SP.2) that τ_u produces (D) [rad/s², m/s²].
        task_torques: the task torques τ_i of (SP.4) as columns (D × K) [N·m].
        W_c: the weighting M_c⁻¹N_c of (SP.1) (D × D).
        N_c: the orthogonal contact nullspace (D × D).
    """

    tau: np.ndarray
    tau_u: np.ndarray
    tau_c: np.ndarray
    qdd: np.ndarray
    task_torques: np.ndarray
    W_c: np.ndarray
    N_c: np.ndarray


class ShapedPidcTorque:
    """τ of a Ψ-shaped DynGHC hierarchy inside PIDC's constrained, actuated space (SP.1–SP.13).

    Keeps one :class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque` (its sort-order
    plans are cached), as a
    controller would. Float inputs take the LAPACK paths of the kernels it calls; any object
    (AutoDiffXd) input their scalar-generic paths (the literal Alg. 1 and the eq. 5.7 projection
    of :class:`primo.systems.controllers.pidc.pidc_projection.PidcProjection`, every rank and
    sort decision taken on the float values), so ``Linearize`` can differentiate the tick.

    Args:
        task_dims: m_1 … m_K, the row counts of the K task Jacobians (order = Ψ's order).
        num_velocities: D.
        eps: Alg. 2's ε (absolute, on the residual norm of a column of L̃ᵀJ̄_augᵀ).
    """

    def __init__(self, task_dims: Sequence[int], num_velocities: int, *, eps: float = DEFAULT_EPS):
        self.task_dims = tuple(int(m) for m in task_dims)
        self.D = int(num_velocities)
        self.eps = float(eps)
        self._shaped = DynGhcTorque(self.task_dims, self.D, eps=self.eps)

    def __call__(
        self, M, h, J_c, Jdot_c_v, F_c_desired, tasks, Psi, actuated, *, nullspace=None
    ) -> np.ndarray:
        """τ (D) [N·m] of (SP.13); the arguments are those of :meth:`evaluate`."""
        return self.evaluate(
            M, h, J_c, Jdot_c_v, F_c_desired, tasks, Psi, actuated, nullspace=nullspace
        ).tau

    def evaluate(
        self,
        M: np.ndarray,
        h: np.ndarray,
        J_c: np.ndarray,
        Jdot_c_v: np.ndarray,
        F_c_desired: np.ndarray,
        tasks: Sequence[TaskAcceleration],
        Psi: np.ndarray,
        actuated: np.ndarray,
        *,
        nullspace: ContactNullspace | None = None,
    ) -> ShapedPidcTick:
        """The full tick of (SP.1)–(SP.13).

        Args:
            M: joint-space inertia (D × D) [kg·m²], positive on the motion space range(N_c).
            h: bias C q̇ − τ_g (D) [N·m].
            J_c: constraint Jacobian (m × D, any rank; m = 0: no contact).
            Jdot_c_v: J̇_c q̇ (m); q̇ is assumed on the constraint (J_c q̇ = 0).
            F_c_desired: the desired contact wrench F_c,des (m, rows of J_c, sign of eq. 2.9).
            tasks: the K tasks (J_i, J̇_i q̇, ẍ_cmd,i) (:class:`TaskAcceleration` or tuples); a
                level the contacts fix entirely gets τ_i = 0 ((SP.4a)).
            Psi: K × K priority matrix (eq. 4.25).
            actuated: S of eq. 5.15 as a boolean mask (D).
            nullspace: the tick's :class:`ContactNullspace` of this J_c (None: built here). A
                caller that already used it (e.g. for W_c = ``nullspace.weighted_inverse(M)``
                of the same M, (SC.1)) passes it so that the QR of J_cᵀ and W_c (SP.1), which
                the nullspace keeps, are computed once per tick; the torques are the same bits.

        Raises:
            ContactError: bad J_c, M singular on the motion space, or a ``nullspace`` of
                another J_c (different shape or values).
            PriorityMatrixError: bad Ψ. ValueError: sizes that do not match the task dims.
        """
        tasks = [TaskAcceleration(*task) for task in tasks]
        arrays = (M, h, J_c, Jdot_c_v, F_c_desired, Psi, *[a for task in tasks for a in task])
        generic = "O" in [np.asarray(a).dtype.kind for a in arrays]  # ≈ 4 µs per tick
        # float: LAPACK paths on float arrays; any object (AutoDiffXd) input: the generic paths
        as_array = np.asarray if generic else _as_float
        M, h = as_array(M), as_array(h)
        D = self.D
        J_c = as_array(J_c).reshape(-1, D)
        Jdot_c_v = as_array(Jdot_c_v).reshape(-1)
        F_c_desired = as_array(F_c_desired).reshape(-1)
        if Jdot_c_v.shape != (J_c.shape[0],) or F_c_desired.shape != (J_c.shape[0],):
            raise ContactError(
                f"ShapedPidcTorque: J_c has {J_c.shape[0]} rows but J̇_c q̇ has "
                f"{Jdot_c_v.size} and F_c,des {F_c_desired.size} entries"
            )
        if tuple(np.shape(task.J)[0] for task in tasks) != self.task_dims:
            raise ValueError(
                f"ShapedPidcTorque: task dims {self.task_dims}, got "
                f"{[np.shape(task.J) for task in tasks]}"
            )
        if nullspace is None:
            nullspace = ContactNullspace(J_c)
        else:
            _check_nullspace(nullspace, J_c)
        N_c = nullspace.matrix()
        W_c = nullspace.weighted_inverse(M)  # (SP.1), raises ContactError if singular
        W_c = 0.5 * (W_c + W_c.T)
        W_tilde = W_c + (np.eye(D) - N_c)  # (SP.5)
        if nullspace.rank:
            Ndot_v = nullspace.derivative_times_velocity(Jdot_c_v)
            qdd_b = nullspace.solve_constrained_inertia(M, Ndot_v)  # (SP.2)
        else:
            qdd_b = np.zeros(D)
        projected = []
        torques = np.empty((D, len(tasks)), dtype=object if generic else float)
        trace_W_c = float((W_c if W_c.dtype != object else values_of(W_c)).trace())
        for i, task in enumerate(tasks):
            J = as_array(task.J)
            J_bar = J @ N_c  # (SP.6)
            if _fixed_by_contacts(J, J_bar, W_tilde, trace_W_c):
                Lambda = np.zeros((J.shape[0], J.shape[0]))  # (SP.4a)
            else:
                Lambda = task_inertia_pinv(J_bar, W_tilde, eps=self.eps)  # (SP.4) via (SP.7)
            rhs = as_array(task.xdd_cmd) - as_array(task.Jdot_v) - J @ qdd_b
            torques[:, i] = J.T @ (Lambda @ rhs)  # (SP.4)
            projected.append(J_bar)
        tau_u = h + self._shaped(Psi, np.vstack(projected), torques, W=W_tilde)  # (SP.8), (SP.9)
        qdd = W_c @ (tau_u - h) + qdd_b  # (SP.2) = eq. 2.47
        tau_c = h + M @ qdd  # (SP.12), eq. 2.48
        if J_c.shape[0]:
            tau_c = tau_c + J_c.T @ F_c_desired
        tau = pidc_torque(J_c, np.asarray(actuated, dtype=bool), tau_u, tau_c)  # (SP.13), eq. 5.7
        return ShapedPidcTick(tau, tau_u, tau_c, qdd, torques, W_c, N_c)


def shaped_pidc_torque(
    M: np.ndarray,
    h: np.ndarray,
    J_c: np.ndarray,
    Jdot_c_v: np.ndarray,
    F_c_desired: np.ndarray,
    tasks: Sequence[TaskAcceleration],
    Psi: np.ndarray,
    actuated: np.ndarray,
    *,
    eps: float = DEFAULT_EPS,
) -> np.ndarray:
    """τ of (SP.13) in one call (a one-shot :class:`ShapedPidcTorque`; see its ``evaluate``)."""
    tasks = [TaskAcceleration(*task) for task in tasks]
    dims = [np.shape(task.J)[0] for task in tasks]
    kernel = ShapedPidcTorque(dims, np.shape(M)[0], eps=eps)
    return kernel(M, h, J_c, Jdot_c_v, F_c_desired, tasks, Psi, actuated)
