"""A time-optimal joint-space reference through waypoints, parameterized by toppra.

:class:`ToppraTrajectorySource` times a joint-space path through waypoints under velocity and
acceleration limits (optionally joint-torque limits through an inverse-dynamics function),
computed by toppra at construction. Like every reference source it has three output ports of
size n: ``position`` (q_des [rad or m], or x_des [m] in task space), ``velocity`` (its time
derivative) and ``acceleration`` (its second time derivative), so a controller's reference
inputs can be wired to any of them. Float-only (toppra works on doubles).
"""

from __future__ import annotations

import numpy as np
import toppra as ta
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError, TrajectoryGenerationError
from primo.systems.sources.reference_arguments import _scalar, _vector

__all__ = ["ToppraTrajectorySource"]


class ToppraTrajectorySource(LeafSystem):
    """A time-optimal joint-space trajectory through waypoints, parameterized by toppra.

    At construction, the waypoints are interpolated by a cubic spline q(s) (toppra's
    ``SplineInterpolator``, not-a-knot) over the path parameter s ∈ [0, 1] spaced by cumulative
    chord length, and TOPP-RA computes the fastest s(t) from rest to rest subject to
    |q̇_j| ≤ max_velocity_j and |q̈_j| ≤ max_acceleration_j (``ParametrizeConstAccel``, which
    keeps the limits between grid points better than the spline re-parameterization).

    Optionally also |τ_j| ≤ max_torque_j with τ = ``inverse_dynamics(q, q̇, q̈)``: toppra's
    ``toppra.constraint.JointTorqueConstraint``, a second-order constraint in the sense of
    Pham & Pham, "A New Approach to Time-Optimal Path Parameterization Based on Reachability
    Analysis", IEEE T-RO 34(3), 2018. Along the path q(s) it writes the torque as
    τ(s) = a(s) s̈ + b(s) ṡ² + c(s) with c = ID(q, 0, 0) (the static torque: gravity),
    a = ID(q, 0, q′) − c (the inertia M(q) q′) and b = ID(q, q′, q″) − c (M q″ plus the
    Coriolis/centrifugal term C(q, q′) q′), so for the rigid-body inverse dynamics
    τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) the whole torque is limited, gravity included. It assumes
    the velocity-dependent part of ``inverse_dynamics`` is quadratic in q̇ (no viscous
    friction; toppra's Coulomb-friction term ``fs_coef`` is zero here). The constraint is
    imposed with toppra's ``Interpolation`` discretization (at both ends of every grid
    interval), like the acceleration constraint.

    The outputs evaluate q(s(t − start_time)) and its first two time derivatives at the context
    time; before ``start_time`` the first waypoint is held and after the end the last one, with
    zero velocity and acceleration. Float-only (toppra works on doubles).

    .. pydrake_system::

        name: ToppraTrajectorySource
        output_ports:
        - position
        - velocity
        - acceleration

    Args:
        waypoints: array (m, n), m ≥ 2 waypoints in path order [rad or m]; consecutive waypoints
            must differ.
        max_velocity: the velocity limits (size n, or a scalar for all) [unit/s], > 0.
        max_acceleration: the acceleration limits (size n, or a scalar) [unit/s²], > 0.
        start_time: the time at which the motion starts [s].
        gridpoints: optional number of TOPP-RA grid points (default: toppra's automatic choice).
        inverse_dynamics: optional ``(q, q̇, q̈) -> τ`` (arrays of size n) [N·m], e.g. the
            ``MultibodyPlant.CalcInverseDynamics`` of the robot with gravity; given together
            with ``max_torque``.
        max_torque: the torque limits (size n, or a scalar) [N·m], > 0, with
            ``inverse_dynamics``.

    Raises:
        ConfigError: waypoints of the wrong shape or non-finite, repeated consecutive waypoints,
            limits ≤ 0 or of the wrong size, only one of ``inverse_dynamics`` / ``max_torque``.
        TrajectoryGenerationError: toppra found no feasible parameterization (e.g. torque limits
            below the gravity torque somewhere on the path).
    """

    def __init__(
        self,
        waypoints,
        *,
        max_velocity,
        max_acceleration,
        start_time: float = 0.0,
        gridpoints: int | None = None,
        inverse_dynamics=None,
        max_torque=None,
    ):
        super().__init__()
        waypoints = np.asarray(waypoints, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[0] < 2 or waypoints.shape[1] < 1:
            raise ConfigError(
                f"waypoints must be an array (m >= 2, n >= 1), got shape {waypoints.shape}",
                key="waypoints",
                value=waypoints,
            )
        if not np.all(np.isfinite(waypoints)):
            raise ConfigError("waypoints must be finite", key="waypoints", value=waypoints)
        self._waypoints = waypoints.copy()
        m, n = waypoints.shape
        self._n = n
        self._max_velocity = _vector(max_velocity, n, "max_velocity", positive=True)  # [unit/s]
        self._max_acceleration = _vector(
            max_acceleration, n, "max_acceleration", positive=True
        )  # [unit/s²]
        self._start_time = _scalar(start_time, "start_time")  # [s]
        chords = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
        if np.any(chords <= 1e-12):
            raise ConfigError(
                f"consecutive waypoints must differ; repeated at indices "
                f"{np.flatnonzero(chords <= 1e-12).tolist()}",
                key="waypoints",
                value=waypoints,
            )
        s_waypoints = np.concatenate([[0.0], np.cumsum(chords)]) / np.sum(chords)
        self._path = ta.SplineInterpolator(s_waypoints, waypoints)
        self._s_waypoints = s_waypoints
        constraints = [
            ta.constraint.JointVelocityConstraint(
                np.stack([-self._max_velocity, self._max_velocity], axis=1)
            ),
            ta.constraint.JointAccelerationConstraint(
                np.stack([-self._max_acceleration, self._max_acceleration], axis=1)
            ),
        ]
        if (inverse_dynamics is None) != (max_torque is None):
            raise ConfigError(
                "inverse_dynamics and max_torque must be given together",
                key="max_torque" if max_torque is None else "inverse_dynamics",
            )
        self._max_torque = None
        if max_torque is not None:
            if not callable(inverse_dynamics):
                raise ConfigError(
                    "inverse_dynamics must be a callable (q, q̇, q̈) -> τ",
                    key="inverse_dynamics",
                    value=inverse_dynamics,
                )
            self._max_torque = _vector(max_torque, n, "max_torque", positive=True)  # [N·m]
            constraints.append(
                ta.constraint.JointTorqueConstraint(
                    inverse_dynamics,
                    np.stack([-self._max_torque, self._max_torque], axis=1),
                    np.zeros(n),  # no Coulomb friction
                    discretization_scheme=ta.constraint.DiscretizationType.Interpolation,
                )
            )
        grid = None
        if gridpoints is not None:
            if int(gridpoints) != gridpoints or gridpoints < 2:
                raise ConfigError(
                    f"gridpoints must be an integer >= 2, got {gridpoints!r}",
                    key="gridpoints",
                    value=gridpoints,
                )
            grid = np.linspace(0.0, 1.0, int(gridpoints))
        algorithm = ta.algorithm.TOPPRA(
            constraints, self._path, gridpoints=grid, parametrizer="ParametrizeConstAccel"
        )
        name = "ToppraTrajectorySource"
        try:
            trajectory = algorithm.compute_trajectory(0.0, 0.0)
        except Exception as error:  # toppra raises assorted errors from its solvers.
            raise TrajectoryGenerationError(name, "toppra", type(error).__name__, str(error))
        if trajectory is None:
            raise TrajectoryGenerationError(
                name, "toppra", "infeasible", "compute_trajectory returned None"
            )
        self._trajectory = trajectory
        self._duration = float(trajectory.duration)  # [s]
        if not np.isfinite(self._duration) or self._duration <= 0.0:
            raise TrajectoryGenerationError(
                name, "toppra", "bad duration", f"duration = {self._duration}"
            )

        self._position = self.DeclareVectorOutputPort(
            "position", n, self._calc_position, prerequisites_of_calc={self.time_ticket()}
        )
        self._velocity = self.DeclareVectorOutputPort(
            "velocity", n, self._calc_velocity, prerequisites_of_calc={self.time_ticket()}
        )
        self._acceleration = self.DeclareVectorOutputPort(
            "acceleration", n, self._calc_acceleration, prerequisites_of_calc={self.time_ticket()}
        )

    def duration(self) -> float:
        """The duration of the motion [s] (from ``start_time`` to rest at the last waypoint)."""
        return self._duration

    @property
    def start_time(self) -> float:
        """The time at which the motion starts [s]."""
        return self._start_time

    def waypoints(self) -> np.ndarray:
        """The waypoints, array (m, n)."""
        return self._waypoints.copy()

    def max_velocity(self) -> np.ndarray:
        """The velocity limits (size n) [unit/s]."""
        return self._max_velocity.copy()

    def max_acceleration(self) -> np.ndarray:
        """The acceleration limits (size n) [unit/s²]."""
        return self._max_acceleration.copy()

    def max_torque(self) -> np.ndarray | None:
        """The torque limits (size n) [N·m], or None without a torque constraint."""
        return None if self._max_torque is None else self._max_torque.copy()

    def get_position_output_port(self):
        """Returns the ``position`` output port."""
        return self._position

    def get_velocity_output_port(self):
        """Returns the ``velocity`` output port."""
        return self._velocity

    def get_acceleration_output_port(self):
        """Returns the ``acceleration`` output port."""
        return self._acceleration

    def evaluate(self, t: float, order: int | None = None):
        """Returns (q, q̇, q̈) at time t [s], or only the derivative ``order`` (0, 1 or 2).

        Outside the motion (before ``start_time``, after the end) the first/last waypoint is
        held with zero velocity and acceleration.
        """
        if order is None:
            return tuple(self.evaluate(t, k) for k in range(3))
        tau = float(t) - self._start_time
        if order != 0 and (tau <= 0.0 or tau >= self._duration):
            return np.zeros(self._n)
        if tau <= 0.0:
            return self._waypoints[0].copy()
        if tau >= self._duration:
            return self._waypoints[-1].copy()
        evaluator = (self._trajectory.eval, self._trajectory.evald, self._trajectory.evaldd)[order]
        return np.asarray(evaluator(tau), dtype=float)

    def _calc_position(self, context, output):
        output.SetFromVector(self.evaluate(context.get_time(), 0))

    def _calc_velocity(self, context, output):
        output.SetFromVector(self.evaluate(context.get_time(), 1))

    def _calc_acceleration(self, context, output):
        output.SetFromVector(self.evaluate(context.get_time(), 2))
