"""Projected inverse dynamics control (PIDC) and the Stack-of-Tasks contact baseline.

Thesis eqs. 2.49, 2.51, 5.7, 5.16–5.17 (PIDC) and eq. 2.41 (SoT).

:data:`ProjectedInverseDynamicsController` decouples motion and contact-wrench control on the
orthogonal subspaces N_c and I − N_c of the contact constraint J_c:

    τ = (N_c S)⁺ N_c τ_u + [I − ((I − S)(I − N_c))⁺](I − N_c) τ_c          (eq. 5.7)

which is eq. 2.49, τ = N_c τ_u + (I − N_c) τ_c, when every joint is actuated (S = I). The
projection itself is the kernel :class:`primo.systems.controllers.pidc.contact.PidcProjection`. The
two inputs are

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
(:func:`primo.systems.controllers.pidc.contact.friction_cone_margins`)
are an output; a negative margin raises the ``friction_violation`` flag and logs a warning.

**Contacts** (:class:`PidcConfig`): named task frames with a kind ``"point"`` (3 rows),
``"full"`` (6 rows [v; ω]) or ``"normal"`` (1 row nᵀv: a surface contact that constrains only
the normal direction — the wiping tool on the table, sec. 5.1). Constraint modes:
``"absolute"`` (J_c = J_ee, sec. 5.5.1) or ``"rigid_grasp"`` (contacts relative to the object:
J_c = J_a − G_aᵀJ_O, the full-row-rank form of eq. 2.36 with the virtual object contact of
eqs. 5.11–5.12, :attr:`primo.systems.controllers.pidc.contact.ContactKinematics.J_c_rows`). A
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
never pays for them, and the friction-cone warning is logged when they are evaluated. For float
PIDC with a full-row-rank J_c and exactly resolved passive coordinates (the hand, ANYmal, the
wiping tool) the tick runs in the rotated coordinates of
:class:`primo.systems.controllers.pidc.contact.FullRankConstraintBasis` (one QR of J_cᵀ, one
Cholesky of Q₂ᵀMQ₂; point
contacts stacked from one spatial Jacobian and one bias acceleration per contact; the object
pose shared by the object terms, the grasp rows and the pose task); every other case (AutoDiffXd,
SoT, dependent rows, rank(B) < n_u, an empty set) takes the generic path above. Both give the
same τ and λ (tested). The fast tick only gathers Drake's terms and the inputs in Python; its
dense math runs in numba-compiled kernels
(:func:`primo.systems.controllers.pidc.contact.rotated_pidc_kernel` for
eqs. 2.47–2.51 and 5.7; kernels here for the grasp rows, the centroid forces, the pose error
and τ₀), compiled once and cached on disk (``cache=True``). Without numba the float controller
takes the generic path.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.pidc.contact import (
    CHOLESKY_PIVOT_RTOL,
    FUSED_COUPLING,
    FUSED_DEPENDENT,
    FUSED_INERTIA,
    FUSED_NONFINITE,
    FUSED_TASK,
    GRAVITY_W,
    HAVE_NUMBA,
    ContactError,
    ContactNullspace,
    FullRankConstraintBasis,
    PidcProjection,
    actuated_mask,
    centroid_contact_forces,
    cone_margin,
    drake_to_thesis_rows,
    friction_cone_margins,
    njit,
    passive_array,
    pidc_torque,
    pushing_contact_forces,
    rotated_pidc_kernel,
    skew,
    uniform_scalars,
)
from primo.systems.controllers.pidc.contact_qp import SOLVERS as QP_SOLVERS
from primo.systems.controllers.pidc.contact_qp import (
    ContactForceQPError,
    contact_force_map,
    distribute_contact_forces,
)
from primo.systems.controllers.pidc.object_dynamics import (
    ObjectModel,
    ObjectModelError,
    free_body_terms_kernel,
    object_bias,
    object_inertia_matrix,
    pose_error,
    replace_object_terms,
    rotation_vector_kernel,
)
from primo.systems.controllers.tasks import CartesianOrientationTask, CartesianPositionTask
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError
from primo.systems.core.scalar import is_float_array, values_of
from primo.systems.dynamics.kinematic_forest import (
    KinematicForest,
    UnsupportedForestError,
    forest_dynamics_kernel,
    free_body_pose_kernel,
)
from primo.systems.numerics import linalg

LOG = logging.getLogger("primo.pidc")

MOTIONS = ("joint", "task", "object")
LAWS = ("pd", "impedance")
CONSTRAINTS = ("absolute", "rigid_grasp")
KINDS = ("point", "full", "normal")
DIRECTIONS = ("centroid", "normal")
OBJECT_MODEL_SIZE = 7  # [m, ixx, iyy, izz, ixy, ixz, iyz] [kg, kg·m²]
_KV = JacobianWrtVariable.kV
_HORIZONTAL = np.array([1.0, 1.0, 0.0])
_NO_INDEX = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class Contact:
    """One controlled contact.

    Attributes:
        frame: task-frame name of the model (e.g. ``"arm0.fingertip"``, ``"ee"``, ``"LF_FOOT"``).
        kind: ``"point"`` (3 rows), ``"full"`` (6 rows [v; ω]) or ``"normal"`` (1 row nᵀv).
        normal: outward unit normal of the contacted surface in world (3), or empty for
            ``"radial"`` (horizontal, from the object frame to the contact: the grasped object's
            side). Used for the friction cone, the ``"normal"`` heuristic and ``"normal"`` rows.
        offset: the contact point P in the frame, p_FoP_F [m] (e.g. the surface point of a
            fingertip sphere, where the contact force acts; the sphere's center would feel a
            moment r × f from the friction force that a point contact cannot balance).
    """

    frame: str
    kind: str = "point"
    normal: tuple[float, ...] = ()
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class PidcConfig:
    """Configuration of :data:`ProjectedInverseDynamicsController` (module docstring).

    Attributes:
        contacts: the controlled contacts.
        constraint: ``"absolute"`` or ``"rigid_grasp"`` (needs ``object_frame``).
        object_frame: task frame of the grasped object's CoM (a free body of the model).
        force_direction: ``"centroid"`` or ``"normal"`` (desired contact-force heuristic).
        mu: friction coefficient for the friction-cone margins.
        allow_empty: accept an empty active contact set (N_c = I).
        slip_threshold: ‖(J_c q̇)_i‖ above this flags slip [m/s].
        motion: ``"joint"``, ``"task"`` or ``"object"``.
        law: ``"pd"`` or ``"impedance"`` (task/object motion).
        kp, kd: motion gains (scalar or per coordinate; joint: nv, task: its dimension,
            object: 6 as [x, y, z, rx, ry, rz]).
        task_frame: frame of the task (task mode) or of the pose (object mode; default
            ``object_frame``).
        task_axes: world axes of the position task (task mode), e.g. ``"xy"``.
        task_orientation: the task also holds the frame's orientation (task mode).
        orientation_kp, orientation_kd: orientation gains (task mode).
        posture_q: the posture target (nq), empty: the model's default_q.
        posture_kp, posture_kd: posture PD on the actuated joints in the nullspace [1/s², 1/s].
        delta: joint velocity damping δ of τ_0 = −δ q̇ [N·m·s/rad] (eq. 5.16).
        nullspace_bias: add h to τ_0 (gravity compensation of the nullspace motion).
        force_distribution: ``"heuristic"`` (the thesis: F_c from ``force_direction`` and the
            magnitudes) or ``"qp"`` (beyond the thesis, point contacts, PIDC, float only):
            F_c such that the predicted contact forces λ = A F_c + b of this tick (eq. 5.7,
            :func:`primo.systems.controllers.pidc.contact_qp.contact_force_map`) lie in the friction
            cones with
            ``qp_margin`` and push with at least ``qp_force_min``, closest to the heuristic's
            F_c (``qp_reference="heuristic"``) or minimal (``"zero"``);
            :func:`primo.systems.controllers.pidc.contact_qp.distribute_contact_forces`, solver
            ``qp_solver``.
        qp_solver: ``"osqp"``, ``"clarabel"`` or ``"clarabel_socp"`` (exact cones).
        qp_force_min: minimum normal force per contact [N].
        qp_margin: friction margin the QP keeps [N].
        qp_weight: weight of ‖F_c − F_ref‖² (the cost also has 1e-6 ‖F_c‖²).
        qp_facets: facets of the linearized friction pyramid (≥ 3).
        qp_reference: ``"heuristic"`` or ``"zero"`` (F_ref).
    """

    contacts: tuple[Contact, ...] = ()
    constraint: str = "absolute"
    object_frame: str | None = None
    force_direction: str = "normal"
    mu: float = 1.0
    allow_empty: bool = False
    slip_threshold: float = 5e-3
    motion: str = "joint"
    law: str = "pd"
    kp: tuple[float, ...] = (100.0,)
    kd: tuple[float, ...] = (20.0,)
    task_frame: str | None = None
    task_axes: str = "xyz"
    task_orientation: bool = False
    orientation_kp: float = 100.0
    orientation_kd: float = 20.0
    posture_q: tuple[float, ...] = ()
    posture_kp: float = 0.0
    posture_kd: float = 0.0
    delta: float = 0.0
    nullspace_bias: bool = True
    force_distribution: str = "heuristic"
    qp_solver: str = "osqp"
    qp_force_min: float = 1.0  # [N]
    qp_margin: float = 0.0  # [N]
    qp_weight: float = 1.0
    qp_facets: int = 4
    qp_reference: str = "heuristic"


FORCE_DISTRIBUTIONS = ("heuristic", "qp")
QP_REFERENCES = ("heuristic", "zero")


@dataclass
class PidcResult:
    """Everything one controller tick computes (cached per context).

    Attributes:
        tau: generalized forces τ (nv) [N·m].
        contact_force: predicted contact forces, 3 per contact (world) [N] (inactive: 0).
        friction_margin: μ f_n − ‖f_t‖ per contact [N] (inactive: 0).
        friction_violation: 1.0 when an active contact is outside its cone.
        constraint_velocity: ‖(J_c q̇)_i‖ per contact (inactive: 0).
        slip: 1.0 when a constraint velocity exceeds the threshold.
        task_error: the motion task error x̃.
    """

    tau: np.ndarray
    contact_force: np.ndarray
    friction_margin: np.ndarray
    friction_violation: float
    constraint_velocity: np.ndarray
    slip: float
    task_error: np.ndarray


@dataclass
class _Tick:
    """What one tick computes for the torque, and what its lazy diagnostics need.

    Attributes:
        tau: generalized forces τ (nv); u: the actuated part Bᵀτ (nu).
        lam: predicted constraint force (J_cᵀ)⁺(τ − h − M q̈) (rows of J_c) or None.
        task_error: the motion task error x̃ (float values).
        J_c, v: the active constraint Jacobian and the velocities (constraint velocity).
        active: mask of the active contacts; slices/kinds: per active contact, its J_c rows
            and kind; normals: active unit normals (b × 3) or None (computed lazily from
            p_WC, p_WO); p_WC: active contact points (b × 3) [m]; p_WO: object CoM or None.
    """

    tau: np.ndarray
    u: np.ndarray
    lam: np.ndarray | None
    task_error: np.ndarray
    J_c: np.ndarray
    v: np.ndarray
    active: np.ndarray
    slices: list
    kinds: list
    normals: np.ndarray | None
    p_WC: np.ndarray
    p_WO: np.ndarray | None


def object_model_vector(model: ObjectModel) -> np.ndarray:
    """The ``object_model`` port value [m, ixx, iyy, izz, ixy, ixz, iyz] of an ObjectModel."""
    inertia = model.inertia_O
    return np.array(
        [
            model.mass,
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        ]
    )


def object_model_from_vector(value: np.ndarray) -> ObjectModel:
    """The ObjectModel of an ``object_model`` port value (validated, raises ObjectModelError)."""
    m, ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in value)
    return ObjectModel(m, np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))


def _gain(name: str, value, n: int) -> np.ndarray:
    gain = np.asarray(value, dtype=float).reshape(-1)
    if gain.size == 1:
        gain = np.full(n, gain[0])
    if gain.shape != (n,) or not np.all(np.isfinite(gain)):
        raise ConfigError(
            f"gain {name!r} must be a finite scalar or {n}-vector, got {value}", key=name
        )
    return gain


def _check_config(model, config: PidcConfig) -> None:
    """Validates names and options of ``config`` for ``model`` (clear errors at construction)."""
    for key, value, valid in (
        ("motion", config.motion, MOTIONS),
        ("law", config.law, LAWS),
        ("constraint", config.constraint, CONSTRAINTS),
        ("force_direction", config.force_direction, DIRECTIONS),
    ):
        if value not in valid:
            raise UnknownNameError(f"PIDC {key}", value, valid)
    if not config.contacts and not config.allow_empty:
        raise ContactError("PIDC: empty contact set (set allow_empty for flight phases)")
    for contact in config.contacts:
        model.frame(contact.frame)  # UnknownNameError listing the frames
        if len(contact.offset) != 3:
            raise ConfigError(f"contact {contact.frame!r}: offset must have 3 entries")
        if contact.kind not in KINDS:
            raise UnknownNameError("contact kind", contact.kind, KINDS)
        if contact.normal and (
            len(contact.normal) != 3 or not np.linalg.norm(contact.normal) > 1e-9
        ):
            raise ConfigError(f"contact {contact.frame!r}: normal must be a nonzero 3-vector")
        if not contact.normal and config.object_frame is None:
            raise ConfigError(
                f"contact {contact.frame!r}: a radial normal needs object_frame", key="normal"
            )
        if contact.kind == "normal" and config.constraint != "absolute":
            raise ConfigError("'normal' contacts need the absolute constraint", key="constraint")
    if config.object_frame is not None:
        model.frame(config.object_frame)
    if config.constraint == "rigid_grasp" and config.object_frame is None:
        raise ConfigError("the rigid_grasp constraint needs object_frame", key="object_frame")
    if config.motion == "object" and (config.task_frame or config.object_frame) is None:
        raise ConfigError("object motion needs task_frame or object_frame", key="task_frame")
    if config.motion == "task":
        if config.task_frame is None:
            raise ConfigError("task motion needs task_frame", key="task_frame")
        model.frame(config.task_frame)
    if not (np.isfinite(config.mu) and config.mu >= 0):
        raise ConfigError(f"mu must be ≥ 0, got {config.mu}", key="mu")
    if not (np.isfinite(config.delta) and config.delta >= 0):
        raise ConfigError(f"delta must be ≥ 0, got {config.delta}", key="delta")
    if not (np.isfinite(config.slip_threshold) and config.slip_threshold >= 0):
        raise ConfigError("slip_threshold must be ≥ 0", key="slip_threshold")
    if config.force_distribution not in FORCE_DISTRIBUTIONS:
        raise UnknownNameError("force distribution", config.force_distribution, FORCE_DISTRIBUTIONS)
    if config.force_distribution == "qp":
        if config.qp_solver not in QP_SOLVERS:
            raise UnknownNameError("QP solver", config.qp_solver, QP_SOLVERS)
        if config.qp_reference not in QP_REFERENCES:
            raise UnknownNameError("QP reference", config.qp_reference, QP_REFERENCES)
        if any(contact.kind != "point" for contact in config.contacts):
            raise ConfigError(
                "force_distribution 'qp' needs point contacts", key="force_distribution"
            )
        for key in ("qp_force_min", "qp_margin", "qp_weight"):
            value = getattr(config, key)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{key} must be finite and ≥ 0, got {value}", key=key)
        if not config.qp_facets >= 3:
            raise ConfigError(f"qp_facets must be ≥ 3, got {config.qp_facets}", key="qp_facets")


class _FrameView:
    """Frames of a RobotModel resolved in a scalar-converted copy of its plant."""

    def __init__(self, model, plant):
        self._model, self.plant = model, plant

    def frame(self, name: str):
        return self.plant.get_frame(self._model.frame(name).index())


def _rotation_of_quaternion(system_name: str, quat) -> np.ndarray:
    """R_ref (3 × 3) of the ``orientation_desired`` quaternion (w, x, y, z), normalized.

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


def _world_quaternion_joint_q(plant, body) -> int:
    """The q index of ``body``'s quaternion_floating joint (world → body frame), else −1."""
    joints = [
        plant.get_joint(j)
        for j in plant.GetJointIndices()
        if plant.get_joint(j).child_body().index() == body.index()
    ]
    if len(joints) != 1 or joints[0].type_name() != "quaternion_floating":
        return -1
    joint = joints[0]
    if (
        joint.frame_on_parent().index() != plant.world_frame().index()
        or joint.frame_on_child().index() != body.body_frame().index()
    ):
        return -1
    return joint.position_start()


def _free_body_velocity_start(frame) -> int | None:
    body = frame.body()
    if body.is_floating_base_body():
        return body.floating_velocities_start_in_v()
    return None


# -- numba kernels of the float fast tick (the dense math of one tick in compiled code) --------


@njit
def _point_rows_kernel(J_c, Jdot_c_v, X, offsets, index, p_WO, v, ov, grasp, centroid, f):
    """Point contacts: p_WC, the rigid-grasp rows (in place) and centroid forces (float).

    The active contacts are ``index`` (b) into the per-contact ``offsets`` p_FC (B × 3) and
    magnitudes f (B). p_WC = p_WF + R_WF p_FC from the frame poses X (b × 3 × 4; empty: not
    needed). Rigid grasp
    (J_c_rows = J_a − G_aᵀJ_O with the free body's selection J_O, as ``_constraint``): the rows
    of contact k get + S(r) on ω_O and − I on v_O, r = p_C − p_O, and J̇_c q̇ gains ṙ × ω_O
    written as ṙ S(ω_O), ṙ = v_C − v_O (the free body's J̇_O q̇ = 0). ``centroid``: F_c of
    :func:`primo.systems.controllers.pidc.contact.centroid_contact_forces` with magnitudes f (sec.
    5.4.1).

    Returns:
        (status, p_WC (b × 3), F_c (3b)); status 1: a contact coincides with the centroid,
        2: a magnitude is negative or not finite (the caller raises for the port).
    """
    b = index.size
    p_WC = np.zeros((b, 3))
    F_c = np.zeros(3 * b)
    if not np.isfinite(f).all():
        return 2, p_WC, F_c
    for k in range(b):
        if f[index[k]] < 0.0:
            return 2, p_WC, F_c
    for k in range(X.shape[0]):
        o = offsets[index[k]]
        for i in range(3):
            p_WC[k, i] = X[k, i, 3] + (X[k, i, 0] * o[0] + X[k, i, 1] * o[1] + X[k, i, 2] * o[2])
    if grasp:
        J_v = np.zeros(3 * b)  # contact point velocities v_C (before the object columns change)
        for row in range(3 * b):
            for j in range(v.size):
                J_v[row] += J_c[row, j] * v[j]
        w0, w1, w2 = v[ov], v[ov + 1], v[ov + 2]
        for k in range(b):
            row = 3 * k
            r0, r1, r2 = p_WC[k, 0] - p_WO[0], p_WC[k, 1] - p_WO[1], p_WC[k, 2] - p_WO[2]
            J_c[row, ov + 1] += -r2  # + S(r) J_Oω
            J_c[row, ov + 2] += r1
            J_c[row + 1, ov] += r2
            J_c[row + 1, ov + 2] += -r0
            J_c[row + 2, ov] += -r1
            J_c[row + 2, ov + 1] += r0
            for i in range(3):
                J_c[row + i, ov + 3 + i] -= 1.0  # − J_Ov
            d0 = J_v[row] - v[ov + 3]  # ṙ = v_C − v_O
            d1 = J_v[row + 1] - v[ov + 4]
            d2 = J_v[row + 2] - v[ov + 5]
            Jdot_c_v[row] += d1 * w2 - d2 * w1
            Jdot_c_v[row + 1] += -d0 * w2 + d2 * w0
            Jdot_c_v[row + 2] += d0 * w1 - d1 * w0
    if centroid:
        center = np.zeros(3)
        for k in range(b):
            center += p_WC[k]
        center = center / b
        for k in range(b):
            d = center - p_WC[k]
            length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            if length < 1e-9:
                return 1, p_WC, F_c
            F_c[3 * k : 3 * k + 3] = f[index[k]] * d / length
    return 0, p_WC, F_c


@njit
def _point_diagnostics_kernel(lam, normals, mu, J_c, v, indices, forces, margin, speed):
    """Per active point contact: predicted force, friction margin, constraint speed (float).

    The diagnostics of :meth:`_calc_diagnostics` for point contacts in one compiled loop:
    forces[i] = λ_k (world) [N]; the margin of
    :func:`primo.systems.controllers.pidc.contact.friction_cone_margins`,
    μ f_n − ‖f_t‖ with f_n = −n·F (n the unit outward normal); speed[i] = ‖(J_c q̇)_k‖ [m/s].
    ``lam`` may be empty (no prediction: forces and margins stay 0). Returns (violation:
    some contact outside its cone or not pushing, status: 1 for a zero/non-finite normal or a
    non-finite force, else 0).
    """
    violation = False
    nv = v.size
    for k in range(indices.size):
        i = indices[k]
        s = 0.0
        for r in range(3):
            rate = 0.0
            for j in range(nv):
                rate += J_c[3 * k + r, j] * v[j]
            s += rate * rate
        speed[i] = math.sqrt(s)
        if lam.size == 0:
            continue
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        length = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if not (length >= 1e-12 and math.isfinite(length)):
            return violation, 1
        n0, n1, n2 = n0 / length, n1 / length, n2 / length
        f0, f1, f2 = lam[3 * k], lam[3 * k + 1], lam[3 * k + 2]
        if not math.isfinite(f0 + f1 + f2):
            return violation, 1
        forces[i, 0], forces[i, 1], forces[i, 2] = f0, f1, f2
        normal, _, margin[i] = cone_margin(f0, f1, f2, n0, n1, n2, mu)
        if not (margin[i] >= 0.0 and normal > 0.0):
            violation = True
    return violation, 0


@njit
def _secondary_kernel(q, v, M, h, params, posture_q, vi, qi):
    """τ₀ = h + M a_post − δ q̇ (float; ``params`` = [δ, nullspace_bias, posture kp, kd]).

    The posture PD a_post = kp (q_post − q) − kd q̇ acts on the velocity indices vi (position
    indices qi), zero elsewhere.
    """
    delta, bias = params[0], params[1] != 0.0
    n = v.size
    tau_0 = np.zeros(n)
    for i in range(n):
        if delta:
            tau_0[i] = h[i] - delta * v[i] if bias else -delta * v[i]
        elif bias:
            tau_0[i] = h[i]
    for k in range(vi.size):  # + M a_post
        j = vi[k]
        a = params[2] * (posture_q[qi[k]] - q[qi[k]]) - params[3] * v[j]
        for i in range(n):
            tau_0[i] += M[i, j] * a
    return tau_0


@njit
def _pose_motion_kernel(
    p_ref, v_ref, a_ref, R_ref, X, q, v, M, h, sel, gains, pd, params, posture_q, vi, qi
):
    """(finite, ẍ_cmd, wrench, x̃, τ₀) of a free body's pose task (sec. 5.4.2, eq. 5.17; float).

    x̃ = [p_ref − p; log(R_ref Rᵀ)] (X = [R | p]), x̃̇ = [v_ref; 0] − [v; ω] (the selection
    ``sel`` of q̇), the feedback K x̃ + D x̃̇ (``gains`` = [K; D], 12) enters ẍ_cmd (``pd``) or
    is the impedance wrench (else empty); τ₀ of :func:`_secondary_kernel` (params, posture_q,
    vi, qi). ``finite`` is False when a reference is not finite (the caller then raises for
    the port).
    """
    finite = np.isfinite(p_ref).all() and np.isfinite(v_ref).all() and np.isfinite(a_ref).all()
    R_err = np.zeros((3, 3))  # R_ref Rᵀ
    for i in range(3):
        for j in range(3):
            for k in range(3):
                R_err[i, j] += R_ref[i, k] * X[j, k]
    error = np.empty(6)
    error[3:] = rotation_vector_kernel(R_err)
    a_cmd = np.zeros(6)
    feedback = np.empty(6)
    for i in range(6):
        error_dot = -v[sel[i]]
        if i < 3:
            error[i] = p_ref[i] - X[i, 3]
            error_dot += v_ref[i]
            a_cmd[i] = a_ref[i]
        feedback[i] = gains[i] * error[i] + gains[6 + i] * error_dot
    tau_0 = _secondary_kernel(q, v, M, h, params, posture_q, vi, qi)
    if pd:
        return finite, a_cmd + feedback, np.zeros(0), error, tau_0
    return finite, a_cmd, feedback, error, tau_0


def _make_impl(T, scheme: str):
    class Impl(LeafSystem_[T], TorqueControllerMixin):
        def _construct(self, model, config: PidcConfig, converter=None):
            LeafSystem_[T].__init__(self, converter)
            _check_config(model, config)
            if scheme == "sot" and config.force_distribution != "heuristic":
                raise ConfigError(
                    "the SoT baseline takes the heuristic contact forces (its λ = F_c)",
                    key="force_distribution",
                )
            self._model, self._config = model, config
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
            # Motion task.
            nv = self.nv
            if config.motion == "joint":
                if self.nq != nv:
                    raise ConfigError("joint motion needs nq = nv (no floating base)", key="motion")
                self._kp, self._kd = _gain("kp", config.kp, nv), _gain("kd", config.kd, nv)
                self.task_dim = nv
                sizes = {"position_desired": self.nq, "velocity_desired": nv}
                sizes["acceleration_desired"] = nv
            elif config.motion == "task":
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
                self._kp = np.r_[
                    self._position_task.kp,
                    self._orientation_task.kp if self._orientation_task else [],
                ]
                self._kd = np.r_[
                    self._position_task.kd,
                    self._orientation_task.kd if self._orientation_task else [],
                ]
                sizes = {"position_desired": k, "velocity_desired": k, "acceleration_desired": k}
                if config.task_orientation:
                    sizes["orientation_desired"] = 4
            else:
                name = config.task_frame or config.object_frame
                self._pose_frame = view.frame(name)
                self._kp, self._kd = _gain("kp", config.kp, 6), _gain("kd", config.kd, 6)
                self.task_dim = 6
                sizes = {"position_desired": 3, "velocity_desired": 3, "acceleration_desired": 3}
                sizes["orientation_desired"] = 4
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
            self._prepare_fast_path(model, config)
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

        # -- accessors ------------------------------------------------------------------------
        def config(self) -> PidcConfig:
            """The configuration."""
            return self._config

        def model(self):
            """The controller's RobotModel (float)."""
            return self._model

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

        def _free_body_jacobian(self, terms, frame):
            """(J [v; ω] rows, J̇q̇) of a frame; constant for a free body's own frame.

            A free body's velocities are [ω_WB; v_WB] in world (Drake's quaternion floating
            joint), so J is a selection and J̇q̇ = 0 (tested against Drake's Jacobian).
            """
            body = frame.body()
            if body.is_floating_base_body() and frame.index() == body.body_frame().index():
                key = frame.index()
                cached = self._selection.get(key)
                if cached is None:
                    start = body.floating_velocities_start_in_v()
                    J = np.zeros((6, self.nv))
                    J[0:3, start + 3 : start + 6] = np.eye(3)
                    J[3:6, start : start + 3] = np.eye(3)
                    cached = self._selection[key] = J
                v = terms.v()
                if is_float_array(v):
                    return cached, np.zeros(6)
                return cached, v[:6] * 0.0
            J = drake_to_thesis_rows(terms.jacobian_spatial(frame))
            return J, drake_to_thesis_rows(terms.jdot_v_spatial(frame))

        def _output_calc(self, entry, attribute: str):
            def calc(context, output):
                value = getattr(entry.Eval(context), attribute)
                output.SetFromVector(np.atleast_1d(np.asarray(value, dtype=float)))

            return calc

        def _object_terms(self, context, M, h, terms):
            """M, h with the object block from the ``object_model`` input (eqs. 5.13–5.14)."""
            port = self._object_model
            if port is None or not port.HasValue(context):
                return M, h
            model = self._object_model_value(context)
            R_WO = terms.pose(self._object_frame).rotation().matrix()
            w_WO = terms.v()[self._object_v : self._object_v + 3]
            M_o = object_inertia_matrix(model, R_WO)
            h_o = object_bias(model, R_WO, w_WO)
            return replace_object_terms(M, h, self._object_v, M_o, h_o)

        def _active_mask(self, context) -> np.ndarray:
            if self.num_contacts == 0:
                return np.zeros(0, dtype=bool)
            if not self._active.HasValue(context):
                return self._all_active  # shared, never modified
            return values_of(self._eval(self._active, context)) > 0.5

        def _constraint(self, terms, active):
            """J_c, J̇_c q̇, per-contact row slices, positions and world normals (active only)."""
            v = terms.v()
            grasp = self._config.constraint == "rigid_grasp"
            if self._object_frame is not None:
                p_WO = terms.position(self._object_frame)
                if grasp:
                    J_O, a_O = self._free_body_jacobian(terms, self._object_frame)
                    J_Ov, J_Ow = J_O[:3], J_O[3:]
                    v_O, w_O = J_Ov @ v, J_Ow @ v
            rows, biases, slices, p_WC, normals, kinds = [], [], [], [], [], []
            start = 0
            for i in np.flatnonzero(active):
                frame, kind, offset = self._contact_frames[i], self._kinds[i], self._offsets[i]
                p = terms.position(frame, offset)
                if kind == "full":
                    J = drake_to_thesis_rows(terms.jacobian_spatial(frame, offset))
                    a = drake_to_thesis_rows(terms.jdot_v_spatial(frame, offset))
                else:
                    J = terms.jacobian_translational(frame, offset)
                    a = terms.jdot_v_translational(frame, offset)
                if grasp:
                    # Contact velocity relative to the object (J_c_rows = J_a − G_aᵀJ_O):
                    # v_C − (v_O + ω_O × r), r = p_C − p_O; d/dt adds −(ω × ṙ) terms.
                    r = p - p_WO
                    S = skew(r)
                    r_dot = J[:3] @ v - v_O
                    Jt = J[:3] - (J_Ov - S @ J_Ow)
                    at = a[:3] - (a_O[:3] - S @ a_O[3:]) + skew(r_dot) @ w_O
                    if kind == "full":
                        Jt = np.concatenate([Jt, J[3:] - J_Ow])
                        at = np.concatenate([at, a[3:] - a_O[3:]])
                    J, a = Jt, at
                n = self._normals[i]
                if n is None:
                    radial = values_of(p - p_WO) * np.array([1.0, 1.0, 0.0])
                    n = radial / max(np.linalg.norm(radial), 1e-12)
                if kind == "normal":
                    J, a = n @ J, np.atleast_1d(n @ a)
                    J = J.reshape(1, -1)
                rows.append(J)
                biases.append(a)
                slices.append(slice(start, start + J.shape[0]))
                start += J.shape[0]
                p_WC.append(values_of(p))
                normals.append(n)
                kinds.append(kind)
            if rows:
                J_c = np.concatenate(rows, axis=0)
                Jdot_c_v = np.concatenate(biases)
            else:
                J_c = (
                    np.zeros((0, self.nv))
                    if is_float_array(v)
                    else uniform_scalars(np.zeros((0, self.nv)))
                )
                Jdot_c_v = np.zeros(0)
            return J_c, Jdot_c_v, slices, np.array(p_WC).reshape(-1, 3), normals, kinds

        def _desired_forces(self, context, active, p_WC, normals, kinds):
            """Stacked F_c (rows of J_c) and the desired force per active contact (world)."""
            if not active.any():
                return np.zeros(0), np.zeros((0, 3))
            f = values_of(self._eval(self._force_desired, context))[active]
            if np.any(f < 0):
                raise ContactError(
                    f"system {self.get_name()!r}, port 'contact_force_desired': magnitudes "
                    f"must be ≥ 0 [N], got {f.tolist()}"
                )
            if self._config.force_direction == "centroid":
                forces = centroid_contact_forces(p_WC, f)
            else:
                forces = pushing_contact_forces(np.array(normals), f)
            stacked = []
            for F, n, kind in zip(forces, normals, kinds):
                if kind == "point":
                    stacked.append(F)
                elif kind == "full":
                    stacked.append(np.r_[F, 0.0, 0.0, 0.0])
                else:
                    stacked.append([n @ F])
            return np.concatenate(stacked), forces

        def _motion_task(self, context, terms):
            """(J, J̇q̇, ẍ_cmd, impedance wrench K x̃ + D x̃̇ or None, x̃) of the task/object."""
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
                        self._orientation_task.Evaluate(
                            terms, refs["orientation_desired"], zero, zero
                        )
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
                R_ref = _rotation_of_quaternion(self.get_name(), quat)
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

        def _secondary(self, terms, M, h):
            """τ_0 = h + M a_post − δ q̇ (module docstring)."""
            config = self._config
            q, v = terms.q(), terms.v()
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

        # -- the tick --------------------------------------------------------------------------
        def CalcGeneralizedForces(self, context, terms):
            """τ of eq. 5.7 (PIDC) or eq. 2.41 (SoT) for the tick (see the module docstring)."""
            return self._result.Eval(context).tau

        def _calc_torque(self, context, output):
            """Output ``torque`` u = Bᵀτ from the cached tick (never NaN)."""
            self._set_finite_torque(output, self._result.Eval(context).u)

        def _calc_tick(self, context, abstract_value):
            tick = self._fast_tick(context) if self._fast else None
            if tick is None:
                tick = self._generic_tick(context)
            abstract_value.set_value(tick)

        def _generic_tick(self, context):
            """The scalar-generic tick (AutoDiffXd, SoT, rank-deficient J_c, rank(B) < n_u)."""
            x = self._eval(self._state, context)
            terms = self._terms
            terms.set_state(x)
            v = terms.v()
            M, h = terms.mass_matrix(), terms.h()
            M, h = self._object_terms(context, M, h, terms)
            active = self._active_mask(context)
            if not active.any() and not self._config.allow_empty:
                raise ContactError(
                    f"system {self.get_name()!r}, port 'contact_active': no active contact "
                    "(empty contact set; allow_empty is off)"
                )
            J_c, Jdot_c_v, slices, p_WC, normals, kinds = self._constraint(terms, active)
            F_c, _ = self._desired_forces(context, active, p_WC, normals, kinds)
            if scheme == "pidc":
                tau, lam, error = self._pidc(context, terms, M, h, v, J_c, Jdot_c_v, F_c, normals)
            else:
                tau, lam, error = self._sot(context, terms, M, h, v, J_c, Jdot_c_v, F_c)
            return _Tick(
                tau=tau,
                u=np.asarray(tau)[self._actuated_v],
                lam=lam,
                task_error=values_of(error),
                J_c=J_c,
                v=v,
                active=active,
                slices=slices,
                kinds=kinds,
                normals=np.array(normals, dtype=float).reshape(-1, 3),
                p_WC=p_WC,
                p_WO=None,
            )

        # -- the float fast path -----------------------------------------------------------------
        def _prepare_fast_path(self, model, config):
            """Index arrays, body offsets and constant normals for :meth:`_fast_tick`."""
            B = self.num_contacts
            nv = self.nv
            plant = self._plant
            # (The QP force distribution runs on the generic tick.)
            self._fast = (
                T is float
                and scheme == "pidc"
                and HAVE_NUMBA
                and config.force_distribution == "heuristic"
            )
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
            self._wv = plant.world_frame()
            # h = C v − τ_g in one inverse-dynamics call (v̇ = 0, the force elements' forces):
            # exact when gravity is the only force element and no joint has damping (the
            # force-element sum includes joint damping; CalcBiasTerm does not).
            self._h_forces = None
            if (
                self._fast
                and plant.num_force_elements() == 1
                and not any(
                    np.any(plant.get_joint(j).default_damping_vector())
                    for j in plant.GetJointIndices()
                )
            ):
                self._h_forces = MultibodyForces(plant)
                self._zero_vdot = np.zeros(nv)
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
            self._posture_vi = posture[:, 0].astype(np.int64) if posture_on else _NO_INDEX
            self._posture_qi = posture[:, 1].astype(np.int64) if posture_on else _NO_INDEX
            self._secondary_args = (
                np.array(
                    [
                        config.delta,
                        float(config.nullspace_bias),
                        config.posture_kp,
                        config.posture_kd,
                    ]
                ),
                np.asarray(self._posture_q, dtype=float),
                self._posture_vi,
                self._posture_qi,
            )
            self._gains = np.r_[self._kp, self._kd]
            self._reference_list = list(self._references.values())
            self._offsets_array = np.array(self._offsets, dtype=float).reshape(B, 3)
            self._frames_offsets = list(zip(self._contact_frames, self._offsets))
            self._all_index = np.arange(B, dtype=np.int64)
            self._no_task = (np.zeros((0, nv)), np.zeros(0))
            self._no_positions = np.zeros((0, 3, 4))
            self._origin = np.zeros(3)
            self._prepare_forest(config)

        def _prepare_forest(self, config):
            """The kinematic forest of the fast tick (or None: Drake's calls).

            :class:`primo.systems.dynamics.kinematic_forest.KinematicForest` gives M, h, the contact
            points'
            Jacobians, biases and poses in one numba call. Used when the plant is a forest the
            kernel models (revolute/prismatic trees, a floating base) plus at most the free
            object (its M, h block then comes from the ``object_model`` input, eqs. 5.13–5.14),
            the contacts are points and the motion is joint space or the pose of a free body
            (the object, a floating base; its pose from its quaternion q); the tick equals the
            Drake-call tick (tested).
            """
            self._forest = None
            plant = self._plant
            if not (self._fast and self._all_points and self.num_contacts):
                return
            if not (config.motion == "joint" or self._pose_sel is not None):
                return
            try:
                forest = KinematicForest.from_plant(plant)
            except UnsupportedForestError:
                return
            free = list(forest.free_velocity_starts)
            self._forest_object_q = self._forest_pose_q = -1
            if free:
                body = self._object_body
                if body is None or free != [self._object_v] or not self._object_uncoupled:
                    return
                self._forest_object_q = _world_quaternion_joint_q(plant, body)
                if self._forest_object_q < 0:
                    return
            if self._pose_sel is not None and not self._pose_is_object:
                self._forest_pose_q = _world_quaternion_joint_q(plant, self._pose_body)
                if self._forest_pose_q < 0:
                    return
            # Floating bases whose quaternion no pose computation checks (a zero one: NaN M, h).
            self._forest_unchecked_q = [
                start for start in forest.floating_position_starts if start != self._forest_pose_q
            ]
            frames = [frame for frame, _ in self._frames_offsets]
            offsets = [offset for _, offset in self._frames_offsets]
            self._forest_points = forest.points(frames, offsets)
            self._zero_offsets = np.zeros_like(self._offsets_array)
            self._forest = forest

        def _forest_pose(self, q, q_start, what):
            """[R | p] (3 × 4) of a quaternion free body from q (ContactError if zero)."""
            X = np.empty((3, 4))
            if free_body_pose_kernel(q, q_start, X):
                raise ContactError(
                    f"system {self.get_name()!r}, port 'state': the {what}'s quaternion "
                    f"{q[q_start : q_start + 4].tolist()} is zero or not finite"
                )
            return X

        def _forest_terms(self, q, v):
            """(M, h, X_WO, X_pose, (J, J̇v, X_WP) of all contacts) from the forest (float).

            X_WO: the object's pose (None: no object); X_pose: the pose task's body's when it is
            not the object (None: none or the object).
            """
            nv, B = self.nv, self.num_contacts
            M, h = np.zeros((nv, nv)), np.zeros(nv)
            J, Jdot_v, X_WP = np.empty((3 * B, nv)), np.empty(3 * B), np.empty((B, 3, 4))
            points = self._forest_points
            forest_dynamics_kernel(
                *self._forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF,
                M, h, J, Jdot_v, X_WP,
            )  # fmt: skip
            X_WO = X_pose = None
            for start in self._forest_unchecked_q:
                self._forest_pose(q, start, "floating base")
            if self._forest_object_q >= 0:
                X_WO = self._forest_pose(q, self._forest_object_q, "object")
            if self._forest_pose_q >= 0:
                X_pose = self._forest_pose(q, self._forest_pose_q, "pose body")
            return M, h, X_WO, X_pose, (J, Jdot_v, X_WP)

        def _fast_tick(self, context):
            """The float tick of eq. 5.7 in the rotated coordinates of FullRankConstraintBasis.

            Drake's terms, the constraint rows and the motion command are gathered here; the
            dense math runs in :func:`primo.systems.controllers.pidc.contact.rotated_pidc_kernel`.
            Returns ``None``
            (the generic tick then runs) when J_c has dependent rows or the passive coordinates
            are not resolved exactly (rank(B) < n_u); both paths give the same τ (tested).
            """
            config = self._config
            x = self._eval(self._state, context)
            nq = self.nq
            q, v = x[:nq], x[nq:]
            rows = X_pose = None  # the contacts' (J, J̇v, X_WP) when the forest computed them
            if self._forest is not None and (
                self._forest_object_q < 0 or self._object_model.HasValue(context)
            ):
                M, h, X_WO, X_pose, rows = self._forest_terms(q, v)
            else:
                plant, pc = self._plant, self._plant_context
                plant.SetPositionsAndVelocities(pc, x)
                M = plant.CalcMassMatrix(pc)
                forces = self._h_forces
                if forces is not None:  # h = C v − τ_g (M v̇ + C v = τ_g + τ with v̇ = 0)
                    plant.CalcForceElementsContribution(pc, forces)
                    h = plant.CalcInverseDynamics(pc, self._zero_vdot, forces)
                else:
                    h = plant.CalcBiasTerm(pc) - plant.CalcGravityGeneralizedForces(pc)
                # [R_WO | p_WO] of the object (or None), shared by the object terms, the grasp
                # rows and the object pose task.
                X_WO = None
                if self._object_body is not None:
                    X_WO = plant.EvalBodyPoseInWorld(pc, self._object_body).GetAsMatrix34()
            if self._object_model is not None and self._object_model.HasValue(context):
                if not self._object_uncoupled:
                    return None
                model = self._object_model_fast(context)
                ov = self._object_v
                # replace_free_body_terms (eqs. 5.13–5.14), its kernel called directly
                free_body_terms_kernel(
                    M, h, ov, model.mass, model.inertia_O, X_WO[:, :3], v[ov : ov + 3], GRAVITY_W
                )
            active = self._active_mask(context)
            all_active = active is self._all_active or bool(active.all())
            if not all_active and not active.any():
                if not config.allow_empty:
                    raise ContactError(
                        f"system {self.get_name()!r}, port 'contact_active': no active contact "
                        "(empty contact set; allow_empty is off)"
                    )
                return None
            p_WO = None
            if self._all_points:
                J_c, Jdot_c_v, F_c, p_WC, p_WO, normals = self._point_constraint(
                    context, active, all_active, v, X_WO, rows
                )
                slices = self._point_slices[: J_c.shape[0] // 3]
                kinds = self._point_kinds[: len(slices)]
            else:
                J_c, Jdot_c_v, slices, p_WC, normals, kinds = self._constraint(self._terms, active)
                F_c, _ = self._desired_forces(context, active, p_WC, normals, kinds)
                normals = np.array(normals, dtype=float).reshape(-1, 3)
            J, rhs = self._no_task
            wrench, tau_u_joint, tau_0 = rhs, h, h
            joint = config.motion == "joint"
            if joint:
                refs = self._eval_all(self._reference_list, context)
                error = refs[0] - q
                a = refs[2] + self._kp * error + self._kd * (refs[1] - v)
                tau_u_joint = M @ a + h
            elif self._pose_sel is not None:
                J = self._pose_J
                rhs, wrench, error, tau_0 = self._fast_pose_motion(
                    context, q, v, M, h, X_WO, X_pose
                )
            else:
                J, Jdot_v, rhs, wrench, error = self._motion_task(context, self._terms)
                wrench = self._no_task[1] if wrench is None else wrench
                error = values_of(error)
                rhs = rhs - Jdot_v  # ẍ_cmd − J̇q̇
                tau_0 = _secondary_kernel(q, v, M, h, *self._secondary_args)
            status, tau, lam = rotated_pidc_kernel(
                M,
                h,
                J_c,
                Jdot_c_v,
                F_c,
                joint,
                tau_u_joint,
                J,
                rhs,
                wrench,
                wrench.size > 0,
                tau_0,
                self._passive,
            )
            if status:
                if status in (FUSED_DEPENDENT, FUSED_COUPLING):
                    return None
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
            return _Tick(
                tau=tau,
                u=tau[self._actuated_v],
                lam=lam,
                task_error=error,
                J_c=J_c,
                v=v,
                active=active,
                slices=slices,
                kinds=kinds,
                normals=normals,
                p_WC=p_WC,
                p_WO=p_WO,
            )

        def _eval_all(self, ports, context) -> list:
            """Float values of several vector inputs, one finiteness check (then per port)."""
            values = [port.Eval(context) for port in ports]
            if not math.isfinite(sum(value.sum() for value in values)):
                values = [self._eval(port, context) for port in ports]  # raises for the port
            return values

        def _object_model_value(self, context) -> ObjectModel:
            """The validated ObjectModel of the ``object_model`` input (cached on its value)."""
            value = self._eval(self._object_model, context)
            if value.dtype == object:
                value = values_of(value)
            key = value.tobytes()
            if self._object_cache is None or self._object_cache[0] != key:
                try:
                    model = object_model_from_vector(value)
                except ObjectModelError as error:
                    raise ObjectModelError(
                        f"system {self.get_name()!r}, port 'object_model': {error}"
                    ) from None
                self._object_cache = (key, model)
            return self._object_cache[1]

        def _object_model_fast(self, context) -> ObjectModel:
            """:meth:`_object_model_value` without a copy when the value is the cached one."""
            key = self._object_model.EvalBasicVector(context).value().tobytes()
            if self._object_cache is not None and self._object_cache[0] == key:
                return self._object_cache[1]  # validated (finite) when it was cached
            return self._object_model_value(context)

        def _point_constraint(self, context, active, all_active, v, X_WO, rows=None):
            """(J_c, J̇_c q̇, F_c, p_WC, p_WO, normals) of point contacts (float, active only).

            Per contact one spatial Jacobian and one spatial bias acceleration of the contact
            point (Drake), or all contacts' ``rows`` (J, J̇v, X_WP) of the kinematic forest;
            the grasp rows (J_c_rows = J_a − G_aᵀJ_O with the free body's
            selection J_O, as :meth:`_constraint`, tested equal), the contact points and the
            centroid forces in :func:`_point_rows_kernel`. p_WC is None when neither the
            constraint nor the forces need it; normals None unless the force heuristic needs
            them (the diagnostics compute them lazily).
            """
            plant, pc, W = self._plant, self._plant_context, self._wv
            if all_active:
                index, contacts = self._all_index, self._frames_offsets
            else:
                index = np.flatnonzero(active)
                contacts = [self._frames_offsets[i] for i in index]
            need_positions = self._need_positions
            poses, offsets = self._no_positions, self._offsets_array
            if rows is not None:  # the forest's: poses at the contact points (zero offsets)
                J_c, Jdot_c_v, poses = rows
                offsets = self._zero_offsets
                if not all_active:
                    take = (3 * index[:, None] + np.arange(3)).reshape(-1)
                    J_c, Jdot_c_v, poses = J_c[take], Jdot_c_v[take], poses[index]
            else:
                J_c = np.concatenate(
                    [
                        plant.CalcJacobianSpatialVelocity(pc, _KV, F, o, W, W)[3:]
                        for F, o in contacts
                    ]
                )
                Jdot_c_v = np.concatenate(
                    [
                        plant.CalcBiasSpatialAcceleration(pc, _KV, F, o, W, W).translational()
                        for F, o in contacts
                    ]
                )
                if need_positions:  # (b, 3, 4) = [R_WF | p_WF]
                    poses = np.array([F.CalcPoseInWorld(pc).GetAsMatrix34() for F, _ in contacts])
            f = self._force_desired.EvalBasicVector(context).value()  # checked by the kernel
            config = self._config
            grasp = config.constraint == "rigid_grasp"
            centroid = config.force_direction == "centroid"
            p_WO = X_WO[:, 3] if X_WO is not None else None
            status, p_WC, F_c = _point_rows_kernel(
                J_c,
                Jdot_c_v,
                poses,
                offsets,
                index,
                p_WO if p_WO is not None else self._origin,
                v,
                self._object_v if grasp else 0,
                grasp,
                centroid,
                f,
            )
            if status == 2:
                f = self._eval(self._force_desired, context)  # NonFiniteInputError if not finite
                raise ContactError(
                    f"system {self.get_name()!r}, port 'contact_force_desired': magnitudes "
                    f"must be ≥ 0 [N], got {(f if all_active else f[active]).tolist()}"
                )
            if status:
                raise ContactError("centroid_contact_forces: a contact coincides with the centroid")
            if not need_positions:
                p_WC = None  # not needed by the torque (absolute constraint, given normals)
            normals = None
            if not centroid:
                normals = self._active_normals(active, all_active, p_WC, p_WO)
                if self._unit_normals is not None:  # given unit normals, f checked above
                    F_c = (-(f if all_active else f[active])[:, None] * normals).reshape(-1)
                else:
                    F_c = pushing_contact_forces(normals, f if all_active else f[active])
                    F_c = F_c.reshape(-1)
            return J_c, Jdot_c_v, F_c, p_WC, p_WO, normals

        def _active_normals(self, active, all_active, p_WC, p_WO):
            """Unit normals (b × 3) of the active contacts (radial ones from the positions)."""
            if self._unit_normals is not None:
                return self._unit_normals if all_active else self._unit_normals[active]
            radial = (p_WC - p_WO) * _HORIZONTAL  # horizontal, object frame → contact
            length = np.sqrt((radial * radial).sum(axis=1))
            radial = radial / np.maximum(length, 1e-12)[:, None]
            mask = self._radial_mask if all_active else self._radial_mask[active]
            if mask.all():
                return radial
            given = self._given_normals if all_active else self._given_normals[active]
            return np.where(mask[:, None], radial, given)

        def _fast_pose_motion(self, context, q, v, M, h, X_WO, X_pose=None):
            """(ẍ_cmd, wrench (empty: none), x̃, τ₀) of the free-body pose task (float).

            X_WO: the object's pose; X_pose: the pose body's (the forest's), else Drake's.
            """
            ports = self._reference_list
            p_ref, v_ref, a_ref, quat = (port.EvalBasicVector(context).value() for port in ports)
            if self._pose_is_object:
                X = X_WO
            elif X_pose is not None:
                X = X_pose
            else:
                X = self._plant.EvalBodyPoseInWorld(self._plant_context, self._pose_body)
                X = X.GetAsMatrix34()
            finite, a_cmd, wrench, error, tau_0 = _pose_motion_kernel(
                p_ref, v_ref, a_ref, self._rotation_reference(quat, context), X, q, v, M, h,
                self._pose_sel, self._gains, self._config.law == "pd", *self._secondary_args,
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
                R_ref = _rotation_of_quaternion(self.get_name(), quat)
                self._reference_rotation = (key, R_ref)
            return self._reference_rotation[1]

        def _motion(self, context, terms, M, h, W, qdd_0):
            """τ_u for the motion mode, given q̈ = W τ_u + q̈_0 (W = M_c⁻¹N_c or N̄M⁻¹)."""
            if self._config.motion == "joint":
                refs = {k: self._eval(p, context) for k, p in self._references.items()}
                error = refs["position_desired"] - terms.q()
                a = (
                    refs["acceleration_desired"]
                    + self._kp * error
                    + self._kd * (refs["velocity_desired"] - terms.v())
                )
                return M @ a + h, error
            J, Jdot_v, a_cmd, wrench, error = self._motion_task(context, terms)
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
            F = linalg.cho_solve(L, a_cmd - J @ qdd_0 - Jdot_v)
            if wrench is not None:
                F = F + wrench
            tau_0 = self._secondary(terms, M, h)
            tau_u = J.T @ F + tau_0 - J.T @ linalg.cho_solve(L, JW @ tau_0)
            return tau_u, error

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

        def _pidc(self, context, terms, M, h, v, J_c, Jdot_c_v, F_c, normals=None):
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
            tau_u, error = self._motion(context, terms, M, h, W, qdd_0)
            qdd = Mc_inv(nullspace.apply(tau_u - h) + Ndot_v)  # eq. 2.47
            epsilon = M @ qdd  # eq. 2.48
            if self._config.force_distribution == "qp" and J_c.shape[0]:
                F_c = self._distribute_forces(J_c, tau_u, h + epsilon, normals, F_c)
            tau_c = (J_c.T @ F_c if J_c.shape[0] else h * 0.0) + h + epsilon
            if fast is not None:
                tau = pidc_torque(J_c, self._actuated, tau_u, tau_c)
            else:
                tau = PidcProjection(nullspace, self._actuated).torque(tau_u, tau_c)
            lam = None
            if nullspace.rank == J_c.shape[0] and nullspace.rank:
                # Exact when N_cτ = N_cτ_u (then the motion, hence M q̈ = ε, is unchanged).
                lam = nullspace.basis.pinv_apply(tau - h - epsilon)
            return tau, lam, error

        def _sot(self, context, terms, M, h, v, J_c, Jdot_c_v, F_c):
            M_inv = linalg.inv_spd(M)
            if J_c.shape[0]:
                MiJt = M_inv @ J_c.T
                Lambda_c = linalg.inv_spd(J_c @ MiJt)
                W = M_inv - MiJt @ Lambda_c @ MiJt.T  # N̄M⁻¹ = M⁻¹N̄ᵀ
                qdd_0 = -W @ h - MiJt @ (Lambda_c @ Jdot_c_v)
            else:
                W, qdd_0 = M_inv, -M_inv @ h
            tau_u, error = self._motion(context, terms, M, h, W, qdd_0)
            if not J_c.shape[0]:
                return tau_u, None, error
            tau_c = J_c.T @ (F_c + Lambda_c @ (J_c @ (M_inv @ h) - Jdot_c_v))  # eq. 2.40 + bias
            tau = tau_c + tau_u - J_c.T @ (Lambda_c @ (MiJt.T @ tau_u))  # eq. 2.41, N̄ᵀτ_u
            return tau, F_c, error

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
                outside, status = _point_diagnostics_kernel(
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


def AddPidcController(builder, model, config: PidcConfig, *, scheme: str = "pidc"):
    """Adds a PIDC (``scheme="pidc"``) or SoT (``"sot"``) controller for ``model``."""
    if scheme == "pidc":
        return builder.AddSystem(ProjectedInverseDynamicsController(model, config))
    if scheme == "sot":
        return builder.AddSystem(StackOfTasksContactController(model, config))
    raise UnknownNameError("controller scheme", scheme, ["pidc", "sot"])


def contacts_from(frames: Sequence[str], kind: str = "point", normal=()) -> tuple[Contact, ...]:
    """Contacts of one kind (and normal) at the given frames."""
    return tuple(Contact(frame, kind, tuple(normal)) for frame in frames)


__all__ = [
    "AddPidcController",
    "Contact",
    "OBJECT_MODEL_SIZE",
    "PidcConfig",
    "PidcResult",
    "ProjectedInverseDynamicsController",
    "ProjectedInverseDynamicsController_",
    "StackOfTasksContactController",
    "StackOfTasksContactController_",
    "contacts_from",
    "object_model_from_vector",
    "object_model_vector",
]
