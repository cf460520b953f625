"""Objective controllers of the soft-priority mixture (thesis sec. 3.2, the controllers of [26]).

Each objective is a small kernel object that computes one torque vector τ_i ∈ R^nv from the
controller's own model (:class:`ObjectiveTerms`, a per-tick view of
:class:`primo.systems.dynamics.model_terms.ModelTerms` that evaluates shared model quantities once)
and, for
the end-effector objectives, the task reference. The mixer
(:mod:`primo.systems.controllers.soft.mixer`)
combines them as τ = Σ λ_i τ_i (eq. 2.30).

The thesis takes the objectives from its reference [26] and defines only JVL (eq. 3.3)
explicitly; the stored public corpora searched for [26] did not contain its text. Where the
thesis is silent we use the following definitions (all with the controller's MultibodyPlant;
g(q) = −τ_g(q) is the gravity compensation torque, ``h`` and τ_g as in
:mod:`primo.systems.dynamics.model_terms`):

====== ======================================================================================
name   τ_i (per unit priority)
====== ======================================================================================
GC     g(q) = −τ_g(q): joint-space gravity compensation (weight fixed to 1 by the mixer).
ME     −k_ME ∂(½‖g(q)‖²)/∂q = −k_ME (∂g/∂q)ᵀ g: minimum effort, descent on the squared
       gravity torque (``me_gain`` k_ME, default 1 /(N·m)).
       ∂g/∂q is the Hessian of the gravitational potential V (g = ∂V/∂q), computed in closed
       form for revolute chains (:func:`gravity_torque_jacobian`), so it is exact for every
       scalar type (AutoDiffXd gives the exact second derivatives that ``Linearize`` needs).
JM     −k_JM M(q) q̇: joint momentum damping at the rate ``jm_gain`` k_JM (default 1 /s).
LM     −A_Lᵀ (A_L q̇): damping of the linear momentum l = A_L q̇ = m ċ (A_L = m J_com).
AM     −A_Kᵀ (A_K q̇): damping of the angular momentum about the CoM k = A_K q̇, with A_K the
       angular rows of the centroidal momentum matrix (:func:`centroidal_momentum_matrix`).
JALP   joint angle limit repulsion, eq. 3.3 applied to the angles: for q_i < θ⁻_i,
       τ_i = ((q_i − θ⁻_i)/(q⁻_i − θ⁻_i))², for q_i > θ⁺_i, τ_i = −((q_i − θ⁺_i)/(q⁺_i − θ⁺_i))²,
       else 0; thresholds θ∓ = q∓ ± ``joint_limit_margin``.
JALD   −a_i(q) q̇_i with the activation a_i = ((q_i − θ_i)/(q_lim,i − θ_i))² of JALP: damping
       that fades in inside the limit zone.
JVLP   joint velocity limit repulsion, eq. 3.3 (and its mirror for the upper limit) with
       thresholds θ̇∓ = ``velocity_threshold_ratio`` · q̇∓.
JVLD   −a_i(q̇) q̇_i with the activation a_i of JVLP (damping inside the velocity band).
EEP    Jᵀ K x̃: the stiffness term of the impedance law eq. 2.16 (``ee_mode="impedance"``) or
       Jᵀ Λ K x̃, the position term of the operational-space law eq. 2.13
       (``ee_mode="operational_space"``), x̃ = x_des − x of the task point. With
       ``ee_saturation`` d > 0, x̃ is scaled by min(1, d/‖x̃‖) (an attractor whose pull is
       bounded by K d far from the target, so a distant target does not command accelerations
       beyond the joint velocity limits; our choice, the thesis does not give [26]'s law). With
       ``ee_feedforward`` it also carries Jᵀ Λ (ẍ_des − J̇ q̇) (the reference-acceleration part of
       eqs. 2.13/2.16 without h, which GC provides for gravity).
EED    Jᵀ D x̃̇ (impedance) or Jᵀ Λ D x̃̇ (operational space), x̃̇ = ẋ_des − ẋ.
====== ======================================================================================

Thesis Table 3.1 names the planar3 end-effector priorities KEP/KED (here EEP/EED) and its single
velocity-limit priority JVL (here JVLP, eq. 3.3 itself). Units: each τ_i is in N·m per unit
priority with the unit gains above (JAL/JVL P parts are 1 N·m at the limit; EE K, D default to
1 N/m, 1 N·s/m); the learned priorities carry the scale.

Model quantities come from the plant only (masses, CoMs, joint axes, Jacobians, M); every kernel
works for float and AutoDiffXd arrays (decisions on values only, via
:func:`primo.systems.core.scalar.values_of`).
"""

# No `from __future__ import annotations`: ObjectiveParameters is embedded in scenario schemas
# that yaml_load_typed reads, which needs real annotations.

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.tree import BodyIndex, FrameIndex, JacobianWrtVariable

from primo.systems.controllers.tasks import (
    CartesianPositionTask,
    TaskState,
    task_inertia,
    task_torque,
)
from primo.systems.core.errors import ConfigError, ModelError, UnknownNameError
from primo.systems.core.scalar import values_of, zeros_like_scalar
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg

GRAVITY_COMPENSATION = "GC"
LEARNED_OBJECTIVES = ("ME", "JM", "LM", "AM", "JALP", "JALD", "JVLP", "JVLD", "EEP", "EED")
"""The objective names a priority vector can weight (GC is always present with weight 1)."""

_EE_MODES = ("impedance", "operational_space")


@dataclass
class ObjectiveParameters:
    """Parameters of the objectives (one set shared by all objectives of a controller)."""

    joint_limit_margin: float = 0.3  # JAL zone width θ⁻ − q⁻ = q⁺ − θ⁺ [rad]
    velocity_threshold_ratio: float = 0.7  # JVL thresholds θ̇∓ = ratio · q̇∓ (0 < ratio < 1)
    ee_frame: str = "tip"  # frame F of the end-effector point P (name in the controller plant)
    ee_point: list[float] = field(default_factory=list)  # p_FoP_F [m]; empty = frame origin
    ee_axes: str = "xyz"  # controlled world axes of the EE position, e.g. "yz" for planar3
    ee_kp: float = 1.0  # EE stiffness K per unit priority [N/m] (impedance) or [1/s²] (OS)
    ee_kd: float = 1.0  # EE damping D per unit priority [N·s/m] (impedance) or [1/s] (OS)
    ee_mode: str = "impedance"  # "impedance" (eq. 2.16 terms) or "operational_space" (eq. 2.13)
    ee_feedforward: bool = False  # add Jᵀ Λ (ẍ_des − J̇ q̇) to EEP
    ee_saturation: float = 0.0  # EEP pull saturates beyond this error distance [m] (0: linear)
    me_gain: float = 1.0  # ME scale k_ME: τ_ME = −k_ME (∂g/∂q)ᵀ g per unit priority [1/(N·m)]
    jm_gain: float = 1.0  # JM rate k_JM: τ_JM = −k_JM M q̇ per unit priority [1/s]

    def validate(self) -> None:
        """Raises ConfigError on an out-of-range parameter."""
        checks = (
            ("joint_limit_margin", self.joint_limit_margin > 0),
            ("velocity_threshold_ratio", 0 < self.velocity_threshold_ratio < 1),
            ("ee_kp", np.isfinite(self.ee_kp)),
            ("ee_kd", np.isfinite(self.ee_kd)),
            ("ee_saturation", np.isfinite(self.ee_saturation) and self.ee_saturation >= 0),
            ("me_gain", np.isfinite(self.me_gain) and self.me_gain >= 0),
            ("jm_gain", np.isfinite(self.jm_gain) and self.jm_gain >= 0),
        )
        for key, ok in checks:
            if not ok:
                raise ConfigError(
                    f"objective parameter {key} = {getattr(self, key)!r} is out of range",
                    key=key,
                    value=getattr(self, key),
                )
        if self.ee_mode not in _EE_MODES:
            raise UnknownNameError("ee_mode", self.ee_mode, _EE_MODES)


@dataclass
class EndEffectorReference:
    """The EE reference x_des, ẋ_des, ẍ_des (each of the task dimension) [m, m/s, m/s²]."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


# ----------------------------------------------------------------------------------------------
# Kernels (model quantities from the plant, scalar-generic)
# ----------------------------------------------------------------------------------------------


class GravityModel:
    """Constant data for the closed-form gravity Jacobian of a revolute chain.

    Args:
        plant: a finalized plant of any scalar type whose non-weld joints are all revolute.

    Raises:
        ModelError: a joint is neither revolute nor a weld.
    """

    def __init__(self, plant):
        self.plant = plant
        nv = plant.num_velocities()
        joints = []
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            if joint.num_velocities() == 0:
                continue
            if joint.type_name() != "revolute":
                raise ModelError(
                    f"ME's closed-form gravity Jacobian needs revolute joints; joint "
                    f"{joint.name()!r} is {joint.type_name()!r}"
                )
            joints.append(joint)
        self.joints = joints
        self.v_indices = np.array([j.velocity_start() for j in joints], dtype=int)
        if sorted(self.v_indices.tolist()) != list(range(nv)):
            raise ModelError("ME: the revolute joints must cover every velocity")
        # Joint frame F is fixed in the parent body P: a_P = R_PF a_F, o_P = p_PoFo_P.
        self.parents, axes_P, origins_P = [], [], []
        for joint in joints:
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            R_PF = values_of(X_PF.rotation().matrix())
            self.parents.append(joint.parent_body())
            axes_P.append(R_PF @ np.asarray(joint.revolute_axis(), dtype=float))
            origins_P.append(values_of(X_PF.translation()))
        self.axes_P, self.origins_P = np.array(axes_P), np.array(origins_P)
        self.identity_order = bool(np.all(self.v_indices == np.arange(nv)))
        bodies = _massive_bodies(plant)
        self.bodies = bodies
        self.masses = np.array([b.default_mass() for b in bodies])  # [kg]
        self.p_BoBcm_B = np.array([np.asarray(b.default_com(), dtype=float) for b in bodies])
        body_set = {b.index(): k for k, b in enumerate(bodies)}
        # S[i, k] = 1 when body k moves with joint i (outboard of it).
        self.S = np.zeros((len(joints), len(bodies)))
        for i, joint in enumerate(joints):
            for body_index in plant.GetBodiesKinematicallyAffectedBy([joint.index()]):
                if body_index in body_set:
                    self.S[i, body_set[body_index]] = 1.0
        # ancestor[i, j]: joint j is joint i or outboard of it (j's child body moves with i).
        children = [j.child_body().index() for j in joints]
        self.ancestor = np.zeros((len(joints), len(joints)), dtype=bool)
        for i, joint in enumerate(joints):
            moved = set(plant.GetBodiesKinematicallyAffectedBy([joint.index()]))
            for j in range(len(joints)):
                self.ancestor[i, j] = children[j] in moved
        self.g_W = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)  # [m/s²]
        self.is_float = _is_float_plant(plant)
        self.total_mass = float(self.masses.sum())  # [kg]
        # Rotational inertia of each massive body about its CoM, in its body frame [kg·m²].
        self.I_Bcm_B = np.array(
            [
                b.default_spatial_inertia()
                .Shift(np.asarray(b.default_com(), dtype=float))
                .CalcRotationalInertia()
                .CopyToFullMatrix3()
                for b in bodies
            ]
        ).reshape(-1, 3, 3)
        # Vectorized float path: the distinct bodies whose poses a tick needs; row 0 is the
        # world (identity), parent_rows/body_rows index the stacked poses.
        world = plant.world_body().index()
        pose_bodies, row_of = [], {world: 0}
        for body in [*self.parents, *bodies]:
            if body.index() not in row_of:
                row_of[body.index()] = len(pose_bodies) + 1
                pose_bodies.append(body)
        self.pose_bodies = pose_bodies
        self.parent_rows = np.array([row_of[b.index()] for b in self.parents], dtype=int)
        self.body_rows = np.array([row_of[b.index()] for b in bodies], dtype=int)


def _massive_bodies(plant) -> list:
    """The plant's bodies with positive mass (the world body excluded)."""
    bodies = []
    for b in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        if body.default_mass() > 0:
            bodies.append(body)
    return bodies


class ChainGeometry:
    """One tick's world geometry of a revolute chain (:func:`chain_geometry`).

    Attributes:
        axes: joint axes a_i in W (n_joints × 3).
        origins: points o_i on the joint axes in W (n_joints × 3) [m].
        coms: body CoM positions p_b in W (n_bodies × 3) [m].
        rotations: body orientations R_WB (n_bodies × 3 × 3) (float path only, else None).
    """

    __slots__ = ("axes", "origins", "coms", "rotations")

    def __init__(self, axes, origins, coms, rotations=None):
        self.axes, self.origins, self.coms, self.rotations = axes, origins, coms, rotations


def chain_geometry(model: GravityModel, terms: ModelTerms) -> ChainGeometry:
    """Joint axes/origins and body CoMs in W from the body poses of ``terms``' context.

    Float plants take a vectorized path (one pose evaluation per distinct body, stacked
    rotations); other scalar types the per-joint loop (same formulas).
    """
    plant, context = terms.plant, terms.context
    if model.is_float and terms.nv:
        n = len(model.pose_bodies) + 1
        R = np.empty((n, 3, 3))
        p = np.empty((n, 3))
        R[0], p[0] = np.eye(3), 0.0
        for row, body in enumerate(model.pose_bodies, start=1):
            X_WB = plant.EvalBodyPoseInWorld(context, body)
            R[row] = X_WB.rotation().matrix()
            p[row] = X_WB.translation()
        R_P, R_B = R[model.parent_rows], R[model.body_rows]
        axes = np.einsum("jab,jb->ja", R_P, model.axes_P)
        origins = np.einsum("jab,jb->ja", R_P, model.origins_P) + p[model.parent_rows]
        coms = np.einsum("bij,bj->bi", R_B, model.p_BoBcm_B) + p[model.body_rows]
        return ChainGeometry(axes, origins, coms, R_B)
    rows_a, rows_o, rows_p = [], [], []
    for body, a_P, o_P in zip(model.parents, model.axes_P, model.origins_P):
        X_WP = plant.EvalBodyPoseInWorld(context, body)
        R_WP = X_WP.rotation().matrix()
        rows_a.append(R_WP @ a_P)
        rows_o.append(R_WP @ o_P + X_WP.translation())
    for body, com in zip(model.bodies, model.p_BoBcm_B):
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        rows_p.append(X_WB.rotation().matrix() @ com + X_WB.translation())
    return ChainGeometry(np.array(rows_a), np.array(rows_o), np.array(rows_p))


def _is_float_plant(plant) -> bool:
    from pydrake.multibody.plant import MultibodyPlant_

    return isinstance(plant, MultibodyPlant_[float])


def gravity_torque_jacobian(
    model: GravityModel, terms: ModelTerms, geometry: ChainGeometry | None = None
) -> np.ndarray:
    """∂g/∂q (nv × nv) of the gravity compensation g = −τ_g, closed form for revolute chains.

    With V(q) = −Σ_b m_b g_Wᵀ p_b the potential, g_i = ∂V/∂q_i = −g_Wᵀ (a_i × w_i), where a_i is
    the world axis of joint i through the point o_i and w_i = Σ_{b outboard of i} m_b (p_b − o_i)
    (mass-weighted subtree CoM lever). Differentiating with ∂p_b/∂q_j = a_j × (p_b − o_j):

        H_ij = ∂g_i/∂q_j = −g_Wᵀ (a_i × (a_j × w_j))   for j outboard of (or equal to) i,

    symmetric (a Hessian), zero for joints on different branches. With a × (b × c) =
    b (a·c) − c (a·b): H_ij = −[(g·a_j)(a_i·w_j) − (g·w_j)(a_i·a_j)].
    """
    geometry = geometry or chain_geometry(model, terms)
    A, origins, P = geometry.axes, geometry.origins, geometry.coms  # a_i, o_i, p_b (W)
    W = (
        model.S @ (model.masses[:, None] * P) - (model.S @ model.masses)[:, None] * origins
    )  # [kg·m]
    g = model.g_W
    ga, gw = A @ g, W @ g
    dots_aw, dots_aa = A @ W.T, A @ A.T
    T = -(dots_aw * ga[None, :] - dots_aa * gw[None, :])  # T_ij for j outboard of i
    H_joint = np.where(model.ancestor, T, np.where(model.ancestor.T, T.T, 0.0 * T))
    if model.identity_order:
        return H_joint
    n = terms.nv
    H = zeros_like_scalar((n, n), H_joint)
    H[np.ix_(model.v_indices, model.v_indices)] = H_joint
    return H


class CentroidalModel:
    """Constant per-body data (mass, CoM, inertia about the CoM) for the centroidal matrix.

    Args:
        plant: the plant.
        chain: a :class:`GravityModel` of the same plant (revolute chain) for the vectorized
            float path of :func:`centroidal_momentum_matrix`; ``None``: Drake's per-body
            Jacobians only.
    """

    def __init__(self, plant, chain: GravityModel | None = None):
        self.chain = chain
        self.bodies, self.masses, self.p_BoBcm_B, self.I_Bcm_B = [], [], [], []
        for body in _massive_bodies(plant):
            com = np.asarray(body.default_com(), dtype=float)
            M_BBo_B = body.default_spatial_inertia()
            I_Bcm_B = M_BBo_B.Shift(com).CalcRotationalInertia().CopyToFullMatrix3()
            self.bodies.append(body)
            self.masses.append(body.default_mass())  # [kg]
            self.p_BoBcm_B.append(com)  # [m]
            self.I_Bcm_B.append(I_Bcm_B)  # [kg·m²]
        if not self.bodies:
            raise ModelError("centroidal momentum: the plant has no body with mass")
        self.total_mass = float(sum(self.masses))


def _skew(p: np.ndarray) -> np.ndarray:
    return np.array(
        [[0.0 * p[0], -p[2], p[1]], [p[2], 0.0 * p[0], -p[0]], [-p[1], p[0], 0.0 * p[0]]],
        dtype=np.asarray(p).dtype,
    )


def centroidal_momentum_matrix(
    model: CentroidalModel, terms: ModelTerms, geometry: ChainGeometry | None = None
) -> np.ndarray:
    """A (6 × nv) with [k; l] = A q̇: angular momentum about the CoM C and linear momentum, in W.

    A = Σ_b [R I_Bcm_B Rᵀ J_ω,b + m_b [p_b − p_C]× J_v,b ; m_b J_v,b] with J_ω,b, J_v,b the
    angular and translational Jacobians of body b's CoM (Drake's CalcJacobianSpatialVelocity;
    for a float revolute chain the columns a_j and a_j × (p_b − o_j) of joints j inboard of b,
    vectorized over bodies and joints).
    """
    plant, context = terms.plant, terms.context
    if model.chain is not None and model.chain.is_float:
        return _chain_centroidal_matrix(model.chain, geometry or chain_geometry(model.chain, terms))
    p_WC = plant.CalcCenterOfMassPositionInWorld(context)
    world = plant.world_frame()
    A = None
    for body, m, com, I_B in zip(model.bodies, model.masses, model.p_BoBcm_B, model.I_Bcm_B):
        J = plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, body.body_frame(), com, world, world
        )
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        R = X_WB.rotation().matrix()
        p_WBcm = R @ com + X_WB.translation()
        angular = (R @ I_B @ R.T) @ J[:3] + m * (_skew(p_WBcm - p_WC) @ J[3:])
        block = np.vstack([angular, m * J[3:]])
        A = block if A is None else A + block
    return A


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _chain_centroidal_matrix(model: GravityModel, geometry: ChainGeometry) -> np.ndarray:
    """Float :func:`centroidal_momentum_matrix` of a revolute chain from its geometry."""
    A, Oj, P, R = geometry.axes, geometry.origins, geometry.coms, geometry.rotations
    moves = model.S.T[:, :, None]  # (bodies, joints, 1): body b moves with joint j
    J_w = A[None, :, :] * moves  # ω columns (bodies, joints, 3)
    # CoM velocity columns a_j × (p_b − o_j) (einsum with the Levi-Civita symbol: np.cross
    # costs several times more on these small arrays).
    J_v = np.einsum("ikl,jk,bjl->bji", _LEVI_CIVITA, A, P[:, None, :] - Oj[None, :, :]) * moves
    m = model.masses
    p_WC = m @ P / model.total_mass  # [m]
    I_W = R @ model.I_Bcm_B @ R.transpose(0, 2, 1)  # R I Rᵀ per body [kg·m²]
    # Σ_b m_b (p_b − p_C) × J_v,b and Σ_b I_W,b J_ω,b, each column j.
    angular = np.einsum("bkl,bjl->kj", I_W, J_w) + np.einsum(
        "ikl,bk,bjl->ij", _LEVI_CIVITA, m[:, None] * (P - p_WC), J_v
    )
    linear = np.einsum("b,bjk->kj", m, J_v)
    A_G = np.vstack([angular, linear])  # columns in joint order
    if model.identity_order:
        return A_G
    out = np.zeros((6, A_G.shape[1]))
    out[:, model.v_indices] = A_G
    return out


def limit_barrier(x: np.ndarray, lower, upper, theta_lower, theta_upper):
    """Eq. 3.3 and its mirror: (repelling value, activation) per component of x.

    For x_i < θ⁻_i: r = (x_i − θ⁻_i)/(x⁻_i − θ⁻_i), value r², activation r²; for x_i > θ⁺_i:
    r = (x_i − θ⁺_i)/(x⁺_i − θ⁺_i), value −r², activation r²; otherwise both 0. Infinite
    limits never activate. The branch is chosen on the values (same for AutoDiffXd).
    """
    values = values_of(x)
    if x.dtype != object:  # vectorized float path, the same formulas
        below, above = values < theta_lower, values > theta_upper
        if not (below.any() or above.any()):  # the common case: inside the free range
            zero = np.zeros(x.shape)
            return zero, zero
        with np.errstate(invalid="ignore", divide="ignore"):
            r_low = np.where(below, (x - theta_lower) / (lower - theta_lower), 0.0)
            r_up = np.where(above, (x - theta_upper) / (upper - theta_upper), 0.0)
        return r_low**2 - r_up**2, r_low**2 + r_up**2
    value = zeros_like_scalar(x.shape, x)
    activation = zeros_like_scalar(x.shape, x)
    for i in np.flatnonzero(values < theta_lower):
        r = (x[i] - theta_lower[i]) / (lower[i] - theta_lower[i])
        value[i], activation[i] = r * r, r * r
    for i in np.flatnonzero(values > theta_upper):
        r = (x[i] - theta_upper[i]) / (upper[i] - theta_upper[i])
        value[i], activation[i] = -(r * r), r * r
    return value, activation


# ----------------------------------------------------------------------------------------------
# Per-tick shared quantities
# ----------------------------------------------------------------------------------------------


class ObjectiveTerms:
    """One tick's model quantities, each evaluated at most once and shared by the objectives.

    Args:
        terms: the controller's ModelTerms, already set to the current state.
        ee_reference: the EE reference (or None when no EE objective is configured).
    """

    def __init__(self, terms: ModelTerms, ee_reference: EndEffectorReference | None = None):
        self.terms = terms
        self.ee_reference = ee_reference
        self._cache: dict[str, object] = {}
        self.v = terms.v()  # q̇, read once per tick [rad/s]

    def get(self, key: str, compute):
        """The cached value of ``key``, computed by ``compute()`` on first use this tick."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    def gravity_compensation(self) -> np.ndarray:
        """g(q) = −τ_g(q) [N·m]."""
        return self.get("g", lambda: -self.terms.gravity_forces())

    def mass_matrix(self) -> np.ndarray:
        """M(q) [kg·m²]."""
        return self.get("M", self.terms.mass_matrix)

    def mass_matrix_inverse(self) -> np.ndarray:
        """M(q)⁻¹."""
        return self.get("M_inv", lambda: linalg.inv_spd(self.mass_matrix()))

    def chain_geometry(self, model: GravityModel) -> ChainGeometry:
        """The tick's :func:`chain_geometry` (shared by ME, LM and AM)."""
        return self.get("chain_geometry", lambda: chain_geometry(model, self.terms))


# ----------------------------------------------------------------------------------------------
# Objectives
# ----------------------------------------------------------------------------------------------


class Objective:
    """Base class: a named objective computing τ (nv) from the tick's ObjectiveTerms."""

    name = ""

    def torque(self, tick: ObjectiveTerms) -> np.ndarray:
        """τ_i (nv) [N·m per unit priority]."""
        raise NotImplementedError


class GravityCompensation(Objective):
    """GC: τ = g(q) = −τ_g(q), joint-space gravity compensation (sec. 3.2)."""

    name = "GC"

    def torque(self, tick):
        """g(q) [N·m]."""
        return tick.gravity_compensation()


class MinimumEffort(Objective):
    """ME: τ = −(∂g/∂q)ᵀ g(q), the negative gradient of ½‖g(q)‖² (closed-form ∂g/∂q)."""

    name = "ME"

    def __init__(self, plant, model: GravityModel | None = None, gain: float = 1.0):
        self._model = model or GravityModel(plant)
        self._gain = float(gain)

    def torque(self, tick):
        """−k_ME (∂g/∂q)ᵀ g [N·m per unit priority]."""
        model = self._model
        H = tick.get(
            "dg_dq",
            lambda: gravity_torque_jacobian(model, tick.terms, tick.chain_geometry(model)),
        )
        return -self._gain * (H.T @ tick.gravity_compensation())


class JointMomentum(Objective):
    """JM: τ = −k_JM M(q) q̇, damping of the joint momentum (rate k_JM per unit priority)."""

    name = "JM"

    def __init__(self, gain: float = 1.0):
        self._gain = float(gain)

    def torque(self, tick):
        """−k_JM M q̇."""
        return -self._gain * (tick.mass_matrix() @ tick.v)


class _MomentumDamping(Objective):
    rows = slice(0, 3)

    def __init__(self, plant, model: CentroidalModel | None = None):
        self._model = model or CentroidalModel(plant)

    def torque(self, tick):
        model = self._model
        A = tick.get(
            "A_G",
            lambda: centroidal_momentum_matrix(
                model,
                tick.terms,
                tick.chain_geometry(model.chain) if model.chain is not None else None,
            ),
        )
        A_part = A[self.rows]
        return -(A_part.T @ (A_part @ tick.v))


class LinearMomentum(_MomentumDamping):
    """LM: τ = −A_Lᵀ l with l = A_L q̇ = m ċ the linear momentum (A_L = m J_com)."""

    name = "LM"
    rows = slice(3, 6)


class AngularMomentum(_MomentumDamping):
    """AM: τ = −A_Kᵀ k with k = A_K q̇ the angular momentum about the CoM."""

    name = "AM"
    rows = slice(0, 3)


def _joint_limits(plant) -> tuple[np.ndarray, np.ndarray]:
    if plant.num_positions() != plant.num_velocities():
        raise ModelError("joint limit objectives need nq = nv (a fixed-base robot)")
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        if joint.num_velocities() and joint.position_start() != joint.velocity_start():
            raise ModelError(f"joint {joint.name()!r}: position and velocity indices differ")
    return (
        np.asarray(plant.GetPositionLowerLimits(), dtype=float),
        np.asarray(plant.GetPositionUpperLimits(), dtype=float),
    )


class _AngleLimit(Objective):
    def __init__(self, plant, margin: float):
        self.lower, self.upper = _joint_limits(plant)  # q∓ [rad]
        self.theta_lower = self.lower + margin  # θ⁻ [rad]
        self.theta_upper = self.upper - margin  # θ⁺ [rad]
        narrow = np.flatnonzero(self.theta_lower >= self.theta_upper)
        if narrow.size:
            raise ConfigError(
                f"joint_limit_margin {margin} leaves no free range for joints {narrow.tolist()}",
                key="joint_limit_margin",
                value=margin,
            )

    def _barrier(self, tick):
        return tick.get(
            "jal",
            lambda: limit_barrier(
                tick.terms.q(), self.lower, self.upper, self.theta_lower, self.theta_upper
            ),
        )


class JointAngleLimitP(_AngleLimit):
    """JALP: eq. 3.3 on the joint angles (repelling from θ∓ = q∓ ± margin on)."""

    name = "JALP"

    def torque(self, tick):
        """The repelling term, 1 at the limit [N·m per unit priority]."""
        return self._barrier(tick)[0]


class JointAngleLimitD(_AngleLimit):
    """JALD: τ_i = −a_i(q) q̇_i, damping with JALP's activation a_i ∈ [0, 1] at the limit."""

    name = "JALD"

    def torque(self, tick):
        """−a(q) ⊙ q̇."""
        return -(self._barrier(tick)[1] * tick.v)


class _VelocityLimit(Objective):
    def __init__(self, plant, ratio: float):
        self.lower = np.asarray(plant.GetVelocityLowerLimits(), dtype=float)  # q̇⁻ [rad/s]
        self.upper = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)  # q̇⁺ [rad/s]
        self.theta_lower = ratio * self.lower  # θ̇⁻ [rad/s]
        self.theta_upper = ratio * self.upper  # θ̇⁺ [rad/s]

    def _barrier(self, tick):
        return tick.get(
            "jvl",
            lambda: limit_barrier(
                tick.v, self.lower, self.upper, self.theta_lower, self.theta_upper
            ),
        )


class JointVelocityLimitP(_VelocityLimit):
    """JVLP: eq. 3.3 — ((q̇_i − θ̇⁻_i)/(q̇⁻_i − θ̇⁻_i))² below θ̇⁻, the mirror above θ̇⁺."""

    name = "JVLP"

    def torque(self, tick):
        """The eq. 3.3 repelling term [N·m per unit priority]."""
        return self._barrier(tick)[0]


class JointVelocityLimitD(_VelocityLimit):
    """JVLD: τ_i = −a_i(q̇) q̇_i, damping with JVLP's activation a_i."""

    name = "JVLD"

    def torque(self, tick):
        """−a(q̇) ⊙ q̇."""
        return -(self._barrier(tick)[1] * tick.v)


class _EndEffector(Objective):
    def __init__(self, plant, params: ObjectiveParameters, task: CartesianPositionTask | None):
        self.params = params
        self.task = task or make_ee_task(plant, params)

    def _state(self, tick) -> TaskState:
        reference = tick.ee_reference
        if reference is None:
            raise ConfigError(f"objective {self.name} needs an end-effector reference")
        return tick.get("ee_state", lambda: self._evaluate(tick, reference))

    def _evaluate(self, tick, reference) -> TaskState:
        # J̇q̇ (a Drake bias-acceleration call) is only needed by the feedforward term.
        if self.params.ee_feedforward:
            return self.task.Evaluate(
                tick.terms, reference.position, reference.velocity, reference.acceleration
            )
        task, terms = self.task, tick.terms
        J = terms.jacobian_translational(task.frame, task.p_FoP_F)[task.rows]
        x = terms.position(task.frame, task.p_FoP_F)[task.rows]
        xdot = J @ tick.v
        return TaskState(
            name=task.name,
            J=J,
            Jdot_v=None,  # not evaluated (no feedforward)
            x=x,
            xdot=xdot,
            error=np.asarray(reference.position).reshape(-1) - x,
            error_dot=np.asarray(reference.velocity).reshape(-1) - xdot,
            a_des=np.asarray(reference.acceleration).reshape(-1),
            kp=task.kp,
            kd=task.kd,
        )

    def _Lambda(self, tick, state: TaskState):
        return tick.get("ee_Lambda", lambda: task_inertia(state.J, tick.mass_matrix_inverse()))

    def _force(self, tick, state: TaskState, f):
        if self.params.ee_mode == "operational_space":
            return self._Lambda(tick, state) @ f
        return f


def make_ee_task(plant, params: ObjectiveParameters) -> CartesianPositionTask:
    """The EE position task of ``params`` on ``plant`` (gains from ee_kp, ee_kd)."""
    point = tuple(params.ee_point) if params.ee_point else (0.0, 0.0, 0.0)
    if not plant.HasFrameNamed(params.ee_frame):
        frames = [plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames())]
        raise UnknownNameError("frame", params.ee_frame, frames)
    return CartesianPositionTask(
        "ee", plant, params.ee_frame, point, params.ee_axes, kp=params.ee_kp, kd=params.ee_kd
    )


class EndEffectorP(_EndEffector):
    """EEP: τ = Jᵀ K x̃ (eq. 2.16 stiffness) or Jᵀ Λ K x̃ (eq. 2.13); opt. Jᵀ Λ (ẍ_des − J̇ q̇)."""

    name = "EEP"

    def torque(self, tick):
        """Position-error term of the EE task."""
        state = self._state(tick)
        error = state.error
        d_sat = self.params.ee_saturation
        if d_sat > 0:  # F = K x̃ min(1, d_sat/‖x̃‖): a bounded attractor far from the target
            distance = float(np.linalg.norm(values_of(error)))
            if distance > d_sat:
                error = error * (d_sat / np.sqrt(error @ error))
        force = self._force(tick, state, state.kp * error)
        if self.params.ee_feedforward:
            force = force + self._Lambda(tick, state) @ (state.a_des - state.Jdot_v)
        return task_torque(state, force)


class EndEffectorD(_EndEffector):
    """EED: τ = Jᵀ D x̃̇ (eq. 2.16 damping) or Jᵀ Λ D x̃̇ (eq. 2.13)."""

    name = "EED"

    def torque(self, tick):
        """Velocity-error term of the EE task."""
        state = self._state(tick)
        return task_torque(state, self._force(tick, state, state.kd * state.error_dot))


def make_objectives(plant, names: Sequence[str], params: ObjectiveParameters) -> list[Objective]:
    """GC followed by the objectives ``names`` (in that order) for ``plant`` (any scalar type).

    Raises:
        UnknownNameError: a name not in :data:`LEARNED_OBJECTIVES` (GC is implicit).
        ConfigError: a repeated name or bad parameters.
    """
    params.validate()
    seen = set()
    for name in names:
        if name not in LEARNED_OBJECTIVES:
            raise UnknownNameError("objective", name, LEARNED_OBJECTIVES)
        if name in seen:
            raise ConfigError(f"objective {name!r} is listed twice", key="objectives", value=name)
        seen.add(name)
    chain = None
    if {"ME", "LM", "AM"} & seen:
        try:  # one revolute-chain model shared by ME and the momentum objectives
            chain = GravityModel(plant)
        except ModelError:
            if "ME" in seen:
                raise
    centroidal = CentroidalModel(plant, chain) if {"LM", "AM"} & seen else None
    ee_task = make_ee_task(plant, params) if {"EEP", "EED"} & seen else None
    factories = {
        "ME": lambda: MinimumEffort(plant, chain, params.me_gain),
        "JM": lambda: JointMomentum(params.jm_gain),
        "LM": lambda: LinearMomentum(plant, centroidal),
        "AM": lambda: AngularMomentum(plant, centroidal),
        "JALP": lambda: JointAngleLimitP(plant, params.joint_limit_margin),
        "JALD": lambda: JointAngleLimitD(plant, params.joint_limit_margin),
        "JVLP": lambda: JointVelocityLimitP(plant, params.velocity_threshold_ratio),
        "JVLD": lambda: JointVelocityLimitD(plant, params.velocity_threshold_ratio),
        "EEP": lambda: EndEffectorP(plant, params, ee_task),
        "EED": lambda: EndEffectorD(plant, params, ee_task),
    }
    return [GravityCompensation()] + [factories[name]() for name in names]


__all__ = [
    "GRAVITY_COMPENSATION",
    "LEARNED_OBJECTIVES",
    "AngularMomentum",
    "CentroidalModel",
    "EndEffectorD",
    "EndEffectorP",
    "EndEffectorReference",
    "GravityCompensation",
    "GravityModel",
    "JointAngleLimitD",
    "JointAngleLimitP",
    "JointMomentum",
    "JointVelocityLimitD",
    "JointVelocityLimitP",
    "LinearMomentum",
    "MinimumEffort",
    "Objective",
    "ObjectiveParameters",
    "ObjectiveTerms",
    "centroidal_momentum_matrix",
    "gravity_torque_jacobian",
    "limit_barrier",
    "make_ee_task",
    "make_objectives",
]


# ----------------------------------------------------------------------------------------------
# Float fast path: every objective of one tick in a single compiled kernel
# ----------------------------------------------------------------------------------------------
# The learning experiments (thesis ch. 3) run ~10⁵ closed-loop simulations. Per tick, the
# objective classes above cost one Python/numpy call per small operation (~150 calls, several
# hundred µs). For float plants that are revolute chains (welds allowed), the controller can
# instead evaluate GC and all objectives in one numba-compiled function: forward kinematics
# from q (joint frames read once from the plant), the body CoM Jacobian columns a_j and
# a_j × (p_b − o_j), M = Σ_b m_b J_v,bᵀ J_v,b + J_ω,bᵀ I_W,b J_ω,b (+ reflected rotor inertia),
# g = −Σ_b m_b J_v,bᵀ g_W, the EE point Jacobian, and then the same objective formulas as the
# classes. tests/test_objectives.py checks it against Drake (poses, M, g, J) and against the
# classes (torques). Without numba (optional dependency) the classes are used.

FAST_CODES = {name: code for code, name in enumerate(LEARNED_OBJECTIVES)}

from primo.systems.numerics.jit import jit as _jit  # noqa: E402 - numba is required; cache follows the sources

HAVE_FAST_KERNEL = True  # kept for callers that test it


@_jit
def _barrier_value(x, limits, value, activation):
    # limits rows: lower, upper, θ⁻, θ⁺ (eq. 3.3 and its mirror, as limit_barrier).
    for i in range(x.size):
        if x[i] < limits[2, i]:
            r = (x[i] - limits[2, i]) / (limits[0, i] - limits[2, i])
            value[i] = r * r
            activation[i] = r * r
        elif x[i] > limits[3, i]:
            r = (x[i] - limits[3, i]) / (limits[1, i] - limits[3, i])
            value[i] = -r * r
            activation[i] = r * r
        else:
            value[i] = 0.0
            activation[i] = 0.0


@_jit
def _cross3(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@_jit
def _mm3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@_jit
def _mv3(A, x, out):
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@_jit
def _chain_forward_kinematics(
    q, fk_parent, fk_qindex, fk_R_PF, fk_p_PF, fk_axis, fk_R_MB, fk_p_MB, R, p
):
    """X_WB of every FK row from q: X_WB = X_WP X_PF X_FM(q) X_MB (rows in topological order)."""
    Rw = np.empty((3, 3))
    Rt = np.empty((3, 3))
    R_FM = np.empty((3, 3))
    t = np.empty(3)
    for r in range(1, fk_parent.size):
        parent = fk_parent[r]
        _mm3(R[parent], fk_R_PF[r], Rw)
        _mv3(R[parent], fk_p_PF[r], t)
        for i in range(3):
            t[i] += p[parent, i]
        k = fk_qindex[r]
        if k >= 0:  # revolute: Rodrigues' formula about the axis in F
            c, s = np.cos(q[k]), np.sin(q[k])
            ax, ay, az = fk_axis[r, 0], fk_axis[r, 1], fk_axis[r, 2]
            C = 1.0 - c
            R_FM[0, 0], R_FM[0, 1], R_FM[0, 2] = (
                c + ax * ax * C,
                ax * ay * C - az * s,
                ax * az * C + ay * s,
            )
            R_FM[1, 0], R_FM[1, 1], R_FM[1, 2] = (
                ay * ax * C + az * s,
                c + ay * ay * C,
                ay * az * C - ax * s,
            )
            R_FM[2, 0], R_FM[2, 1], R_FM[2, 2] = (
                az * ax * C - ay * s,
                az * ay * C + ax * s,
                c + az * az * C,
            )
            _mm3(Rw, R_FM, Rt)
            Rw[:, :] = Rt
        _mm3(Rw, fk_R_MB[r], R[r])
        _mv3(Rw, fk_p_MB[r], p[r])
        for i in range(3):
            p[r, i] += t[i]


@_jit
def _fast_tick(
    codes, lam, x,
    fk_parent, fk_qindex, fk_R_PF, fk_p_PF, fk_axis, fk_R_MB, fk_p_MB,
    joint_child_rows, joint_qindex, axes_B, origins_B, body_rows, coms_B, masses, inertias_B,
    S, ancestor, g_W, rotor_inertia, q_limits, v_limits,
    ee_row, ee_point_B, ee_moves, ee_rows, ee_x_des, ee_v_des, ee_kp, ee_kd, ee_saturation,
    me_gain, jm_gain, weighted,
):  # fmt: skip
    """Fills ``weighted`` ((K+1) × nv) with [g; λ_1 τ_1; ...]; returns Σ_i λ_i ‖τ_i‖.

    Joint j (velocity index ``joint_qindex[j]``) rotates its child body (FK row
    ``joint_child_rows[j]``) about the axis ``axes_B[j]`` through the point ``origins_B[j]``,
    both in that body's frame (the joint frame M is fixed in the child body).
    """
    nv = x.size // 2
    q = x[:nv]
    v = x[nv:]
    n_rows = fk_parent.size
    R = np.empty((n_rows, 3, 3))
    p = np.empty((n_rows, 3))
    R[0] = 0.0
    R[0, 0, 0] = R[0, 1, 1] = R[0, 2, 2] = 1.0
    p[0] = 0.0
    _chain_forward_kinematics(
        q, fk_parent, fk_qindex, fk_R_PF, fk_p_PF, fk_axis, fk_R_MB, fk_p_MB, R, p
    )
    nj, nb = S.shape
    # Joint axes a_j and origins o_j in W (the joint frame M is fixed in the child body).
    A = np.empty((nj, 3))
    Oj = np.empty((nj, 3))
    for j in range(nj):
        r = joint_child_rows[j]
        _mv3(R[r], axes_B[j], A[j])
        _mv3(R[r], origins_B[j], Oj[j])
        for i in range(3):
            Oj[j, i] += p[r, i]
    # Body CoMs p_b, CoM velocity columns J_v (a_j × (p_b − o_j)) and angular columns J_ω.
    P = np.empty((nb, 3))
    Jv = np.zeros((nb, 3, nv))
    Jw = np.zeros((nb, 3, nv))
    I_W = np.zeros((nb, 3, 3))
    Rt = np.empty((3, 3))
    for b in range(nb):
        rb = body_rows[b]
        _mv3(R[rb], coms_B[b], P[b])
        for i in range(3):
            P[b, i] += p[rb, i]
        _mm3(R[rb], inertias_B[b], Rt)
        for i in range(3):
            for k in range(3):
                I_W[b, i, k] = (
                    Rt[i, 0] * R[rb, k, 0] + Rt[i, 1] * R[rb, k, 1] + Rt[i, 2] * R[rb, k, 2]
                )
        for j in range(nj):
            if S[j, b] != 0.0:
                k = joint_qindex[j]
                c0, c1, c2 = _cross3(
                    A[j, 0],
                    A[j, 1],
                    A[j, 2],
                    P[b, 0] - Oj[j, 0],
                    P[b, 1] - Oj[j, 1],
                    P[b, 2] - Oj[j, 2],
                )
                Jv[b, 0, k], Jv[b, 1, k], Jv[b, 2, k] = c0, c1, c2
                Jw[b, 0, k], Jw[b, 1, k], Jw[b, 2, k] = A[j, 0], A[j, 1], A[j, 2]
    # g = −τ_g = −Σ_b m_b J_v,bᵀ g_W (gravity compensation, weight 1).
    g_comp = np.zeros(nv)
    for b in range(nb):
        for k in range(nv):
            g_comp[k] -= masses[b] * (
                Jv[b, 0, k] * g_W[0] + Jv[b, 1, k] * g_W[1] + Jv[b, 2, k] * g_W[2]
            )
    for i in range(nv):
        weighted[0, i] = g_comp[i]
    K = codes.size
    need_M = False
    need_momentum = False
    for k in range(K):
        if codes[k] == 1:
            need_M = True
        if codes[k] == 2 or codes[k] == 3:
            need_momentum = True
    u = np.empty(3)
    w = np.empty(3)
    Mv = np.zeros(nv)
    if need_M:  # M q̇ = Σ_b m J_vᵀ (J_v q̇) + J_ωᵀ I_W (J_ω q̇) + reflected rotor inertia
        for b in range(nb):
            for i in range(3):
                u[i] = 0.0
                w[i] = 0.0
                for k in range(nv):
                    u[i] += Jv[b, i, k] * v[k]
                    w[i] += Jw[b, i, k] * v[k]
            _mv3(I_W[b], w, Rt[0])
            for k in range(nv):
                Mv[k] += masses[b] * (Jv[b, 0, k] * u[0] + Jv[b, 1, k] * u[1] + Jv[b, 2, k] * u[2])
                Mv[k] += Jw[b, 0, k] * Rt[0, 0] + Jw[b, 1, k] * Rt[0, 1] + Jw[b, 2, k] * Rt[0, 2]
        for k in range(nv):
            Mv[k] += rotor_inertia[k] * v[k]
    A_G = np.zeros((6, nv))
    if need_momentum:
        c = np.zeros(3)
        for b in range(nb):
            for i in range(3):
                c[i] += masses[b] * P[b, i]
        m_total = masses.sum()
        for i in range(3):
            c[i] /= m_total
        for b in range(nb):
            r0, r1, r2 = P[b, 0] - c[0], P[b, 1] - c[1], P[b, 2] - c[2]
            mb = masses[b]
            for k in range(nv):
                t0, t1, t2 = _cross3(r0, r1, r2, Jv[b, 0, k], Jv[b, 1, k], Jv[b, 2, k])
                for i in range(3):
                    A_G[i, k] += (
                        I_W[b, i, 0] * Jw[b, 0, k]
                        + I_W[b, i, 1] * Jw[b, 1, k]
                        + I_W[b, i, 2] * Jw[b, 2, k]
                    )
                    A_G[3 + i, k] += mb * Jv[b, i, k]
                A_G[0, k] += mb * t0
                A_G[1, k] += mb * t1
                A_G[2, k] += mb * t2
    # EE point P fixed in body B: p_WP and the translational Jacobian (selected rows).
    m = ee_rows.size
    J_ee = np.zeros((m, nv))
    x_ee = np.zeros(m)
    if ee_row >= 0:
        _mv3(R[ee_row], ee_point_B, u)
        for i in range(3):
            u[i] += p[ee_row, i]
        for a in range(m):
            x_ee[a] = u[ee_rows[a]]
        for j in range(nj):
            if ee_moves[j]:
                c0, c1, c2 = _cross3(
                    A[j, 0], A[j, 1], A[j, 2], u[0] - Oj[j, 0], u[1] - Oj[j, 1], u[2] - Oj[j, 2]
                )
                w[0], w[1], w[2] = c0, c1, c2
                for a in range(m):
                    J_ee[a, joint_qindex[j]] = w[ee_rows[a]]
    value = np.zeros(nv)
    activation = np.zeros(nv)
    tau = np.zeros(nv)
    f = np.zeros(max(m, 3))
    regularization = 0.0
    for kk in range(K):
        code = codes[kk]
        for i in range(nv):
            tau[i] = 0.0
        if code == 0:  # ME: −Hᵀ g with H of gravity_torque_jacobian (H symmetric)
            W = np.zeros((nj, 3))
            for j in range(nj):
                for b in range(nb):
                    if S[j, b] != 0.0:
                        for i in range(3):
                            W[j, i] += masses[b] * (P[b, i] - Oj[j, i])
            for i in range(nj):
                for j in range(nj):
                    if ancestor[i, j]:
                        aw = A[i, 0] * W[j, 0] + A[i, 1] * W[j, 1] + A[i, 2] * W[j, 2]
                        aa = A[i, 0] * A[j, 0] + A[i, 1] * A[j, 1] + A[i, 2] * A[j, 2]
                        ga = A[j, 0] * g_W[0] + A[j, 1] * g_W[1] + A[j, 2] * g_W[2]
                        gw = W[j, 0] * g_W[0] + W[j, 1] * g_W[1] + W[j, 2] * g_W[2]
                        h = -me_gain * (aw * ga - aa * gw)
                        qi, qj = joint_qindex[i], joint_qindex[j]
                        tau[qi] -= h * g_comp[qj]
                        if qi != qj:
                            tau[qj] -= h * g_comp[qi]
        elif code == 1:  # JM
            for i in range(nv):
                tau[i] = -jm_gain * Mv[i]
        elif code == 2 or code == 3:  # LM / AM: −A_partᵀ (A_part q̇)
            row0 = 3 if code == 2 else 0
            for i in range(3):
                f[i] = 0.0
                for k in range(nv):
                    f[i] += A_G[row0 + i, k] * v[k]
            for k in range(nv):
                tau[k] = -(A_G[row0, k] * f[0] + A_G[row0 + 1, k] * f[1] + A_G[row0 + 2, k] * f[2])
        elif code == 4 or code == 5:  # JALP / JALD
            _barrier_value(q, q_limits, value, activation)
            for i in range(nv):
                tau[i] = value[i] if code == 4 else -activation[i] * v[i]
        elif code == 6 or code == 7:  # JVLP / JVLD
            _barrier_value(v, v_limits, value, activation)
            for i in range(nv):
                tau[i] = value[i] if code == 6 else -activation[i] * v[i]
        else:  # EEP / EED (impedance): Jᵀ K x̃ (saturated pull) or Jᵀ D x̃̇
            if code == 8:
                d2 = 0.0
                for a in range(m):
                    f[a] = ee_x_des[a] - x_ee[a]
                    d2 += f[a] * f[a]
                d = np.sqrt(d2)
                scale = ee_saturation / d if (ee_saturation > 0.0 and d > ee_saturation) else 1.0
                for a in range(m):
                    f[a] *= scale * ee_kp[a]
            else:
                for a in range(m):
                    xdot = 0.0
                    for k in range(nv):
                        xdot += J_ee[a, k] * v[k]
                    f[a] = ee_kd[a] * (ee_v_des[a] - xdot)
            for k in range(nv):
                for a in range(m):
                    tau[k] += J_ee[a, k] * f[a]
        norm = 0.0
        for i in range(nv):
            weighted[kk + 1, i] = lam[kk] * tau[i]
            norm += weighted[kk + 1, i] * weighted[kk + 1, i]
        regularization += np.sqrt(norm)
    return regularization


class FastObjectives:
    """The float fast path of GC + ``names`` on a fixed-base revolute-chain plant (see above).

    Args:
        plant: the controller's float plant (fixed base; revolute and weld joints only).
        names: the learned objectives, in λ order.
        params: the objective parameters.

    Raises:
        ModelError: the plant has another joint type or a floating base, or the EE settings
            need the generic path (operational space, feedforward); the caller then uses the
            objective classes.
    """

    def __init__(self, plant, names: Sequence[str], params: ObjectiveParameters):
        if not HAVE_FAST_KERNEL:
            raise ModelError("the fast objective kernel needs numba")
        if params.ee_mode != "impedance" or params.ee_feedforward:
            raise ModelError("the fast objective kernel supports impedance EE terms only")
        chain = GravityModel(plant)  # revolute joints covering every velocity
        self.codes = np.array([FAST_CODES[name] for name in names], dtype=np.int64)
        self.names = tuple(names)
        nv = plant.num_velocities()
        if plant.num_positions() != nv:
            raise ModelError("the fast objective kernel needs nq = nv (a fixed base)")
        # Forward kinematics rows in topological order (row 0: the world).
        world = plant.world_body().index()
        row_of = {world: 0}
        parent, qindex, R_PF, p_PF, axis, R_MB, p_MB = (
            [0],
            [-1],
            [np.eye(3)],
            [np.zeros(3)],
            [np.zeros(3)],
            [np.eye(3)],
            [np.zeros(3)],
        )
        joints = [plant.get_joint(i) for i in plant.GetJointIndices()]
        pending = list(joints)
        while pending:
            progressed = False
            for joint in list(pending):
                if joint.parent_body().index() not in row_of:
                    continue
                kind = joint.type_name()
                if kind not in ("revolute", "weld"):
                    raise ModelError(f"fast objective kernel: joint {joint.name()!r} is {kind!r}")
                X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
                X_BM = joint.frame_on_child().GetFixedPoseInBodyFrame()
                if kind == "weld":
                    X_PF = X_PF.multiply(joint.X_FM())
                X_MB = X_BM.inverse()
                row_of[joint.child_body().index()] = len(parent)
                parent.append(row_of[joint.parent_body().index()])
                qindex.append(joint.position_start() if kind == "revolute" else -1)
                R_PF.append(X_PF.rotation().matrix())
                p_PF.append(X_PF.translation())
                axis.append(
                    np.asarray(joint.revolute_axis(), dtype=float)
                    if kind == "revolute"
                    else np.zeros(3)
                )
                R_MB.append(X_MB.rotation().matrix())
                p_MB.append(X_MB.translation())
                pending.remove(joint)
                progressed = True
            if not progressed:
                raise ModelError("fast objective kernel: the joints do not form a tree")
        for b in range(1, plant.num_bodies()):
            if BodyIndex(b) not in row_of:
                raise ModelError("fast objective kernel: a body is not connected by a joint")
        self._fk = (
            np.array(parent, dtype=np.int64),
            np.array(qindex, dtype=np.int64),
            np.array(R_PF),
            np.array(p_PF),
            np.array(axis),
            np.array(R_MB),
            np.array(p_MB),
        )
        self._row_of = row_of
        # Joint data: child FK row, velocity index, axis in the child body frame.
        child_rows, q_indices, axes_B, origins_B = [], [], [], []
        for joint in chain.joints:
            child_rows.append(row_of[joint.child_body().index()])
            q_indices.append(joint.velocity_start())
            X_BM = joint.frame_on_child().GetFixedPoseInBodyFrame()
            # a_B = R_BM a_M (a_F = a_M for a revolute joint); o = p_BoMo_B.
            axes_B.append(X_BM.rotation().matrix() @ np.asarray(joint.revolute_axis(), float))
            origins_B.append(X_BM.translation())
        body_rows = [row_of[b.index()] for b in chain.bodies]
        rotor = np.zeros(nv)
        for index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(index)
            rotor[actuator.joint().velocity_start()] += actuator.default_reflected_inertia()
        self._chain = (
            np.array(child_rows, dtype=np.int64),
            np.array(q_indices, dtype=np.int64),
            np.array(axes_B),
            np.array(origins_B),
            np.array(body_rows, dtype=np.int64),
            np.ascontiguousarray(chain.p_BoBcm_B),
            np.ascontiguousarray(chain.masses),
            np.ascontiguousarray(chain.I_Bcm_B),
            np.ascontiguousarray(chain.S, dtype=float),
            np.ascontiguousarray(chain.ancestor),
            np.ascontiguousarray(chain.g_W),
            rotor,
        )
        margin, ratio = params.joint_limit_margin, params.velocity_threshold_ratio
        lower, upper = _joint_limits(plant)
        v_lower = np.asarray(plant.GetVelocityLowerLimits(), dtype=float)
        v_upper = np.asarray(plant.GetVelocityUpperLimits(), dtype=float)
        self._limits = (
            np.array([lower, upper, lower + margin, upper - margin]),
            np.array([v_lower, v_upper, ratio * v_lower, ratio * v_upper]),
        )
        self.has_ee = bool({"EEP", "EED"} & set(names))
        m = len(params.ee_axes)
        if self.has_ee:
            task = make_ee_task(plant, params)
            body = task.frame.body()
            X_BF = task.frame.GetFixedPoseInBodyFrame()
            ee_row = row_of[body.index()]
            ee_moves = np.array(
                [
                    body.index() in set(plant.GetBodiesKinematicallyAffectedBy([j.index()]))
                    for j in chain.joints
                ]
            )
            self._ee = (
                ee_row,
                X_BF.multiply(task.p_FoP_F),
                ee_moves,
                np.array(task.rows, dtype=np.int64),
            )
            self._ee_gains = (np.asarray(task.kp, float), np.asarray(task.kd, float))
        else:
            self._ee = (
                -1,
                np.zeros(3),
                np.zeros(len(chain.joints), dtype=bool),
                np.zeros(0, dtype=np.int64),
            )
            self._ee_gains = (np.zeros(0), np.zeros(0))
        self._zero_ref = np.zeros(m if self.has_ee else 0)
        self.ee_saturation = float(params.ee_saturation)
        self.me_gain, self.jm_gain = float(params.me_gain), float(params.jm_gain)

    def evaluate(self, x: np.ndarray, lam: np.ndarray, reference=None) -> tuple:
        """(τ, weighted (K+1, nv), Σ_i λ_i ‖τ_i‖) at the state x = [q; q̇] (float)."""
        nv = x.size // 2
        weighted = np.empty((self.codes.size + 1, nv))
        if self.has_ee:
            x_des = np.asarray(reference.position, dtype=float)
            v_des = np.asarray(reference.velocity, dtype=float)
        else:
            x_des = v_des = self._zero_ref
        regularization = _fast_tick(
            self.codes,
            np.asarray(lam, dtype=float),
            np.asarray(x, dtype=float),
            *self._fk,
            *self._chain,
            *self._limits,
            *self._ee,
            x_des,
            v_des,
            *self._ee_gains,
            self.ee_saturation,
            self.me_gain,
            self.jm_gain,
            weighted,
        )
        return weighted.sum(axis=0), weighted, float(regularization)

    def poses(self, q: np.ndarray) -> dict:
        """X_WB as (R, p) per body index from the kernel's forward kinematics (for tests)."""
        n = self._fk[0].size
        R, p = np.zeros((n, 3, 3)), np.zeros((n, 3))
        R[0] = np.eye(3)
        _chain_forward_kinematics(np.asarray(q, dtype=float), *self._fk, R, p)
        return {index: (R[row], p[row]) for index, row in self._row_of.items()}
