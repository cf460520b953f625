"""A numba "kinematic forest": M, h, point Jacobians and poses of revolute/prismatic trees.

One compiled call computes what a controller tick of a fixed-base (or free-object, or
floating-base) robot asks Drake for in ~15 separate calls: the joint-space mass matrix M(q),
the bias h(q, v) = C(q, v) v − τ_g(q) (thesis eq. 2.9), and for a set of points P fixed on
the bodies the translational Jacobians J_P (world frame, w.r.t. v), the bias accelerations
J̇_P v and the poses X_WP. Two post-passes on what that call leaves in its scratch array give,
for fixed-base forests, the gravity-torque Jacobian ∂g/∂q and the centroidal momentum matrix
with the CoM, for the soft-priority objectives ME, LM and AM (thesis sec. 3.2). The arrays are
extracted once from a float ``MultibodyPlant`` (:meth:`KinematicForest.from_plant`); at run time
the kernels do not call Drake.

This module holds the :class:`KinematicForest` wrapper (points and frames in node frames,
allocating convenience calls); the compiled kernels are
:mod:`primo.systems.dynamics.forest_kernels` (M, h, J_P, J̇_P v, X_WP; the algorithms) and
:mod:`primo.systems.dynamics.forest_post_passes` (∂g/∂q, centroidal momentum), their array
layout :mod:`primo.systems.dynamics.forest_layout`, the extraction from a plant
:mod:`primo.systems.dynamics.forest_topology`.

The forest (what :meth:`KinematicForest.from_plant` accepts):

- joints of type ``revolute`` and ``prismatic`` (one DoF each, Drake's q and v: the angle
  [rad] / the translation [m] along the joint axis, q̇ = v) form trees rooted at the world;
- ``weld`` joints are composed away: a body welded to a moving body becomes part of that
  body's **node** (its spatial inertia is merged into the node's, its frame is a fixed offset
  in the node frame); a body welded (directly or through other welds) to the world is static
  and belongs to node 0, the world;
- free bodies (``quaternion_floating`` / ``rpy_floating`` joint to the world) with no other
  body attached: their six velocities are the caller's "free DoFs"
  (:attr:`KinematicForest.free_velocity_starts`): the kernels leave their rows/columns of M and
  h untouched and write zero Jacobian columns for them;
- a **floating base** (ANYmal's torso): a ``quaternion_floating`` or ``rpy_floating`` joint
  from the world frame to the body frame B of a body with bodies attached is a 6-DoF node
  (:data:`~primo.systems.dynamics.forest_layout.FLOATING` /
  :data:`~primo.systems.dynamics.forest_layout.RPY_FLOATING`,
  node frame N = B) with Drake's coordinates:
  q = [qw, qx, qy, qz, x, y, z] (R_WB of the quaternion normalized, as Drake's rotation of a
  non-unit quaternion) or [roll, pitch, yaw, x, y, z] (R_WB = Rz(yaw) Ry(pitch) Rx(roll)),
  p_WBo = (x, y, z), and v = [ω_WB; v_WBo], both in W (q̇ ≠ v; the kernels only use v). In
  the absolute coordinates below its 6 × 6 motion subspace is S = [[1, 0], [[p_WBo]ₓ, 1]]
  (v_Wo = v_WBo + p_WBo × ω) with Ṡ v = [0; v_WBo × ω]; its CRBA block is Sᵀ I^c S, the
  block coupling it with a DoF i below it (subspace S_i) is Sᵀ I^c_i S_i, its generalized force
  Sᵀ f = [n_Bo; f] (the moment about Bo). The base's tree is evaluated as if Bo were at Wo
  (M, h, J and J̇v do not depend on the base position; the tree's point positions are shifted
  back by p_WBo), so the rounding errors of the absolute coordinates (∝ m |p|²) do not grow
  with the distance from Wo. Its angular / translational joint damping (one coefficient
  each) is treated as the 1-DoF joints' damping. A floating joint with another
  parent frame (an offset frame on the world) or child frame than the body frame is refused;
- actuators' reflected rotor inertia ρ·g² (``JointActuator.calc_reflected_inertia``) is added
  exactly to M's diagonal, as Drake's ``CalcMassMatrix`` does;
- joint damping D: Drake's ``CalcBiasTerm`` (and therefore h of
  :mod:`primo.systems.dynamics.model_terms`)
  does not contain the damping force −D v, so a plant with damping ≠ 0 on a forest joint is
  refused unless ``include_damping=True`` is passed, which adds it exactly: h = C v − τ_g + D v
  (= Drake's ``CalcInverseDynamics`` at v̇ = 0 with the forces of
  ``CalcForceElementsContribution``: gravity and −D v; tested);
- the only force element allowed is the ``UniformGravityFieldElement``, enabled for every model
  instance; gravity g_W is ``plant.gravity_field().gravity_vector()`` [m/s²].

Anything else — a floating joint not between the world frame and a body frame,
ball/universal/planar/screw joints, reversed moving joints, kinematic loops, other force
elements — raises :class:`UnsupportedForestError` naming the joint, body or element.
Parameters (body inertias, frame offsets, damping, rotor inertias) are read from the context
passed to ``from_plant`` (by default the plant's default context) at extraction time; a later
change of a context parameter needs a new forest.


Node frames. A floating base's node frame is its body frame B. Each 1-DoF node has a frame
N: the joint's child frame M, rotated (fixed) so that its z axis is the joint axis, X_PN(q) =
X_PF' · Rz(q) (revolute) or X_PF' · [I | z q] (prismatic), where P is the parent node's frame
and F' Drake's parent-side joint frame F with the same rotation. N is **not** a Drake frame:
points and frames are converted with :meth:`KinematicForest.point` /
:meth:`KinematicForest.rotation` (or :meth:`KinematicForest.points`), which give p_NP [m] and
R_NF of a Drake frame F (the kernels call the node frame B: their arguments ``points_B`` =
p_BP and ``R_BF``; their ``X_WP_out`` is [R_WF | p_WP], the pose of F shifted to P, as
``frame.CalcPoseInWorld``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel, forest_points_kernel
from primo.systems.dynamics.forest_layout import (
    FLOATING,
    JOINT_TYPE,
    Q_INDEX,
    V_INDEX,
    WORK_SIZE,
)
from primo.systems.dynamics.forest_post_passes import (
    forest_centroidal_kernel,
    forest_gravity_jacobian_kernel,
)
from primo.systems.dynamics.forest_topology import (
    UnsupportedForestError,
    body_label,
    forest_tables,
)


@dataclass(frozen=True)
class ForestPoints:
    """Kernel arguments describing points fixed on forest bodies.

    Attributes:
        bodies: forest node of each point (int64, b).
        p_BP: p_NP, the point in its node frame (b × 3) [m] (the kernels' ``points_B``).
        R_BF: R_NF, the orientation of the point's Drake frame in the node frame (b × 3 × 3).
    """

    bodies: np.ndarray
    p_BP: np.ndarray
    R_BF: np.ndarray


@dataclass(frozen=True)
class ForestDynamics:
    """Outputs of :meth:`KinematicForest.dynamics` (see :func:`forest_dynamics_kernel`).

    Free-DoF rows/columns of M and h are 0 here (the kernel leaves them to the caller).
    """

    M: np.ndarray
    h: np.ndarray
    J: np.ndarray
    Jdot_v: np.ndarray
    X_WP: np.ndarray


class KinematicForest:
    """Revolute/prismatic trees on the world or a floating base, from a float MultibodyPlant.

    See the module docstring for what is supported, the node frames and the array layout.
    Build with :meth:`from_plant`; call the kernels as
    ``forest_dynamics_kernel(*forest.arrays, q, v, pts.bodies, pts.p_BP, pts.R_BF, M, h, J,
    Jdot_v, X_WP)`` with ``pts = forest.points(frames, offsets)``.

    Attributes:
        nq: the plant's number of positions.
        nv: the plant's number of velocities.
        free_velocity_starts: v index of each free body's six velocities (the caller's DoFs).
        free_position_starts: q index of each free body's positions.
        forest_velocities: v indices of the forest DoFs (in node order; a floating base's 6).
        floating_velocity_starts: v index of each floating base's six velocities [ω; v_WBo].
        floating_position_starts: q index of each floating base's positions (its pose:
            :func:`free_body_pose_kernel` for a quaternion base).
        nodes_i: int node table (n × NODE_INT_SIZE).
        nodes_f: float node table (n × NODE_FLOAT_SIZE).
        gravity_W: g_W (3) [m/s²].
        work: the forest's own scratch array (n × WORK_SIZE).
    """

    def __init__(
        self,
        *,
        nq: int,
        nv: int,
        nodes_i: np.ndarray,
        nodes_f: np.ndarray,
        gravity_W: np.ndarray,
        free_velocity_starts: list[int],
        free_position_starts: list[int],
        body_nodes: dict[int, int],
        X_NB: dict[int, np.ndarray],
        free_bodies: dict[int, str],
        plant,
        context,
    ):
        self.nq, self.nv = nq, nv
        self.nodes_i, self.nodes_f = nodes_i, nodes_f
        self.gravity_W = gravity_W
        self.free_velocity_starts = free_velocity_starts
        self.free_position_starts = free_position_starts
        self.forest_velocities = np.array(
            [
                nodes_i[k, V_INDEX] + d
                for k in range(1, len(nodes_i))
                for d in range(6 if nodes_i[k, JOINT_TYPE] >= FLOATING else 1)
            ],
            dtype=np.int64,
        )
        floating = [k for k in range(1, len(nodes_i)) if nodes_i[k, JOINT_TYPE] >= FLOATING]
        self.floating_velocity_starts = [int(nodes_i[k, V_INDEX]) for k in floating]
        self.floating_position_starts = [int(nodes_i[k, Q_INDEX]) for k in floating]
        self._body_nodes = body_nodes
        self._X_NB = X_NB  # body index → 4×4 pose of the Drake body frame in its node frame
        self._free_bodies = free_bodies
        self._plant, self._context = plant, context  # for frames' X_BF (context parameters)
        self.work = self.workspace()

    @property
    def num_nodes(self) -> int:
        """Number of nodes (the world node 0 included)."""
        return self.nodes_i.shape[0]

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(nodes_i, nodes_f, gravity_W, work): the kernels' first four arguments."""
        return self.nodes_i, self.nodes_f, self.gravity_W, self.work

    def workspace(self) -> np.ndarray:
        """A new scratch array for the kernels (one per thread)."""
        return np.zeros((self.num_nodes, WORK_SIZE))

    # -- extraction ---------------------------------------------------------------------------
    @staticmethod
    def from_plant(plant, context=None, *, include_damping: bool = False) -> KinematicForest:
        """Extracts the forest of a finalized float ``MultibodyPlant``.

        The topology walk is :func:`primo.systems.dynamics.forest_topology.forest_tables`.

        Args:
            plant: a finalized ``MultibodyPlant_[float]``.
            context: a context of ``plant`` whose parameters (inertias, frame offsets, damping,
                rotor inertias) are used; default: the plant's default context.
            include_damping: add the joints' viscous damping to h (h = C v − τ_g + D v);
                otherwise damping ≠ 0 on a forest joint is refused.

        Raises:
            UnsupportedForestError: naming the joint, body or force element outside the
                supported set (module docstring).
        """
        return KinematicForest(**forest_tables(plant, context, include_damping=include_damping))

    # -- bodies, frames and points ------------------------------------------------------------
    def body_index(self, body) -> int:
        """The forest node of a Drake ``body`` (its welded-to moving ancestor's; 0 if static).

        Raises:
            UnsupportedForestError: ``body`` is a free body (its motion is the caller's) or a
                body of another plant.
        """
        if body.GetParentPlant() is not self._plant:
            raise UnsupportedForestError(body_label(body), "is a body of another plant")
        index = int(body.index())
        if index in self._free_bodies:
            raise UnsupportedForestError(
                body_label(body), "is a free body; its DoFs are not part of the forest"
            )
        return self._body_nodes[index]

    def _X_NF(self, frame) -> tuple[int, np.ndarray]:
        body = frame.body()
        node = self.body_index(body)
        X_BF = frame.CalcPoseInBodyFrame(self._context).GetAsMatrix4()
        return node, self._X_NB[int(body.index())] @ X_BF

    def point(self, frame, p_FoP_F=(0.0, 0.0, 0.0)) -> tuple[int, np.ndarray]:
        """(node, p_NP [m]): the point P at ``p_FoP_F`` in the Drake ``frame`` F.

        Works for body frames, fixed offset frames and frames of welded bodies; a frame on a
        world-static body gives node 0 (P is then fixed in the world).
        """
        node, X_NF = self._X_NF(frame)
        p_NP = X_NF[:3, :3] @ np.asarray(p_FoP_F, dtype=float).reshape(3) + X_NF[:3, 3]
        return node, p_NP

    def rotation(self, frame) -> tuple[int, np.ndarray]:
        """(node, R_NF): the orientation of the Drake ``frame`` F in its node frame N."""
        node, X_NF = self._X_NF(frame)
        return node, X_NF[:3, :3].copy()

    def points(self, frames: Sequence, offsets: Sequence | None = None) -> ForestPoints:
        """The kernels' point arguments for ``frames`` and points ``offsets`` (p_FoP_F) [m].

        ``offsets`` defaults to the frames' origins.
        """
        if offsets is None:
            offsets = [(0.0, 0.0, 0.0)] * len(frames)
        if len(offsets) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(offsets)} offsets")
        b = len(frames)
        bodies = np.zeros(b, dtype=np.int64)
        p_BP = np.zeros((b, 3))
        R_BF = np.zeros((b, 3, 3))
        for k, (frame, offset) in enumerate(zip(frames, offsets)):
            bodies[k], p_BP[k] = self.point(frame, offset)
            R_BF[k] = self.rotation(frame)[1]
        return ForestPoints(bodies, p_BP, R_BF)

    # -- convenience wrappers (allocate their outputs; the hot path calls a kernel) -----------
    def _check_state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(q, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        if q.shape != (self.nq,) or v.shape != (self.nv,):
            raise ValueError(
                f"kinematic forest: q must have shape ({self.nq},) and v ({self.nv},); got "
                f"{q.shape} and {v.shape}"
            )
        return q, v

    def dynamics(self, q, v, points: ForestPoints) -> ForestDynamics:
        """M, h, J, J̇v and X_WP at (q, v) by :func:`forest_dynamics_kernel`."""
        q, v = self._check_state(q, v)
        b = len(points.bodies)
        out = ForestDynamics(
            M=np.zeros((self.nv, self.nv)),
            h=np.zeros(self.nv),
            J=np.zeros((3 * b, self.nv)),
            Jdot_v=np.zeros(3 * b),
            X_WP=np.zeros((b, 3, 4)),
        )
        forest_dynamics_kernel(
            *self.arrays,
            q,
            v,
            points.bodies,
            points.p_BP,
            points.R_BF,
            out.M,
            out.h,
            out.J,
            out.Jdot_v,
            out.X_WP,
        )
        return out

    def kinematics(self, q, v, points: ForestPoints) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_WP (b × 3) [m], v_WP (b × 3) [m/s], R_WF (b × 3 × 3)) by forest_points_kernel."""
        q, v = self._check_state(q, v)
        b = len(points.bodies)
        p_WP, v_WP, R_WF = np.zeros((b, 3)), np.zeros((b, 3)), np.zeros((b, 3, 3))
        forest_points_kernel(
            *self.arrays, q, v, points.bodies, points.p_BP, points.R_BF, p_WP, v_WP, R_WF
        )
        return p_WP, v_WP, R_WF

    def _fixed_base_terms(self, q, what: str) -> np.ndarray:
        """Runs the dynamics kernel at (q, v = 0) (no points); refuses floating bases."""
        if self.floating_velocity_starts:
            raise UnsupportedForestError("floating base", f"{what} is for fixed-base forests")
        q, v = self._check_state(q, np.zeros(self.nv))
        empty = np.zeros((0, 3))
        forest_dynamics_kernel(
            *self.arrays,
            q,
            v,
            np.zeros(0, dtype=np.int64),
            empty,
            np.zeros((0, 3, 3)),
            np.zeros((self.nv, self.nv)),
            np.zeros(self.nv),
            np.zeros((0, self.nv)),
            np.zeros(0),
            np.zeros((0, 3, 4)),
        )
        return q

    def gravity_jacobian(self, q) -> np.ndarray:
        """∂g/∂q (nv × nv) of g = −τ_g at q by :func:`forest_gravity_jacobian_kernel`.

        Raises:
            UnsupportedForestError: the forest has a floating base.
        """
        self._fixed_base_terms(q, "the gravity Jacobian")
        H = np.zeros((self.nv, self.nv))
        forest_gravity_jacobian_kernel(self.nodes_i, self.gravity_W, self.work, H)
        return H

    def centroidal_momentum(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(A_G (6 × nv), p_WC (3) [m]) at q by :func:`forest_centroidal_kernel`.

        Raises:
            UnsupportedForestError: the forest has a floating base.
        """
        self._fixed_base_terms(q, "the centroidal momentum matrix")
        A, p_WC = np.zeros((6, self.nv)), np.zeros(3)
        forest_centroidal_kernel(self.nodes_i, self.nodes_f, self.work, A, p_WC)
        return A, p_WC
