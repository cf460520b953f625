"""Stop rules of a goal simulation: end a run at a joint-limit violation (a failure) or at rest.

The chapter-3 goal simulations (thesis sec. 3.2) stop at once when a joint angle or velocity
limit is violated, and a reaching goal also ends when the arm has come to rest.
:class:`StopRules` watches the plant state once per simulator step and makes
``Simulator.AdvanceTo`` return (``EventStatus.ReachedTermination``); its verdict
(:class:`StopOutcome`) is a function of its context, read after the run with
:meth:`StopRules.outcome` or the ``outcome`` output port.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

__all__ = ["RestCondition", "StopOutcome", "StopRules"]


@dataclass(frozen=True)
class RestCondition:
    """When a run counts as "at rest": max_i |q̇_i| < ``rest_velocity`` for ``rest_hold``.

    Attributes:
        min_time: no rest test before this time (the arm starts at rest) [s].
        rest_velocity: at rest: max_i |q̇_i| below this [rad/s] ...
        rest_hold: ... for this long [s].
    """

    min_time: float
    rest_velocity: float
    rest_hold: float


@dataclass(frozen=True)
class StopOutcome:
    """The verdict of :class:`StopRules` on one state of a run.

    Attributes:
        failed: a limit was violated or the state is non-finite.
        reason: why the run stopped ("" while it goes on).
        at_rest: the rest condition held (the run stopped at rest).
    """

    failed: bool = False
    reason: str = ""
    at_rest: bool = False

    @property
    def stopped(self) -> bool:
        """The run ends at this state."""
        return bool(self.reason)


_GOING_ON = StopOutcome()  # the verdict of (nearly) every step
_AT_REST = StopOutcome(False, "at rest", True)


class StopRules(LeafSystem):
    """Ends a run early: at a joint angle/velocity limit violation (a failure) or at rest.

    A per-step publish event judges the current plant state x = [q; q̇] (size nq + nv) and
    returns ``ReachedTermination`` (which makes ``Simulator.AdvanceTo`` return) when

    - the state is non-finite, or (``check_limits``) some q_i ∉ [q⁻_i, q⁺_i] or q̇_i ∉
      [q̇⁻_i, q̇⁺_i] — ``failed`` with a ``reason``;
    - (``rest`` given) t ≥ min_time and max_i |q̇_i| < rest_velocity for rest_hold seconds —
      ``at_rest``.

    All state is in the context: with a rest condition, one discrete state entry holds the time
    since which the run has been slow (−∞: not slow, so that equal runs have equal states),
    advanced by a per-step unrestricted update from the same state the previous step's publish
    judged (it runs before a discrete plant's update of the step). The verdict is therefore a
    pure function of the context (time, state input, that entry): :meth:`outcome` after the run
    gives exactly what the last check saw.

    .. pydrake_system::

        name: StopRules
        input_ports:
        - state
        output_ports:
        - outcome

    The ``outcome`` output (an abstract :class:`StopOutcome`) is the verdict on the current
    state.

    Args:
        plant: the simulated ``MultibodyPlant`` (its limits and state size).
        check_limits: stop (failed) at a joint angle/velocity limit violation.
        rest: stop (at rest) under this condition (``None``: never).
    """

    def __init__(self, plant, *, check_limits: bool, rest: RestCondition | None):
        super().__init__()
        self.set_name("stop_rules")
        self._nq = plant.num_positions()
        self._q_lower, self._q_upper = (
            plant.GetPositionLowerLimits(),
            plant.GetPositionUpperLimits(),
        )
        self._v_lower, self._v_upper = (
            plant.GetVelocityLowerLimits(),
            plant.GetVelocityUpperLimits(),
        )
        self._check_limits = check_limits
        # One comparison per step on the stacked state (NaN fails it too); the diagnosis
        # below only runs when it fails.
        infinite = np.full(plant.num_multibody_states(), np.inf)
        self._x_lower = np.r_[self._q_lower, self._v_lower] if check_limits else -infinite
        self._x_upper = np.r_[self._q_upper, self._v_upper] if check_limits else infinite
        self._rest = rest
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._slow_since = None
        if rest is not None:  # [s] start of the current slow stretch; −∞: not slow
            self._slow_since = self.DeclareDiscreteState(np.array([-math.inf]))
            # A discrete update reads the context before any of the step's discrete updates is
            # applied (a discrete plant's step among them), so it sees the state the previous
            # step's publish judged. (A discrete, not an unrestricted, update: Drake then copies
            # only the discrete state; the goal simulations run ≈ 7 % faster.)
            self.DeclarePerStepDiscreteUpdateEvent(self._advance_slow_since)
        self._outcome = self.DeclareAbstractOutputPort(
            "outcome", lambda: AbstractValue.Make(StopOutcome()), self._calc_outcome
        )
        self.DeclarePerStepPublishEvent(self._check)

    def get_state_input_port(self):
        """Input ``state`` [q; q̇] (nq + nv)."""
        return self._state

    def get_outcome_output_port(self):
        """Output ``outcome``: the :class:`StopOutcome` of the current state."""
        return self._outcome

    def outcome(self, context) -> StopOutcome:
        """The verdict on the state in ``context`` (this system's context)."""
        return self._judge(context)[0]

    def _slow_since_of(self, context) -> float | None:
        if self._slow_since is None:
            return None
        value = context.get_discrete_state(self._slow_since).GetAtIndex(0)
        return None if value == -math.inf else value

    def _judge(self, context) -> tuple[StopOutcome, float | None]:
        """(verdict, updated start of the slow stretch) at the time and state of ``context``."""
        t = context.get_time()
        x = self._state.Eval(context)
        q, v = x[: self._nq], x[self._nq :]
        slow_since = self._slow_since_of(context)
        if ((x >= self._x_lower) & (x <= self._x_upper)).all():
            return self._judge_rest(t, v, slow_since)
        if not np.all(np.isfinite(x)):
            return StopOutcome(True, f"non-finite state at t = {t:.4f} s"), slow_since
        if self._check_limits:
            bad_q = np.flatnonzero((q < self._q_lower) | (q > self._q_upper))
            if bad_q.size:
                reason = f"joint angle limit violated at {bad_q.tolist()}, t = {t:.4f} s"
                return StopOutcome(True, reason), slow_since
            bad_v = np.flatnonzero((v < self._v_lower) | (v > self._v_upper))
            if bad_v.size:
                reason = f"joint velocity limit violated at {bad_v.tolist()}, t = {t:.4f} s"
                return StopOutcome(True, reason), slow_since
        return self._judge_rest(t, v, slow_since)

    def _judge_rest(self, t: float, v: np.ndarray, slow_since: float | None):
        rest = self._rest
        if rest is not None and t >= rest.min_time:
            if np.abs(v).max() < rest.rest_velocity:
                slow_since = t if slow_since is None else slow_since
                if t - slow_since >= rest.rest_hold:
                    return _AT_REST, slow_since
                return _GOING_ON, slow_since
            return _GOING_ON, None
        return _GOING_ON, slow_since

    def _check(self, context):
        outcome = self._judge(context)[0]
        if outcome.stopped:
            return EventStatus.ReachedTermination(self, outcome.reason)
        return EventStatus.DidNothing()

    def _advance_slow_since(self, context, discrete_state):
        # Only the rest rule (as _judge_rest): the previous step's publish judged this same
        # sample, and a sample that fails the limit checks ended the run there. Drake hands the
        # handler a copy of the current value, so an unchanged start needs no write.
        t = context.get_time()
        if t < self._rest.min_time:
            return EventStatus.DidNothing()
        v = self._state.Eval(context)[self._nq :]
        slow_since = discrete_state.get_vector(self._slow_since).GetAtIndex(0)
        if np.abs(v).max() < self._rest.rest_velocity:
            if slow_since != -math.inf:
                return EventStatus.DidNothing()
            slow_since = t  # a slow stretch starts at this sample
        elif slow_since == -math.inf:
            return EventStatus.DidNothing()
        else:
            slow_since = -math.inf
        discrete_state.get_mutable_vector(self._slow_since).SetAtIndex(0, slow_since)
        return EventStatus.Succeeded()

    def _calc_outcome(self, context, output) -> None:
        output.set_value(self.outcome(context))
