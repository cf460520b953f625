"""Online jerk-limited point-to-point reference motion computed by the ruckig library.

:class:`RuckigTrajectorySource` re-plans a time-optimal, jerk-limited motion to the current
target every control period (re-targetable through an input port, or following a time schedule
of targets). Like every reference source it has three output ports of size n: ``position``
(q_des [rad or m], or x_des [m] in task space), ``velocity`` (its time derivative) and
``acceleration`` (its second time derivative), so a controller's reference inputs can be wired
to any of them. Float-only (ruckig works on doubles).
"""

from __future__ import annotations

import atexit
import bisect
import weakref
from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem
from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Trajectory

from primo.systems.core.errors import (
    ConfigError,
    NonFiniteInputError,
    PortSizeError,
    TrajectoryGenerationError,
)
from primo.systems.sources.reference_arguments import _scalar, _vector

__all__ = ["RuckigTrajectorySource"]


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
        # The per-step lookup in plain Python (bisect on a list, the targets as ruckig's lists):
        # the same schedule as the arrays, without numpy calls per step.
        self._schedule_time_list = self._schedule_times.tolist()
        self._schedule_target_lists = self._schedule_targets.tolist()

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
        self._position_index = int(self._position_state)
        self._velocity_index = int(self._velocity_state)
        self._acceleration_index = int(self._acceleration_state)
        self._time_to_target_index = int(self._time_to_target_state)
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

    def _current_target(self, context, q_now: list) -> list:
        if self._target.HasValue(context):
            target = np.asarray(self._target.Eval(context), dtype=float)
            if not np.all(np.isfinite(target)):
                raise NonFiniteInputError(self._name(), "target", target)
            return target.tolist()
        if not self._schedule_time_list:
            raise ConfigError(
                f"system {self._name()!r}: the 'target' input is not connected and no "
                "targets schedule was given",
                key="targets",
            )
        active = bisect.bisect_right(self._schedule_time_list, context.get_time()) - 1
        # Before the first switch time the source holds the position it was started from.
        return self._schedule_target_lists[active] if active >= 0 else q_now

    def _load_input(self, context, discrete_state) -> None:
        # value(i) is a copy of the group; ruckig takes lists (its own vectors).
        q = discrete_state.value(self._position_index).tolist()
        self._input.current_position = q
        self._input.current_velocity = discrete_state.value(self._velocity_index).tolist()
        self._input.current_acceleration = discrete_state.value(self._acceleration_index).tolist()
        self._input.target_position = self._current_target(context, q)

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
        # set_value of a numpy array: ruckig's lists converted once (a list is slower to set).
        discrete_state.set_value(self._position_index, np.array(output.new_position))
        discrete_state.set_value(self._velocity_index, np.array(output.new_velocity))
        discrete_state.set_value(self._acceleration_index, np.array(output.new_acceleration))
        remaining = 0.0 if result == Result.Finished else output.trajectory.duration - output.time
        discrete_state.set_value(self._time_to_target_index, np.array([max(remaining, 0.0)]))
        return EventStatus.Succeeded()
