"""The motion stage of the PIDC / SoT tick: the motion command and the motion torque τ_u.

Thesis eqs. 2.49 (joint), 2.51 (a task in the constrained operational space), 5.16–5.17 (the
object / a floating base pose, PD or impedance law); the laws are in the module docstring of
:mod:`primo.systems.controllers.pidc.controller`.

:meth:`PidcMotion._motion_command` evaluates the references and the task once per tick
(:class:`MotionCommand`); :meth:`PidcMotion._motion_torque` turns it into τ_u given the
weighting W (M_c⁻¹N_c for PIDC, N̄_cM⁻¹ for SoT) and the drift q̈₀ of q̈ = W τ_u + q̈₀ (the
scalar-generic projections of :mod:`primo.systems.controllers.pidc.projection`; the float
kernel ``rotated_pidc_kernel`` does the same math in rotated coordinates). Float providers use
the compiled pose task and τ₀ of :mod:`primo.systems.controllers.pidc.kernels`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix

from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.kernels import pose_motion_kernel, secondary_kernel
from primo.systems.controllers.pidc.model_terms import TickTerms
from primo.systems.controllers.pidc.object_dynamics import pose_error
from primo.systems.core.errors import ConfigError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.numerics import linalg
from primo.systems.numerics.compiled import CHOLESKY_PIVOT_RTOL


@dataclass(slots=True)
class MotionCommand:
    """The motion command of one tick.

    Attributes:
        error: the task error x̃ (joint: q_des − q).
        tau_u: joint motion: τ_u = M q̈_cmd + h (eq. 2.49); else None (a task).
        J, Jdot_v: the task Jacobian and J̇q̇ (None: zero, a free body's selection Jacobian).
        a_cmd: ẍ_cmd; wrench: the impedance wrench K x̃ + D x̃̇ (eq. 5.17) or None (PD law).
        tau_0: the secondary torque τ₀ = h + M a_post − δ q̇ (eq. 5.16; joint motion: None).
    """

    error: np.ndarray
    tau_u: np.ndarray | None = None
    J: np.ndarray | None = None
    Jdot_v: np.ndarray | None = None
    a_cmd: np.ndarray | None = None
    wrench: np.ndarray | None = None
    tau_0: np.ndarray | None = None


def rotation_of_quaternion(system_name: str, quat) -> np.ndarray:
    """R_ref (3 × 3) of the ``orientation_desired`` quaternion (w, x, y, z), normalized.

    Args:
        system_name: the controller's name (error message).
        quat: the quaternion (4).

    Raises:
        ConfigError: the quaternion is (numerically) zero.
    """
    norm = float(np.linalg.norm(quat))
    if not norm > 1e-9:
        raise ConfigError(
            f"system {system_name!r}: orientation_desired must be a nonzero quaternion "
            "(w, x, y, z)",
            key="orientation_desired",
        )
    return RotationMatrix(Quaternion(np.asarray(quat, dtype=float) / norm)).matrix()


class PidcMotion:
    """The motion stage of the tick (mixin of the controller's LeafSystem)."""

    def _motion_command(self, context, terms: TickTerms) -> MotionCommand:
        """The references, the task and τ₀ of this tick (joint, task or pose motion)."""
        config = self._config
        M, h = terms.M, terms.h
        if config.motion == "joint":
            if terms.compiled:
                refs = self._eval_all(self._reference_list, context)
            else:
                refs = [self._eval(port, context) for port in self._reference_list]
            error = refs[0] - terms.q
            a = refs[2] + self._kp * error + self._kd * (refs[1] - terms.v)
            return MotionCommand(error, tau_u=M @ a + h)
        if terms.compiled and self._pose_sel is not None:
            a_cmd, wrench, error, tau_0 = self._compiled_pose_motion(context, terms)
            wrench = wrench if wrench.size else None
            return MotionCommand(error, None, self._pose_J, None, a_cmd, wrench, tau_0)
        J, Jdot_v, a_cmd, wrench, error = self._motion_task(context, terms.terms)
        if terms.compiled:
            tau_0 = secondary_kernel(terms.q, terms.v, M, h, *self._secondary_args)
        else:
            tau_0 = self._secondary(terms)
        return MotionCommand(error, None, J, Jdot_v, a_cmd, wrench, tau_0)

    def _motion_task(self, context, terms):
        """(J, J̇q̇, ẍ_cmd, impedance wrench K x̃ + D x̃̇ or None, x̃) of the task/object.

        ``terms`` is the ModelTerms at the tick's state (any scalar).
        """
        config = self._config
        if config.motion == "task":
            refs = {k: self._eval(p, context) for k, p in self._references.items()}
            states = [
                self._position_task.Evaluate(
                    terms,
                    refs["position_desired"],
                    refs["velocity_desired"],
                    refs["acceleration_desired"],
                )
            ]
            if self._orientation_task is not None:
                zero = np.zeros(3)
                states.append(
                    self._orientation_task.Evaluate(terms, refs["orientation_desired"], zero, zero)
                )
            J = np.concatenate([s.J for s in states])
            Jdot_v = np.concatenate([s.Jdot_v for s in states])
            error = np.concatenate([s.error for s in states])
            error_dot = np.concatenate([s.error_dot for s in states])
            a_des = np.concatenate([s.a_des for s in states])
        else:
            frame = self._pose_frame
            J, Jdot_v = self._free_body_jacobian(terms, frame)
            X_WF = terms.pose(frame)
            p_ref = self._eval(self._references["position_desired"], context)
            quat = values_of(self._eval(self._references["orientation_desired"], context))
            R_ref = rotation_of_quaternion(self.get_name(), quat)
            with np.errstate(divide="ignore", invalid="ignore"):  # AutoDiffXd √0 at x̃ = 0
                error = pose_error(p_ref, R_ref, X_WF.translation(), X_WF.rotation().matrix())
            v_ref = self._eval(self._references["velocity_desired"], context)
            error_dot = np.concatenate([v_ref, np.zeros(3)]) - J @ terms.v()
            a_des = np.concatenate(
                [self._eval(self._references["acceleration_desired"], context), np.zeros(3)]
            )
        feedback = self._kp * error + self._kd * error_dot
        if config.law == "pd":
            return J, Jdot_v, a_des + feedback, None, error
        return J, Jdot_v, a_des, feedback, error

    def _secondary(self, terms: TickTerms):
        """τ_0 = h + M a_post − δ q̇ (eq. 5.16 with the posture PD; any scalar)."""
        config = self._config
        q, v, M, h = terms.q, terms.v, terms.M, terms.h
        tau_0 = -config.delta * v
        if config.nullspace_bias:
            tau_0 = tau_0 + h
        if (config.posture_kp or config.posture_kd) and self._posture_map.size:
            vi, qi = self._posture_map[:, 0], self._posture_map[:, 1]
            a_post = np.zeros(self.nv) if is_float_array(v) else v * 0.0
            a_post[vi] = config.posture_kp * (self._posture_q[qi] - q[qi]) - (
                config.posture_kd * v[vi]
            )
            tau_0 = tau_0 + M @ a_post
        return tau_0

    def _compiled_pose_motion(self, context, terms: TickTerms):
        """(ẍ_cmd, wrench (empty: none), x̃, τ₀) of the free-body pose task (float).

        The pose is the object's (shared with the object terms and the grasp rows), the
        forest's, or Drake's; the math in
        :func:`~primo.systems.controllers.pidc.kernels.pose_motion_kernel`.
        """
        ports = self._reference_list
        p_ref, v_ref, a_ref, quat = (port.EvalBasicVector(context).value() for port in ports)
        if self._pose_is_object:
            X = terms.X_WO
        elif terms.X_pose is not None:
            X = terms.X_pose
        else:
            X = self._provider.pose_of(self._pose_body)
        finite, a_cmd, wrench, error, tau_0 = pose_motion_kernel(
            p_ref, v_ref, a_ref, self._rotation_reference(quat, context), X, terms.q, terms.v,
            terms.M, terms.h, self._pose_sel, self._gains, self._config.law == "pd",
            *self._secondary_args,
        )  # fmt: skip
        if not finite:
            self._eval_all(ports, context)  # raises NonFiniteInputError for the port
        return a_cmd, wrench, error, tau_0

    def _rotation_reference(self, quat, context):
        """R_ref of the ``orientation_desired`` quaternion (cached on its value)."""
        key = quat.tobytes()
        if self._reference_rotation is None or self._reference_rotation[0] != key:
            if not np.all(np.isfinite(quat)):  # the references in port order
                self._eval_all(self._reference_list, context)  # raises NonFiniteInputError
            R_ref = rotation_of_quaternion(self.get_name(), quat)
            self._reference_rotation = (key, R_ref)
        return self._reference_rotation[1]

    def _motion_torque(self, command: MotionCommand, M, W, qdd_0):
        """τ_u given q̈ = W τ_u + q̈_0 (W = M_c⁻¹N_c or N̄M⁻¹; eqs. 2.49, 2.51, 5.17).

        Task: τ_u = Jᵀ Λ_c (ẍ_cmd − J q̈₀ − J̇q̇) [+ Jᵀ wrench] + N_tᵀ τ₀ with
        Λ_c = (J W Jᵀ)⁻¹ by a Cholesky factorization whose pivots must exceed roundoff.
        """
        if command.tau_u is not None:
            return command.tau_u
        J = command.J
        JW = J @ W
        Lambda_inv = JW @ J.T
        try:
            L = linalg.cholesky(0.5 * (Lambda_inv + Lambda_inv.T))
            pivots = linalg.values_of(np.diag(L)) ** 2  # d_j of the factorization
            scale = np.max(linalg.values_of(np.diag(Lambda_inv)))
            if np.any(pivots <= CHOLESKY_PIVOT_RTOL * scale):  # positive by roundoff only
                raise linalg.LinAlgError("a pivot is zero to within roundoff")
        except linalg.LinAlgError as err:
            raise ContactError(
                f"system {self.get_name()!r}: the task-space inertia Λ_c is singular "
                f"({err}); is the object held / the task consistent with the contacts "
                "(a task direction the contacts fix)?"
            ) from None
        rhs = command.a_cmd - J @ qdd_0
        if command.Jdot_v is not None:
            rhs = rhs - command.Jdot_v
        F = linalg.cho_solve(L, rhs)
        if command.wrench is not None:
            F = F + command.wrench
        tau_0 = command.tau_0
        return J.T @ F + tau_0 - J.T @ linalg.cho_solve(L, JW @ tau_0)


__all__ = ["MotionCommand", "PidcMotion", "rotation_of_quaternion"]
