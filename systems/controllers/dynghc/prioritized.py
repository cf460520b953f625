"""The shared machinery of the prioritized task controllers of thesis ch. 4.

:data:`primo.systems.controllers.dynghc.extended_sot.ExtendedStackOfTasks` (eq. 4.4) and
:data:`primo.systems.controllers.dynghc.controller.DynGhcController` (eq. 4.26) both combine K
task terms (:mod:`primo.systems.controllers.tasks`) described by
:class:`primo.systems.controllers.dynghc.task_spec.TaskSpec` and follow the controller interface
of :mod:`primo.systems.controllers.interface` (input ``state``, output ``torque``, own model
plant, float and AutoDiffXd). :class:`_PrioritizedTaskControllerMixin` holds what they share:
task construction, the reference ports, one evaluation per tick (:class:`_Tick`; on a
kinematic-forest plant (:mod:`primo.systems.dynamics.kinematic_forest`) with position and
posture tasks the float tick takes M, h, J, J̇ q̇ from the forest and the task torques from one
compiled call, :mod:`primo.systems.controllers.dynghc.forest_task_kernel`, equal to the
Drake-call tick to rounding, tested) and the interference outputs.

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

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import ValueProducer

from primo.systems.controllers.dynghc.forest_task_kernel import (
    _FULL_POSTURE,
    _IMPEDANCE,
    _PD,
    _POSITION,
    _POSTURE,
    _forest_task_kernel,
)
from primo.systems.controllers.dynghc.task_inertia import (
    _COND_MARGIN,
    RANK_RTOL,
    _inv_spd,
    task_inertia_pinv,
)
from primo.systems.controllers.dynghc.task_spec import (
    TaskSpec,
    default_target,
    make_task,
    reference_size,
)
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.tasks import (
    CartesianPositionTask,
    TaskState,
    impedance_force,
    operational_space_force,
    task_inertia,
)
from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest
from primo.systems.numerics import linalg

__all__ = ["WEIGHTINGS", "coupling_matrix"]

# "inverse_inertia": W = M⁻¹ (dynamically consistent: DynGHC, dynamically consistent SoT);
# "identity": W = I (statically consistent: GHC [43], the orthogonal SoT).
WEIGHTINGS = ("inverse_inertia", "identity")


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
        self._defaults = [default_target(s, t) for s, t in zip(specs, self._tasks)]
        self._reference_ports = []
        for spec, task in zip(specs, self._tasks):
            size = reference_size(spec, task)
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
            self._eps * self._eps,  # (TI.1)'s trace floor at this controller's ε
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
        return task_inertia_pinv(J, M_inv, M, eps=self._eps, floor=True)  # a task's own J: (TI.1)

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
        sum Σ N'_i τ_i from the subclass's ``_combine`` (DynGHC:
        :class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque`). The references are
        a cache entry of their ports only; the task states are built when an output asks for
        them.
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
