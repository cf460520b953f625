"""Configuration of the PIDC controller and its SoT baseline: contacts, options, results.

Thesis eqs. 2.41 (SoT), 2.49, 2.51, 5.7, 5.16–5.17 (PIDC); the controller itself is
:mod:`primo.systems.controllers.pidc.controller`. :func:`check_config` validates a
:class:`PidcConfig` against a RobotModel at construction (clear errors, never in the tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.controllers.pidc.contact_qp import SOLVERS as QP_SOLVERS
from primo.systems.controllers.pidc.object_dynamics import ObjectModel
from primo.systems.core.errors import ConfigError, UnknownNameError

MOTIONS = ("joint", "task", "object")
LAWS = ("pd", "impedance")
CONSTRAINTS = ("absolute", "rigid_grasp")
KINDS = ("point", "full", "normal")
DIRECTIONS = ("centroid", "normal")
OBJECT_MODEL_SIZE = 7  # [m, ixx, iyy, izz, ixy, ixz, iyz] [kg, kg·m²]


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
    """Configuration of the PIDC controller and the SoT baseline.

    See :mod:`primo.systems.controllers.pidc.controller` (its module docstring) for the laws.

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
class PidcTick:
    """What one tick computes for the torque, and what its lazy diagnostics need.

    Attributes:
        tau: generalized forces τ (nv); u: the actuated part Bᵀτ (nu).
        lam: predicted constraint force (J_cᵀ)⁺(τ − h − M q̈) (rows of J_c) or None.
        task_error: the motion task error x̃ (float values).
        J_c, v: the active constraint Jacobian and the velocities (constraint velocity).
        active: mask of the active contacts; slices/kinds: per active contact, its J_c rows
            and kind; normals: active unit normals (b × 3) or None (computed lazily from
            p_WC, p_WO); p_WC: active contact points (b × 3) [m]; p_WO: object CoM or None.
        projection: how eq. 5.7 / 2.41 was evaluated: ``"fused_kernel"`` (the whole tick in
            :func:`~primo.systems.controllers.pidc.fused_tick.fused_pidc_tick_kernel`, which
            calls the rotated kernel), ``"rotated_kernel"`` (the compiled
            float kernel), ``"nullspace"`` (ContactNullspace, any scalar) or ``"sot"``.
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
    projection: str = ""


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


def gain_vector(name: str, value, n: int) -> np.ndarray:
    """A gain as an n-vector (a scalar broadcast); ConfigError unless finite of size 1 or n."""
    gain = np.asarray(value, dtype=float).reshape(-1)
    if gain.size == 1:
        gain = np.full(n, gain[0])
    if gain.shape != (n,) or not np.all(np.isfinite(gain)):
        raise ConfigError(
            f"gain {name!r} must be a finite scalar or {n}-vector, got {value}", key=name
        )
    return gain


def check_config(model, config: PidcConfig) -> None:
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


def contacts_from(frames: Sequence[str], kind: str = "point", normal=()) -> tuple[Contact, ...]:
    """Contacts of one kind (and normal) at the given frames."""
    return tuple(Contact(frame, kind, tuple(normal)) for frame in frames)
