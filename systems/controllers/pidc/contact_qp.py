"""Optional QP distribution of the desired contact forces F_c of PIDC (thesis secs. 5.3, 5.6).

The thesis commands F_c with a heuristic (forces toward the contact centroid, or pushing along
the normals, of configured magnitudes; sec. 5.4.1,
:func:`primo.systems.controllers.pidc.contact_forces.centroid_contact_forces`)
and notes that "friction cones are not considered for simplicity … because inequality
constraints cannot be solved analytically by projection operations" (sec. 5.6). It points to the
optimization of the contact wrenches as a quadratic program: for the fully actuated PIDC in

- [96] H.-C. Lin, J. Smith, K. K. Babarahmati, N. Dehio, M. Mistry, "A projected inverse
  dynamics approach for multi-arm Cartesian impedance control", IEEE/RSJ ICRA 2018 — "a
  quadratic program optimizes contact wrenches which satisfy friction cone constraints and
  minimize reference torques";

and its extension to the underactuated case "based on the analytical projector described here"
(eq. 5.7), [112] (cited in sec. 5.6; its entry is missing from the bibliography text we have,
which ends at [98]). This module implements that idea, grasp force optimization as a QP, on top
of the analytical projection:

1. :func:`contact_force_map`: for an underactuated robot the force the robot really exerts is
   not the commanded F_c. With τ(F) = pidc_torque(J_c, S, τ_u, J_cᵀF + h + ε) (eq. 5.7 with the
   τ_c of eq. 2.48) the predicted constraint force is λ(F) = (J_cᵀ)⁺(τ(F) − h − ε) (the
   ``contact_force`` output of :mod:`primo.systems.controllers.pidc.controller`), which is affine:
   λ(F) = A F + b. With the
   notation of :mod:`primo.systems.controllers.pidc.contact` (J_cᵀ = Q₁R, B = UᵀQ₁, the contact
   operator
   Q₁(I − B⁺B)Q₁ᵀ of eq. 5.7):

       A = R⁻¹(I − B⁺B)R,    b = λ(0) = (J_cᵀ)⁺(τ(0) − h − ε).

   B⁺B is the orthogonal projector onto range(Bᵀ), so A is an (oblique) projector: the passive
   coordinates remove n_u directions of F (A = I for a fully actuated robot), and b carries
   what the object's or base's motion demands (for the hand at rest: the object's weight).
2. :func:`distribute_contact_forces`: the QP

       min_F  ½ w ‖F − F_ref‖² + ½ ε_F ‖F‖²
       s.t.   f_n,i = −n_iᵀλ_i ≥ f_min,i                      [N]
              d_ijᵀλ_i ≤ μ_eff,i f_n,i − margin,   j = 1…k     [N]
              λ = A F + b

   with the outward unit normals n_i of the contacted surfaces (the convention of
   :func:`primo.systems.controllers.pidc.contact_forces.friction_cone_margins` and
   :func:`primo.systems.controllers.pidc.contact_forces.pushing_contact_forces`: λ is the force the
   robot exerts *on* the
   surface, so it pushes along −n_i, and f_n > 0 means pushing), and a linearized friction
   pyramid of k facets (unit tangential facet normals d_ij, equally spaced) inscribed in the
   Coulomb cone ‖f_t‖ ≤ μ f_n: μ_eff = μ cos(π/k). The pyramid with margin m lies inside the
   cone with the margin m / cos(π/k) ≥ m (its vertices are at the radius
   (μ_eff f_n − m) / cos(π/k) = μ f_n − m / cos(π/k)), so :func:`friction_cone_margins` of the
   solution reports margins ≥ m. ``"clarabel_socp"`` imposes the exact cone
   ‖f_t‖ ≤ μ f_n − m as a second-order cone instead.

   ε_F (``regularization``, default 1e-6, in the units of w) keeps the Hessian (w + ε_F) I
   positive definite when w = 0 (then F is the minimum-norm feasible command) and otherwise
   biases the solution toward smaller forces by the relative amount ε_F / (w + ε_F). With the
   default F_ref = 0 the QP returns the minimum-norm command whose predicted forces satisfy the
   friction constraints; with F_ref = the heuristic F_c it returns the closest feasible
   command to the heuristic (F_ref itself when that is feasible, up to ε_F / (w + ε_F)).

Point contacts only (3 rows of λ per contact, world-aligned). Float only: a QP solution is not
differentiable, so AutoDiffXd inputs raise (a controller that linearizes must hold F_c fixed).

The QP is a Drake :class:`~pydrake.solvers.MathematicalProgram` solved by the solver named
explicitly (``"osqp"`` → :class:`~pydrake.solvers.OsqpSolver`, ``"clarabel"`` and
``"clarabel_socp"`` → :class:`~pydrake.solvers.ClarabelSolver`), never a solver Drake would pick.

Errors: :class:`ContactForceQPError` (a
:class:`primo.systems.controllers.pidc.contact.ContactError`) when the solver is
unavailable, the problem is infeasible, or the solver fails or returns an inaccurate or
non-finite solution (names the solver and the status);
:class:`~primo.systems.controllers.pidc.contact.ContactError`
for invalid input (shapes, μ ≤ 0, f_min < 0, non-finite values, a rank-deficient J_c);
:class:`~primo.systems.core.errors.UnknownNameError` for an unknown solver name.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from primo.systems.controllers.pidc.contact import COUPLING_ATOL, ContactError
from primo.systems.controllers.pidc.contact_forces import friction_cone_margins
from primo.systems.controllers.pidc.contact_nullspace import FullRankConstraintBasis
from primo.systems.controllers.pidc.pidc_projection import pidc_torque
from primo.systems.core.errors import UnknownNameError
from primo.systems.numerics.linalg import range_basis

SOLVERS = ("osqp", "clarabel", "clarabel_socp")
DEFAULT_FACETS = 4  # friction pyramid facets k
DEFAULT_REGULARIZATION = 1e-6  # ε_F of the cost (module docstring)
DEFAULT_TOLERANCE = 1e-8  # OSQP eps_abs / eps_rel, Clarabel tol_feas / tol_gap_abs / tol_gap_rel
# A returned solution may violate a constraint by at most this much relative to the force scale
# max(1 N, ‖λ‖∞, ‖b‖∞); a larger violation is an inaccurate solve (ContactForceQPError).
FEASIBILITY_RTOL = 1e-6
_OSQP_SOLVED = 1  # OSQP's status_val for "solved" (2 is "solved inaccurate")
_CLARABEL_SOLVED = "Solved"  # not "AlmostSolved" (reduced accuracy)


class ContactForceQPError(ContactError):
    """The contact-force QP failed: solver unavailable, infeasible, inaccurate or non-finite.

    Attributes:
        solver: the solver name (``"osqp"``, ``"clarabel"``, ``"clarabel_socp"``).
        status: the solver's status (Drake's SolutionResult name, the solver's own code).
    """

    def __init__(self, solver: str, status: str, detail: str = ""):
        self.solver, self.status = solver, status
        super().__init__(
            f"contact-force QP with solver {solver!r} failed: {status}"
            + (f" ({detail})" if detail else "")
        )


# ---------------------------------------------------------------------------------------------
# The affine map F_c → predicted λ
# ---------------------------------------------------------------------------------------------


def _float_vector(name: str, x, size: int) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype == object:
        raise ContactError(f"{name}: float input required (the QP is not differentiable)")
    x = x.astype(float, copy=False)
    if x.shape != (size,):
        raise ContactError(f"{name} must have shape ({size},), got {x.shape}")
    if not math.isfinite(x.sum()):
        raise ContactError(f"{name} has non-finite entries")
    return x


def contact_force_map(
    J_c: np.ndarray, actuated: np.ndarray, tau_u: np.ndarray, tau_rest: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with λ(F) = A F + b, the predicted constraint force of PIDC for the command F.

    τ(F) = pidc_torque(J_c, S, τ_u, J_cᵀF + τ_rest) (eq. 5.7, τ_c of eq. 2.48 with
    τ_rest = h + ε) and λ(F) = (J_cᵀ)⁺(τ(F) − τ_rest) (the predicted force of
    :mod:`primo.systems.controllers.pidc.controller`). A = ∂λ/∂F = R⁻¹(I − B⁺B)R from J_cᵀ = Q₁R
    (unpivoted QR) and
    B = Q₁[passive] (B⁺B the projector onto range(Bᵀ), rank decided with
    :data:`primo.systems.controllers.pidc.contact.COUPLING_ATOL` as in
    :class:`primo.systems.controllers.pidc.pidc_projection.PidcProjection`), and
    b = λ(0) from :func:`primo.systems.controllers.pidc.pidc_projection.pidc_torque`. A = I when
    every joint is actuated.

    Args:
        J_c: constraint Jacobian (m × D), full row rank (e.g.
            :attr:`primo.systems.controllers.pidc.contact_set.ContactKinematics.J_c_rows`, an
            absolute point-foot stack).
        actuated: S as a boolean mask (D),
        :func:`primo.systems.controllers.pidc.pidc_projection.actuated_mask`.
        tau_u: the motion torque τ_u (D) [N·m or N].
        tau_rest: h + ε (D) [N·m or N] (eq. 2.48).

    Returns:
        A (m × m) [1] and b (m) [N].

    Raises:
        ContactError: wrong shapes, non-finite or AutoDiffXd input, no rows, or J_c without
            full row rank.
    """
    J_c = np.asarray(J_c)
    if J_c.dtype == object:
        raise ContactError("contact_force_map: float J_c required (the QP is not differentiable)")
    J_c = J_c.astype(float, copy=False)
    if J_c.ndim != 2 or J_c.shape[0] == 0:
        raise ContactError(f"contact_force_map: J_c must be a non-empty m × D, got {J_c.shape}")
    m, D = J_c.shape
    actuated = np.asarray(actuated)
    if actuated.shape != (D,) or actuated.dtype != bool:
        raise ContactError(
            f"contact_force_map: actuated must be a boolean mask of shape ({D},), "
            f"got {actuated.dtype} {actuated.shape}"
        )
    tau_u = _float_vector("contact_force_map: tau_u", tau_u, D)
    tau_rest = _float_vector("contact_force_map: tau_rest", tau_rest, D)
    basis = FullRankConstraintBasis(J_c)  # ContactError for non-finite entries
    if not basis.full_rank:
        raise ContactError(
            f"contact_force_map: J_c ({m} × {D}) does not have full row rank; pass independent "
            "rows (ContactKinematics.J_c_rows, not eq. 2.36's J_c)"
        )
    R = np.triu(basis.R)  # m × m, J_cᵀ = Q₁R
    B = basis.Q1[~actuated]  # n_u × m
    A = np.eye(m)
    if B.shape[0]:
        Q_b = range_basis(B.T, rtol=None, atol=COUPLING_ATOL).Q  # range(Bᵀ), B⁺B = Q_bQ_bᵀ
        if Q_b.shape[1]:
            A = A - basis.solve_R(Q_b @ (Q_b.T @ R))
    tau_0 = pidc_torque(J_c, actuated, tau_u, tau_rest)
    b = basis.pinv_apply(tau_0 - tau_rest)
    return A, b


# ---------------------------------------------------------------------------------------------
# The friction pyramid
# ---------------------------------------------------------------------------------------------


def tangent_basis(normals_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents t₁, t₂ (B × 3 each) with (t₁, t₂, n) right-handed, for unit normals n."""
    n = np.asarray(normals_W, dtype=float).reshape(-1, 3)
    # The world axis least aligned with n keeps t₁ well conditioned.
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
    t1 = axis - (axis * n).sum(axis=1)[:, None] * n
    t1 /= np.sqrt((t1 * t1).sum(axis=1))[:, None]
    return t1, np.cross(n, t1)


def friction_pyramid(normals_W: np.ndarray, mu, *, facets: int = DEFAULT_FACETS):
    """Facet rows of the k-facet pyramid inscribed in each friction cone (module docstring).

    λ_i (the force on the surface of outward unit normal n_i) is inside pyramid i with margin m
    iff G_i λ_i ≤ −m componentwise, G_i = [d_ijᵀ + μ_eff,i n_iᵀ]_j (k × 3): the tangential
    force along d_ij is at most μ_eff f_n − m, f_n = −n_iᵀλ_i, μ_eff = μ cos(π/k).

    Args:
        normals_W: unit normals (B × 3), outward from the contacted surfaces.
        mu: friction coefficient μ per contact (B) or one for all.
        facets: k ≥ 3.

    Returns:
        G (B × k × 3) [1] and μ_eff (B).
    """
    n = np.asarray(normals_W, dtype=float).reshape(-1, 3)
    mu = np.broadcast_to(np.asarray(mu, dtype=float), (n.shape[0],))
    mu_eff = mu * math.cos(math.pi / facets)
    t1, t2 = tangent_basis(n)
    angles = 2.0 * math.pi * np.arange(facets) / facets
    d = np.cos(angles)[None, :, None] * t1[:, None, :] + np.sin(angles)[None, :, None] * t2[:, None]
    return d + mu_eff[:, None, None] * n[:, None, :], mu_eff


# ---------------------------------------------------------------------------------------------
# The QP
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactForceDistribution:
    """The solution of :func:`distribute_contact_forces`.

    Attributes:
        F: the commanded contact forces F_c (stacked, 3 per contact, world) [N].
        lam: the predicted constraint forces λ = A F + b (same layout) [N].
        margins: friction-cone margins μ f_n − ‖f_t‖ of λ per contact (exact cone,
            :func:`primo.systems.controllers.pidc.contact_forces.friction_cone_margins`) [N].
        solver: the solver name used (``"osqp"``, ``"clarabel"``, ``"clarabel_socp"``).
        solve_time: wall time of the solver's Solve call [s].
        status: Drake's SolutionResult name (``"kSolutionFound"``).
    """

    F: np.ndarray
    lam: np.ndarray
    margins: np.ndarray
    solver: str
    solve_time: float
    status: str


def _per_contact(name: str, value, count: int) -> np.ndarray:
    x = np.asarray(value, dtype=float)
    if x.ndim > 1 or (x.ndim == 1 and x.shape != (count,)):
        raise ContactError(f"distribute_contact_forces: {name} must be a scalar or ({count},)")
    x = np.broadcast_to(x, (count,))
    if not math.isfinite(x.sum()):
        raise ContactError(f"distribute_contact_forces: {name} must be finite, got {x}")
    return x


def _scalar(name: str, value, *, positive: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ContactError(
            f"distribute_contact_forces: {name} must be a number, got {value!r}"
        ) from None
    if not math.isfinite(x) or x < 0 or (positive and x == 0):
        bound = "> 0" if positive else "≥ 0"
        raise ContactError(f"distribute_contact_forces: {name} must be finite and {bound}, got {x}")
    return x


def _solver_and_options(solver: str, tolerance: float):
    if solver not in SOLVERS:
        raise UnknownNameError("contact-force solver", solver, SOLVERS)
    options = SolverOptions()
    if solver == "osqp":
        instance = OsqpSolver()
        for key in ("eps_abs", "eps_rel"):
            options.SetOption(OsqpSolver.id(), key, tolerance)
        # No polishing: OSQP 1.x prints "Polishing not needed" on every solve whatever its
        # verbose setting; eps 1e-8 meets the 1e-6 feasibility check without it.
        options.SetOption(OsqpSolver.id(), "polishing", 0)
        options.SetOption(OsqpSolver.id(), "max_iter", 20000)
        options.SetOption(OsqpSolver.id(), "verbose", 0)
    else:
        instance = ClarabelSolver()
        for key in ("tol_feas", "tol_gap_abs", "tol_gap_rel"):
            options.SetOption(ClarabelSolver.id(), key, tolerance)
        options.SetOption(ClarabelSolver.id(), "verbose", 0)
    if not instance.available():
        raise ContactForceQPError(solver, "unavailable", "this Drake build has no such solver")
    return instance, options


def distribute_contact_forces(
    A: np.ndarray,
    b: np.ndarray,
    normals: np.ndarray,
    mu,
    *,
    f_min,
    margin: float = 0.0,
    F_ref: np.ndarray | None = None,
    weight: float = 1.0,
    solver: str = "osqp",
    facets: int = DEFAULT_FACETS,
    regularization: float = DEFAULT_REGULARIZATION,
    tolerance: float = DEFAULT_TOLERANCE,
) -> ContactForceDistribution:
    """Contact forces F_c whose predicted λ = A F + b lie in the friction cones (QP, [96]).

    Solves the QP of the module docstring: min ½w‖F − F_ref‖² + ½ε_F‖F‖² subject to
    −n_iᵀλ_i ≥ f_min,i and the k-facet pyramid inscribed in the cone of μ_i shrunk by
    ``margin`` (``"clarabel_socp"``: the exact cone ‖f_t‖ ≤ μ f_n − margin).

    Args:
        A: ∂λ/∂F (3B × n_F), e.g. from :func:`contact_force_map` (n_F = 3B there).
        b: λ at F = 0 (3B) [N].
        normals: outward unit normals of the contacted surfaces (B × 3, or 3B), as for
            :func:`primo.systems.controllers.pidc.contact_forces.friction_cone_margins` (ground: +z;
            the
            hand: the object's
            surface normals); normalized here.
        mu: friction coefficient per contact (B) or one for all, > 0.
        f_min: minimum normal force per contact (B) or one for all, ≥ 0 [N].
        margin: the pyramid's facets are moved inward by this much, ≥ 0 [N].
        F_ref: the reference command (n_F) [N], default 0 (minimum force).
        weight: w ≥ 0 of the reference term.
        solver: ``"osqp"``, ``"clarabel"`` (the pyramid) or ``"clarabel_socp"`` (the exact cone).
        facets: k ≥ 3 pyramid facets.
        regularization: ε_F ≥ 0 (w + ε_F > 0).
        tolerance: the solver's feasibility and optimality tolerances (see
            :data:`DEFAULT_TOLERANCE`).

    Raises:
        ContactError: invalid shapes or values (μ ≤ 0, f_min < 0, non-finite entries).
        UnknownNameError: an unknown solver name.
        ContactForceQPError: the solver is unavailable, the QP is infeasible, or the solve
            failed or was inaccurate (names the solver and its status).
    """
    instance, options = _solver_and_options(solver, _scalar("tolerance", tolerance, positive=True))
    A = np.asarray(A)
    if A.dtype == object or A.ndim != 2 or A.shape[0] == 0 or A.shape[0] % 3 or A.shape[1] == 0:
        raise ContactError(
            "distribute_contact_forces: A must be a float 3B × n_F matrix (3 rows per point "
            f"contact), got {A.dtype} {A.shape}"
        )
    A = A.astype(float, copy=False)
    if not math.isfinite(A.sum()):
        raise ContactError("distribute_contact_forces: A has non-finite entries")
    m, n_F = A.shape
    count = m // 3
    b = _float_vector("distribute_contact_forces: b", b, m)
    n = np.asarray(normals, dtype=float)
    if n.size != m or n.ndim not in (1, 2) or (n.ndim == 2 and n.shape[1] != 3):
        raise ContactError(
            f"distribute_contact_forces: normals must have shape ({count}, 3), got {n.shape}"
        )
    n = n.reshape(count, 3)
    length = np.sqrt((n * n).sum(axis=1))
    if not (math.isfinite(length.sum()) and length.min() > 1e-12):
        raise ContactError(f"distribute_contact_forces: zero or non-finite normal in {n.tolist()}")
    n = n / length[:, None]
    mu = _per_contact("mu", mu, count)
    if mu.min() <= 0:
        raise ContactError(f"distribute_contact_forces: mu must be > 0, got {mu.tolist()}")
    f_min = _per_contact("f_min", f_min, count)
    if f_min.min() < 0:
        raise ContactError(f"distribute_contact_forces: f_min must be ≥ 0 [N], got {f_min}")
    margin = _scalar("margin", margin)
    weight = _scalar("weight", weight)
    regularization = _scalar("regularization", regularization)
    if weight + regularization <= 0:
        raise ContactError("distribute_contact_forces: weight + regularization must be > 0")
    if not isinstance(facets, int | np.integer) or facets < 3:
        raise ContactError(f"distribute_contact_forces: facets must be an integer ≥ 3: {facets}")
    F_ref = np.zeros(n_F) if F_ref is None else _float_vector("F_ref", F_ref, n_F)

    A_i = A.reshape(count, 3, n_F)
    b_i = b.reshape(count, 3)
    # Normal force rows: n_iᵀ(A_i F + b_i) ≤ −f_min,i.
    rows = [np.einsum("ij,ijk->ik", n, A_i)]
    upper = [-f_min - (n * b_i).sum(axis=1)]
    prog = MathematicalProgram()
    F = prog.NewContinuousVariables(n_F, "F")
    socp = solver == "clarabel_socp"
    if socp:
        t1, t2 = tangent_basis(n)
        for i in range(count):
            # z = [μ f_n − margin; t₁ᵀλ; t₂ᵀλ] in the Lorentz cone z₀ ≥ ‖(z₁, z₂)‖.
            P = np.stack([-mu[i] * n[i], t1[i], t2[i]])
            offset = P @ b_i[i] - np.array([margin, 0.0, 0.0])
            prog.AddLorentzConeConstraint(P @ A_i[i], offset, F)
    else:
        G, _ = friction_pyramid(n, mu, facets=int(facets))  # B × k × 3
        rows.append(np.einsum("ijl,ilk->ijk", G, A_i).reshape(-1, n_F))
        upper.append((-margin - np.einsum("ijl,il->ij", G, b_i)).reshape(-1))
    C, d = np.concatenate(rows), np.concatenate(upper)
    prog.AddLinearConstraint(C, np.full(d.size, -np.inf), d, F)
    prog.AddQuadraticCost(
        (weight + regularization) * np.eye(n_F), -weight * F_ref, F, is_convex=True
    )

    start = time.perf_counter()
    result = instance.Solve(prog, None, options)
    solve_time = time.perf_counter() - start
    status = result.get_solution_result().name
    details = result.get_solver_details()
    if solver == "osqp":
        code = f"OSQP status_val {details.status_val}"
        ok = details.status_val == _OSQP_SOLVED
    else:
        code = f"Clarabel status {details.status}"
        ok = details.status == _CLARABEL_SOLVED
    if not (result.is_success() and ok):
        raise ContactForceQPError(solver, f"{status}, {code}", _infeasibility_hint(f_min, mu))
    F_value = np.asarray(result.GetSolution(F), dtype=float)
    if not math.isfinite(F_value.sum()):
        raise ContactForceQPError(solver, f"{status}, {code}", "non-finite solution")
    lam = A @ F_value + b
    scale = max(1.0, float(np.abs(lam).max()), float(np.abs(b).max()))
    violation = float(np.max(C @ F_value - d))
    report = friction_cone_margins(lam, n, mu)
    if socp:
        violation = max(violation, float(np.max(margin - report.margin)))
    if violation > FEASIBILITY_RTOL * scale:
        raise ContactForceQPError(
            solver, f"{status}, {code}", f"inaccurate: constraint violated by {violation:.3g} N"
        )
    return ContactForceDistribution(F_value, lam, report.margin, solver, solve_time, status)


def _infeasibility_hint(f_min: np.ndarray, mu: np.ndarray) -> str:
    return (
        f"f_min = {np.round(f_min, 6).tolist()} N, mu = {np.round(mu, 6).tolist()}: no command "
        "puts the predicted forces inside the friction cones (infeasible or solver failure)"
    )


__all__ = [
    "ContactForceDistribution",
    "ContactForceQPError",
    "DEFAULT_FACETS",
    "DEFAULT_REGULARIZATION",
    "DEFAULT_TOLERANCE",
    "SOLVERS",
    "contact_force_map",
    "distribute_contact_forces",
    "friction_pyramid",
    "tangent_basis",
]
