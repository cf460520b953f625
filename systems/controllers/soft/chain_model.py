"""Scalar-generic model quantities of a revolute chain for the objective classes.

The soft-priority objectives ME, LM and AM (thesis sec. 3.2; their definitions in
:mod:`primo.systems.controllers.soft.objectives`) need the gravity-torque Jacobian ∂g/∂q and
the centroidal momentum matrix. Here they are computed from the plant's body poses for every
scalar type (float and AutoDiffXd, so ``Linearize`` gets exact second derivatives): the
closed form of :func:`gravity_torque_jacobian` and :func:`centroidal_momentum_matrix`. The
compiled float tick (:mod:`primo.systems.controllers.soft.fast_objectives`) takes the same
quantities from the kinematic forest instead
(:func:`~primo.systems.dynamics.forest_post_passes.forest_gravity_jacobian_kernel`,
:func:`~primo.systems.dynamics.forest_post_passes.forest_centroidal_kernel`); the tests hold
the two to 1e-10.
"""

import numpy as np
from pydrake.multibody.plant import MultibodyPlant_
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable

from primo.systems.core.errors import ModelError
from primo.systems.core.scalar import values_of, zeros_like_scalar
from primo.systems.dynamics.model_terms import ModelTerms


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


__all__ = [
    "CentroidalModel",
    "ChainGeometry",
    "GravityModel",
    "centroidal_momentum_matrix",
    "chain_geometry",
    "gravity_torque_jacobian",
]
