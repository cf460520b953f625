"""Rigid contacts in local coordinates: the constrained plant that ``Linearize`` can use.

One job: :class:`RigidGraspChart`, a LeafSystem simulating a robot whose contact points are
rigidly attached — to a free object (a grasp: the rigid-grasp constrained dynamics of thesis eqs.
2.36–2.37) or to the world (stance feet welded to the ground: J_c the points' translational
Jacobians in world, eq. 2.32; :func:`MakeStanceChart`) — M v̇ + h + J_cᵀλ = B u,
J_c v̇ + J̇_c v = 0 (eq. 2.9 and the KKT system of sec. 2.3), in coordinates of the constraint's
tangent space at an equilibrium. Drake cannot differentiate through the discrete SAP contact
solver, so a contact scenario's closed loop is linearized on this continuous chart instead (the
hand: :mod:`primo.diagrams.contact.linearization`, thesis sec. 5.4; ANYmal's stance:
:mod:`primo.diagrams.anymal.shaped_linearization`).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import plant_for_scalar
from primo.systems.controllers.pidc.contact import drake_to_thesis_rows, skew
from primo.systems.dynamics.model_terms import ModelTerms
from primo.systems.numerics import linalg


def _rigid_grasp_rows(terms, tips, offset, object_frame, T):
    """J_c (12 × nv) and J̇_c v of the fingertip points relative to the object (world rows).

    An implementation independent of :mod:`primo.systems.controllers.pidc.controller` (Drake's
    Jacobians of the object frame instead of the free-body selection), for the simulated
    constrained dynamics: row block i is J_i − J_O,v + S(p_i − p_O) J_O,ω (the relative point
    velocity of eq. 2.36 in world rows; S of eq. 2.34).
    """
    v = terms.v()
    p_O = terms.position(object_frame)
    J_O = drake_to_thesis_rows(terms.jacobian_spatial(object_frame))
    a_O = drake_to_thesis_rows(terms.jdot_v_spatial(object_frame))
    rows, bias = [], []
    for frame in tips:
        p = terms.position(frame, offset)
        J = terms.jacobian_translational(frame, offset)
        a = terms.jdot_v_translational(frame, offset)
        S = skew(p - p_O)
        r_dot = J @ v - J_O[:3] @ v
        rows.append(J - J_O[:3] + S @ J_O[3:])
        bias.append(a - a_O[:3] + S @ a_O[3:] + skew(r_dot) @ (J_O[3:] @ v))
    return np.concatenate(rows), np.concatenate(bias)


def world_point_rows(terms, points, offset):
    """J_c (3b × nv) and J̇_c v of points welded to the world (eq. 2.32, world rows)."""
    rows = [terms.jacobian_translational(frame, offset) for frame in points]
    bias = [terms.jdot_v_translational(frame, offset) for frame in points]
    return np.concatenate(rows), np.concatenate(bias)


def _constraint_rows(terms, points, offset, object_frame, T):
    """The chart's J_c, J̇_c v: relative to the object, or world-fixed (``object_frame`` None)."""
    if object_frame is None:
        return world_point_rows(terms, points, offset)
    return _rigid_grasp_rows(terms, points, offset, object_frame, T)


@TemplateSystem.define("RigidGraspChart_")
def RigidGraspChart_(T):
    """The scalar-type template of :class:`RigidGraspChart` (T: float, AutoDiffXd)."""

    class Impl(LeafSystem_[T]):
        """A robot with points rigidly attached to an object or the world, in local coordinates.

        The constrained dynamics (KKT: M v̇ + h + J_cᵀλ = Bu, J_c v̇ + J̇_c v = 0) written in
        coordinates z = [a; b] of the constraint's tangent space at the equilibrium x*:
        δθ = Z a (positions in velocity coordinates, the free body's rotation as a world
        rotation vector), v = Z b, Z an orthonormal basis of null(J_c(x*)). ż = [Zᵀ v; Zᵀ v̇]
        is exact to first order at x* (all Linearize needs) and removes the quaternion-norm
        and constraint-violation directions (structural zero eigenvalues of the full-state
        linearization). The model has one quaternion free body (``base_frame``'s: the hand's
        object, ANYmal's base); every other joint has one position and one velocity.

        .. pydrake_system::

            name: RigidGraspChart
            input_ports:
            - actuation
            output_ports:
            - state

        Args:
            model: the RobotModel (a float plant with one free body).
            x_star: the equilibrium state x* = [q*; v*] of the float plant.
            fingertips: task-frame names of the attached points' frames (fingertips, feet).
            fingertip_point: the attached point p_FP in each of those frames F [m].
            object_frame: task-frame name of the object's body frame the points are attached
                to (rows of eq. 2.36); None: the points are welded to the world (eq. 2.32).
            base_frame: task-frame name of a frame of the free body whose rotation the chart
                parametrizes (None: ``object_frame``).
        """

        def _construct(
            self,
            model,
            x_star,
            *,
            fingertips,
            fingertip_point,
            object_frame="object",
            base_frame=None,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self._model, self._x_star = model, np.asarray(x_star, float)
            self._fingertips = tuple(fingertips)
            self._fingertip_point = np.asarray(fingertip_point, dtype=float)
            self._object_frame, self._base_frame = object_frame, base_frame
            plant_f = model.plant
            self._plant = plant_for_scalar(plant_f, T)
            self._context = self._plant.CreateDefaultContext()
            self._terms = ModelTerms(self._plant, self._context)
            self._tips = [self._plant.get_frame(model.frame(f).index()) for f in self._fingertips]
            self._object = (
                None
                if object_frame is None
                else self._plant.get_frame(model.frame(object_frame).index())
            )
            body = model.frame(object_frame if base_frame is None else base_frame).body()
            self._qs, self._vs = (
                body.floating_positions_start(),
                (body.floating_velocities_start_in_v()),
            )
            nq, nv = plant_f.num_positions(), plant_f.num_velocities()
            self.nq, self.nv = nq, nv
            # the other joints' (1-DoF) positions and velocities, in the same order
            qs, vs = self._qs, self._vs
            self._joint_q = np.r_[0:qs, qs + 7 : nq].astype(int)
            self._joint_v = np.r_[0:vs, vs + 6 : nv].astype(int)
            # Z from the float plant at x*.
            context = plant_f.CreateDefaultContext()
            plant_f.SetPositionsAndVelocities(context, self._x_star)
            J_c, _ = _constraint_rows(
                ModelTerms(plant_f, context),
                [model.frame(f) for f in self._fingertips],
                self._fingertip_point,
                None if object_frame is None else model.frame(object_frame),
                float,
            )
            _, s, Vt = np.linalg.svd(J_c)
            rank = int(np.sum(s > 1e-9 * s[0]))
            self._Z = Vt[rank:].T  # nv × (nv − rank)
            self._B = plant_f.MakeActuationMatrix()
            k = self._Z.shape[1]
            self.DeclareContinuousState(2 * k)
            self._u = self.DeclareVectorInputPort("actuation", plant_f.num_actuators())
            self.DeclareVectorOutputPort(
                "state", nq + nv, self._calc_state, {self.all_state_ticket()}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._model,
                other._x_star,
                fingertips=other._fingertips,
                fingertip_point=other._fingertip_point,
                object_frame=other._object_frame,
                base_frame=other._base_frame,
                converter=converter,
            )

        def _x(self, context):
            z = context.get_continuous_state_vector().CopyToVector()
            k = self._Z.shape[1]
            d_theta, v = self._Z @ z[:k], self._Z @ z[k:]
            q = np.array(self._x_star[: self.nq], dtype=z.dtype) + 0.0 * z[0]
            qs, vs = self._qs, self._vs
            arm, arm_v = self._joint_q, self._joint_v
            q[arm] = q[arm] + d_theta[arm_v]
            w = d_theta[vs : vs + 3]
            q0 = self._x_star[qs : qs + 4]
            dq = np.array([1.0 + 0.0 * w[0], 0.5 * w[0], 0.5 * w[1], 0.5 * w[2]])
            dq = dq / np.sqrt(dq @ dq)
            a0, a1, a2, a3 = dq
            b0, b1, b2, b3 = q0
            q[qs : qs + 4] = [
                a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
            ]
            q[qs + 4 : qs + 7] = q[qs + 4 : qs + 7] + d_theta[vs + 3 : vs + 6]
            return np.concatenate([q, v]), z

        def _calc_state(self, context, output):
            output.SetFromVector(self._x(context)[0])

        def DoCalcTimeDerivatives(self, context, derivatives):
            x, z = self._x(context)
            terms = self._terms
            terms.set_state(x)
            M, h = terms.mass_matrix(), terms.h()
            J_c, Jdot_v = _constraint_rows(
                terms, self._tips, self._fingertip_point, self._object, T
            )
            u = self._u.Eval(context)
            m = J_c.shape[0]
            zero = np.zeros((m, m)) if T is float else np.full((m, m), 0.0 * z[0])
            K = np.block([[M, J_c.T], [J_c, zero]])
            rhs = np.concatenate([self._B @ u - h, -Jdot_v])
            vdot = linalg.solve(K, rhs)[: self.nv]
            derivatives.get_mutable_vector().SetFromVector(
                np.concatenate([self._Z.T @ x[self.nq :], self._Z.T @ vdot])
            )

    return Impl


RigidGraspChart = RigidGraspChart_[None]


def MakeStanceChart(model, x_star, feet, *, base_frame: str = "base", foot_point=(0.0, 0.0, 0.0)):
    """A legged robot's :class:`RigidGraspChart` with its stance feet welded to the ground.

    The stance constraint J_c v = 0 of eq. 2.32 with J_c the feet points' translational
    Jacobians in world (3 rows per foot; no object), the base's rotation as the chart's
    rotation vector.

    Args:
        model: the RobotModel (a floating base; every leg joint 1-DoF).
        x_star: the equilibrium state x* = [q*; v*].
        feet: task-frame names of the stance feet (e.g. ``("RF_FOOT", "LH_FOOT", "RH_FOOT")``).
        base_frame: task-frame name of the floating base's frame.
        foot_point: the welded point p_FP in each foot frame F [m].
    """
    return RigidGraspChart(
        model,
        x_star,
        fingertips=tuple(feet),
        fingertip_point=foot_point,
        object_frame=None,
        base_frame=base_frame,
    )
