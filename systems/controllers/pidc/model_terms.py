"""Model-term providers of the PIDC tick: M, h, object/pose-body poses and point-contact rows.

The PIDC controller (:mod:`primo.systems.controllers.pidc.controller`) chooses ONE provider at
construction (:func:`choose_model_terms`, the reason recorded); the stages of
:mod:`primo.systems.controllers.pidc.pipeline` after it are written once. Conventions of
:mod:`primo.systems.dynamics.model_terms`: M(q) v̇ + h(q, v) = τ + Σ JᵀF, h = C v − τ_g
(thesis eq. 2.9).

- :class:`DrakeModelTerms`: pydrake's calls through
  :class:`primo.systems.dynamics.model_terms.ModelTerms`, any scalar type (AutoDiffXd for
  ``Linearize``); the stages then run their scalar-generic implementations.
- :class:`FloatDrakeModelTerms`: pydrake's calls on the float plant with the float kernels of
  the stages: h = C v − τ_g in one inverse-dynamics call where that is exact, the object's pose
  shared by the object terms, the grasp rows and the pose task, and each point contact's rows
  from one spatial Jacobian and one bias acceleration.
- :class:`ForestModelTerms`: M, h and the point contacts' J, J̇v and poses in one numba call of
  :class:`primo.systems.dynamics.kinematic_forest.KinematicForest` (float only); the free
  object's M, h block comes from the ``object_model`` input (eqs. 5.13–5.14), so without that
  input the tick takes its :class:`FloatDrakeModelTerms` delegate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces

from primo.systems.controllers.pidc.contact import ContactError
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel, free_body_pose_kernel
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest

_KV = JacobianWrtVariable.kV


@dataclass(slots=True)
class TickTerms:
    """The model terms of one tick.

    Attributes:
        q, v: generalized positions (nq) and velocities (nv) [rad, m; rad/s, m/s].
        M, h: joint-space inertia (nv × nv) and h = C v − τ_g (nv) (thesis eq. 2.9).
        terms: the ModelTerms at this state for the scalar-generic stages (frame queries), or
            None (the forest: the plant context is not set).
        compiled: the stages' float kernels apply (a float provider).
        X_WO: [R_WO | p_WO] (3 × 4) of the object (float providers; None: no object).
        X_pose: the pose task's free body's [R | p] when the forest computed it, else None.
        rows: the forest's (J, J̇v, X_WP) of all point contacts, else None.
    """

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    h: np.ndarray
    terms: object | None
    compiled: bool
    X_WO: np.ndarray | None = None
    X_pose: np.ndarray | None = None
    rows: tuple | None = None


class DrakeModelTerms:
    """M, h from pydrake's calls on the controller's plant of any scalar type (generic stages).

    Args:
        terms: the controller's :class:`primo.systems.dynamics.model_terms.ModelTerms`.
        reason: why this provider was chosen (recorded for ``model_terms_reason``).
    """

    name = "drake"
    compiled = False

    def __init__(self, terms, reason: str):
        self._terms = terms
        self.reason = reason

    def evaluate(self, x, object_model_given: bool) -> TickTerms:
        """The terms at state x = [q; v] (``object_model_given`` is unused here)."""
        terms = self._terms
        terms.set_state(x)
        return TickTerms(terms.q(), terms.v(), terms.mass_matrix(), terms.h(), terms, False)


class FloatDrakeModelTerms:
    """M, h, the object pose and point-contact rows from pydrake's calls (float plant).

    Args:
        terms: the controller's ModelTerms (float plant and its context).
        object_body: the free object's body or None.
        contacts: (frame, offset p_FC [m]) per contact.
        need_positions: the contact poses are needed (grasp rows, centroid, radial normals).
        reason: why this provider was chosen.
    """

    name = "drake_float"
    compiled = True

    def __init__(self, terms, object_body, contacts, need_positions: bool, reason: str):
        plant = terms.plant
        self._terms, self._plant, self._context = terms, plant, terms.context
        self._nq = plant.num_positions()
        self._object_body = object_body
        self._contacts = contacts
        self._need_positions = need_positions
        self._world = plant.world_frame()
        self._no_positions = np.zeros((0, 3, 4))
        self._offsets = np.array([o for _, o in contacts], dtype=float).reshape(-1, 3)
        self.reason = reason
        # h = C v − τ_g in one inverse-dynamics call (v̇ = 0, the force elements' forces):
        # exact when gravity is the only force element and no joint has damping (the
        # force-element sum includes joint damping; CalcBiasTerm does not).
        self._h_forces = None
        if plant.num_force_elements() == 1 and not any(
            np.any(plant.get_joint(j).default_damping_vector()) for j in plant.GetJointIndices()
        ):
            self._h_forces = MultibodyForces(plant)
            self._zero_vdot = np.zeros(plant.num_velocities())

    def evaluate(self, x, object_model_given: bool) -> TickTerms:
        """The terms at state x = [q; v] (``object_model_given`` is unused here)."""
        plant, pc = self._plant, self._context
        plant.SetPositionsAndVelocities(pc, x)
        M = plant.CalcMassMatrix(pc)
        forces = self._h_forces
        if forces is not None:  # h = C v − τ_g (M v̇ + C v = τ_g + τ with v̇ = 0)
            plant.CalcForceElementsContribution(pc, forces)
            h = plant.CalcInverseDynamics(pc, self._zero_vdot, forces)
        else:
            h = plant.CalcBiasTerm(pc) - plant.CalcGravityGeneralizedForces(pc)
        X_WO = None
        if self._object_body is not None:
            X_WO = plant.EvalBodyPoseInWorld(pc, self._object_body).GetAsMatrix34()
        nq = self._nq
        return TickTerms(x[:nq], x[nq:], M, h, self._terms, True, X_WO)

    def point_rows(self, terms: TickTerms, index, all_active: bool):
        """(J (3b × nv), J̇v (3b), poses (b × 3 × 4) or empty, offsets p_FC) of the active points.

        One spatial Jacobian and one spatial bias acceleration per contact point; the poses
        [R_WF | p_WF] of the contact frames only when needed (offsets applied by the caller).
        """
        plant, pc, W = self._plant, self._context, self._world
        contacts = self._contacts if all_active else [self._contacts[i] for i in index]
        J_c = np.concatenate(
            [plant.CalcJacobianSpatialVelocity(pc, _KV, F, o, W, W)[3:] for F, o in contacts]
        )
        Jdot_c_v = np.concatenate(
            [
                plant.CalcBiasSpatialAcceleration(pc, _KV, F, o, W, W).translational()
                for F, o in contacts
            ]
        )
        poses = self._no_positions
        if self._need_positions:  # (b, 3, 4) = [R_WF | p_WF]
            poses = np.array([F.CalcPoseInWorld(pc).GetAsMatrix34() for F, _ in contacts])
        return J_c, Jdot_c_v, poses, self._offsets

    def pose_of(self, body) -> np.ndarray:
        """[R | p] (3 × 4) of ``body`` at the state of the last :meth:`evaluate`."""
        return self._plant.EvalBodyPoseInWorld(self._context, body).GetAsMatrix34()


class ForestModelTerms:
    """M, h, point-contact rows and free-body poses in one kinematic-forest call (float).

    Args:
        forest: the plant's KinematicForest.
        points: its compiled contact points (``forest.points(frames, offsets)``).
        object_q: q index of the free object's quaternion (−1: no object).
        pose_q: q index of the pose task's free body's quaternion when it is not the object.
        drake: the :class:`FloatDrakeModelTerms` delegate (ticks without ``object_model``).
        system_name: returns the controller's name (for the error messages).
        reason: why this provider was chosen.
    """

    name = "forest"
    compiled = True

    def __init__(self, forest, points, object_q, pose_q, drake, system_name, reason):
        self._forest, self._points = forest, points
        self._object_q, self._pose_q = object_q, pose_q
        self.drake = drake
        self.system_name = system_name
        self.reason = reason
        # Floating bases whose quaternion no pose computation checks (a zero one: NaN M, h).
        self._unchecked_q = [s for s in forest.floating_position_starts if s != pose_q]
        self._nv, self._nq = forest.nv, forest.nq
        self._B = len(points.bodies)
        self._zero_offsets = np.zeros((self._B, 3))

    def _pose(self, q, q_start, what):
        """[R | p] (3 × 4) of a quaternion free body from q (ContactError if zero)."""
        X = np.empty((3, 4))
        if free_body_pose_kernel(q, q_start, X):
            raise ContactError(
                f"system {self.system_name()!r}, port 'state': the {what}'s quaternion "
                f"{q[q_start : q_start + 4].tolist()} is zero or not finite"
            )
        return X

    def evaluate(self, x, object_model_given: bool) -> TickTerms:
        """The terms at x = [q; v]; the Drake delegate's when the object's block is unknown."""
        if self._object_q >= 0 and not object_model_given:
            return self.drake.evaluate(x, object_model_given)
        nq, nv, B = self._nq, self._nv, self._B
        q, v = x[:nq], x[nq:]
        M, h = np.zeros((nv, nv)), np.zeros(nv)
        J, Jdot_v, X_WP = np.empty((3 * B, nv)), np.empty(3 * B), np.empty((B, 3, 4))
        points = self._points
        forest_dynamics_kernel(
            *self._forest.arrays, q, v, points.bodies, points.p_BP, points.R_BF,
            M, h, J, Jdot_v, X_WP,
        )  # fmt: skip
        X_WO = X_pose = None
        for start in self._unchecked_q:
            self._pose(q, start, "floating base")
        if self._object_q >= 0:
            X_WO = self._pose(q, self._object_q, "object")
        if self._pose_q >= 0:
            X_pose = self._pose(q, self._pose_q, "pose body")
        return TickTerms(q, v, M, h, None, True, X_WO, X_pose, (J, Jdot_v, X_WP))

    def point_rows(self, terms: TickTerms, index, all_active: bool):
        """The active points' rows of :meth:`evaluate` (poses at the points: zero offsets)."""
        if terms.rows is None:  # the Drake delegate evaluated this tick
            return self.drake.point_rows(terms, index, all_active)
        J_c, Jdot_c_v, poses = terms.rows
        if not all_active:
            take = (3 * index[:, None] + np.arange(3)).reshape(-1)
            J_c, Jdot_c_v, poses = J_c[take], Jdot_c_v[take], poses[index]
        return J_c, Jdot_c_v, poses, self._zero_offsets

    def pose_of(self, body) -> np.ndarray:
        """[R | p] of ``body`` from Drake (the pose task's body when the forest has none)."""
        return self.drake.pose_of(body)


def world_quaternion_joint_q(plant, body) -> int:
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


def choose_model_terms(
    terms,
    *,
    compiled: str | None,
    object_body,
    object_uncoupled: bool,
    pose_body,
    pose_is_object: bool,
    joint_motion: bool,
    contacts,
    all_points: bool,
    need_positions: bool,
    system_name,
):
    """The provider of the controller's tick, with the reason of the choice (``.reason``).

    Args:
        terms: the controller's ModelTerms (its plant of scalar T and context).
        compiled: None when the float kernels apply, else why not (e.g. "AutoDiffXd scalar").
        object_body: the free object's body or None.
        object_uncoupled: no joint attaches the object (its block of M is its own).
        pose_body: the pose task's free body (its own frame) or None.
        pose_is_object: the pose body is the object.
        joint_motion: the motion mode is ``"joint"``.
        contacts: (frame, offset) per contact.
        all_points: every contact is a point.
        need_positions: the contact poses are needed (grasp rows, centroid, radial normals).
        system_name: returns the controller's name (error messages).

    Returns:
        A :class:`DrakeModelTerms`, :class:`FloatDrakeModelTerms` or :class:`ForestModelTerms`.
    """
    if compiled is not None:
        return DrakeModelTerms(terms, f"drake (generic stages): {compiled}")
    plant = terms.plant

    def drake(why):
        return FloatDrakeModelTerms(
            terms, object_body, contacts, need_positions, f"drake_float: {why}"
        )

    if not (all_points and contacts):
        return drake("the forest models point contacts only (and at least one)")
    if not (joint_motion or pose_body is not None):
        return drake("task motion queries Drake's frames (forest: joint or free-body pose only)")
    try:
        forest = KinematicForest.from_plant(plant)
    except UnsupportedForestError as error:
        return drake(f"not a kinematic forest the kernel models ({error})")
    free = list(forest.free_velocity_starts)
    object_q = pose_q = -1
    if free:
        if object_body is None or not object_uncoupled:
            return drake("a free body other than an uncoupled object")
        if free != [object_body.floating_velocities_start_in_v()]:
            return drake("a free body other than the object")
        object_q = world_quaternion_joint_q(plant, object_body)
        if object_q < 0:
            return drake("the object's free joint is not world → body frame")
    if pose_body is not None and not pose_is_object:
        pose_q = world_quaternion_joint_q(plant, pose_body)
        if pose_q < 0:
            return drake("the pose body's free joint is not world → body frame")
    points = forest.points([f for f, _ in contacts], [o for _, o in contacts])
    reason = "forest: plant is a kinematic forest of revolute/prismatic joints"
    if object_q >= 0:
        reason += " and the free object (its M, h block from object_model)"
    return ForestModelTerms(
        forest, points, object_q, pose_q, drake("the forest's delegate"), system_name, reason
    )


__all__ = [
    "DrakeModelTerms",
    "FloatDrakeModelTerms",
    "ForestModelTerms",
    "TickTerms",
    "choose_model_terms",
    "world_quaternion_joint_q",
]
