"""Task terms: Cartesian and joint-space objectives with their Jacobians and PD laws.

A *task term* is a plain (non-System) object that every controller evaluates once per tick on
its own model (:class:`primo.systems.dynamics.model_terms.ModelTerms`, any scalar type). Evaluating
a task at
a reference gives a :class:`TaskState` with everything the prioritization schemes need:

- x, ẋ = J q̇ (eq. 2.1), J, J̇ q̇ (the bias of eq. 2.2),
- the error x̃ = x_des − x and its rate x̃̇ = ẋ_des − ẋ,
- the PD acceleration command ẍ_cmd = ẍ_des + K x̃ + D x̃̇ (the bracket of eq. 2.13).

The task-space control laws are functions of a TaskState (one place for each equation):
:func:`task_inertia` (Λ = (J M⁻¹ Jᵀ)⁻¹), :func:`operational_space_force` (eq. 2.13),
:func:`impedance_force` (eq. 2.16), :func:`task_torque` (eq. 2.3) and
:func:`induced_task_acceleration` (the coupling ẍ_j = J_j M⁻¹ τ_i + J̇_j q̇ of eq. 4.29).

Conventions: positions in world [m], orientation errors as the rotation vector (axis·angle) of
R_des R_WFᵀ expressed in world [rad], spatial rows ordered [ω; v] as Drake's Jacobians.
A task is built for one plant (one scalar type); controllers build their tasks inside
``_construct`` so the AutoDiffXd copy gets AutoDiffXd tasks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion_
from pydrake.math import RotationMatrix_

from primo.systems.core.errors import ConfigError
from primo.systems.core.scalar import scalar_type_of, values_of
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg

_AXES = {"x": 0, "y": 1, "z": 2}


def _gains(name: str, value, m: int) -> np.ndarray:
    gain = np.asarray(value, dtype=float).reshape(-1)
    if gain.size == 1:
        gain = np.full(m, gain[0])
    if gain.shape != (m,) or not np.all(np.isfinite(gain)):
        raise ConfigError(
            f"task gain {name!r} must be a finite scalar or {m}-vector, got {value}",
            key=name,
            value=value,
        )
    return gain


def rotation_vector(R) -> np.ndarray:
    """The rotation vector (axis·angle, angle in [0, π]) of a Drake RotationMatrix_ [rad].

    Uses the quaternion (w, v): θ = 2 atan2(‖v‖, w) with w ≥ 0, axis·θ = v θ / ‖v‖, and the
    smooth limit 2 v / w for ‖v‖ → 0 so that AutoDiffXd derivatives stay finite at zero error.
    """
    quaternion = R.ToQuaternion()
    w = quaternion.w()
    v = np.array([quaternion.x(), quaternion.y(), quaternion.z()])
    if values_of(np.array([w]))[0] < 0:  # q and −q are the same rotation; take w ≥ 0
        w, v = -w, -v
    norm_value = float(np.linalg.norm(values_of(v)))
    if norm_value < 1e-8:
        return 2.0 * v / w
    norm = np.sqrt(v @ v)
    angle = 2.0 * np.arctan2(norm, w)
    return v * (angle / norm)


@dataclass
class TaskState:
    """One task evaluated at the current state and reference (all arrays of the plant's scalar).

    Attributes:
        name: task name.
        J: task Jacobian (m × nv).
        Jdot_v: J̇ q̇ (m).
        x: task coordinates (m) (orientation tasks: zeros; only the error is defined).
        xdot: ẋ = J q̇ (m).
        error: x̃ = x_des − x (m).
        error_dot: x̃̇ = ẋ_des − ẋ (m).
        a_des: ẍ_des (m).
        kp: stiffness-like gains K (m) [1/s²] for ẍ_cmd, [N/m] when used as eq. 2.16 stiffness.
        kd: damping-like gains D (m).
    """

    name: str
    J: np.ndarray
    Jdot_v: np.ndarray
    x: np.ndarray
    xdot: np.ndarray
    error: np.ndarray
    error_dot: np.ndarray
    a_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    @property
    def dim(self) -> int:
        """Task dimension m."""
        return self.J.shape[0]

    def acceleration_command(self) -> np.ndarray:
        """ẍ_cmd = ẍ_des + K x̃ + D x̃̇ (eq. 2.13's bracket without the model terms)."""
        return self.a_des + self.kp * self.error + self.kd * self.error_dot


class TaskTerm:
    """Base class: a named task of dimension ``dim`` with diagonal gains."""

    def __init__(self, name: str, dim: int, kp, kd):
        self.name = name
        self.dim = dim
        self.kp = _gains(f"{name}.kp", kp, dim)
        self.kd = _gains(f"{name}.kd", kd, dim)

    def Evaluate(self, terms: ModelTerms, x_des, xdot_des, xddot_des) -> TaskState:
        """The task at the current state of ``terms`` and the reference (each size ``dim``)."""
        raise NotImplementedError

    def _state(self, J, Jdot_v, x, xdot, x_des, xdot_des, xddot_des, error=None) -> TaskState:
        x_des = np.asarray(x_des).reshape(-1)
        error = x_des - x if error is None else error
        return TaskState(
            name=self.name,
            J=J,
            Jdot_v=Jdot_v,
            x=x,
            xdot=xdot,
            error=error,
            error_dot=np.asarray(xdot_des).reshape(-1) - xdot,
            a_des=np.asarray(xddot_des).reshape(-1),
            kp=self.kp,
            kd=self.kd,
        )


class CartesianPositionTask(TaskTerm):
    """Position of a point P fixed in a frame F, in world, optionally a subset of axes.

    Args:
        name: task name (used for port names, e.g. ``"ee"``).
        plant: the plant (of the controller's scalar type) the task is evaluated on.
        frame_name: the frame F (a body or fixed-offset frame of ``plant``).
        p_FoP_F: the point P in F [m].
        axes: which world axes to control, e.g. ``"xyz"`` or ``"yz"``.
        kp: K [1/s²]; kd: D [1/s] (scalar or per axis).
    """

    def __init__(
        self,
        name: str,
        plant,
        frame_name: str,
        p_FoP_F=(0.0, 0.0, 0.0),
        axes: str = "xyz",
        kp=100.0,
        kd=20.0,
    ):
        if not axes or any(a not in _AXES for a in axes) or len(set(axes)) != len(axes):
            raise ConfigError(
                f"task {name!r}: axes must be a subset of 'xyz', got {axes!r}",
                key=f"{name}.axes",
                value=axes,
            )
        super().__init__(name, len(axes), kp, kd)
        self.frame = plant.GetFrameByName(frame_name)
        self.p_FoP_F = np.asarray(p_FoP_F, dtype=float)
        self.rows = [_AXES[a] for a in axes]

    def Evaluate(self, terms, x_des, xdot_des, xddot_des) -> TaskState:
        """Position task state (eq. 2.1, 2.2 for the selected rows)."""
        J = terms.jacobian_translational(self.frame, self.p_FoP_F)[self.rows]
        Jdot_v = terms.jdot_v_translational(self.frame, self.p_FoP_F)[self.rows]
        x = terms.position(self.frame, self.p_FoP_F)[self.rows]
        return self._state(J, Jdot_v, x, J @ terms.v(), x_des, xdot_des, xddot_des)


class CartesianOrientationTask(TaskTerm):
    """Orientation of frame F in world; reference as a quaternion (w, x, y, z) with ω, α.

    The error is the rotation vector of R_des R_WFᵀ (world frame); x̃̇ = ω_des − ω.
    """

    def __init__(self, name: str, plant, frame_name: str, kp=100.0, kd=20.0):
        super().__init__(name, 3, kp, kd)
        self.frame = plant.GetFrameByName(frame_name)
        self._T = scalar_type_of(plant)

    def Evaluate(self, terms, quat_des, omega_des, alpha_des) -> TaskState:
        """Orientation task state; ``quat_des`` is (w, x, y, z) of R_des."""
        J = terms.jacobian_spatial(self.frame)[:3]
        Jdot_v = terms.jdot_v_spatial(self.frame)[:3]
        R_WF = terms.pose(self.frame).rotation()
        T = self._T
        quat = np.asarray(quat_des).reshape(-1)
        if T is not float and quat.dtype != object:
            quat = np.array([T(value) for value in quat], dtype=object)
        R_des = RotationMatrix_[T](Quaternion_[T](quat / np.sqrt(quat @ quat)))
        error = rotation_vector(R_des.multiply(R_WF.inverse()))
        zero = np.zeros(3) if T is float else np.array([T(0.0)] * 3, dtype=object)
        return self._state(J, Jdot_v, zero, J @ terms.v(), zero, omega_des, alpha_des, error=error)


class PostureTask(TaskTerm):
    """Joint-space posture q_J of a subset of joints (all by default, fixed base: q = positions).

    Args:
        name: task name.
        plant: the plant; ``joints``: velocity indices to control (default: all nv, nq = nv).
        kp, kd: gains per controlled joint.
    """

    def __init__(self, name: str, plant, joints: Sequence[int] | None = None, kp=100.0, kd=20.0):
        nv = plant.num_velocities()
        if joints is None:
            if plant.num_positions() != nv:
                raise ConfigError(f"task {name!r}: give explicit joints for a floating base")
            joints = range(nv)
        self.v_indices = np.asarray(list(joints), dtype=int)
        if self.v_indices.size == 0 or np.any(self.v_indices < 0) or np.any(self.v_indices >= nv):
            raise ConfigError(
                f"task {name!r}: joint indices must lie in [0, {nv})",
                key=f"{name}.joints",
                value=list(joints),
            )
        super().__init__(name, self.v_indices.size, kp, kd)
        # The joint's position index for each velocity index (1-DoF joints).
        self.q_indices = np.full_like(self.v_indices, -1)
        for joint_index in plant.GetJointIndices():
            joint = plant.get_joint(joint_index)
            if joint.num_velocities() == 1 and joint.num_positions() == 1:
                hits = np.flatnonzero(self.v_indices == joint.velocity_start())
                self.q_indices[hits] = joint.position_start()
        if np.any(self.q_indices < 0):
            bad = self.v_indices[self.q_indices < 0].tolist()
            raise ConfigError(
                f"task {name!r}: velocities {bad} do not belong to 1-DoF joints "
                "(a posture task controls revolute/prismatic joints only)",
                key=f"{name}.joints",
                value=bad,
            )
        self.selection = np.eye(nv)[self.v_indices]

    def Evaluate(self, terms, q_des, v_des, a_des) -> TaskState:
        """Posture task state (J a selection matrix, J̇ = 0)."""
        q, v = terms.q(), terms.v()
        x = q[self.q_indices]
        zero = np.zeros(self.dim) if terms.v().dtype != object else v[self.v_indices] * 0.0
        return self._state(self.selection, zero, x, v[self.v_indices], q_des, v_des, a_des)


def task_inertia(J: np.ndarray, M_inv: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """Λ = (J M⁻¹ Jᵀ + δ² I)⁻¹, the task-space inertia (sec. 2.1; δ = 0 is exact).

    Raises:
        linalg.LinAlgError: J M⁻¹ Jᵀ is singular (J rank deficient) and no damping is given.
    """
    G = J @ M_inv @ J.T
    if damping:
        G = G + damping**2 * np.eye(G.shape[0])
    return linalg.inv_spd(G)


def operational_space_force(
    state: TaskState, M_inv: np.ndarray, h: np.ndarray, Lambda: np.ndarray | None = None
) -> np.ndarray:
    """F = Λ (ẍ_des + K x̃ + D x̃̇ − J̇ q̇ + J M⁻¹ h), so that τ = Jᵀ F is eq. 2.13."""
    Lambda = task_inertia(state.J, M_inv) if Lambda is None else Lambda
    return Lambda @ (state.acceleration_command() - state.Jdot_v + state.J @ (M_inv @ h))


def impedance_force(
    state: TaskState, M_inv: np.ndarray, h: np.ndarray, Lambda: np.ndarray | None = None
) -> np.ndarray:
    """F = Λ (ẍ_des − J̇ q̇ + J M⁻¹ h) + K x̃ + D x̃̇, so that τ = Jᵀ F is eq. 2.16.

    Here K [N/m] and D [N·s/m] are the desired stiffness and damping (Λ_des = Λ).
    """
    Lambda = task_inertia(state.J, M_inv) if Lambda is None else Lambda
    return Lambda @ (state.a_des - state.Jdot_v + state.J @ (M_inv @ h)) + (
        state.kp * state.error + state.kd * state.error_dot
    )


def task_torque(state: TaskState, F: np.ndarray) -> np.ndarray:
    """τ = Jᵀ F (eq. 2.3)."""
    return state.J.T @ F


def induced_task_acceleration(
    state_j: TaskState, M_inv: np.ndarray, tau_i: np.ndarray, include_bias: bool = True
) -> np.ndarray:
    """ẍ_j = J_j M⁻¹ τ_i + J̇_j q̇ (eq. 4.29): the acceleration τ_i induces in task j's space."""
    acceleration = state_j.J @ (M_inv @ tau_i)
    return acceleration + state_j.Jdot_v if include_bias else acceleration
