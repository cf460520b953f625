"""Trajectory sources: reference position, velocity and acceleration for the controllers.

Every source here has the same three output ports, each of size n:

- ``position``: the desired position (q_des [rad or m], or x_des [m] in task space),
- ``velocity``: its time derivative (q̇_des / ẋ_des),
- ``acceleration``: its second time derivative (q̈_des / ẍ_des),

so a controller's reference inputs can be wired to any of them.

The sources:

- :class:`RuckigTrajectorySource`: online, jerk-limited point-to-point motion computed by the
  ruckig library (re-targetable through an input port, or following a time schedule of targets).
- :class:`ToppraTrajectorySource`: a time-optimal parameterization of a joint-space path through
  waypoints under velocity and acceleration limits (optionally joint-torque limits through an
  inverse-dynamics function), computed by toppra at construction.
- :class:`MinimumJerkSource` and :class:`CircleSource`: closed-form references, templated on the
  scalar type so that Drake's ``ToAutoDiffXd()`` / ``Linearize`` can use them.
- :func:`MakeTabulatedReference`: any of them (or a Diagram of them) sampled once into Drake's
  compiled ``TrajectorySource`` systems — exact at the knots, no Python per simulation step.

The ruckig and toppra sources are float-only (they call compiled libraries that work on doubles).
"""

from __future__ import annotations

import atexit
import weakref
from collections.abc import Sequence

import numpy as np
import toppra as ta
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import cos, sin
from pydrake.systems.framework import EventStatus, LeafSystem, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Trajectory

from primo.systems.core.errors import (
    ConfigError,
    NonFiniteInputError,
    PortSizeError,
    TrajectoryGenerationError,
)

__all__ = [
    "MakeTabulatedReference",
    "CircleSource",
    "CircleSource_",
    "MinimumJerkSource",
    "MinimumJerkSource_",
    "RuckigTrajectorySource",
    "ToppraTrajectorySource",
    "TrajectoryGenerationError",
]


def _vector(value, n: int | None, key: str, *, positive: bool = False) -> np.ndarray:
    """Returns ``value`` as a finite float vector of size n (a scalar is broadcast), or raises."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0 and n is not None:
        array = np.full(n, float(array))
    if array.ndim != 1 or (n is not None and array.size != n):
        raise ConfigError(
            f"{key} must be a vector of size {n}, got shape {array.shape}", key=key, value=value
        )
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{key} must be finite, got {array}", key=key, value=value)
    if positive and not np.all(array > 0.0):
        raise ConfigError(f"{key} must be > 0 componentwise, got {array}", key=key, value=value)
    return array


def _scalar(value, key: str, *, positive: bool = False) -> float:
    """Returns ``value`` as a finite float (> 0 if asked), or raises ConfigError."""
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{key} must be a number, got {value!r}", key=key, value=value) from error
    if not np.isfinite(number) or (positive and number <= 0.0):
        raise ConfigError(
            f"{key} must be finite{' and > 0' if positive else ''}, got {number}",
            key=key,
            value=value,
        )
    return number


# --------------------------------------------------------------------------------------------
# ruckig
# --------------------------------------------------------------------------------------------


# Drake keeps Python systems of a built diagram alive until interpreter shutdown, after which
# nanobind (ruckig's binding) reports the still-referenced ruckig objects as leaks. Releasing them
# in an atexit hook (which runs before the module teardown) keeps the exit quiet.
_LIVE_RUCKIG_SOURCES: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _release_ruckig_objects() -> None:
    for source in list(_LIVE_RUCKIG_SOURCES):
        source._ruckig = source._input = source._output = None


class RuckigTrajectorySource(LeafSystem):
    """Online jerk-limited point-to-point motion in n dimensions, computed by ruckig.

    Every control period ``dt`` a periodic discrete update hands the current kinematic state
    (position, velocity, acceleration) and the current target to ``Ruckig.update``, which
    (re-)plans a time-optimal, jerk-limited trajectory to the target at rest when the target or
    the state changed and advances it by ``dt``. Re-targeting mid-motion therefore starts the new
    motion from the current position, velocity and acceleration: position and velocity stay
    continuous, acceleration changes by at most ``max_jerk·dt`` per period.

    The target comes from the ``target`` input port when it is connected (or fixed); otherwise
    from the ``targets`` schedule given at construction: at time t the target is the last
    ``q_target`` whose ``t_switch <= t`` (before the first switch time, the initial position is
    held). The target velocity and acceleration are zero (point-to-point motion).

    Timing: the update at t = k·dt (k ≥ 0) reads the target at k·dt and advances the state from
    the ruckig sample at k·dt to the one at (k+1)·dt. The outputs are the discrete state, so a
    reader at a sample time k·dt (a publisher, or another discrete system updating at k·dt, which
    sees the pre-update state) gets the exact ruckig sample at k·dt, and a continuous system
    integrating over (k·dt, (k+1)·dt] sees the sample at (k+1)·dt (one period ahead).

    ``time_to_target`` [s] is the remaining duration of the current ruckig trajectory as of the
    last update (computed at initialization too); it is 0 once the target is reached.

    This system is float-only (ruckig works on doubles). The ruckig object caches its last
    trajectory and only re-plans when its input differs from its last output, so several contexts
    may share one system (at the cost of re-planning when they interleave).

    .. pydrake_system::

        name: RuckigTrajectorySource
        input_ports:
        - target (optional)
        output_ports:
        - position
        - velocity
        - acceleration
        - time_to_target

    Args:
        n: the number of dimensions (joints or task coordinates).
        max_velocity: the velocity limits (size n, or a scalar for all) [unit/s], > 0.
        max_acceleration: the acceleration limits [unit/s²], > 0.
        max_jerk: the jerk limits [unit/s³], > 0.
        dt: the control period [s], > 0 (e.g. 1e-3).
        initial_position: the position at t = 0 (size n), at rest.
        targets: optional schedule ``[(t_switch [s], q_target), ...]`` with non-decreasing switch
            times, used when the ``target`` input is not connected.

    Raises:
        ConfigError: n < 1, a limit ≤ 0 or of the wrong size, dt ≤ 0, an unsorted or non-finite
            schedule.
        PortSizeError: a schedule target whose size is not n.
        NonFiniteInputError: (at run time) a non-finite vector on the ``target`` input.
        TrajectoryGenerationError: (at run time) ruckig reports an error result (or rejects the
            state, e.g. a NaN in the discrete state).
        ConfigError: (at run time) neither a ``target`` input nor a schedule.
    """

    def __init__(
        self,
        n: int,
        *,
        max_velocity,
        max_acceleration,
        max_jerk,
        dt: float,
        initial_position,
        targets: Sequence[tuple[float, Sequence[float]]] | None = None,
    ):
        super().__init__()
        if int(n) != n or n < 1:
            raise ConfigError(f"n must be a positive integer, got {n!r}", key="n", value=n)
        self._n = n = int(n)
        self._max_velocity = _vector(max_velocity, n, "max_velocity", positive=True)  # [unit/s]
        self._max_acceleration = _vector(
            max_acceleration, n, "max_acceleration", positive=True
        )  # [unit/s²]
        self._max_jerk = _vector(max_jerk, n, "max_jerk", positive=True)  # [unit/s³]
        self._dt = _scalar(dt, "dt", positive=True)  # [s]
        q0 = _vector(initial_position, n, "initial_position")
        self._schedule_times, self._schedule_targets = self._check_schedule(targets)

        self._ruckig = Ruckig(n, self._dt)
        self._input = InputParameter(n)
        self._output = OutputParameter(n)
        _LIVE_RUCKIG_SOURCES.add(self)
        self._input.max_velocity = self._max_velocity.tolist()
        self._input.max_acceleration = self._max_acceleration.tolist()
        self._input.max_jerk = self._max_jerk.tolist()
        self._input.target_velocity = [0.0] * n
        self._input.target_acceleration = [0.0] * n

        self._target = self.DeclareVectorInputPort("target", n)
        self._position_state = self.DeclareDiscreteState(q0)  # [unit]
        self._velocity_state = self.DeclareDiscreteState(np.zeros(n))  # [unit/s]
        self._acceleration_state = self.DeclareDiscreteState(np.zeros(n))  # [unit/s²]
        self._time_to_target_state = self.DeclareDiscreteState(np.zeros(1))  # [s]
        self.DeclareInitializationDiscreteUpdateEvent(update=self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._dt, offset_sec=0.0, update=self._step
        )
        self._position = self.DeclareStateOutputPort("position", self._position_state)
        self._velocity = self.DeclareStateOutputPort("velocity", self._velocity_state)
        self._acceleration = self.DeclareStateOutputPort("acceleration", self._acceleration_state)
        self._time_to_target = self.DeclareStateOutputPort(
            "time_to_target", self._time_to_target_state
        )

    def _check_schedule(self, targets) -> tuple[np.ndarray, np.ndarray]:
        if targets is None:
            return np.zeros(0), np.zeros((0, self._n))
        times, qs = [], []
        for index, entry in enumerate(targets):
            try:
                t_switch, q_target = entry
            except (TypeError, ValueError) as error:
                raise ConfigError(
                    f"targets[{index}] must be a pair (t_switch, q_target), got {entry!r}",
                    key="targets",
                    value=entry,
                ) from error
            t_switch = _scalar(t_switch, f"targets[{index}].t_switch")
            q_target = np.asarray(q_target, dtype=float).ravel()
            if q_target.size != self._n:
                raise PortSizeError(self._name(), "target", self._n, q_target.size)
            if not np.all(np.isfinite(q_target)):
                raise ConfigError(
                    f"targets[{index}] target must be finite, got {q_target}",
                    key="targets",
                    value=q_target,
                )
            if times and t_switch < times[-1]:
                raise ConfigError(
                    f"targets switch times must be non-decreasing, got {t_switch} after "
                    f"{times[-1]}",
                    key="targets",
                    value=t_switch,
                )
            times.append(t_switch)
            qs.append(q_target)
        return np.array(times), np.array(qs).reshape(-1, self._n)

    @property
    def dt(self) -> float:
        """The control period [s]."""
        return self._dt

    def max_velocity(self) -> np.ndarray:
        """The velocity limits (size n) [unit/s]."""
        return self._max_velocity.copy()

    def max_acceleration(self) -> np.ndarray:
        """The acceleration limits (size n) [unit/s²]."""
        return self._max_acceleration.copy()

    def max_jerk(self) -> np.ndarray:
        """The jerk limits (size n) [unit/s³]."""
        return self._max_jerk.copy()

    def get_target_input_port(self):
        """Returns the ``target`` input port (size n position target)."""
        return self._target

    def get_position_output_port(self):
        """Returns the ``position`` output port."""
        return self._position

    def get_velocity_output_port(self):
        """Returns the ``velocity`` output port."""
        return self._velocity

    def get_acceleration_output_port(self):
        """Returns the ``acceleration`` output port."""
        return self._acceleration

    def get_time_to_target_output_port(self):
        """Returns the ``time_to_target`` output port (size 1) [s]."""
        return self._time_to_target

    def _name(self) -> str:
        return self.get_name() or "RuckigTrajectorySource"

    def _current_target(self, context, q_now: np.ndarray) -> np.ndarray:
        if self._target.HasValue(context):
            target = np.asarray(self._target.Eval(context), dtype=float)
            if not np.all(np.isfinite(target)):
                raise NonFiniteInputError(self._name(), "target", target)
            return target
        if self._schedule_times.size == 0:
            raise ConfigError(
                f"system {self._name()!r}: the 'target' input is not connected and no "
                "targets schedule was given",
                key="targets",
            )
        active = np.searchsorted(self._schedule_times, context.get_time(), side="right") - 1
        # Before the first switch time the source holds the position it was started from.
        return self._schedule_targets[active] if active >= 0 else q_now

    def _load_input(self, context, discrete_state) -> None:
        q = discrete_state.get_vector(self._position_state).CopyToVector()
        self._input.current_position = q.tolist()
        self._input.current_velocity = (
            discrete_state.get_vector(self._velocity_state).CopyToVector().tolist()
        )
        self._input.current_acceleration = (
            discrete_state.get_vector(self._acceleration_state).CopyToVector().tolist()
        )
        self._input.target_position = self._current_target(context, q).tolist()

    def _raise_for(self, result, detail: str = ""):
        raise TrajectoryGenerationError(self._name(), "ruckig", str(result), detail)

    def _initialize(self, context, discrete_state):
        # Plans (without advancing) only to report time_to_target at t = 0.
        self._load_input(context, discrete_state)
        trajectory = Trajectory(self._n)
        try:
            result = self._ruckig.calculate(self._input, trajectory)
        except RuckigError as error:
            self._raise_for("RuckigError", str(error).strip())
        if result not in (Result.Working, Result.Finished):
            self._raise_for(result)
        discrete_state.get_mutable_vector(self._time_to_target_state).SetFromVector(
            [trajectory.duration]
        )
        return EventStatus.Succeeded()

    def _step(self, context, discrete_state):
        self._load_input(context, discrete_state)
        try:
            result = self._ruckig.update(self._input, self._output)
        except RuckigError as error:
            self._raise_for("RuckigError", str(error).strip())
        if result not in (Result.Working, Result.Finished):
            self._raise_for(result)
        output = self._output
        discrete_state.get_mutable_vector(self._position_state).SetFromVector(output.new_position)
        discrete_state.get_mutable_vector(self._velocity_state).SetFromVector(output.new_velocity)
        discrete_state.get_mutable_vector(self._acceleration_state).SetFromVector(
            output.new_acceleration
        )
        remaining = 0.0 if result == Result.Finished else output.trajectory.duration - output.time
        discrete_state.get_mutable_vector(self._time_to_target_state).SetFromVector(
            [max(remaining, 0.0)]
        )
        return EventStatus.Succeeded()


# --------------------------------------------------------------------------------------------
# toppra
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Closed-form sources (scalar-type templated)
# --------------------------------------------------------------------------------------------


def _value(x) -> float:
    """The double value of a float or an AutoDiffXd."""
    return x.value() if isinstance(x, AutoDiffXd) else float(x)


@TemplateSystem.define("MinimumJerkSource_", T_list=[float, AutoDiffXd])
def MinimumJerkSource_(T):
    """The MinimumJerkSource template over the scalar types float and AutoDiffXd."""

    class Impl(LeafSystem_[T]):
        """A minimum-jerk segment from x0 to x1 over a duration, in n dimensions.

        With s = (t − t0)/T_d clamped to [0, 1] and Δ = x1 − x0 (the closed form of the
        minimum-jerk point-to-point motion, zero velocity and acceleration at both ends):

            x(t) = x0 + Δ (10 s³ − 15 s⁴ + 6 s⁵)
            ẋ(t) = Δ/T_d (30 s² − 60 s³ + 30 s⁴)
            ẍ(t) = Δ/T_d² (60 s − 180 s² + 120 s³)

        Before t0 the outputs hold x0, after t0 + T_d they hold x1 (velocity and acceleration
        zero). Templated on the scalar type (float, AutoDiffXd): ``ToAutoDiffXd()`` works, and the
        time derivative of the position carried by an AutoDiffXd time equals ``velocity``.

        .. pydrake_system::

            name: MinimumJerkSource
            output_ports:
            - position
            - velocity
            - acceleration

        Args:
            x0: the start position (size n) [unit].
            x1: the end position (size n) [unit].
            duration: the segment duration T_d [s], > 0.
            t0: the start time [s].

        Raises:
            ConfigError: x0, x1 of different sizes or non-finite, duration ≤ 0.
        """

        def _construct(self, x0, x1, duration: float, t0: float = 0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._x0 = _vector(x0, None, "x0")  # [unit]
            self._x1 = _vector(x1, self._x0.size, "x1")  # [unit]
            self._duration = _scalar(duration, "duration", positive=True)  # [s]
            self._t0 = _scalar(t0, "t0")  # [s]
            n = self._x0.size
            ticket = {self.time_ticket()}
            self._position = self.DeclareVectorOutputPort(
                "position", n, self._calc_position, prerequisites_of_calc=ticket
            )
            self._velocity = self.DeclareVectorOutputPort(
                "velocity", n, self._calc_velocity, prerequisites_of_calc=ticket
            )
            self._acceleration = self.DeclareVectorOutputPort(
                "acceleration", n, self._calc_acceleration, prerequisites_of_calc=ticket
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other._x0, other._x1, other._duration, other._t0, converter=converter
            )

        def get_position_output_port(self):
            """Returns the ``position`` output port."""
            return self._position

        def get_velocity_output_port(self):
            """Returns the ``velocity`` output port."""
            return self._velocity

        def get_acceleration_output_port(self):
            """Returns the ``acceleration`` output port."""
            return self._acceleration

        def _phase(self, context):
            t = context.get_time()
            s = (t - self._t0) / self._duration
            # Clamping keeps the scalar type (an AutoDiffXd constant has zero derivatives).
            if _value(s) <= 0.0:
                return 0.0 * s, False
            if _value(s) >= 1.0:
                return 0.0 * s + 1.0, False
            return s, True

        def _calc_position(self, context, output):
            s, _ = self._phase(context)
            shape = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
            output.SetFromVector(self._x0 + (self._x1 - self._x0) * shape)

        def _calc_velocity(self, context, output):
            s, moving = self._phase(context)
            rate = s**2 * (30.0 - 60.0 * s + 30.0 * s**2) / self._duration
            if not moving:
                rate = 0.0 * rate
            output.SetFromVector((self._x1 - self._x0) * rate)

        def _calc_acceleration(self, context, output):
            s, moving = self._phase(context)
            rate = s * (60.0 - 180.0 * s + 120.0 * s**2) / self._duration**2
            if not moving:
                rate = 0.0 * rate
            output.SetFromVector((self._x1 - self._x0) * rate)

    return Impl


MinimumJerkSource = MinimumJerkSource_[None]
"""The float MinimumJerkSource (``MinimumJerkSource_[float]``)."""


@TemplateSystem.define("CircleSource_", T_list=[float, AutoDiffXd])
def CircleSource_(T):
    """The CircleSource template over the scalar types float and AutoDiffXd."""

    class Impl(LeafSystem_[T]):
        """A circle in 3-D: position, velocity and acceleration in closed form.

        With θ(t) = 2π f t + φ, the center c, radius r and the orthonormal in-plane axes u, w:

            p(t) = c + r (cos θ u + sin θ w)
            ṗ(t) = r ω (−sin θ u + cos θ w),           ω = 2π f
            p̈(t) = −r ω² (cos θ u + sin θ w)

        so the motion is counter-clockwise about u × w for f > 0. Templated on the scalar type
        (float, AutoDiffXd) for ``ToAutoDiffXd()`` / ``Linearize``.

        .. pydrake_system::

            name: CircleSource
            output_ports:
            - position
            - velocity
            - acceleration

        Args:
            center: the center c (size 3) [m].
            radius: the radius r [m], > 0.
            axis_u: the first in-plane unit axis u (size 3), the direction at θ = 0.
            axis_w: the second in-plane unit axis w (size 3), orthogonal to u.
            frequency: revolutions per second f [Hz] (negative: clockwise, 0: at rest).
            phase: the angle φ at t = 0 [rad].

        Raises:
            ConfigError: vectors not of size 3 or non-finite, radius ≤ 0, axes not orthonormal
                (to 1e-9).
        """

        def _construct(
            self,
            center,
            radius: float,
            axis_u=(1.0, 0.0, 0.0),
            axis_w=(0.0, 1.0, 0.0),
            frequency: float = 1.0,
            phase: float = 0.0,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self._center = _vector(center, 3, "center")  # [m]
            self._radius = _scalar(radius, "radius", positive=True)  # [m]
            self._axis_u = _vector(axis_u, 3, "axis_u")
            self._axis_w = _vector(axis_w, 3, "axis_w")
            gram = np.array(
                [
                    [self._axis_u @ self._axis_u, self._axis_u @ self._axis_w],
                    [self._axis_w @ self._axis_u, self._axis_w @ self._axis_w],
                ]
            )
            if not np.allclose(gram, np.eye(2), atol=1e-9, rtol=0.0):
                raise ConfigError(
                    f"axis_u and axis_w must be orthonormal, got u = {self._axis_u}, "
                    f"w = {self._axis_w}",
                    key="axis_u/axis_w",
                    value=(self._axis_u, self._axis_w),
                )
            self._frequency = _scalar(frequency, "frequency")  # [Hz]
            self._phase = _scalar(phase, "phase")  # [rad]
            ticket = {self.time_ticket()}
            self._position = self.DeclareVectorOutputPort(
                "position", 3, self._calc_position, prerequisites_of_calc=ticket
            )
            self._velocity = self.DeclareVectorOutputPort(
                "velocity", 3, self._calc_velocity, prerequisites_of_calc=ticket
            )
            self._acceleration = self.DeclareVectorOutputPort(
                "acceleration", 3, self._calc_acceleration, prerequisites_of_calc=ticket
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._center,
                other._radius,
                other._axis_u,
                other._axis_w,
                other._frequency,
                other._phase,
                converter=converter,
            )

        def get_position_output_port(self):
            """Returns the ``position`` output port."""
            return self._position

        def get_velocity_output_port(self):
            """Returns the ``velocity`` output port."""
            return self._velocity

        def get_acceleration_output_port(self):
            """Returns the ``acceleration`` output port."""
            return self._acceleration

        def _angle(self, context):
            omega = 2.0 * np.pi * self._frequency  # [rad/s]
            return omega * context.get_time() + self._phase, omega

        def _calc_position(self, context, output):
            theta, _ = self._angle(context)
            radial = cos(theta) * self._axis_u + sin(theta) * self._axis_w
            output.SetFromVector(self._center + self._radius * radial)

        def _calc_velocity(self, context, output):
            theta, omega = self._angle(context)
            output.SetFromVector(
                self._radius * omega * (-sin(theta) * self._axis_u + cos(theta) * self._axis_w)
            )

        def _calc_acceleration(self, context, output):
            theta, omega = self._angle(context)
            output.SetFromVector(
                -self._radius * omega**2 * (cos(theta) * self._axis_u + sin(theta) * self._axis_w)
            )

    return Impl


CircleSource = CircleSource_[None]
"""The float CircleSource (``CircleSource_[float]``)."""


# --------------------------------------------------------------------------------------------
# Tabulated references (compiled sources sampled from any reference system)
# --------------------------------------------------------------------------------------------


def MakeTabulatedReference(source, times, *, name: str = "tabulated_reference"):
    """A Diagram reproducing ``source``'s reference outputs with Drake's compiled sources.

    ``source`` is a System with the three reference outputs of this module (``position``,
    ``velocity``, ``acceleration``, no inputs), e.g. a Diagram of closed-form Python sources. It
    is evaluated once at ``times`` (increasing [s]); the returned Diagram (same three output
    ports) holds position and velocity as the piecewise cubic Hermite polynomial through the
    samples (p and ṗ exact at the knots, C¹ between) and the acceleration as the piecewise
    linear interpolation of the sampled p̈ (exact at the knots), both in C++
    ``TrajectorySource`` systems, so a simulation evaluates no Python per step. With the knots
    at the controller's sample times (multiples of its period) the controller sees the exact
    reference; between knots the interpolation error is O(h⁴ p⁽⁴⁾) in p and O(h p⁽³⁾) in p̈.
    Outside [times[0], times[-1]] Drake holds each output at its end-knot value (also the
    velocity and acceleration, so they no longer match the position): cover the whole run.

    Raises:
        ConfigError: fewer than 2 times, times not increasing or not finite, or a source
            without the three outputs.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    times = np.asarray(times, dtype=float).reshape(-1)
    if times.size < 2 or not np.all(np.isfinite(times)) or not np.all(np.diff(times) > 0):
        raise ConfigError(
            f"{name}: times must be ≥ 2 finite increasing values [s], got {times.size} values",
            key="times",
        )
    try:
        ports = [source.GetOutputPort(port) for port in ("position", "velocity", "acceleration")]
    except RuntimeError as error:
        raise ConfigError(
            f"{name}: source {source.get_name()!r} needs outputs position, velocity and "
            f"acceleration ({error})",
            key="source",
        ) from None
    context = source.CreateDefaultContext()
    samples = []
    for t in times:
        context.SetTime(float(t))
        samples.append(np.concatenate([np.asarray(port.Eval(context), float) for port in ports]))
    samples = np.array(samples).T  # (3n × k)
    n = ports[0].size()
    if not np.all(np.isfinite(samples)):
        raise ConfigError(f"{name}: the source's samples are not finite", key="source")
    builder = DiagramBuilder()
    motion = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.CubicHermite(times, samples[:n], samples[n : 2 * n]),
            output_derivative_order=1,
        )
    )
    motion.set_name("position_velocity")
    acceleration = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, samples[2 * n :]))
    )
    acceleration.set_name("acceleration")
    split = builder.AddSystem(Demultiplexer([n, n]))
    builder.Connect(motion.get_output_port(), split.get_input_port())
    builder.ExportOutput(split.get_output_port(0), "position")
    builder.ExportOutput(split.get_output_port(1), "velocity")
    builder.ExportOutput(acceleration.get_output_port(), "acceleration")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram
