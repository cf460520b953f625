"""Projected inverse dynamics control (PIDC) and the Stack-of-Tasks contact baseline.

Thesis eqs. 2.49, 2.51, 5.7, 5.16–5.17 (PIDC) and eq. 2.41 (SoT).

:data:`ProjectedInverseDynamicsController` decouples motion and contact-wrench control on the
orthogonal subspaces N_c and I − N_c of the contact constraint J_c:

    τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c          (eq. 5.7)

which is eq. 2.49, τ = N_c τ_u + (I − N_c) τ_c, when every joint is actuated (S = I). The
projection itself is the kernel
:class:`primo.systems.controllers.pidc.pidc_projection.PidcProjection`. The two inputs are

- the **motion torque** τ_u, one of (``PidcConfig.motion``):

  * ``"joint"``: τ_u = M q̈_cmd + h, q̈_cmd = q̈_des + K (q_des − q) + D (q̇_des − q̇) (eq. 2.49);
  * ``"task"``: a Cartesian task (a position task on some axes of a frame, optionally with its
    orientation) in the constrained operational space (eq. 2.51),
    τ_u = Jᵀ Λ_c (ẍ_cmd − J̇q̇ + J M_c⁻¹(N_c h − Ṅ_c q̇)) + N_t τ_0,
    Λ_c = (J M_c⁻¹ N_c Jᵀ)⁻¹, N_t = I − JᵀΛ_c J M_c⁻¹N_c (the dynamically consistent nullspace
    with weighting W_c = M_c⁻¹N_c, sec. 2.3.3);
  * ``"object"``: a 6-D pose task of a frame — the grasped object's CoM (eqs. 5.16–5.17) or a
    floating base (sec. 5.3.2) — with the same law, either as PD on the acceleration
    (``law="pd"``: ẍ_cmd = ẍ_ref + K x̃ + D x̃̇, sec. 5.4.2) or as the impedance of eq. 5.17
    (``law="impedance"``: F_o = Λ_o[ẍ_ref + …] + K x̃ + D x̃̇, K [N/m], D [N·s/m]).

  The secondary torque is τ_0 = h + M a_post − δ q̇ with a joint posture PD a_post on the
  actuated joints (zero gains by default). The thesis's τ_0 = −δ q̇ (eq. 5.16) relies on the
  KUKA's own gravity compensation of the arms (FRI joint impedance mode, sec. 5.4.1); in
  simulation the h term does that job (``nullspace_bias``); it is dynamically consistent, so it
  adds no task/object acceleration.

  **Object Jacobian.** For a grasped object the thesis uses J_o = (G⁺)ᵀJ_ee (eq. 5.16). Here the
  object frame's own Jacobian J_O (the free body's six virtual joints, eq. 5.12) is used: with
  G = [G_a, I₆] one has J_o = J_O + (GGᵀ)⁻¹G_a J_c (J_c the rigid-grasp constraint of the point
  contacts), so J_o W_c = J_O W_c (J_c W_c = 0), Λ_o is the same, J_oᵀF_o differs only inside
  range(J_cᵀ) (removed by N_c) and on the constraint the bias terms agree as well: the PIDC
  torque is identical (tested against the kernels of
  :mod:`primo.systems.controllers.pidc.object_dynamics`).

- the **contact torque** τ_c = J_cᵀF_c + h + ε, ε = M M_c⁻¹(N_c(τ_u − h) + Ṅ_c q̇) (eq. 2.48), so
  that the constraint force equals the desired F_c for a fully actuated robot. The desired
  contact forces come from magnitudes (input ``contact_force_desired``) and a direction
  heuristic: toward the centroid of the contacts (grasp, sec. 5.4.1) or pushing into the
  surface along −n (feet, wiping; sec. 5.5.2).

The object model (mass, inertia; input ``object_model``) replaces the object's block of M and
h (eqs. 5.13–5.14, :func:`primo.systems.controllers.pidc.object_dynamics.replace_object_terms`)
every tick, so it can
be changed during a run (sec. 5.4.3); m_o = 0, I_o = 0 neglects the object (footnote 4).

**Predicted contact forces.** With J_c of full row rank the constraint force the commanded τ
produces under the rigid-contact model is λ = (J_cᵀ)⁺(τ − h − M q̈), q̈ = M_c⁻¹(N_c(τ − h) +
Ṅ_c q̇) (eqs. 2.45–2.47); for the hand it includes the part τ_s that carries the object's weight
(eq. 5.2). Its friction-cone margins μ f_n − ‖f_t‖
(:func:`primo.systems.controllers.pidc.contact_forces.friction_cone_margins`)
are an output; a negative margin raises the ``friction_violation`` flag and logs a warning.

**Contacts** (:class:`PidcConfig`): named task frames with a kind ``"point"`` (3 rows),
``"full"`` (6 rows [v; ω]) or ``"normal"`` (1 row nᵀv: a surface contact that constrains only
the normal direction — the wiping tool on the table, sec. 5.1). Constraint modes:
``"absolute"`` (J_c = J_ee, sec. 5.5.1) or ``"rigid_grasp"`` (contacts relative to the object:
J_c = J_a − G_aᵀJ_O, the full-row-rank form of eq. 2.36 with the virtual object contact of
eqs. 5.11–5.12, :attr:`primo.systems.controllers.pidc.contact_set.ContactKinematics.J_c_rows`). A
contact can be switched
off per tick (input ``contact_active``); an empty set is an error unless ``allow_empty``.

:data:`StackOfTasksContactController` is the baseline of eq. 2.41, τ = τ_c + N̄_cᵀτ_u with the
dynamically consistent N̄_c = I − M⁻¹J_cᵀΛ_cJ_c, Λ_c = (J_cM⁻¹J_cᵀ)⁻¹, τ_c = J_cᵀ(F_c +
Λ_c(J_cM⁻¹h − J̇_cq̇)) (eq. 2.40 plus the bias that makes the constraint force equal F_c), and
the same motion laws with the weighting W = N̄_cM⁻¹ in place of M_c⁻¹N_c. Fully actuated only.

**With the exact model the baseline and PIDC give the same τ** (fully actuated, same motion law
and τ_0). Proof: (i) the weightings agree, M_c⁻¹N_c = N̄_cM⁻¹: both are the τ-Jacobian of the
constrained acceleration of M q̈ + h = τ + J_cᵀλ, J_c q̈ + J̇_c q̇ = 0, which is unique —
q̈ = N̄_cM⁻¹(τ − h) − M⁻¹J_cᵀΛ_cJ̇_cq̇ (λ eliminated) and q̈ = M_c⁻¹(N_c(τ − h) + Ṅ_cq̇)
(eq. 2.47) are two closed forms of it. Hence J W Jᵀ, the task's Λ_c, q̈₀ and τ_u agree.
(ii) Both τ produce that q̈ with the constraint force F_c (PIDC by eq. 2.48, the baseline by its
bias term), and for S = I the torque is fixed by (q̈, F_c): τ = M q̈ + h + J_cᵀF_c. So the
thesis' "both approaches achieve similar results" (sec. 5.1, Fig. 5.3) holds exactly here; the
two differ only when the controller's M, h differ from the robot's (PIDC's N_c uses no inertia,
sec. 2.3.3). Tested on the wiping runs (``tests/test_contact_scenarios.py``).

Both are :class:`~primo.systems.controllers.interface.TorqueControllerMixin` controllers (float and
AutoDiffXd).

**Evaluation.** One cache entry holds the tick (τ, u = Bᵀτ, the predicted λ, x̃ and what the
diagnostics need); ``torque`` and ``task_error`` read it. The diagnostics (``contact_force``,
``friction_margin``, ``friction_violation``, ``constraint_velocity``, ``slip``) are a second cache
entry that depends only on the tick and is computed when one of them is evaluated — the torque
never pays for them, and the friction-cone warning is logged when they are evaluated.

**One tick pipeline.** The tick (:mod:`primo.systems.controllers.pidc.pipeline`) takes its model
terms (M, h, the object's and the pose body's poses, the point contacts' J and J̇v) from ONE
provider chosen at construction
(:func:`primo.systems.controllers.pidc.model_terms.choose_model_terms`, the reason in
:meth:`model_terms_reason`): pydrake's calls on the plant of scalar T (AutoDiffXd, SoT, the QP
force distribution, an object coupled by joints: the scalar-generic stages), pydrake's calls on
the float plant, or the kinematic forest (one numba call: revolute/prismatic trees, a floating
base, the free object). The stages after it — object terms (eqs. 5.13–5.14), contact rows,
motion command (:mod:`primo.systems.controllers.pidc.motion`), projection (eq. 5.7 / 2.41,
:mod:`primo.systems.controllers.pidc.projection`) and the actuated part — are written once; with
a float provider their float implementations are the compiled kernels of
:mod:`primo.systems.controllers.pidc.kernels` and
:func:`primo.systems.controllers.pidc.projection_kernels.rotated_pidc_kernel` (eqs. 2.47–2.51 and
5.7 in the rotated coordinates of
:class:`primo.systems.controllers.pidc.contact_nullspace.FullRankConstraintBasis`), equal to the
generic ones to rounding (tested; 1e-10 relative).

**The fused tick.** For the common float case — forest model terms, point contacts, a free
body's pose task (ANYmal's torso, the hand's object) — the whole tick after reading the ports is
ONE compiled call of those same kernels
(:func:`primo.systems.controllers.pidc.fused_tick.fused_pidc_tick_kernel`), and the inputs other
than ``state`` are read through a cache entry that depends on those ports only. Chosen at
construction (the reason in :meth:`fused_tick_reason`); a tick it cannot finish (bad input,
dependent rows, a contact switched off, no object model) runs the staged pipeline, which gives
the same equations' result or raises primo's error. Equal to the staged tick to rounding (tested).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.pidc.config import (
    OBJECT_MODEL_SIZE,
    PidcConfig,
    PidcResult,
    check_config,
    gain_vector,
)
from primo.systems.controllers.pidc.fused_tick import PidcFusedTick
from primo.systems.controllers.pidc.model_terms import DrakeModelTerms, choose_model_terms
from primo.systems.controllers.pidc.motion import PidcMotion
from primo.systems.controllers.pidc.pidc_projection import actuated_mask, passive_array
from primo.systems.controllers.pidc.pipeline import PidcPipeline
from primo.systems.controllers.pidc.projection import PidcProjectionStage
from primo.systems.controllers.tasks import CartesianOrientationTask, CartesianPositionTask
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError

_NO_INDEX = np.zeros(0, dtype=np.int64)


class _FrameView:
    """Frames of a RobotModel resolved in a scalar-converted copy of its plant."""

    def __init__(self, model, plant):
        self._model, self.plant = model, plant

    def frame(self, name: str):
        return self.plant.get_frame(self._model.frame(name).index())


def _free_body_velocity_start(frame) -> int | None:
    body = frame.body()
    if body.is_floating_base_body():
        return body.floating_velocities_start_in_v()
    return None


def _make_impl(T, scheme: str):
    class Impl(
        LeafSystem_[T],
        TorqueControllerMixin,
        PidcPipeline,
        PidcMotion,
        PidcProjectionStage,
        PidcFusedTick,
    ):
        def _construct(self, model, config: PidcConfig, converter=None):
            LeafSystem_[T].__init__(self, converter)
            check_config(model, config)
            if scheme == "sot" and config.force_distribution != "heuristic":
                raise ConfigError(
                    "the SoT baseline takes the heuristic contact forces (its λ = F_c)",
                    key="force_distribution",
                )
            self._model, self._config, self._scheme = model, config, scheme
            plant = model.plant
            self._init_controller(T, plant)
            self._actuated = actuated_mask(plant)
            if scheme == "sot" and not np.all(self._actuated):
                raise ModelError("the Stack-of-Tasks baseline (eq. 2.41) needs full actuation")
            view = _FrameView(model, self._plant)
            self._contact_frames = [view.frame(c.frame) for c in config.contacts]
            self._kinds = [c.kind for c in config.contacts]
            self._offsets = [np.asarray(c.offset, dtype=float) for c in config.contacts]
            self._normals = [
                np.asarray(c.normal, float) / np.linalg.norm(c.normal) if c.normal else None
                for c in config.contacts
            ]
            self.num_contacts = len(config.contacts)
            self._object_frame = (
                view.frame(config.object_frame) if config.object_frame is not None else None
            )
            self._object_v = (
                _free_body_velocity_start(self._object_frame)
                if self._object_frame is not None
                else None
            )
            if config.constraint == "rigid_grasp" and self._object_v is None:
                raise ModelError("rigid_grasp: the object frame must belong to a free body")
            sizes = self._declare_motion(view, config)
            self._references = {
                name: self.DeclareVectorInputPort(name, size) for name, size in sizes.items()
            }
            posture = np.asarray(config.posture_q, float) if config.posture_q else model.default_q
            if posture.shape != (self.nq,):
                raise ConfigError(f"posture_q must have {self.nq} entries", key="posture_q")
            self._posture_q = posture
            self._posture_map = self._actuated_position_indices(plant)
            B = max(self.num_contacts, 1)
            self._force_desired = self.DeclareVectorInputPort("contact_force_desired", B)
            self._active = self.DeclareVectorInputPort("contact_active", B)
            self._object_model = (
                self.DeclareVectorInputPort("object_model", OBJECT_MODEL_SIZE)
                if self._object_v is not None
                else None
            )
            self._object_cache: tuple | None = None
            self._reference_rotation: tuple | None = None
            self._selection = {}
            self._violating = False
            self._prepare_stages(config)
            self._provider = self._choose_provider(config)
            self._fused_reason = self._prepare_fused(config)  # one compiled call per tick?
            # The tick (τ and what the diagnostics need) is cached per context; the diagnostics
            # (predicted forces, friction margins, slip) are a second cache entry computed only
            # when one of their outputs is evaluated, never inside the torque calculation.
            self._result = self.DeclareCacheEntry(
                "pidc_tick",
                ValueProducer(allocate=lambda: AbstractValue.Make(object()), calc=self._calc_tick),
                prerequisites_of_calc={self.all_input_ports_ticket()},
            )
            self._diagnostics_entry = self.DeclareCacheEntry(
                "pidc_diagnostics",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(object()), calc=self._calc_diagnostics
                ),
                prerequisites_of_calc={self._result.ticket()},
            )
            outputs = (
                ("contact_force", 3 * B, "contact_force"),
                ("friction_margin", B, "friction_margin"),
                ("friction_violation", 1, "friction_violation"),
                ("constraint_velocity", B, "constraint_velocity"),
                ("slip", 1, "slip"),
                ("task_error", self.task_dim, "task_error"),
            )
            self._outputs = {}
            for port_name, size, attribute in outputs:
                entry = self._result if attribute == "task_error" else self._diagnostics_entry
                self._outputs[port_name] = self.DeclareVectorOutputPort(
                    port_name,
                    size,
                    self._output_calc(entry, attribute),
                    prerequisites_of_calc={entry.ticket()},
                )
            self.set_name("pidc" if scheme == "pidc" else "sot_contact")

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._model, other._config, converter=converter)
            self.set_name(other.get_name())

        def _declare_motion(self, view, config: PidcConfig) -> dict:
            """Gains and tasks of the motion mode; returns the reference port sizes."""
            nv = self.nv
            if config.motion == "joint":
                if self.nq != nv:
                    raise ConfigError("joint motion needs nq = nv (no floating base)", key="motion")
                self._kp, self._kd = (
                    gain_vector("kp", config.kp, nv),
                    gain_vector("kd", config.kd, nv),
                )
                self.task_dim = nv
                return {
                    "position_desired": self.nq,
                    "velocity_desired": nv,
                    "acceleration_desired": nv,
                }
            if config.motion == "task":
                frame_name = view.frame(config.task_frame).name()
                k = len(config.task_axes)
                self._position_task = CartesianPositionTask(
                    "task",
                    self._plant,
                    frame_name,
                    axes=config.task_axes,
                    kp=config.kp,
                    kd=config.kd,
                )
                self._orientation_task = (
                    CartesianOrientationTask(
                        "orientation",
                        self._plant,
                        frame_name,
                        kp=config.orientation_kp,
                        kd=config.orientation_kd,
                    )
                    if config.task_orientation
                    else None
                )
                self.task_dim = k + (3 if config.task_orientation else 0)
                orientation = self._orientation_task
                self._kp = np.r_[self._position_task.kp, orientation.kp if orientation else []]
                self._kd = np.r_[self._position_task.kd, orientation.kd if orientation else []]
                sizes = {"position_desired": k, "velocity_desired": k, "acceleration_desired": k}
                if config.task_orientation:
                    sizes["orientation_desired"] = 4
                return sizes
            self._pose_frame = view.frame(config.task_frame or config.object_frame)
            self._kp, self._kd = gain_vector("kp", config.kp, 6), gain_vector("kd", config.kd, 6)
            self.task_dim = 6
            return {
                "position_desired": 3,
                "velocity_desired": 3,
                "acceleration_desired": 3,
                "orientation_desired": 4,
            }

        def _prepare_stages(self, config: PidcConfig) -> None:
            """Index arrays, body data and constant normals the stages read every tick."""
            B, nv, plant = self.num_contacts, self.nv, self._plant
            self._all_active = np.ones(B, dtype=bool)
            self._no_lambda = np.zeros(0)  # the diagnostics kernel's "no prediction"
            self._passive = passive_array(self._actuated)
            self._all_points = all(kind == "point" for kind in self._kinds)
            self._point_slices = [slice(3 * k, 3 * k + 3) for k in range(B)]
            self._point_kinds = ["point"] * B
            self._unit_normals = None
            if all(n is not None for n in self._normals) and B:
                self._unit_normals = np.array(self._normals, dtype=float).reshape(B, 3)
            self._radial_mask = np.array([n is None for n in self._normals], dtype=bool)
            self._given_normals = np.array(
                [n if n is not None else np.zeros(3) for n in self._normals], dtype=float
            ).reshape(B, 3)
            # Object: a free body with no joint attached to it (M's object block uncoupled).
            self._object_body = None
            self._object_uncoupled = False
            if self._object_v is not None:
                body = self._object_frame.body()
                self._object_body = body
                self._object_uncoupled = self._object_frame.index() == body.body_frame().index()
                for joint_index in plant.GetJointIndices():
                    joint = plant.get_joint(joint_index)
                    own = joint.velocity_start() == self._object_v  # its floating joint
                    if not own and body.index() in (
                        joint.parent_body().index(),
                        joint.child_body().index(),
                    ):
                        self._object_uncoupled = False
            # Motion: the pose of a free body's own frame has a selection Jacobian.
            self._pose_sel = self._pose_body = self._pose_J = None
            self._pose_is_object = False
            self._need_positions = (
                config.constraint == "rigid_grasp"
                or config.force_direction == "centroid"
                or any(n is None for n in self._normals)
            )
            if config.motion == "object":
                frame = self._pose_frame
                body = frame.body()
                if body.is_floating_base_body() and frame.index() == body.body_frame().index():
                    start = body.floating_velocities_start_in_v()
                    # thesis rows [v; ω] ← Drake's free-body velocities [ω_WB; v_WB]
                    self._pose_sel = np.r_[start + 3 : start + 6, start : start + 3]
                    self._pose_J = np.zeros((6, nv))  # the selection as a matrix (exact)
                    self._pose_J[np.arange(6), self._pose_sel] = 1.0
                    self._pose_body = body
                    self._pose_is_object = (
                        self._object_body is not None and body.index() == self._object_body.index()
                    )
            posture = self._posture_map
            posture_on = bool((config.posture_kp or config.posture_kd) and posture.size)
            vi = posture[:, 0].astype(np.int64) if posture_on else _NO_INDEX
            qi = posture[:, 1].astype(np.int64) if posture_on else _NO_INDEX
            params = [
                config.delta,
                float(config.nullspace_bias),
                config.posture_kp,
                config.posture_kd,
            ]
            self._secondary_args = (np.array(params), np.asarray(self._posture_q, float), vi, qi)
            self._gains = np.r_[self._kp, self._kd]
            self._reference_list = list(self._references.values())
            self._all_index = np.arange(B, dtype=np.int64)
            self._no_task = (np.zeros((0, nv)), np.zeros(0))
            self._origin = np.zeros(3)

        def _choose_provider(self, config: PidcConfig):
            """The model-term provider of the tick, chosen once (its ``reason`` recorded)."""
            why_generic = None
            if T is not float:
                why_generic = f"scalar {T.__name__} (the compiled stages are float-only)"
            elif scheme != "pidc":
                why_generic = "the SoT baseline has no compiled stages"
            elif config.force_distribution != "heuristic":
                why_generic = "the QP force distribution (float, generic projection)"
            elif self._object_v is not None and not self._object_uncoupled:
                why_generic = "the object is coupled by joints (its block of M is not its own)"
            return choose_model_terms(
                self._terms,
                compiled=why_generic,
                object_body=self._object_body,
                object_uncoupled=self._object_uncoupled,
                pose_body=self._pose_body,
                pose_is_object=self._pose_is_object,
                joint_motion=config.motion == "joint",
                contacts=list(zip(self._contact_frames, self._offsets)),
                all_points=self._all_points,
                need_positions=self._need_positions,
                system_name=self.get_name,
            )

        def _generic_provider(self):
            """A pydrake-call provider with the scalar-generic stages (the reference of tests)."""
            return DrakeModelTerms(self._terms, "drake (generic stages): requested")

        # -- accessors ------------------------------------------------------------------------
        def config(self) -> PidcConfig:
            """The configuration."""
            return self._config

        def model(self):
            """The controller's RobotModel (float)."""
            return self._model

        def model_terms_reason(self) -> str:
            """Which model-term provider the tick uses, and why (chosen at construction)."""
            return self._provider.reason

        def fused_tick_reason(self) -> str:
            """Whether the tick is one fused compiled call, and why (chosen at construction)."""
            return self._fused_reason

        def get_contact_force_desired_input_port(self):
            """Input ``contact_force_desired`` (B) [N]: magnitudes ≥ 0."""
            return self._force_desired

        def get_contact_active_input_port(self):
            """Input ``contact_active`` (B): > 0.5 active (unconnected: all active)."""
            return self._active

        def get_object_model_input_port(self):
            """Input ``object_model`` (7) or None (unconnected: the model's own object)."""
            return self._object_model

        def get_reference_input_port(self, name: str):
            """A motion reference input (``position_desired``, ...)."""
            if name not in self._references:
                raise UnknownNameError("reference port", name, self._references)
            return self._references[name]

        def reference_port_names(self) -> list[str]:
            """Names of the motion reference inputs of this motion mode."""
            return list(self._references)

        def get_output(self, name: str):
            """One of the diagnostic outputs (``friction_margin``, ``slip``, ...)."""
            if name not in self._outputs:
                raise UnknownNameError("PIDC output", name, self._outputs)
            return self._outputs[name]

        def Evaluate(self, context) -> PidcResult:
            """The cached tick result with its diagnostics for ``context``."""
            return self._diagnostics_entry.Eval(context)

        # -- helpers ----------------------------------------------------------------------------
        def _actuated_position_indices(self, plant) -> np.ndarray:
            """(v index, q index) pairs of the actuated 1-DoF joints (posture task)."""
            pairs = []
            for joint_index in plant.GetJointIndices():
                joint = plant.get_joint(joint_index)
                if joint.num_velocities() == 1 and self._actuated[joint.velocity_start()]:
                    pairs.append((joint.velocity_start(), joint.position_start()))
            return np.array(pairs, dtype=int).reshape(-1, 2)

        def _output_calc(self, entry, attribute: str):
            def calc(context, output):
                value = getattr(entry.Eval(context), attribute)
                output.SetFromVector(np.atleast_1d(np.asarray(value, dtype=float)))

            return calc

        # -- the tick --------------------------------------------------------------------------
        def CalcGeneralizedForces(self, context, terms):
            """τ of eq. 5.7 (PIDC) or eq. 2.41 (SoT) for the tick (see the module docstring)."""
            return self._result.Eval(context).tau

        def _calc_torque(self, context, output):
            """Output ``torque`` u = Bᵀτ from the cached tick (never NaN)."""
            tick = self._result.Eval(context)
            if tick.projection == "fused_kernel":  # u finite: checked inside the fused kernel
                output.SetFromVector(tick.u)
            else:
                self._set_finite_torque(output, tick.u)

        def _calc_tick(self, context, abstract_value):
            tick = self._fused_tick(context) if self._fused_args is not None else None
            if tick is None:  # not fused, or a tick the fused kernel hands back
                tick = self._run_tick(context, self._provider)
            abstract_value.set_value(tick)

    return Impl


@TemplateSystem.define("ProjectedInverseDynamicsController_")
def ProjectedInverseDynamicsController_(T):
    """PIDC (eqs. 2.49, 2.51, 5.7, 5.16–5.17) over the scalar type T; see the module docstring.

    .. pydrake_system::

        name: ProjectedInverseDynamicsController
        input_ports:
        - state
        - position_desired
        - velocity_desired
        - acceleration_desired
        - orientation_desired (task with orientation, object)
        - contact_force_desired
        - contact_active (optional)
        - object_model (optional, models with a free object)
        output_ports:
        - torque
        - contact_force
        - friction_margin
        - friction_violation
        - constraint_velocity
        - slip
        - task_error

    Args:
        T: the scalar type (float, AutoDiffXd); the constructed system's arguments are
        model: the controller's own :class:`primo.models.registry.RobotModel` (standalone plant).
        config: :class:`PidcConfig`.

    Raises:
        UnknownNameError: an unknown frame, contact kind, motion, law or constraint name.
        ConfigError, ContactError: inconsistent options (empty contact set, missing frames).
    """
    return _make_impl(T, "pidc")


@TemplateSystem.define("StackOfTasksContactController_")
def StackOfTasksContactController_(T):
    """The Stack-of-Tasks contact baseline (eq. 2.41) with the same ports as PIDC.

    .. pydrake_system::

        name: StackOfTasksContactController
        input_ports:
        - state
        - position_desired
        - velocity_desired
        - acceleration_desired
        - orientation_desired (task with orientation)
        - contact_force_desired
        - contact_active (optional)
        output_ports:
        - torque
        - contact_force
        - friction_margin
        - friction_violation
        - constraint_velocity
        - slip
        - task_error
    """
    return _make_impl(T, "sot")


ProjectedInverseDynamicsController = ProjectedInverseDynamicsController_[None]
StackOfTasksContactController = StackOfTasksContactController_[None]


__all__ = [
    "ProjectedInverseDynamicsController",
    "ProjectedInverseDynamicsController_",
    "StackOfTasksContactController",
    "StackOfTasksContactController_",
]
