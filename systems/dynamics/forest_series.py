"""A point's world position, velocity and acceleration over many samples in one compiled call.

Scoring a finished goal simulation (thesis eqs. 3.5/3.6) needs the end-effector point P's
position x = p_WP(q), velocity ẋ = J_P(q) v and acceleration ẍ = J_P(q) v̇ + J̇_P v at every
logged sample. Asked of Drake, that is one to three pydrake calls per sample (≈ 50 µs for
COMAN's 11 joints: 0.35 s for a 7 s goal logged at 1 ms). :func:`point_series` gives the same
series from the kinematic forest (:mod:`primo.systems.dynamics.kinematic_forest`) in one call
over all samples: per sample the forest's forward kinematics
(:func:`~primo.systems.dynamics.forest_kernels.forest_points_kernel`, positions only) or its
dynamics pass (:func:`~primo.systems.dynamics.forest_kernels.forest_dynamics_kernel`, for J_P
and J̇_P v). :func:`drake_point_series` is the same series from Drake's ``CalcPointsPositions``
/ ``CalcJacobianTranslationalVelocity`` / ``CalcBiasTranslationalAcceleration``, sample by
sample: for plants outside the forest, and the tests' reference (the two agree to rounding,
tests/test_forest_series.py: 1e-12).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from primo.systems.core.errors import ConfigError, ModelError
from primo.systems.dynamics.forest_kernels import forest_dynamics_kernel, forest_points_kernel
from primo.systems.dynamics.kinematic_forest import ForestPoints, KinematicForest
from primo.systems.numerics.jit import jit

__all__ = ["drake_point_series", "point_series"]


@jit
def point_positions_kernel(nodes_i, nodes_f, gravity_W, work, Q, bodies, p_BP, R_BF, x_out):
    """x_out[k] = p_WP(Q[k]) [m] for every sample k (Q: samples × nq; one point)."""
    v = np.zeros(Q.shape[1])  # positions only (a fixed base: nv = nq)
    p_WP, v_WP, R_WF = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3, 3))
    for k in range(Q.shape[0]):
        forest_points_kernel(
            nodes_i, nodes_f, gravity_W, work, Q[k], v, bodies, p_BP, R_BF, p_WP, v_WP, R_WF
        )
        x_out[k, :] = p_WP[0]


@jit
def point_motion_kernel(
    nodes_i, nodes_f, gravity_W, work, Q, V, A, with_acceleration, bodies, p_BP, R_BF,
    x_out, xd_out, xdd_out,
):  # fmt: skip
    """The point's position, velocity and acceleration at every sample k (one point).

    x = p_WP [m], ẋ = J_P v [m/s] and (``with_acceleration``) ẍ = J_P v̇ + J̇_P v [m/s²], with
    J_P and J̇_P v from the forest's dynamics pass; Q, V, A: samples × nq / nv.
    """
    nv = V.shape[1]
    M, h = np.zeros((nv, nv)), np.zeros(nv)
    J, Jdot_v, X_WP = np.zeros((3, nv)), np.zeros(3), np.zeros((1, 3, 4))
    for k in range(Q.shape[0]):
        forest_dynamics_kernel(
            nodes_i, nodes_f, gravity_W, work, Q[k], V[k], bodies, p_BP, R_BF,
            M, h, J, Jdot_v, X_WP,
        )  # fmt: skip
        for r in range(3):
            x_out[k, r] = X_WP[0, r, 3]
            velocity = 0.0
            for j in range(nv):
                velocity += J[r, j] * V[k, j]
            xd_out[k, r] = velocity
            if with_acceleration:
                acceleration = Jdot_v[r]
                for j in range(nv):
                    acceleration += J[r, j] * A[k, j]
                xdd_out[k, r] = acceleration


def point_series(
    forest: KinematicForest,
    points: ForestPoints,
    q: np.ndarray,
    v: np.ndarray | None = None,
    vdot: np.ndarray | None = None,
):
    """p_WP (and ṗ_WP = J_P v, p̈_WP = J_P v̇ + J̇_P v) of one point over samples (columns).

    Args:
        forest: a fixed-base forest (nq = nv, no free bodies).
        points: one point (``forest.points([frame], [p_FoP_F])``).
        q: positions, nq × samples [rad].
        v: velocities, nv × samples [rad/s] (``None``: positions only).
        vdot: accelerations, nv × samples [rad/s²] (needs ``v``).

    Returns:
        x (3 × samples) [m]; with ``v``: (x, ẋ) [m, m/s]; with ``vdot``: (x, ẋ, ẍ) [m/s²].

    Raises:
        ConfigError: not one point, ``vdot`` without ``v``, or arrays of the wrong shapes.
        ModelError: a forest with a floating base or free bodies.
    """
    if points.bodies.size != 1:
        raise ConfigError(
            f"point_series takes one point, got {points.bodies.size}",
            key="points",
            value=points.bodies.size,
        )
    if forest.nq != forest.nv or forest.free_velocity_starts or forest.floating_velocity_starts:
        raise ModelError("point_series needs a fixed-base forest (nq = nv, no free DoFs)")
    q = np.asarray(q, dtype=float)
    if q.ndim != 2:
        raise ConfigError(
            f"point_series: q must be nq × samples (2-D), got shape {q.shape}",
            key="q",
            value=q.shape,
        )
    Q = np.ascontiguousarray(q.T)
    samples = Q.shape[0]
    shapes = [("q", Q, forest.nq)]
    V = A = None
    if v is not None:
        V = np.ascontiguousarray(np.asarray(v, dtype=float).T)
        shapes.append(("v", V, forest.nv))
    if vdot is not None:
        if v is None:
            raise ConfigError("point_series: vdot needs v", key="v", value=None)
        A = np.ascontiguousarray(np.asarray(vdot, dtype=float).T)
        shapes.append(("vdot", A, forest.nv))
    for name, array, rows in shapes:
        if array.ndim != 2 or array.shape != (samples, rows):
            raise ConfigError(
                f"point_series: {name} must be {rows} × {samples}, got {array.T.shape}",
                key=name,
                value=array.T.shape,
            )
    x = np.zeros((samples, 3))
    point = (points.bodies, points.p_BP, np.ascontiguousarray(points.R_BF))
    if V is None:
        point_positions_kernel(*forest.arrays, Q, *point, x)
        return x.T
    xd, xdd = np.zeros((samples, 3)), np.zeros((samples, 3))
    with_acceleration = A is not None
    A = A if with_acceleration else np.zeros((samples, forest.nv))
    point_motion_kernel(*forest.arrays, Q, V, A, with_acceleration, *point, x, xd, xdd)
    return (x.T, xd.T, xdd.T) if with_acceleration else (x.T, xd.T)


def drake_point_series(
    plant,
    frame,
    p_FoP_F,
    q: np.ndarray,
    v: np.ndarray | None = None,
    vdot: np.ndarray | None = None,
):
    """:func:`point_series` from Drake's own kinematics, one sample at a time (module docstring).

    Args:
        plant: a float ``MultibodyPlant``.
        frame: the Drake frame F the point is fixed in.
        p_FoP_F: the point in F [m].
        q: positions, nq × samples [rad].
        v: velocities, nv × samples [rad/s] (``None``: positions only).
        vdot: accelerations, nv × samples [rad/s²] (needs ``v``).

    Returns:
        As :func:`point_series`.
    """
    context, world = plant.CreateDefaultContext(), plant.world_frame()
    p_FoP_F = np.asarray(p_FoP_F, dtype=float).reshape(3, 1)
    xs, xds, xdds = [], [], []
    for k in range(q.shape[1]):
        plant.SetPositions(context, q[:, k])
        xs.append(plant.CalcPointsPositions(context, frame, p_FoP_F, world)[:, 0])
        if v is None:
            continue
        plant.SetVelocities(context, v[:, k])
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, p_FoP_F, world, world
        )
        xds.append(J @ v[:, k])
        if vdot is not None:
            bias = plant.CalcBiasTranslationalAcceleration(
                context, JacobianWrtVariable.kV, frame, p_FoP_F, world, world
            )[:, 0]
            xdds.append(J @ vdot[:, k] + bias)
    x = np.array(xs).reshape(-1, 3).T
    if v is None:
        return x
    xd = np.array(xds).reshape(-1, 3).T
    return (x, xd, np.array(xdds).reshape(-1, 3).T) if vdot is not None else (x, xd)
