"""Prioritized task controllers of thesis ch. 4: the extended Stack of Tasks and (Dyn)GHC.

Both controllers combine K task terms (:mod:`primo.systems.controllers.tasks`) described by
:class:`TaskSpec`
and follow the controller interface of :mod:`primo.systems.controllers.interface` (input ``state``,
output
``torque``, own model plant, float and AutoDiffXd):

- :data:`ExtendedStackOfTasks`: eq. 4.4, τ = h + Σ_i N'_i J_iᵀ T_i F_i with the shaped
  augmented nullspaces N'_i of eq. 4.24 and task-direction shaping T_i = diag(a_i) (sec. 4.1.6,
  QRD basis); the per-dimension activations a ∈ [0, 1]^H come from the input ``activations``.
- :data:`DynGhcController`: eq. 4.26, τ = h + Σ_i N'_{A_i} τ_i with the shaped projectors of
  Alg. 1 / eq. 4.28 for the priority matrix Ψ (eq. 4.25) from the input ``priorities``.
  Weighting ``"inverse_inertia"`` (W = M⁻¹, DynGHC) or ``"identity"`` (W = I, GHC [43]).
  The float path is :class:`primo.systems.controllers.dynghc.projectors.DynGhcTorque` (fast, N'_i
  never formed), the
  AutoDiffXd path the literal Alg. 1 of
  :func:`primo.systems.controllers.dynghc.projectors.dynghc_projector`. On a
  kinematic-forest plant (:mod:`primo.systems.dynamics.kinematic_forest`) with position and posture
  tasks the
  float tick takes M, h, J, J̇ q̇ from the forest and the task torques from one compiled call
  (equal to the Drake-call tick to rounding, tested).

Task torques. Every task is a PD (eq. 2.13) or impedance (eq. 2.16) law on its own operational
space, τ_i = J_iᵀ F_i. The gravity and Coriolis compensation h = C q̇ − τ_g is **not** projected:
it is added once in joint space, outside the prioritized sum, and the task forces are eqs. 2.13 /
2.16 with their J M⁻¹ h term left out (F = Λ (ẍ_cmd − J̇ q̇)). Chapter 4 writes the prioritized
sums (eqs. 4.4, 4.26, 4.33) without h; the thesis adds the compensation as a separate joint-space
term of weight one outside the prioritization (sec. 3.2, "Gravity Compensation (GC) in
joint-space is added with weight equal to one") and its SoT reference [15] writes τ = g + Σ N_i
τ_i. With h outside, the closed loop (exact model) reads M q̈ = Σ_i N'_i τ_i, so the
acceleration a task induces is exactly the coupling of eq. 4.29 and strict DynGHC priorities
decouple the tasks (eq. 4.30) whatever the prioritization of h would be.

Outputs for the analysis of interference (all from the controller's own model):

- ``<task>.error`` (m_j): x̃_j = x_des − x (orientation: rotation vector) [m, rad].
- ``<task>.acceleration`` (m_j): ẍ_j = J_j M⁻¹ (τ − h) + J̇_j q̇, the task acceleration the
  command produces (eq. 2.2 with M q̈ = τ − h) = Σ_i ``coupling``_{i→j} + J̇_j q̇ [m/s², rad/s²].
- ``coupling`` (K·H): the stacked vectors ẍ_{i→j} = J_j M⁻¹ N'_i τ_i (eq. 4.29 without the
  J̇_j q̇ bias, which belongs to no task): block i (source task, size H) holds the targets
  j = 1..K at the task offsets; ``coupling_matrix`` reshapes.
- ``coupling_norms`` (K·K): ‖ẍ_{i→j}‖, row-major with row i the source, column j the target.
- ``task_torques`` (K·nv): the projected task torques N'_i τ_i [N·m], stacked.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem
from scipy.linalg import lapack

from primo.systems.controllers.dynghc.projectors import (
    DEFAULT_EPS,
    DynGhcTorque,
    PriorityMatrixError,
    cholesky_lower_into,
    priority_matrix_check,
    shaped_augmented_nullspaces,
    task_shaping_direction,
    weighted_pinv,
)
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.tasks import (
    CartesianOrientationTask,
    CartesianPositionTask,
    PostureTask,
    TaskState,
    TaskTerm,
    impedance_force,
    operational_space_force,
    task_inertia,
)
from primo.systems.core.errors import ConfigError, ModelError, PortSizeError, PrimoError
from primo.systems.core.scalar import values_of
from primo.systems.dynamics.kinematic_forest import (
    KinematicForest,
    UnsupportedForestError,
    forest_dynamics_kernel,
)
from primo.systems.numerics import linalg
from primo.systems.numerics.jit import jit

__all__ = [
    "DynGhcController",
    "DynGhcController_",
    "ExtendedStackOfTasks",
    "ExtendedStackOfTasks_",
    "ShapingError",
    "TaskSpec",
    "WEIGHTINGS",
    "coupling_matrix",
    "make_task",
]

TASK_KINDS = ("position", "orientation", "posture")
TASK_LAWS = ("pd", "impedance")
# "inverse_inertia": W = M⁻¹ (dynamically consistent: DynGHC, dynamically consistent SoT);
# "identity": W = I (statically consistent: GHC [43], the orthogonal SoT).
WEIGHTINGS = ("inverse_inertia", "identity")


class ShapingError(PrimoError, ValueError):
    """An activation (per-dimension shaping a ∈ [0, 1], sec. 4.1.6) outside [0, 1] or NaN.

    Attributes:
        system, port: where it came from.
        index: the first bad entry; value: its value.
    """

    def __init__(self, system: str, port: str, values):
        values = np.asarray(values, dtype=float).reshape(-1)
        bad = np.flatnonzero(~((values >= 0.0) & (values <= 1.0)))
        self.system, self.port = system, port
        self.index = int(bad[0]) if bad.size else None
        self.value = float(values[bad[0]]) if bad.size else None
        super().__init__(
            f"system {system!r}, port {port!r}: activations must lie in [0, 1]; bad entries at "
            f"indices {bad.tolist()}: {values[bad].tolist()}"
        )


@dataclass(frozen=True)
class TaskSpec:
    """Description of one task of a prioritized controller (built per scalar type).

    Attributes:
        name: task name, the prefix of its ports (``<name>.error``, ...); unique.
        kind: ``"position"`` (a point of a frame, selected world axes), ``"orientation"``
            (a frame's orientation, reference quaternion (w, x, y, z)) or ``"posture"``
            (joint positions).
        frame: the frame's name in the controller's plant (position/orientation).
        axes: world axes of a position task, e.g. ``"yz"``.
        offset: the point P in the frame, p_FoP_F [m] (position).
        joints: velocity indices of a posture task (empty: all joints).
        kp: K (scalar or per dimension) [1/s²] (``law="impedance"``: stiffness [N/m]).
        kd: D (scalar or per dimension) [1/s] (``law="impedance"``: damping [N·s/m]).
        law: ``"pd"`` (eq. 2.13) or ``"impedance"`` (eq. 2.16), both without the J M⁻¹ h term.
        target: the reference used while ``<name>.position_desired`` is unconnected
            (m entries; 4 for orientation; empty: zeros / identity quaternion).
    """

    name: str
    kind: str = "position"
    frame: str = ""
    axes: str = "xyz"
    offset: tuple = (0.0, 0.0, 0.0)
    joints: tuple = ()
    kp: tuple = (100.0,)
    kd: tuple = (20.0,)
    law: str = "pd"
    target: tuple = ()

    def __post_init__(self):
        for key in ("offset", "joints", "kp", "kd", "target"):
            value = getattr(self, key)
            value = (value,) if np.isscalar(value) else tuple(np.asarray(value).reshape(-1))
            object.__setattr__(self, key, tuple(float(v) for v in value))
        object.__setattr__(self, "joints", tuple(int(j) for j in self.joints))
        if not self.name:
            raise ConfigError(f"task name {self.name!r} must be non-empty", key="name")
        if self.kind not in TASK_KINDS:
            raise ConfigError(
                f"task {self.name!r}: kind must be one of {TASK_KINDS}, got {self.kind!r}",
                key=f"{self.name}.kind",
                value=self.kind,
            )
        if self.law not in TASK_LAWS:
            raise ConfigError(
                f"task {self.name!r}: law must be one of {TASK_LAWS}, got {self.law!r}",
                key=f"{self.name}.law",
                value=self.law,
            )
        if self.kind != "posture" and not self.frame:
            raise ConfigError(f"task {self.name!r}: a {self.kind} task needs a frame", key="frame")


def make_task(plant, spec: TaskSpec) -> TaskTerm:
    """The task term of ``spec`` on ``plant`` (of any scalar type).

    Raises:
        ConfigError: bad axes, joints or gains. RuntimeError: unknown frame (Drake's message).
    """
    make = {
        "position": lambda: CartesianPositionTask(
            spec.name, plant, spec.frame, spec.offset, spec.axes, spec.kp, spec.kd
        ),
        "orientation": lambda: CartesianOrientationTask(
            spec.name, plant, spec.frame, spec.kp, spec.kd
        ),
        "posture": lambda: PostureTask(spec.name, plant, spec.joints or None, spec.kp, spec.kd),
    }
    return make[spec.kind]()  # TaskSpec checked the kind


def _reference_size(spec: TaskSpec, task: TaskTerm) -> int:
    return 4 if spec.kind == "orientation" else task.dim


def _default_target(spec: TaskSpec, task: TaskTerm) -> np.ndarray:
    size = _reference_size(spec, task)
    if not spec.target:
        return np.eye(4)[0] if spec.kind == "orientation" else np.zeros(size)
    target = np.asarray(spec.target, dtype=float)
    if target.shape != (size,):
        raise ConfigError(
            f"task {spec.name!r}: target must have {size} entries, got {target.size}",
            key=f"{spec.name}.target",
            value=list(spec.target),
        )
    return target


def _inv_spd(A: np.ndarray, what: str) -> np.ndarray:
    """A⁻¹ of a symmetric positive definite A (float: one LAPACK call, objects: linalg)."""
    if A.dtype == object:
        return linalg.inv_spd(A)
    factor, info = lapack.dpotrf(A, lower=1, clean=0)
    if info == 0:
        inverse, info = lapack.dpotrs(factor, _eye(A.shape[0]), lower=1)
    if info != 0:
        raise linalg.LinAlgError(f"{what} is not positive definite")
    return inverse


_EYES: dict[int, np.ndarray] = {}  # read-only identities for dpotrs (one per size)


def _eye(m: int) -> np.ndarray:
    """A read-only m × m identity, allocated once per size (dpotrs copies its right side)."""
    eye = _EYES.get(m)
    if eye is None:
        eye = _EYES[m] = np.eye(m)
        eye.flags.writeable = False
    return eye


# "wrench": eq. 4.24 as printed, T shapes the wrench (eq. 4.4, 4.16);
# "acceleration": T shapes the task acceleration (eq. 4.17) in the tasks and the nullspaces.
SHAPINGS = ("wrench", "acceleration")
RANK_RTOL = 1e-9  # J M⁻¹ Jᵀ is rank deficient when λ_min ≤ RANK_RTOL λ_max (values)


# The trace bound below certifies λ_min > RANK_RTOL λ_max only with this margin, so that the
# rounding of G⁻¹ (relative ≈ cond(G) · 1e-16 ≤ 1e-7 here) cannot flip the decision.
_COND_MARGIN = 0.5


def _well_conditioned_inverse(G: np.ndarray) -> np.ndarray | None:
    """G⁻¹ of a float SPD G when cond(G) < RANK_RTOL⁻¹ is certain, else None (then decide exactly).

    Instead of the eigenvalues: λ_max ≤ tr G and λ_min⁻¹ ≤ tr G⁻¹, so tr G · tr G⁻¹ <
    _COND_MARGIN / RANK_RTOL implies the full-rank test λ_min > RANK_RTOL λ_max of
    :func:`task_inertia_pinv`. The inverse is the one that test would return (the same
    ``dpotrf`` + ``dpotrs`` as :func:`_inv_spd`, bit for bit); None when the Cholesky fails or
    the bound does not certify (nearly rank-deficient tasks take the exact route).
    """
    factor, info = lapack.dpotrf(G, lower=1, clean=0)
    if info != 0:
        return None
    inverse, info = lapack.dpotrs(factor, _eye(G.shape[0]), lower=1)
    if info != 0 or not G.trace() * inverse.trace() < _COND_MARGIN / RANK_RTOL:
        return None
    return inverse


def task_inertia_pinv(
    J: np.ndarray, M_inv: np.ndarray, M: np.ndarray | None = None, *, eps: float = DEFAULT_EPS
) -> np.ndarray:
    """Task inertia Λ = (J M⁻¹ Jᵀ)⁻¹, or (J M⁻¹ Jᵀ)⁺ for a rank-deficient task (sec. 2.1).

    Some task points cannot move in every direction: the LWR's elbow (at A4) and the lwr11's
    shoulder (at j4) move on a sphere, so their 3-D position Jacobian has rank 2 everywhere.
    There Λ = (J^{W,+})ᵀ W⁻¹ J^{W,+} with W = M⁻¹ (= (J L Lᵀ Jᵀ)⁺ for W = L Lᵀ, App. B), the
    inertia of the reachable directions, with Alg. 2's rank threshold ``eps``; the unreachable
    error component gets no force. Full rank (λ_min > RANK_RTOL λ_max, decided on the values):
    the plain inverse. Float: a Cholesky solve certifies most full-rank tasks without the
    eigenvalues (:func:`_well_conditioned_inverse`, the same decision and the same inverse).
    """
    G = J @ M_inv @ J.T
    if G.dtype != object:
        inverse = _well_conditioned_inverse(G)
        if inverse is not None:
            return inverse
    values = values_of(G)
    eigenvalues = np.linalg.eigvalsh(values) if values is not None else np.ones(1)
    if eigenvalues[0] > RANK_RTOL * max(eigenvalues[-1], 0.0):
        return _inv_spd(G, "the task-space inverse inertia J M⁻¹ Jᵀ")
    pinv = weighted_pinv(J, M_inv, eps=eps)  # J^{M⁻¹,+} (D × m), rank by Alg. 2's ε
    M = linalg.inv_spd(M_inv) if M is None else M
    return pinv.T @ M @ pinv


def coupling_matrix(coupling: np.ndarray, task_dims: Sequence[int]) -> list[list[np.ndarray]]:
    """Splits a ``coupling`` output (K·H) into ẍ_{i→j} blocks: ``result[i][j]`` (m_j)."""
    dims = [int(m) for m in task_dims]
    H = sum(dims)
    coupling = np.asarray(coupling).reshape(len(dims), H)
    offsets = np.cumsum([0, *dims])
    return [
        [coupling[i, offsets[j] : offsets[j + 1]] for j in range(len(dims))]
        for i in range(len(dims))
    ]


# Task kinds and laws of the compiled forest tick.
_POSITION, _POSTURE, _FULL_POSTURE = 0, 1, 2
_PD, _IMPEDANCE = 0, 1


@jit
def _forest_task_kernel(
    M, J_P, Jdot_v_P, p_WP, q, v, references, rows, q_rows, kinds, laws, starts, kp, kd,
    bound, M_inv, J_aug, Jdot_v, x, xdot, error, error_dot, torques, status,
):  # fmt: skip
    """The tasks of the float forest tick in one compiled call (writes the outputs).

    M⁻¹ (Cholesky, M = C Cᵀ), and per task i (rows starts[i]..starts[i+1] of the stacks):
    J, J̇ q̇, x from the forest's point rows (position) or the selection (posture), x̃, x̃̇,
    Λ_i = (J_i M⁻¹ J_iᵀ)⁻¹ (sec. 2.1; Λ = M for a posture of all joints) and
    τ_i = J_iᵀ F_i with eq. 2.13 / 2.16 at h = 0 into column i of ``torques``. ``status[i]``
    = 1 when tr G · tr G⁻¹ < ``bound`` does not certify that G = J_i M⁻¹ J_iᵀ is full rank
    (:func:`_well_conditioned_inverse`): the caller computes that column by the exact
    :func:`task_inertia_pinv`. Returns False when M is not positive definite (nothing written
    but the stacks). ``references``: rows x_des, ẋ_des, ẍ_des (3 × H).
    """
    nv = M.shape[0]
    H = J_aug.shape[0]
    for r in range(H):
        k = rows[r]
        if kinds[_task_of(starts, r)] == _POSITION:
            t = 0.0
            for d in range(nv):
                J_aug[r, d] = J_P[k, d]
                t += J_P[k, d] * v[d]
            Jdot_v[r] = Jdot_v_P[k]
            x[r] = p_WP[k]
            xdot[r] = t
        else:
            for d in range(nv):
                J_aug[r, d] = 0.0
            J_aug[r, k] = 1.0
            Jdot_v[r] = 0.0
            x[r] = q[q_rows[r]]
            xdot[r] = v[k]
        error[r] = references[0, r] - x[r]
        error_dot[r] = references[1, r] - xdot[r]
    C = np.zeros((nv, nv))
    if not cholesky_lower_into(M, C):
        return False
    M_inv[:, :] = _spd_inverse_from_factor(C)
    trace_M = trace_M_inv = 0.0
    for a in range(nv):
        trace_M += M[a, a]
        trace_M_inv += M_inv[a, a]
    K = kinds.shape[0]
    for i in range(K):
        s0, s1 = starts[i], starts[i + 1]
        m = s1 - s0
        command = np.empty(m)
        for r in range(m):
            R = s0 + r
            if laws[i] == _PD:  # ẍ_cmd − J̇ q̇ (eq. 2.13's bracket, TaskState's order)
                command[r] = references[2, R] + kp[R] * error[R] + kd[R] * error_dot[R] - Jdot_v[R]
            else:  # ẍ_des − J̇ q̇ (eq. 2.16; K x̃ + D x̃̇ is added to F below)
                command[r] = references[2, R] - Jdot_v[R]
        status[i] = 0
        if kinds[i] == _FULL_POSTURE:
            if not trace_M * trace_M_inv < bound:
                status[i] = 1
                continue
            Lambda = M
        else:
            W = np.empty((m, nv))  # J M⁻¹
            for r in range(m):
                for d in range(nv):
                    t = 0.0
                    for k in range(nv):
                        t += J_aug[s0 + r, k] * M_inv[k, d]
                    W[r, d] = t
            G = np.empty((m, m))
            trace_G = 0.0
            for a in range(m):
                for b in range(m):
                    t = 0.0
                    for k in range(nv):
                        t += W[a, k] * J_aug[s0 + b, k]
                    G[a, b] = t
                trace_G += G[a, a]
            L = np.zeros((m, m))
            if not cholesky_lower_into(G, L):
                status[i] = 1
                continue
            Lambda = _spd_inverse_from_factor(L)
            trace_Lambda = 0.0
            for a in range(m):
                trace_Lambda += Lambda[a, a]
            if not trace_G * trace_Lambda < bound:
                status[i] = 1
                continue
        F = np.empty(m)
        for a in range(m):
            t = 0.0
            for b in range(m):
                t += Lambda[a, b] * command[b]
            if laws[i] == _IMPEDANCE:
                t += kp[s0 + a] * error[s0 + a] + kd[s0 + a] * error_dot[s0 + a]
            F[a] = t
        for d in range(nv):
            t = 0.0
            for a in range(m):
                t += J_aug[s0 + a, d] * F[a]
            torques[d, i] = t
    return True


@jit
def _task_of(starts, r):
    """The task whose rows starts[i]..starts[i+1] hold stack row r."""
    i = 0
    while starts[i + 1] <= r:
        i += 1
    return i




@jit
def _spd_inverse_from_factor(C):
    """(C Cᵀ)⁻¹ from the lower Cholesky factor C."""
    n = C.shape[0]
    C_inv = np.zeros((n, n))
    for j in range(n):
        C_inv[j, j] = 1.0 / C[j, j]
        for r in range(j + 1, n):
            t = 0.0
            for k in range(j, r):
                t -= C[r, k] * C_inv[k, j]
            C_inv[r, j] = t / C[r, r]
    inverse = np.empty((n, n))
    for a in range(n):
        for b in range(a + 1):
            t = 0.0
            for k in range(a, n):
                t += C_inv[k, a] * C_inv[k, b]
            inverse[a, b] = t
            inverse[b, a] = t
    return inverse


class _Tick:
    """What one evaluation of the controller computes (shared by the torque and every output)."""

    __slots__ = (
        "M", "M_inv", "h", "_states", "make_states", "J_aug", "torques", "combined",
        "projected", "v",
    )  # fmt: skip

    def __init__(self):
        self.projected = None  # D × K columns N'_i τ_i when the sum needed them anyway
        self._states = None
        self.make_states = None  # the forest tick builds the TaskStates when first asked

    @property
    def states(self) -> list[TaskState]:
        """The K task states (built on first use by the forest tick)."""
        if self._states is None and self.make_states is not None:
            self._states = self.make_states()
        return self._states

    @states.setter
    def states(self, value: list[TaskState]) -> None:
        self._states = value


class _PrioritizedTaskControllerMixin:
    """Task construction, reference ports and the interference outputs of both controllers.

    The subclass sets ``self._name_default`` and implements ``_combine(context, tick)`` (the
    prioritized sum Σ N'_i τ_i, D) and ``_project_each(context, tick)`` (D × K, columns N'_i τ_i).
    """

    def _init_tasks(self, T, plant: MultibodyPlant, tasks: Sequence[TaskSpec], weighting: str):
        if not (plant.num_positions() == plant.num_velocities() == plant.num_actuators()):
            raise ModelError(
                f"{type(self).__name__} needs a fixed-base, fully actuated plant (nq = nv = nu), "
                f"got nq={plant.num_positions()}, nv={plant.num_velocities()}, "
                f"nu={plant.num_actuators()}"
            )
        if weighting not in WEIGHTINGS:
            raise ConfigError(
                f"weighting must be one of {WEIGHTINGS}, got {weighting!r}",
                key="weighting",
                value=weighting,
            )
        specs = tuple(tasks)
        if not specs or not all(isinstance(s, TaskSpec) for s in specs):
            raise ConfigError("a prioritized controller needs a non-empty list of TaskSpec")
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ConfigError(f"task names must be unique, got {names}", key="tasks", value=names)
        self._specs = specs
        self._weighting = weighting
        self._inverse_inertia = weighting == "inverse_inertia"  # W = M⁻¹, else W = I
        self._damping = 0.0  # z of the damped task inertias (ExtendedStackOfTasks only)
        self._forest = None  # the kinematic forest of the float tick (_init_forest_tick)
        self._init_controller(T, plant)
        self._tasks = [make_task(self._plant, spec) for spec in specs]
        self.task_dims = tuple(task.dim for task in self._tasks)
        self.K = len(self._tasks)
        self.H = sum(self.task_dims)
        self._offsets = np.cumsum([0, *self.task_dims])
        self._defaults = [_default_target(s, t) for s, t in zip(specs, self._tasks)]
        self._reference_ports = []
        for spec, task in zip(specs, self._tasks):
            size = _reference_size(spec, task)
            self._reference_ports.append(
                (
                    self.DeclareVectorInputPort(f"{spec.name}.position_desired", size),
                    self.DeclareVectorInputPort(f"{spec.name}.velocity_desired", task.dim),
                    self.DeclareVectorInputPort(f"{spec.name}.acceleration_desired", task.dim),
                )
            )

    def _init_forest_tick(self) -> None:
        """Prepares the float tick from the kinematic forest (else Drake's calls stay in use).

        :class:`primo.systems.dynamics.kinematic_forest.KinematicForest` gives M, h (eq. 2.9) and,
        for every
        position task's point, J, J̇ q̇ and the position in one numba call (tested against Drake
        at 1e-10). Used for a float controller whose plant is a forest the kernel models
        without free bodies and whose tasks are position and posture tasks (an orientation task
        needs the angular rows, which the kernel does not give); the tick then equals the
        Drake-call tick to rounding (tested).
        """
        self._forest = None
        if self._T is not float or any(s.kind == "orientation" for s in self._specs):
            return
        try:
            forest = KinematicForest.from_plant(self._plant_float)
        except UnsupportedForestError:
            return
        if forest.free_velocity_starts:
            return
        position = [t for t in self._tasks if isinstance(t, CartesianPositionTask)]
        self._forest_points = forest.points(
            [t.frame for t in position], [t.p_FoP_F for t in position]
        )
        # Rows of the forest's stacked point Jacobian (3 per point) that each task keeps.
        self._forest_rows, k = [], 0
        for task in self._tasks:
            if isinstance(task, CartesianPositionTask):
                self._forest_rows.append(np.asarray(task.rows, dtype=np.intp) + 3 * k)
                k += 1
            else:
                self._forest_rows.append(None)  # a posture task: J is its selection
        rows, q_rows, kinds = [], [], []
        for task, task_rows in zip(self._tasks, self._forest_rows):
            if task_rows is not None:
                rows.append(task_rows)
                q_rows.append(np.zeros(task.dim, dtype=np.intp))
                kinds.append(_POSITION)
            else:
                rows.append(task.v_indices)
                q_rows.append(task.q_indices)
                full = np.array_equal(task.v_indices, np.arange(self.nv))
                kinds.append(_FULL_POSTURE if full else _POSTURE)
        self._forest_tables = (
            np.concatenate(rows).astype(np.int64),
            np.concatenate(q_rows).astype(np.int64),
            np.asarray(kinds, dtype=np.int64),
            np.asarray([_PD if s.law == "pd" else _IMPEDANCE for s in self._specs], np.int64),
            np.asarray(self._offsets, dtype=np.int64),
            np.concatenate([task.kp for task in self._tasks]),
            np.concatenate([task.kd for task in self._tasks]),
            _COND_MARGIN / RANK_RTOL,
        )
        # The references (3 × H: x_des, ẋ_des, ẍ_des) as a cache entry of their own ports: a
        # new state alone does not re-read them.
        tickets = {
            self.input_port_ticket(port.get_index())
            for ports in self._reference_ports
            for port in ports
        }
        self._references_cache = self.DeclareCacheEntry(
            description="stacked task references",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros((3, self.H))),
                calc=self._calc_references,
            ),
            prerequisites_of_calc=tickets,
        )
        self._forest = forest

    def _calc_references(self, context, value) -> None:
        references = [self._references(context, j) for j in range(self.K)]  # checks, names
        value.set_value(np.vstack([np.concatenate([r[k] for r in references]) for k in range(3)]))

    def _init_outputs(self) -> None:
        """Declares the caches and the interference outputs (after the command inputs)."""
        self._tick_cache = self.DeclareCacheEntry(
            description="prioritized task tick",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(_Tick()), calc=self._calc_tick
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self._projected_cache = self.DeclareCacheEntry(
            description="projected task torques",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(0)), calc=self._calc_projected
            ),
            prerequisites_of_calc={self._tick_cache.ticket()},
        )
        self._coupling_cache = self.DeclareCacheEntry(
            description="coupling blocks",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make([]), calc=self._calc_coupling_blocks
            ),
            prerequisites_of_calc={self._projected_cache.ticket()},
        )
        tick = {self._tick_cache.ticket()}
        projected = {self._projected_cache.ticket()}
        coupling = {self._coupling_cache.ticket()}
        self._error_ports, self._acceleration_ports = [], []
        for j, spec in enumerate(self._specs):
            m = self.task_dims[j]
            self._error_ports.append(
                self.DeclareVectorOutputPort(
                    f"{spec.name}.error",
                    m,
                    lambda context, output, j=j: output.SetFromVector(
                        self._tick_cache.Eval(context).states[j].error
                    ),
                    prerequisites_of_calc=tick,
                )
            )
            self._acceleration_ports.append(
                self.DeclareVectorOutputPort(
                    f"{spec.name}.acceleration",
                    m,
                    lambda context, output, j=j: output.SetFromVector(
                        self._task_acceleration(context, j)
                    ),
                    prerequisites_of_calc=tick,
                )
            )
        self._coupling = self.DeclareVectorOutputPort(
            "coupling", self.K * self.H, self._calc_coupling, prerequisites_of_calc=coupling
        )
        self._coupling_norms = self.DeclareVectorOutputPort(
            "coupling_norms",
            self.K * self.K,
            self._calc_coupling_norms,
            prerequisites_of_calc=coupling,
        )
        self._task_torques = self.DeclareVectorOutputPort(
            "task_torques",
            self.K * self.nv,
            self._calc_task_torques,
            prerequisites_of_calc=projected,
        )

    # -- accessors --------------------------------------------------------------------------
    def task_specs(self) -> tuple[TaskSpec, ...]:
        """The task descriptions, in the controller's task order."""
        return self._specs

    def task_names(self) -> list[str]:
        """The task names, in order."""
        return [s.name for s in self._specs]

    def weighting(self) -> str:
        """``"inverse_inertia"`` (W = M⁻¹) or ``"identity"`` (W = I)."""
        return self._weighting

    def get_reference_input_port(self, task: str, kind: str = "position"):
        """Input ``<task>.<kind>_desired`` (kind: position, velocity, acceleration)."""
        return self.GetInputPort(f"{task}.{kind}_desired")

    def get_error_output_port(self, task: str):
        """Output ``<task>.error``."""
        return self.GetOutputPort(f"{task}.error")

    def get_acceleration_output_port(self, task: str):
        """Output ``<task>.acceleration``."""
        return self.GetOutputPort(f"{task}.acceleration")

    def get_coupling_output_port(self):
        """Output ``coupling`` (K·H)."""
        return self._coupling

    def get_coupling_norms_output_port(self):
        """Output ``coupling_norms`` (K·K)."""
        return self._coupling_norms

    def get_task_torques_output_port(self):
        """Output ``task_torques`` (K·nv)."""
        return self._task_torques

    # -- computation ------------------------------------------------------------------------
    def _references(self, context, j: int):
        position, velocity, acceleration = self._reference_ports[j]
        m = self.task_dims[j]
        if position.HasValue(context):
            x_des = self._eval(position, context)
        else:
            x_des = self._defaults[j]
        xd = self._eval(velocity, context) if velocity.HasValue(context) else np.zeros(m)
        xdd = self._eval(acceleration, context) if acceleration.HasValue(context) else np.zeros(m)
        return x_des, xd, xdd

    def _task_inertia(self, J, M_inv, M=None):
        """Λ: exact (pseudo)inverse, or the damped (J M⁻¹ Jᵀ + z² I)⁻¹ (eq. 2.31's DLS, z > 0)."""
        if self._damping > 0.0:
            return task_inertia(J, M_inv, self._damping)
        return task_inertia_pinv(J, M_inv, M, eps=self._eps)

    def _task_force(self, state: TaskState, spec: TaskSpec, M_inv, zero_h, M=None):
        # Eqs. 2.13 / 2.16 with h = 0: the compensation h is added once outside the sum.
        Lambda = self._task_inertia(state.J, M_inv, M)
        if zero_h is None:  # float: the J M⁻¹ h term of h = 0 is exactly 0, not formed
            if spec.law == "pd":
                return Lambda @ (state.acceleration_command() - state.Jdot_v)
            return Lambda @ (state.a_des - state.Jdot_v) + (
                state.kp * state.error + state.kd * state.error_dot
            )
        if spec.law == "pd":
            return operational_space_force(state, M_inv, zero_h, Lambda)
        return impedance_force(state, M_inv, zero_h, Lambda)

    def _calc_tick(self, context, value) -> None:
        if self._forest is not None:
            value.set_value(self._forest_tick(context))
            return
        x = self._eval(self._state, context)
        terms = self._terms
        terms.set_state(x)
        tick = _Tick()
        tick.M = terms.mass_matrix()
        tick.M_inv = _inv_spd(tick.M, "the joint-space inertia M")
        tick.h = terms.h()
        tick.v = terms.v()
        zero_h = tick.v * 0.0
        tick.states = [
            task.Evaluate(terms, *self._references(context, j))
            for j, task in enumerate(self._tasks)
        ]
        J = [s.J for s in tick.states]
        tick.J_aug = np.vstack(J)  # object rows (AutoDiffXd) stack to an object array
        tick.torques = self._task_torques_of(tick, zero_h)
        tick.combined = self._combine(context, tick)
        value.set_value(tick)

    def _forest_tick(self, context) -> _Tick:
        """The float tick of the forest: no Drake call, three compiled calls.

        M, h (eq. 2.9) and the tasks' J, J̇ q̇, x from :func:`forest_dynamics_kernel`, the task
        torques τ_i = J_iᵀ F_i from :func:`_forest_task_kernel` (a task whose J M⁻¹ Jᵀ is not
        certified full rank: :func:`task_inertia_pinv`, exactly as the Drake-call tick), the
        sum Σ N'_i τ_i from :class:`DynGhcTorque`. The references are a cache entry of their
        ports only; the task states are built when an output asks for them.
        """
        x = self._eval(self._state, context)  # a fresh array: q, v stay views of it
        nv, H = self.nv, self.H
        q, v = x[: self.nq], x[self.nq :]
        points = self._forest_points
        b = points.bodies.size
        references = self._references_cache.Eval(context)
        # New outputs each tick: a cached tick must not change when another context ticks.
        M, h = np.zeros((nv, nv)), np.zeros(nv)
        J_P, Jdot_v_P, X_WP = np.empty((3 * b, nv)), np.empty(3 * b), np.empty((b, 3, 4))
        forest_dynamics_kernel(
            *self._forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF,
            M, h, J_P, Jdot_v_P, X_WP,
        )  # fmt: skip
        M_inv, J_aug = np.empty((nv, nv)), np.empty((H, nv))
        Jdot_v, x_task, xdot, error, error_dot = np.empty((5, H))
        torques, status = np.empty((nv, self.K)), np.empty(self.K, dtype=np.int64)
        if not _forest_task_kernel(
            M, J_P, Jdot_v_P, X_WP[:, :, 3].reshape(-1), q, v, references, *self._forest_tables,
            M_inv, J_aug, Jdot_v, x_task, xdot, error, error_dot, torques, status,
        ):  # fmt: skip
            raise linalg.LinAlgError("the joint-space inertia M is not positive definite")
        tick = _Tick()
        tick.M, tick.M_inv, tick.h, tick.v, tick.J_aug = M, M_inv, h, v, J_aug
        o = self._offsets

        def make_states():
            return [
                TaskState(
                    name=task.name,
                    J=J_aug[o[j] : o[j + 1]],
                    Jdot_v=Jdot_v[o[j] : o[j + 1]],
                    x=x_task[o[j] : o[j + 1]],
                    xdot=xdot[o[j] : o[j + 1]],
                    error=error[o[j] : o[j + 1]],
                    error_dot=error_dot[o[j] : o[j + 1]],
                    a_des=references[2, o[j] : o[j + 1]],
                    kp=task.kp,
                    kd=task.kd,
                )
                for j, task in enumerate(self._tasks)
            ]

        tick.make_states = make_states
        if status.any():  # a task inertia not certified full rank: the exact Λ (sec. 2.1)
            states = tick.states
            for i in np.flatnonzero(status):
                state = states[i]
                torques[:, i] = state.J.T @ self._task_force(state, self._specs[i], M_inv, None, M)
        tick.torques = torques
        tick.combined = self._combine(context, tick)
        return tick

    def _calc_torque(self, context, output) -> None:
        if self._forest is None:  # Drake's terms (set to the state) for the tick
            TorqueControllerMixin._calc_torque(self, context, output)
            return
        tick = self._tick_cache.Eval(context)  # the forest tick reads the state itself
        self._set_finite_torque(output, (tick.h + tick.combined)[self._actuated_v])

    def _task_torques_of(self, tick: _Tick, zero_h) -> np.ndarray:
        """D × K matrix of the task torques τ_i = J_iᵀ F_i (eq. 2.3)."""
        columns = [
            state.J.T @ self._task_force(state, spec, tick.M_inv, zero_h, tick.M)
            for state, spec in zip(tick.states, self._specs)
        ]
        return np.column_stack(columns)

    def _calc_projected(self, context, value) -> None:
        tick = self._tick_cache.Eval(context)
        projected = tick.projected
        value.set_value(projected if projected is not None else self._project_each(context, tick))

    def _task_acceleration(self, context, j: int):
        tick = self._tick_cache.Eval(context)
        state = tick.states[j]
        return state.J @ (tick.M_inv @ tick.combined) + state.Jdot_v

    def _calc_coupling_blocks(self, context, value) -> None:
        """ẍ_{i→j} = J_j M⁻¹ N'_i τ_i (eq. 4.29 without J̇_j q̇) as blocks[i][j]."""
        tick = self._tick_cache.Eval(context)
        projected = self._projected_cache.Eval(context)
        accelerations = tick.M_inv @ projected  # (D × K): M⁻¹ N'_i τ_i
        value.set_value(
            [[state.J @ accelerations[:, i] for state in tick.states] for i in range(self.K)]
        )

    def _calc_coupling(self, context, output) -> None:
        blocks = self._coupling_cache.Eval(context)
        output.SetFromVector(np.concatenate([np.concatenate(row) for row in blocks]))

    def _calc_coupling_norms(self, context, output) -> None:
        blocks = self._coupling_cache.Eval(context)
        output.SetFromVector(np.array([linalg.norm(b) for row in blocks for b in row]))

    def _calc_task_torques(self, context, output) -> None:
        projected = self._projected_cache.Eval(context)
        output.SetFromVector(np.asarray(projected).T.reshape(-1))

    def CalcGeneralizedForces(self, context, terms):
        """τ = h + Σ_i N'_i τ_i on the controller's own model (h outside the sum)."""
        tick = self._tick_cache.Eval(context)
        return tick.h + tick.combined


@TemplateSystem.define("ExtendedStackOfTasks_")
def ExtendedStackOfTasks_(T):
    """Template over the scalar type; use :data:`ExtendedStackOfTasks` for float."""

    class Impl(LeafSystem_[T], _PrioritizedTaskControllerMixin, TorqueControllerMixin):
        """Extended Stack of Tasks, thesis eq. 4.4 with the shaped augmented nullspaces eq. 4.24.

            τ = h + Σ_i N'_i J_iᵀ T_i F_i,   T_i = diag(a_i)   (task-direction shaping, 4.1.6)
            N'_1 = I,  N'_i = I − J_aug,iᵀ blockdiag(T_1 … T_{i−1}) (J_aug,i^{W,+})ᵀ

        Tasks are in strict priority order (task 1 highest). An activation a_{i,k} ∈ [0, 1]
        scales dimension k of task i: 1 is the classical SoT (T_i = I, eq. 2.29 with weighting
        W), 0 removes that dimension from task i *and* from the nullspace of the lower tasks, so
        the released degree of freedom goes to the next level (sec. 4.3). With
        ``weighting="inverse_inertia"`` W = M⁻¹ (the dynamically consistent hierarchy of
        sec. 4.3.1), ``"identity"`` W = I. h is added outside the sum (module docstring).

        .. pydrake_system::

            name: ExtendedStackOfTasks
            input_ports:
            - state
            - activations
            - <task>.position_desired
            - <task>.velocity_desired
            - <task>.acceleration_desired
            output_ports:
            - torque
            - <task>.error
            - <task>.acceleration
            - coupling
            - coupling_norms
            - task_torques

        - ``activations`` (H = Σ m_i): a stacked in task order; unconnected: the default.
        - ``<task>.*_desired``: the task reference (unconnected: the spec's ``target``, at rest).

        Args:
            plant: the controller's own finalized model plant (float), fixed base, nq = nv = nu.
            tasks: the K :class:`TaskSpec`, highest priority first.
            activations: the default activations (H entries in [0, 1]; default all ones).
            weighting: ``"inverse_inertia"`` (W = M⁻¹) or ``"identity"`` (W = I).
            eps: the rank threshold of the pseudoinverses (:data:`DEFAULT_EPS`).
            shaping: ``"wrench"``: eq. 4.24 and τ_i = J_iᵀ T_i F_i as printed (T shapes the
                wrench, eq. 4.16); ``"acceleration"``: T shapes the task acceleration (eq. 4.17,
                sec. 4.1.8) in the task, τ_i = J_iᵀ Λ_i T_i ẍ_i, and in the nullspaces,
                N'_i = I − J_augᵀ (J_aug W J_augᵀ)⁻¹ T_aug J_aug W; with W = M⁻¹ the active
                dimensions of the higher tasks are then exactly decoupled (eq. 4.31: the
                induced acceleration is (I − T) J M⁻¹ τ), which sec. 4.3 names as the way to
                "dynamic consistency in a subset of all DOFs". PD tasks only; the stacked
                J_aug must have full row rank.
            damping: z ≥ 0 [√(1/kg) for position tasks]: every task inertia and the inverse in
                the nullspaces become damped least squares, (J M⁻¹ Jᵀ + z² I)⁻¹ (eq. 2.31 with
                Z = z² I; N'_i = I − J_augᵀ (J_aug W J_augᵀ + z² I)⁻¹ T_aug J_aug W, resp.
                with T_aug in front for ``"wrench"``). This bounds Λ ≤ I / z² near kinematic
                singularities of the stacked J_aug (which conflicting targets drive the arm
                into) at the price of O(z²/σ²) coupling for singular values σ² of J W Jᵀ.
                0 (default): exact inverses (pseudoinverses for rank-deficient tasks).

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: bad task specs or weighting. ShapingError: an activation ∉ [0, 1].
        """

        def _construct(
            self,
            plant: MultibodyPlant,
            tasks: Sequence[TaskSpec] = (),
            activations: Sequence[float] | None = None,
            weighting: str = "inverse_inertia",
            eps: float = DEFAULT_EPS,
            shaping: str = "wrench",
            damping: float = 0.0,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("extended_sot")
            if not (np.isfinite(damping) and damping >= 0.0):
                raise ConfigError(
                    f"damping must be a finite z >= 0, got {damping!r}",
                    key="damping",
                    value=damping,
                )
            if shaping not in SHAPINGS:
                raise ConfigError(
                    f"shaping must be one of {SHAPINGS}, got {shaping!r}",
                    key="shaping",
                    value=shaping,
                )
            self._shaping = shaping
            self._wrench = shaping == "wrench"  # else "acceleration"
            if shaping == "acceleration" and any(t.law != "pd" for t in tasks):
                raise ConfigError("acceleration shaping (eq. 4.17) needs PD tasks", key="shaping")
            self._init_tasks(T, plant, tasks, weighting)
            self._damping = float(damping)
            self._eps = float(eps)
            default = np.ones(self.H) if activations is None else activations
            self._default_activations = self._check_activations(default, "activations (default)")
            self._activations = self.DeclareVectorInputPort("activations", self.H)
            self._init_outputs()

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._plant_float,
                other._specs,
                other._default_activations,
                other._weighting,
                other._eps,
                other._shaping,
                other._damping,
                converter=converter,
            )
            self.set_name(other.get_name())

        def get_activations_input_port(self):
            """Input ``activations`` (H)."""
            return self._activations

        def default_activations(self) -> np.ndarray:
            """The activations used while ``activations`` is unconnected."""
            return self._default_activations.copy()

        def _check_activations(self, values, port: str):
            a = np.asarray(values).reshape(-1)
            if a.size != self.H:
                raise PortSizeError(self.get_name(), port, self.H, a.size)
            checked = values_of(a)
            if checked is not None and not np.all((checked >= 0.0) & (checked <= 1.0)):
                raise ShapingError(self.get_name(), port, checked)
            return a if a.dtype == object else a.astype(float)

        def _shapings(self, context) -> list[np.ndarray]:
            if self._activations.HasValue(context):
                a = self._check_activations(self._eval(self._activations, context), "activations")
            else:
                a = self._default_activations
            o = self._offsets
            return [task_shaping_direction(a[o[i] : o[i + 1]]) for i in range(self.K)]

        def _projectors(self, context, tick):
            shapings = self._shapings(context)
            W = tick.M_inv if self._inverse_inertia else None
            J = [s.J for s in tick.states]
            if self._wrench and self._damping == 0.0:
                return shapings, shaped_augmented_nullspaces(J, shapings, W, eps=self._eps)
            # Acceleration shaping (sec. 4.1.8, eq. 4.17) inside eq. 4.24:
            # N'_i = I − J_augᵀ (J_aug W J_augᵀ)⁺ T_aug J_aug W, so that
            # J_aug M⁻¹ N'_i = (I − T_aug) J_aug M⁻¹ for W = M⁻¹ (eq. 4.31 for the stack) when
            # J_aug has full row rank; (·)⁺ keeps it defined at rank-deficient stacks.
            N = [None] * self.K
            eye = np.eye(self.nv)
            W_inv = tick.M if W is not None else eye
            W = tick.M_inv if W is not None else eye
            for i in range(self.K):
                if i == 0:
                    N[i] = eye
                    continue
                T_aug = linalg.block_diag(shapings[:i])
                J_aug = np.vstack(J[:i])
                if self._damping > 0.0:  # eq. 2.31: (J_aug W J_augᵀ + z² I)⁻¹
                    Lambda_aug = task_inertia(J_aug, W, self._damping)
                else:
                    Lambda_aug = task_inertia_pinv(J_aug, W, W_inv, eps=self._eps)
                if self._wrench:  # eq. 4.24 with the damped J_aug^{W,+}
                    N[i] = eye - J_aug.T @ (T_aug @ (Lambda_aug @ (J_aug @ W)))
                else:
                    N[i] = eye - J_aug.T @ (Lambda_aug @ (T_aug @ (J_aug @ W)))
            return shapings, N

        def _shaped_torques(self, context, tick) -> np.ndarray:
            shapings, N = self._projectors(context, tick)
            zero_h = tick.v * 0.0
            columns = []
            for i, (state, spec) in enumerate(zip(tick.states, self._specs)):
                if self._wrench:  # eq. 4.4: N'_i J_iᵀ T_i F_i
                    F = self._task_force(state, spec, tick.M_inv, zero_h, tick.M)
                    columns.append(N[i] @ (state.J.T @ (shapings[i] @ F)))
                else:  # eq. 4.17: N'_i J_iᵀ Λ_i T_i ẍ_i (ẍ_i = the PD command − J̇ q̇)
                    Lambda = self._task_inertia(state.J, tick.M_inv, tick.M)
                    xdd = state.acceleration_command() - state.Jdot_v
                    columns.append(N[i] @ (state.J.T @ (Lambda @ (shapings[i] @ xdd))))
            return np.column_stack(columns)

        def _combine(self, context, tick):
            tick.projected = self._shaped_torques(context, tick)  # the projectors are formed
            return tick.projected.sum(axis=1)

        def _project_each(self, context, tick):
            return self._shaped_torques(context, tick)

    return Impl


ExtendedStackOfTasks = ExtendedStackOfTasks_[None]
"""The float ExtendedStackOfTasks."""


@TemplateSystem.define("DynGhcController_")
def DynGhcController_(T):
    """Template over the scalar type; use :data:`DynGhcController` for float."""

    class Impl(LeafSystem_[T], _PrioritizedTaskControllerMixin, TorqueControllerMixin):
        """(Dyn)GHC, thesis eq. 4.26: τ = h + Σ_i N'_{A_i} τ_i with Ψ from an input port.

        N'_{A_i} = (Lᵀ)⁻¹ (I − Q_i A_isr Q_iᵀ) Lᵀ (Alg. 1, eq. 4.28) with W = L Lᵀ, A_i from row i
        of the priority matrix Ψ = [α_{i,j}] (eqs. 4.25, 4.27): α_{i,j} = 1 projects task i into
        the nullspace of task j (j strictly higher), 0 leaves it free (j strictly lower), in
        between is a soft priority; α_{i,i} = 1 removes task i. ``weighting="inverse_inertia"``
        is DynGHC (W = M⁻¹, dynamically consistent: J_j M⁻¹ N'_i = 0 for α_{i,j} = 1),
        ``"identity"`` is GHC [43] (W = I, statically consistent only). τ_i = J_iᵀ F_i with
        eq. 2.13 / 2.16 forces; h outside the sum (module docstring).

        .. pydrake_system::

            name: DynGhcController
            input_ports:
            - state
            - priorities
            - <task>.position_desired
            - <task>.velocity_desired
            - <task>.acceleration_desired
            output_ports:
            - torque
            - <task>.error
            - <task>.acceleration
            - coupling
            - coupling_norms
            - task_torques

        - ``priorities`` (K·K): Ψ row-major (row i = task i); unconnected: the default Ψ.
        - ``<task>.*_desired``: the task reference (unconnected: the spec's ``target``, at rest).

        Args:
            plant: the controller's own finalized model plant (float), fixed base, nq = nv = nu.
            tasks: the K :class:`TaskSpec` (their order is the order of Ψ's rows/columns).
            priorities: the default Ψ (K × K or K² entries in [0, 1]).
            weighting: ``"inverse_inertia"`` (DynGHC) or ``"identity"`` (GHC).
            eps: Alg. 2's ε.

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: bad task specs or weighting.
            PriorityMatrixError: a Ψ entry outside [0, 1] or NaN (names system, port, entry).
        """

        def _construct(
            self,
            plant: MultibodyPlant,
            tasks: Sequence[TaskSpec] = (),
            priorities=None,
            weighting: str = "inverse_inertia",
            eps: float = DEFAULT_EPS,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("dynghc" if weighting == "inverse_inertia" else "ghc")
            self._init_tasks(T, plant, tasks, weighting)
            self._eps = float(eps)
            K = self.K
            default = np.zeros((K, K)) if priorities is None else priorities
            self._default_priorities = self._check_priorities(default, "priorities (default)")
            self._priorities = self.DeclareVectorInputPort("priorities", K * K)
            self._kernel = DynGhcTorque(self.task_dims, self.nv, eps=self._eps)
            self._init_forest_tick()
            self._init_outputs()

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._plant_float,
                other._specs,
                other._default_priorities,
                other._weighting,
                other._eps,
                converter=converter,
            )
            self.set_name(other.get_name())

        def get_priorities_input_port(self):
            """Input ``priorities`` (K·K, Ψ row-major)."""
            return self._priorities

        def default_priorities(self) -> np.ndarray:
            """The Ψ used while ``priorities`` is unconnected (K × K)."""
            return np.array(self._default_priorities, copy=True)

        def _check_priorities(self, values, port: str):
            K = self.K
            Psi = np.asarray(values)
            if Psi.size != K * K:
                raise PortSizeError(self.get_name(), port, K * K, Psi.size)
            Psi = Psi.reshape(K, K)
            try:
                priority_matrix_check(Psi, K)
            except PriorityMatrixError as error:
                raise PriorityMatrixError(
                    f"system {self.get_name()!r}, port {port!r}: {error}",
                    index=error.index,
                    value=error.value,
                ) from None
            return Psi if Psi.dtype == object else Psi.astype(float)

        def _psi(self, context):
            if not self._priorities.HasValue(context):
                return self._default_priorities
            Psi = self._eval(self._priorities, context).reshape(self.K, self.K)
            values = values_of(Psi)
            if values is not None and not np.all((values >= 0.0) & (values <= 1.0)):
                self._check_priorities(Psi, "priorities")  # raises, naming the entry
            return Psi

        def _weighted_call(self, Psi, tick, torques):
            if self._inverse_inertia:
                return self._kernel(Psi, tick.J_aug, torques, M=tick.M)
            return self._kernel(Psi, tick.J_aug, torques)

        def _combine(self, context, tick):
            return self._weighted_call(self._psi(context), tick, tick.torques)

        def _project_each(self, context, tick):
            # N'_i τ_i by the fast kernel with only column i of the torques; the last one is
            # the sum minus the others (the kernel is linear in the torques).
            Psi = self._psi(context)
            columns = []
            for i in range(self.K - 1):
                mask = np.zeros(self.K)
                mask[i] = 1.0
                columns.append(self._weighted_call(Psi, tick, tick.torques * mask))
            last = tick.combined
            for column in columns:
                last = last - column
            columns.append(last)
            return np.column_stack(columns)

    return Impl


DynGhcController = DynGhcController_[None]
"""The float DynGhcController."""
