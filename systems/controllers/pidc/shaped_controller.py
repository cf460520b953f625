"""The Ψ-shaped PIDC controller: DynGHC priorities inside PIDC's contact-consistent space.

Thesis ch. 6, "Future Directions", item 2 (issue 16, item 1): a controller LeafSystem for an
underactuated robot with point contacts (ANYmal: 12 actuated joints, 6 passive floating-base
coordinates, the feet as contacts) whose K motion tasks are combined by a continuous priority
matrix Ψ (ch. 4, eq. 4.25) inside the contact-consistent, actuated-only space of eq. 5.7, while
the contact wrenches are controlled on the orthogonal subspace I − N_c. The equations (SP.0)–
(SP.14) are derived in :mod:`primo.systems.controllers.pidc.shaped_pidc`, whose kernel
:class:`~primo.systems.controllers.pidc.shaped_pidc.ShapedPidcTorque` this system calls once
per tick; here only the model terms, the task commands and the desired contact wrench are
assembled:

- **Model terms** (M, h of eq. 2.9, the point contacts' J_c and J̇_c q̇ of eq. 2.32) from the
  float pydrake provider of PIDC,
  :class:`primo.systems.controllers.pidc.model_terms.FloatDrakeModelTerms`, chosen at
  construction (``model_terms_reason``). The task Jacobians and J̇q̇ come from the task terms
  of :func:`primo.systems.controllers.dynghc.task_spec.make_task` on the same plant context.
  The kinematic-forest provider is not wired yet (the task terms need Drake's context).
- **Tasks.** A *level* of the hierarchy (one row/column of Ψ) is one
  :class:`~primo.systems.controllers.dynghc.task_spec.TaskSpec` or a tuple of them whose rows
  are stacked (a torso pose = a position and an orientation spec of the base frame). Each spec
  has the PD law of eq. 2.13, ẍ_cmd = ẍ_des + K x̃ + D x̃̇ (SP.4), or the impedance law of eq.
  5.17 / 2.16, F = Λ_c(ẍ_des − J̇q̇ − J q̈_b) + K x̃ + D x̃̇, which (SP.4) realizes with

      ẍ_cmd = ẍ_des + Λ_c⁻¹ (K x̃ + D x̃̇) ,   Λ_c⁻¹ = J W_c Jᵀ   (eq. 2.51's Λ_c, (SP.1)),  (SC.1)

  exact when Λ_c⁻¹ is invertible (a rank-deficient level keeps the wrench's part in
  range(Λ_c⁻¹), the rows the contacts leave free). With one torso pose level, Ψ = 0 and the
  impedance law this is today's PIDC on ANYmal (limit (A) of the kernel; tested).
- **Contact wrench.** F_c,des stacks F_k = −f_k n_k per active foot (eq. 2.9 sign, pushing into
  the surface along −n, sec. 5.5.2;
  :func:`primo.systems.controllers.pidc.contact_forces.pushing_contact_forces`) from the
  magnitudes f_k ≥ 0 of ``contact_force_desired``. Under underactuation only its internal part
  is controlled ((SP.14)).
- **Contact switching.** ``contact_active`` (> 0.5: active) removes a foot's three rows from
  J_c (and F_c,des) for the tick: N_c then changes discontinuously (sec. 5.3.2); fading a contact
  into a task through the priority schedule is issue 16 item 2, not done here.
- **One nullspace per tick.** The tick builds one
  :class:`~primo.systems.controllers.pidc.contact_nullspace.ContactNullspace` of J_c and hands
  it to the kernel (``nullspace=``): one QR of J_cᵀ, and one W_c (SP.1), which the nullspace
  keeps for the tick's M, serves (SC.1), (SP.1) and q̈_b of (SP.2) (the same bits as computing
  it three times).

Scalar types: a ``TemplateSystem`` of float and AutoDiffXd (``Linearize`` of the closed loop,
:mod:`primo.diagrams.anymal.shaped_linearization`). The float system takes the float provider
above and the kernel's LAPACK paths (unchanged, bit for bit); AutoDiffXd takes pydrake's calls
on the converted plant (:class:`~primo.systems.controllers.pidc.model_terms.DrakeModelTerms`,
the feet's rows from :class:`~primo.systems.dynamics.model_terms.ModelTerms`) and the kernel's
scalar-generic paths (Alg. 1 literally, eq. 5.7 by
:class:`~primo.systems.controllers.pidc.pidc_projection.PidcProjection`; every rank and sort
decision on the float values, so both scalars take the same branch). Bad input raises primo's
errors: a NaN/inf on any input (:class:`~primo.systems.core.errors.NonFiniteInputError`), Ψ
outside [0, 1] (:class:`~primo.systems.controllers.dynghc.priority_projector.PriorityMatrixError`),
negative force magnitudes or a configured contact set with no active contact, M singular on the
motion space (:class:`~primo.systems.controllers.pidc.contact.ContactError`), a non-finite τ
(:class:`~primo.systems.core.errors.NonFiniteOutputError`); never NaN torques.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.dynghc.priority_projector import (
    priority_port_check,
)
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS
from primo.systems.controllers.dynghc.task_spec import (
    TaskSpec,
    default_target,
    make_task,
    reference_size,
)
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.pidc.config import Contact
from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_forces import pushing_contact_forces
from primo.systems.controllers.pidc.contact_nullspace import ContactNullspace
from primo.systems.controllers.pidc.model_terms import DrakeModelTerms, FloatDrakeModelTerms
from primo.systems.controllers.pidc.pidc_projection import actuated_mask
from primo.systems.controllers.pidc.shaped_pidc import (
    ShapedPidcTick,
    ShapedPidcTorque,
    TaskAcceleration,
)
from primo.systems.core.errors import ConfigError, UnknownNameError
from primo.systems.core.scalar import values_of

__all__ = ["ShapedPidcController", "ShapedPidcController_", "task_levels"]


def task_levels(tasks) -> list[tuple[TaskSpec, ...]]:
    """The hierarchy levels of ``tasks``: each entry a TaskSpec or a non-empty tuple of them.

    Raises:
        ConfigError: no level, an empty level, an entry that is not a TaskSpec, or a repeated
            task name.
    """
    levels = []
    for entry in tasks:
        level = (entry,) if isinstance(entry, TaskSpec) else tuple(entry)
        if not level or not all(isinstance(spec, TaskSpec) for spec in level):
            raise ConfigError(
                "ShapedPidcController: each task level is a TaskSpec or a tuple of TaskSpec",
                key="tasks",
            )
        levels.append(level)
    names = [spec.name for level in levels for spec in level]
    if not levels or len(set(names)) != len(names):
        raise ConfigError(
            f"ShapedPidcController needs ≥ 1 task level and unique task names, got {names}",
            key="tasks",
            value=names,
        )
    return levels


def _values(array) -> np.ndarray:
    """The float values of a port's float or AutoDiffXd vector (for the decisions on it)."""
    return array if array.dtype != object else values_of(array)


class _ShapedPidcMixin:
    """The tick of :data:`ShapedPidcController` for every scalar type (its docstring)."""


    def _init_shaped(self, T, model, tasks, contacts, priorities, eps: float) -> None:
        """The construction shared by every scalar type (ports, tasks, contacts, provider)."""
        self.set_name("shaped_pidc")
        plant = model if isinstance(model, MultibodyPlant) else model.plant
        self._model = None if isinstance(model, MultibodyPlant) else model
        self._model_arg, self._tasks_arg = model, tasks
        self._init_controller(T, plant)
        self._levels = [
            tuple(
                replace(spec, frame=self._frame(spec.frame).name()) if spec.frame else spec
                for spec in level
            )
            for level in task_levels(tasks)
        ]
        self._specs = [spec for level in self._levels for spec in level]
        self._tasks = [make_task(self._plant, spec) for spec in self._specs]
        self._defaults = [default_target(s, t) for s, t in zip(self._specs, self._tasks)]
        self.K = len(self._levels)
        spans, start = [], 0
        for level in self._levels:
            spans.append(range(start, start + len(level)))
            start += len(level)
        self._spans = spans
        self.task_dims = tuple(sum(self._tasks[k].dim for k in span) for span in spans)
        self._impedance = [spec.law == "impedance" for spec in self._specs]
        self._impedance_levels = [any(self._impedance[k] for k in span) for span in spans]
        self._reference_ports = [
            (
                self.DeclareVectorInputPort(f"{s.name}.position_desired", reference_size(s, t)),
                self.DeclareVectorInputPort(f"{s.name}.velocity_desired", t.dim),
                self.DeclareVectorInputPort(f"{s.name}.acceleration_desired", t.dim),
            )
            for s, t in zip(self._specs, self._tasks)
        ]
        self._contacts = tuple(contacts)
        frames, offsets, normals = [], [], []
        for contact in self._contacts:
            if contact.kind != "point" or len(contact.normal) != 3:
                raise ConfigError(
                    f"ShapedPidcController: contact {contact.frame!r} must be a 'point' contact "
                    f"with a 3-D outward normal, got kind {contact.kind!r}, normal "
                    f"{contact.normal!r}",
                    key="contacts",
                    value=contact.frame,
                )
            frames.append(self._frame(contact.frame))
            offsets.append(np.asarray(contact.offset, dtype=float))
            normals.append(np.asarray(contact.normal, dtype=float))
        self.num_contacts = B = len(self._contacts)
        self._normals = np.array(normals, dtype=float).reshape(B, 3)
        pushing_contact_forces(self._normals, np.zeros(B))  # raises ContactError: zero normal
        self._points = list(zip(frames, offsets))
        if T is float:
            self._provider = FloatDrakeModelTerms(
                self._terms,
                None,
                self._points,
                False,
                "drake_float: pydrake's M, h and point-contact rows on the float plant (the task "
                "terms evaluate on the same context; the kinematic-forest provider is not wired "
                "yet)",
            )
        else:
            self._provider = DrakeModelTerms(
                self._terms,
                f"drake (generic stages): scalar {T.__name__} (the kernel's LAPACK paths are "
                "float-only); the point-contact rows from ModelTerms",
            )
        # −n̂_k per contact: F_k = f_k (−n̂_k) of the tick (pushing_contact_forces with unit
        # magnitudes, so the direction convention stays that function's)
        self._unit_push = pushing_contact_forces(self._normals, np.ones(B))
        self._actuated = actuated_mask(plant)
        self._eps = float(eps)
        default = np.zeros((self.K, self.K)) if priorities is None else priorities
        self._default_priorities = self._check_priorities(default, "priorities (default)")
        self._priorities = self.DeclareVectorInputPort("priorities", self.K * self.K)
        self._force_desired = self.DeclareVectorInputPort("contact_force_desired", B)
        self._active = self.DeclareVectorInputPort("contact_active", B)
        self._kernel = ShapedPidcTorque(self.task_dims, self.nv, eps=self._eps)
        self._all_index = list(range(B))
        self._contacts_arg, self._priorities_arg = contacts, priorities

    def _frame(self, name: str):
        """The plant frame of a task-frame name of the model (else of a plant frame name).

        A RobotModel's task frames can differ from the plant frames of the same name (ANYmal's
        ``LF_FOOT`` is the sole point ``LF_FOOT_center``), as PIDC resolves them; resolved on the
        float plant, returned in the controller's plant of scalar T.
        """
        plant = self._plant_float
        if self._model is not None and name in self._model.frames:
            frame = self._model.frame(name)
        elif plant.HasFrameNamed(name):
            frame = plant.GetFrameByName(name)
        else:
            if self._model is not None:
                self._model.frame(name)  # raises UnknownNameError listing the task frames
            names = [plant.get_frame(i).name() for i in range(plant.num_frames())]
            raise UnknownNameError("frame", name, names)
        return self._plant.get_frame(frame.index())  # the same frame of the plant of scalar T

    # -- accessors ----------------------------------------------------------------------------
    def model_terms_reason(self) -> str:
        """Which model-term provider the tick uses, and why (chosen at construction)."""
        return self._provider.reason

    def get_priorities_input_port(self):
        """Input ``priorities`` (K·K, Ψ row-major)."""
        return self._priorities

    def get_contact_force_desired_input_port(self):
        """Input ``contact_force_desired`` (B) [N]: magnitudes ≥ 0 (unconnected: zero)."""
        return self._force_desired

    def get_contact_active_input_port(self):
        """Input ``contact_active`` (B): > 0.5 active (unconnected: all active)."""
        return self._active

    def get_reference_input_port(self, task: str, kind: str = "position"):
        """Input ``<task>.<kind>_desired`` (kind: position, velocity, acceleration)."""
        name = f"{task}.{kind}_desired"
        if not self.HasInputPort(name):
            ports = [self.get_input_port(i).get_name() for i in range(self.num_input_ports())]
            raise UnknownNameError("reference port", name, ports)
        return self.GetInputPort(name)

    def default_priorities(self) -> np.ndarray:
        """The Ψ used while ``priorities`` is unconnected (K × K)."""
        return np.array(self._default_priorities, copy=True)

    def task_levels(self) -> list[tuple[TaskSpec, ...]]:
        """The K hierarchy levels (TaskSpecs per level, in Ψ's order)."""
        return list(self._levels)

    # -- the tick -----------------------------------------------------------------------------
    def _check_priorities(self, values, port: str) -> np.ndarray:
        return priority_port_check(
            self.get_name(), port, np.asarray(values, dtype=float), self.K
        )

    def _psi(self, context) -> np.ndarray:
        if not self._priorities.HasValue(context):
            return self._default_priorities
        Psi = self._eval(self._priorities, context)
        if Psi.dtype != object:
            return self._check_priorities(Psi, "priorities")
        self._check_priorities(values_of(Psi), "priorities")  # raises, naming the entry
        return Psi.reshape(self.K, self.K)  # AutoDiffXd: Ψ keeps its derivatives

    def _contact_terms(self, context, tick_terms):
        """(J_c, J̇_c q̇, F_c,des) of the active contacts (rows of eq. 2.32, sign of eq. 2.9)."""
        B = self.num_contacts
        if B == 0:
            return np.zeros((0, self.nv)), np.zeros(0), np.zeros(0)
        active = np.ones(B, dtype=bool)
        if self._active.HasValue(context):
            active = _values(self._eval(self._active, context)) > 0.5
        if not active.any():
            raise ContactError(
                f"system {self.get_name()!r}: no active contact (port 'contact_active'); the "
                "Ψ-shaped PIDC needs at least one of its configured contacts"
            )
        f = np.zeros(B)
        if self._force_desired.HasValue(context):
            f = self._eval(self._force_desired, context)
        if np.any(_values(f) < 0):
            raise ContactError(
                f"system {self.get_name()!r}, port 'contact_force_desired': magnitudes must be "
                f"≥ 0 [N], got {_values(f).tolist()}"
            )
        index = np.flatnonzero(active)
        # F_k = f_k (−n̂_k): the bits of pushing_contact_forces (−f_k n̂_k; a sign flip is exact)
        # without its per-tick checks (f is finite by the port, ≥ 0 checked above)
        F_des = (f[index][:, None] * self._unit_push[index]).reshape(-1)
        if self._T is float:
            J_c, Jdot_c_v, _, _ = self._provider.point_rows(tick_terms, index, bool(active.all()))
            return J_c, Jdot_c_v, F_des
        terms, points = tick_terms.terms, [self._points[k] for k in index]
        J_c = np.concatenate([terms.jacobian_translational(F, o) for F, o in points])
        Jdot_c_v = np.concatenate([terms.jdot_v_translational(F, o) for F, o in points])
        return J_c, Jdot_c_v, F_des

    def _references(self, context, k: int):
        position, velocity, acceleration = self._reference_ports[k]
        m = self._tasks[k].dim
        x_des = self._eval(position, context) if position.HasValue(context) else self._defaults[k]
        xd = self._eval(velocity, context) if velocity.HasValue(context) else np.zeros(m)
        xdd = self._eval(acceleration, context) if acceleration.HasValue(context) else np.zeros(m)
        return x_des, xd, xdd

    def _level_commands(self, context, M, nullspace: ContactNullspace):
        """The K :class:`TaskAcceleration` of the levels (eq. 2.13, or eq. 5.17 by (SC.1)).

        ``nullspace`` is the tick's N_c of J_c; the W_c of (SC.1) it keeps is the kernel's (SP.1).
        """
        states = [
            task.Evaluate(self._terms, *self._references(context, k))
            for k, task in enumerate(self._tasks)
        ]
        W_c = None
        levels = []
        for span, impedance_level in zip(self._spans, self._impedance_levels):
            if len(span) == 1:  # one spec: its arrays (stacking one array copies the same values)
                J, Jdot_v = states[span[0]].J, states[span[0]].Jdot_v
            else:
                J = np.vstack([states[k].J for k in span])
                Jdot_v = np.concatenate([states[k].Jdot_v for k in span])
            commands, wrench = [], []
            for k in span:
                s = states[k]
                feedback = s.kp * s.error + s.kd * s.error_dot
                impedance = self._impedance[k]
                commands.append(s.a_des if impedance else s.a_des + feedback)
                if impedance_level:
                    wrench.append(feedback if impedance else np.zeros(s.dim))
            xdd_cmd = commands[0] if len(span) == 1 else np.concatenate(commands)
            if impedance_level:
                if W_c is None:
                    W_c = nullspace.weighted_inverse(M)  # (SP.1), kept for the kernel
                    W_c = 0.5 * (W_c + W_c.T)
                xdd_cmd = xdd_cmd + J @ (W_c @ (J.T @ np.concatenate(wrench)))  # (SC.1)
            levels.append(TaskAcceleration(J, Jdot_v, xdd_cmd))
        return levels

    def Evaluate(self, context) -> ShapedPidcTick:
        """The kernel's full tick (τ, τ_u, τ_c, q̈, τ_i, W_c, N_c) at ``context``."""
        x = self._eval(self._state, context)
        tick_terms = self._provider.evaluate(x, False)  # sets the plant context to x
        M, h = tick_terms.M, tick_terms.h
        J_c, Jdot_c_v, F_des = self._contact_terms(context, tick_terms)
        # one QR of J_cᵀ and one W_c per tick, shared by (SC.1) and the kernel's (SP.1), (SP.2)
        nullspace = ContactNullspace(J_c)
        levels = self._level_commands(context, M, nullspace)
        return self._kernel.evaluate(
            M, h, J_c, Jdot_c_v, F_des, levels, self._psi(context), self._actuated,
            nullspace=nullspace,
        )  # fmt: skip

    def CalcGeneralizedForces(self, context, terms):
        """τ (nv) of (SP.13) at ``context`` (``terms`` is set by :meth:`Evaluate` itself)."""
        return self.Evaluate(context).tau

    def _calc_torque(self, context, output) -> None:
        """Output ``torque`` u = Bᵀτ (never NaN: NonFiniteOutputError)."""
        self._set_finite_torque(output, self.Evaluate(context).tau[self._actuated_v])


@TemplateSystem.define("ShapedPidcController_")
def ShapedPidcController_(T):
    """Template over the scalar type (float, AutoDiffXd); use :data:`ShapedPidcController`."""

    class Impl(LeafSystem_[T], _ShapedPidcMixin, TorqueControllerMixin):
        """τ of a Ψ-shaped task hierarchy inside PIDC's constrained, actuated space.

        Per tick, with the model terms at the state (module docstring):

            τ_i = J_iᵀ Λ_{c,i} (ẍ_cmd,i − J̇_i q̇ − J_i q̈_b)           (SP.4, eq. 2.51; (SC.1))
            τ_u = h + Σ_i N'_{c,i} τ_i                                 (SP.8–SP.9, eqs. 4.26, 4.28)
            τ_c = J_cᵀ F_c,des + h + M q̈(τ_u)                          (SP.12, eq. 2.48)
            τ   = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c     (SP.13, eq. 5.7)

        with N_c = I − J_c⁺J_c (eqs. 2.42–2.43), W_c = M_c⁻¹N_c (SP.1, eq. 2.47), the shaped
        projectors N'_{c,i} of Alg. 1 on the completion W̃_c (SP.5) and the projected Jacobians
        J_iN_c (SP.6); S = the actuated joints (eq. 5.15). Output u = Bᵀτ. Float and AutoDiffXd
        (module docstring).

        .. pydrake_system::

            name: ShapedPidcController
            input_ports:
            - state
            - priorities
            - <task>.position_desired
            - <task>.velocity_desired
            - <task>.acceleration_desired
            - contact_force_desired
            - contact_active (optional)
            output_ports:
            - torque

        - ``priorities`` (K·K): Ψ row-major (row i = level i); unconnected: the default Ψ.
        - ``<task>.*_desired``: per TaskSpec (orientation: a quaternion (w, x, y, z) and ω, α);
          unconnected: the spec's ``target``, at rest.
        - ``contact_force_desired`` (B) [N]: magnitudes f_k ≥ 0 along −n_k; unconnected: zero.
        - ``contact_active`` (B): > 0.5 active; unconnected: all configured contacts active.

        Args:
            model: the controller's own :class:`primo.models.registry.RobotModel` (its task-frame
                names, as PIDC) or a finalized float MultibodyPlant (its frame names); floating
                base allowed.
            tasks: the K levels (a TaskSpec or a tuple of TaskSpecs each; the order of Ψ).
            contacts: the point contacts (:class:`~primo.systems.controllers.pidc.config.Contact`
                of kind ``"point"`` with an outward normal; may be empty).
            priorities: the default Ψ (K × K or K² entries in [0, 1]; None: zeros).
            eps: Alg. 2's ε.

        Raises:
            ConfigError: bad task levels, a contact that is not a point with a normal.
            UnknownNameError: an unknown task or contact frame.
            PortSizeError, PriorityMatrixError: a bad default Ψ.
        """

        def _construct(
            self,
            model,
            tasks: Sequence,
            contacts: Sequence[Contact] = (),
            priorities=None,
            *,
            eps: float = DEFAULT_EPS,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self._init_shaped(T, model, tasks, contacts, priorities, eps)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._model_arg,
                other._tasks_arg,
                other._contacts_arg,
                other._default_priorities,
                eps=other._eps,
                converter=converter,
            )
            self.set_name(other.get_name())

    return Impl


ShapedPidcController = ShapedPidcController_[None]
"""The float ShapedPidcController."""
