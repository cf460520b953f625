"""The projection stage of the PIDC / SoT tick (eqs. 2.41, 2.47–2.48, 5.7) and its diagnostics.

PIDC: τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c (eq. 5.7) with
τ_c = J_cᵀF_c + h + ε, ε = M q̈, q̈ = M_c⁻¹(N_c(τ_u − h) + Ṅ_c q̇) (eqs. 2.47–2.48) and the
predicted λ = (J_cᵀ)⁺(τ − h − M q̈) (eqs. 2.45–2.47). Float providers run it in
:func:`primo.systems.controllers.pidc.projection_kernels.rotated_pidc_kernel` (the rotated
coordinates of :class:`primo.systems.controllers.pidc.contact_nullspace.FullRankConstraintBasis`);
when this tick's J_c has dependent rows, the passive coordinates are not resolved exactly (rank(B) <
n_u) or no contact is active, that kernel's coordinates do not exist and the stage computes the same
equations with :class:`~primo.systems.controllers.pidc.contact_nullspace.ContactNullspace` (any
scalar).

SoT (eq. 2.41): τ = τ_c + N̄_cᵀτ_u, N̄_c = I − M⁻¹J_cᵀΛ_cJ_c, τ_c = J_cᵀ(F_c +
Λ_c(J_cM⁻¹h − J̇_cq̇)) (eq. 2.40 plus the bias that makes the constraint force equal F_c).

The diagnostics (predicted contact forces, friction-cone margins, constraint velocities, slip)
are a second cache entry computed only when one of their outputs is evaluated.
:class:`PidcProjectionStage` is a mixin of the controller's LeafSystem.
"""

from __future__ import annotations

import logging

import numpy as np

from primo.systems.controllers.pidc.config import PidcResult
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_forces import friction_cone_margins
from primo.systems.controllers.pidc.contact_nullspace import (
    ContactNullspace,
    FullRankConstraintBasis,
)
from primo.systems.controllers.pidc.contact_qp import (
    ContactForceQPError,
    contact_force_map,
    distribute_contact_forces,
)
from primo.systems.controllers.pidc.kernels import point_diagnostics_kernel
from primo.systems.controllers.pidc.model_terms import TickTerms
from primo.systems.controllers.pidc.motion import MotionCommand
from primo.systems.controllers.pidc.pidc_projection import PidcProjection, pidc_torque
from primo.systems.controllers.pidc.pipeline import ContactRows
from primo.systems.controllers.pidc.projection_kernels import (
    FUSED_COUPLING,
    FUSED_DEPENDENT,
    FUSED_INERTIA,
    FUSED_NONFINITE,
    FUSED_TASK,
    rotated_pidc_kernel,
)
from primo.systems.core.errors import ConfigError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics import linalg

LOG = logging.getLogger("primo.pidc")


class PidcProjectionStage:
    """The projection and diagnostics stages of the tick (mixin of the LeafSystem)."""

    def _project(self, terms: TickTerms, rows: ContactRows, command: MotionCommand):
        """(τ, predicted λ or None, route) of eq. 5.7 (PIDC) or eq. 2.41 (SoT).

        route: ``"rotated_kernel"``, ``"nullspace"`` (the generic PIDC projection) or ``"sot"``.
        """
        if self._scheme == "sot":
            return (*self._sot(terms, rows, command), "sot")
        if terms.compiled and rows.J_c.shape[0]:
            return self._compiled_pidc(terms, rows, command)
        return (*self._pidc(terms, rows, command), "nullspace")

    def _compiled_pidc(self, terms: TickTerms, rows: ContactRows, command: MotionCommand):
        """(τ, λ, route) of eq. 5.7 in the rotated coordinates of FullRankConstraintBasis."""
        joint = command.tau_u is not None
        J, rhs, wrench = self._no_task[0], self._no_task[1], self._no_task[1]
        tau_u_joint = tau_0 = terms.h
        if joint:
            tau_u_joint = command.tau_u
        else:
            J, tau_0 = command.J, command.tau_0
            rhs = command.a_cmd if command.Jdot_v is None else command.a_cmd - command.Jdot_v
            if command.wrench is not None:
                wrench = command.wrench
        status, tau, lam = rotated_pidc_kernel(
            terms.M, terms.h, rows.J_c, rows.Jdot_c_v, rows.F_c, joint, tau_u_joint, J, rhs,
            wrench, wrench.size > 0, tau_0, self._passive,
        )  # fmt: skip
        if status:
            if status in (FUSED_DEPENDENT, FUSED_COUPLING):
                # No full-rank rotated basis this tick: the same equations on ContactNullspace.
                return (*self._pidc(terms, rows, command), "nullspace")
            if status == FUSED_NONFINITE:
                raise ContactError("J_c has non-finite entries")
            if status == FUSED_INERTIA:
                raise ContactError(
                    f"system {self.get_name()!r}: the inertia is singular on the "
                    "contact-consistent motion space (mass-less object not held?)"
                )
            assert status == FUSED_TASK
            raise ContactError(
                f"system {self.get_name()!r}: the task-space inertia Λ_c is singular "
                "(Cholesky failed); is the object held / the task consistent with the "
                "contacts?"
            )
        return tau, lam, "rotated_kernel"

    def _pidc(self, terms: TickTerms, rows: ContactRows, command: MotionCommand):
        """Eqs. 2.47–2.48 and 5.7 on ContactNullspace / FullRankConstraintBasis (any scalar)."""
        M, h, J_c, Jdot_c_v, F_c = terms.M, terms.h, rows.J_c, rows.Jdot_c_v, rows.F_c
        fast = None
        if is_float_array(J_c) and is_float_array(M) and J_c.shape[0]:
            fast = FullRankConstraintBasis(J_c)
            if not fast.full_rank:
                fast = None
        nullspace = fast if fast is not None else ContactNullspace(J_c)
        Q1 = nullspace.Q1
        try:
            W = nullspace.weighted_inverse(M)  # M_c⁻¹N_c
        except ContactError as err:
            raise ContactError(f"system {self.get_name()!r}: {err}") from None

        def Mc_inv(y):  # M_c⁻¹ y (ContactNullspace.solve_constrained_inertia, shared W)
            x1 = Q1 @ (Q1.T @ y)
            return x1 + W @ (y - M @ x1)

        Ndot_v = nullspace.derivative_times_velocity(Jdot_c_v) if nullspace.rank else h * 0.0
        qdd_0 = -Mc_inv(nullspace.apply(h) - Ndot_v)
        tau_u = self._motion_torque(command, M, W, qdd_0)
        qdd = Mc_inv(nullspace.apply(tau_u - h) + Ndot_v)  # eq. 2.47
        epsilon = M @ qdd  # eq. 2.48
        if self._config.force_distribution == "qp" and J_c.shape[0]:
            F_c = self._distribute_forces(J_c, tau_u, h + epsilon, rows.normals, F_c)
        tau_c = (J_c.T @ F_c if J_c.shape[0] else h * 0.0) + h + epsilon
        if fast is not None:
            tau = pidc_torque(J_c, self._actuated, tau_u, tau_c)
        else:
            tau = PidcProjection(nullspace, self._actuated).torque(tau_u, tau_c)
        lam = None
        if nullspace.rank == J_c.shape[0] and nullspace.rank:
            # Exact when N_cτ = N_cτ_u (then the motion, hence M q̈ = ε, is unchanged).
            lam = nullspace.basis.pinv_apply(tau - h - epsilon)
        return tau, lam

    def _sot(self, terms: TickTerms, rows: ContactRows, command: MotionCommand):
        """Eq. 2.41 with the dynamically consistent N̄_c (any scalar; λ = F_c)."""
        M, h, J_c, Jdot_c_v, F_c = terms.M, terms.h, rows.J_c, rows.Jdot_c_v, rows.F_c
        M_inv = linalg.inv_spd(M)
        if J_c.shape[0]:
            MiJt = M_inv @ J_c.T
            Lambda_c = linalg.inv_spd(J_c @ MiJt)
            W = M_inv - MiJt @ Lambda_c @ MiJt.T  # N̄M⁻¹ = M⁻¹N̄ᵀ
            qdd_0 = -W @ h - MiJt @ (Lambda_c @ Jdot_c_v)
        else:
            W, qdd_0 = M_inv, -M_inv @ h
        tau_u = self._motion_torque(command, M, W, qdd_0)
        if not J_c.shape[0]:
            return tau_u, None
        tau_c = J_c.T @ (F_c + Lambda_c @ (J_c @ (M_inv @ h) - Jdot_c_v))  # eq. 2.40 + bias
        tau = tau_c + tau_u - J_c.T @ (Lambda_c @ (MiJt.T @ tau_u))  # eq. 2.41, N̄ᵀτ_u
        return tau, F_c

    def _distribute_forces(self, J_c, tau_u, tau_rest, normals, F_c):
        """F_c of the QP force distribution (``force_distribution="qp"``, float only)."""
        config = self._config
        if not (is_float_array(J_c) and is_float_array(tau_u)):
            raise ConfigError(
                f"system {self.get_name()!r}: force_distribution 'qp' is float-only (a QP "
                "solution is not differentiable); linearize with 'heuristic'",
                key="force_distribution",
            )
        try:
            A, b = contact_force_map(J_c, self._actuated, tau_u, tau_rest)
            solution = distribute_contact_forces(
                A,
                b,
                np.asarray(normals, dtype=float).reshape(-1, 3),
                config.mu,
                f_min=config.qp_force_min,
                margin=config.qp_margin,
                F_ref=F_c if config.qp_reference == "heuristic" else None,
                weight=config.qp_weight,
                solver=config.qp_solver,
                facets=config.qp_facets,
            )
        except ContactForceQPError as error:
            raise ContactForceQPError(
                error.solver, error.status, f"system {self.get_name()!r}"
            ) from error
        return solution.F

    def _calc_diagnostics(self, context, abstract_value):
        """PidcResult of the tick: predicted forces, friction margins, slip (lazy)."""
        tick = self._result.Eval(context)
        B = max(self.num_contacts, 1)
        forces = np.zeros((B, 3))
        margin = np.zeros(B)
        speed = np.zeros(B)
        violation = 0.0
        active, kinds, slices = tick.active, tick.kinds, tick.slices
        indices = np.flatnonzero(active)
        J_c = tick.J_c
        points = len(kinds) == indices.size and all(kind == "point" for kind in kinds)
        fast = points and is_float_array(J_c) and np.isscalar(self._config.mu)
        rate = values_of(J_c @ tick.v) if J_c.shape[0] and not fast else np.zeros(0)
        normals = tick.normals
        if normals is None and indices.size:
            all_active = indices.size == self.num_contacts
            normals = self._active_normals(active, all_active, tick.p_WC, tick.p_WO)
        if fast and indices.size:  # the loops below in one compiled kernel (tested equal)
            lam_v = self._no_lambda if tick.lam is None else tick.lam
            outside, status = point_diagnostics_kernel(
                lam_v, normals, float(self._config.mu), J_c, tick.v, indices, forces,
                margin, speed,
            )  # fmt: skip
            if status:
                raise ContactError(
                    f"system {self.get_name()!r}: zero normal or non-finite predicted force"
                )
            violation = 1.0 if outside else 0.0
        elif tick.lam is not None and indices.size:
            lam_v = values_of(tick.lam)
            if points:
                forces[indices] = lam_v.reshape(-1, 3)
            else:
                for k, i in enumerate(indices):
                    part = lam_v[slices[k]]
                    forces[i] = part[:3] if kinds[k] != "normal" else part[0] * normals[k]
            report = friction_cone_margins(forces[indices], normals, self._config.mu)
            margin[indices] = report.margin
            violation = 0.0 if report.all_inside else 1.0
        if fast:
            pass  # speeds from the kernel
        elif points and indices.size:
            speed[indices] = np.sqrt(np.square(rate.reshape(-1, 3)).sum(axis=1))
        else:
            for k, i in enumerate(indices):
                speed[i] = float(np.linalg.norm(rate[slices[k]]))
        if violation and not self._violating:
            LOG.warning(
                "%s: predicted contact force outside the friction cone (margins %s N)",
                self.get_name(),
                np.round(margin, 3).tolist(),
            )
        self._violating = bool(violation)
        slip = float(speed.max() > self._config.slip_threshold)
        abstract_value.set_value(
            PidcResult(
                tau=tick.tau,
                contact_force=forces.reshape(-1),
                friction_margin=margin,
                friction_violation=violation,
                constraint_velocity=speed,
                slip=slip,
                task_error=tick.task_error,
            )
        )


__all__ = ["LOG", "PidcProjectionStage"]
