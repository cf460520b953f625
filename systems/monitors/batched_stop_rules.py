"""The stop rules of G goal simulations that share one plant: each goal stops on its own.

:class:`BatchedStopRules` applies :class:`~primo.systems.monitors.stop_rules.StopRules`' rules
(a joint angle or velocity limit violated or a non-finite state: failed; at rest: done; thesis
sec. 3.2) to each of G goals simulated side by side as model instances of one
``MultibodyPlant``, with the state layout of
:mod:`primo.systems.controllers.soft.batched_objectives` (all q, then all v, goal-major). A goal
stops at the first sample its rules fire on, with the same verdict, time and reason the
single-goal :class:`StopRules` gives on the same trajectory; the others go on. The run ends
(``ReachedTermination``) once every goal has stopped.

Timing (the same samples the single-goal rules judge): at the start of every simulator step, a
discrete update judges the state x(t_k) that the previous step ended at, for every goal still
running, and records a verdict (its stop time t_k, a code and the offending joints); the
``active`` output (1 running, 0 stopped, from the discrete state only: no feedthrough) lets the
controller stop driving a stopped goal. The state the last step ends at is judged by
:meth:`BatchedStopRules.outcomes` after the run, as :meth:`StopRules.outcome` does.

A discrete plant (``time_step`` h > 0) has already taken its step when the per-step update
reads its state: at a step's start t_k the ``state`` input is x_{k+1}, the sample logged (and
judged by the single-goal rules' publish) at t_k + h. ``sample_lag`` = h labels the verdict
with that sample's time, so the stop time and the reason are the single-goal rules' (measured:
with the lag 0 a discrete COMAN goal stopped one step, 1 ms, early). With a lag, a stopped
goal stays ``active`` up to its stop time (to half a step), so the torque and regularization
logged at its stop sample are the single-goal run's.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from primo.systems.core.errors import ConfigError
from primo.systems.monitors.stop_rules import RestCondition, StopOutcome
from primo.systems.numerics.jit import jit

__all__ = ["BatchedStopRules", "outcome_of"]

RUNNING, AT_REST, ANGLE_LIMIT, VELOCITY_LIMIT, NON_FINITE, EMPTY = range(6)
"""Record codes; EMPTY marks a slot without a goal (a batch of fewer goals than arms)."""


@jit
def judge_goals(
    t, x, G, n, q_lower, q_upper, v_lower, v_upper, check_limits,
    has_rest, min_time, rest_velocity, rest_hold, record,
):  # fmt: skip
    """StopRules' rules (``StopRules._judge``) for every running goal; updates ``record``.

    ``record`` = [slow_since (G), stop time (G), code (G), joint mask (G)]; a goal whose rules
    fire gets its stop time t, its code and the offending joints' mask; the order of the tests
    is StopRules': the limits (non-finite first, then angles, then velocities), then the rest
    condition.
    """
    for g in range(G):
        if record[2 * G + g] != RUNNING:
            continue
        code = RUNNING
        mask = 0.0
        within = True
        finite = True
        for j in range(n):
            qj = x[g * n + j]
            vj = x[G * n + g * n + j]
            inside_q = qj >= q_lower[j] and qj <= q_upper[j]  # NaN fails both tests
            if not (inside_q and vj >= v_lower[j] and vj <= v_upper[j]):
                within = False
            if not (np.isfinite(qj) and np.isfinite(vj)):
                finite = False
        if not within:
            if not finite:
                code = NON_FINITE
            elif check_limits:
                for j in range(n):
                    qj = x[g * n + j]
                    if qj < q_lower[j] or qj > q_upper[j]:
                        code = ANGLE_LIMIT
                        mask += 2.0**j
                if code == RUNNING:
                    for j in range(n):
                        vj = x[G * n + g * n + j]
                        if vj < v_lower[j] or vj > v_upper[j]:
                            code = VELOCITY_LIMIT
                            mask += 2.0**j
        if code == RUNNING and has_rest and t >= min_time:
            speed = 0.0
            for j in range(n):
                speed = max(speed, abs(x[G * n + g * n + j]))
            if speed < rest_velocity:
                if record[g] == -np.inf:
                    record[g] = t
                if t - record[g] >= rest_hold:
                    code = AT_REST
            else:
                record[g] = -np.inf
        if code != RUNNING:
            record[G + g] = t
            record[2 * G + g] = code
            record[3 * G + g] = mask


class BatchedStopRules(LeafSystem):
    """Per-goal stop rules of G goals in one plant (module docstring).

    .. pydrake_system::

        name: BatchedStopRules
        input_ports:
        - state
        output_ports:
        - active

    The discrete state holds, per goal: the start of its slow stretch (−∞: not slow), its stop
    time (+∞: running), its code (0 running, 1 at rest, 2 angle limit, 3 velocity limit, 4
    non-finite state) and a bit mask of the offending joints.

    Args:
        goals: G.
        q_limits: (lower, upper) joint angle limits of one goal's arm (n each) [rad].
        v_limits: (lower, upper) joint velocity limits of one goal's arm (n each) [rad/s].
        check_limits: stop (failed) at a limit violation.
        rest: stop (at rest) under this condition (``None``: never).
        sample_lag: the time between a step's start and the sample its ``state`` input holds
            [s] (module docstring): 0 for a continuous plant, the time step of a discrete one.

    Raises:
        ConfigError: fewer than one goal, limits of different sizes, more than 52 joints, or a
            negative or non-finite ``sample_lag``.
    """

    def __init__(
        self, goals: int, q_limits, v_limits, *, check_limits: bool, rest, sample_lag: float = 0.0
    ):
        super().__init__()
        self.set_name("batched_stop_rules")
        G = int(goals)
        q_lower, q_upper = (np.asarray(a, dtype=float).reshape(-1) for a in q_limits)
        v_lower, v_upper = (np.asarray(a, dtype=float).reshape(-1) for a in v_limits)
        n = q_lower.size
        if G < 1 or not (q_upper.size == v_lower.size == v_upper.size == n):
            raise ConfigError(
                f"batched stop rules need G ≥ 1 and limits of one size, got G = {G}, sizes "
                f"{[a.size for a in (q_lower, q_upper, v_lower, v_upper)]}",
                key="goals",
                value=G,
            )
        if n > 52:  # the joint masks are stored exactly in a float
            raise ConfigError(f"at most 52 joints per goal, got {n}", key="limits", value=n)
        if not (math.isfinite(sample_lag) and sample_lag >= 0):
            raise ConfigError(
                f"sample_lag must be finite and ≥ 0 [s], got {sample_lag!r}",
                key="sample_lag",
                value=sample_lag,
            )
        self._sample_lag = float(sample_lag)
        self.goals, self.n = G, n
        infinite = np.full(n, np.inf)
        self._q_limits = (q_lower, q_upper) if check_limits else (-infinite, infinite)
        self._v_limits = (v_lower, v_upper) if check_limits else (-infinite, infinite)
        self._check_limits = bool(check_limits)
        self._rest: RestCondition | None = rest
        self._state = self.DeclareVectorInputPort("state", 2 * G * n)
        initial = np.concatenate(
            [np.full(G, -math.inf), np.full(G, math.inf), np.zeros(G), np.zeros(G)]
        )
        self._record = self.DeclareDiscreteState(initial)
        self.DeclarePerStepDiscreteUpdateEvent(self._update)
        self.DeclarePerStepPublishEvent(self._check)
        self._active = self.DeclareVectorOutputPort(
            "active",
            BasicVector(G),
            self._calc_active,
            # time only with a lag (a stopped goal runs up to its stop sample: _calc_active)
            prerequisites_of_calc={self.xd_ticket()}
            | ({self.time_ticket()} if self._sample_lag > 0 else set()),
        )

    def get_state_input_port(self):
        """Input ``state``: all q, then all v (2 G n)."""
        return self._state

    def get_active_output_port(self):
        """Output ``active`` (G): 1 while a goal runs, 0 once it stopped."""
        return self._active

    # -- the rules --------------------------------------------------------------------------
    def _judge(self, t: float, x: np.ndarray, record: np.ndarray) -> np.ndarray:
        """The record after judging every running goal of ``record`` at (t, x) (a copy)."""
        new = record.copy()
        rest = self._rest
        judge_goals(
            t, x, self.goals, self.n, *self._q_limits, *self._v_limits, self._check_limits,
            rest is not None, rest.min_time if rest else 0.0,
            rest.rest_velocity if rest else 0.0, rest.rest_hold if rest else 0.0, new,
        )  # fmt: skip
        return new

    def _update(self, context, discrete_state):
        record = context.get_discrete_state(self._record).get_value()
        t = context.get_time() + self._sample_lag  # the time of the judged sample
        new = self._judge(t, self._state.Eval(context), record)
        # Most steps change nothing: no write, so nothing that depends on the record (the
        # ``active`` output, the controller's tick) is invalidated.
        if np.array_equal(new, record):
            return EventStatus.DidNothing()
        discrete_state.get_mutable_vector(self._record).SetFromVector(new)
        return EventStatus.Succeeded()

    def _check(self, context):
        record = context.get_discrete_state(self._record).get_value()
        G = self.goals
        if (record[2 * G : 3 * G] != RUNNING).all():
            return EventStatus.ReachedTermination(self, "every goal has stopped")
        return EventStatus.DidNothing()

    def _calc_active(self, context, output) -> None:
        record = context.get_discrete_state(self._record).get_value()
        G = self.goals
        active = record[2 * G : 3 * G] == RUNNING
        if self._sample_lag > 0:  # a goal runs up to its stop sample (logged at the stop time)
            active |= context.get_time() < record[G : 2 * G] + 0.5 * self._sample_lag
        output.SetFromVector(active.astype(float))

    # -- the record (moving goals between batches) ------------------------------------------
    def get_record(self, context) -> np.ndarray:
        """A copy of the record: 4 rows (slow since, stop time, code, mask) × G."""
        return context.get_discrete_state(self._record).get_value().reshape(4, self.goals).copy()

    def set_record(self, context, record: np.ndarray) -> None:
        """Writes a record (4 × G, as :meth:`get_record`) into ``context``."""
        record = np.asarray(record, dtype=float)
        if record.shape != (4, self.goals):
            raise ConfigError(
                f"a record is 4 × {self.goals}, got {record.shape}", key="record", value=None
            )
        context.get_mutable_discrete_state(self._record).SetFromVector(record.reshape(-1))

    # -- the verdicts -----------------------------------------------------------------------
    def outcomes(self, context) -> list[tuple[float, StopOutcome]]:
        """(stop time [s], verdict) per goal after a run (this system's ``context``).

        A goal still running is judged on the current state (the end of the run), as
        :meth:`StopRules.outcome`; its time is the current time.
        """
        record = context.get_discrete_state(self._record).get_value()
        G = self.goals
        t_now = context.get_time()
        if (record[2 * G : 3 * G] == RUNNING).any():
            record = self._judge(t_now, self._state.Eval(context), record)
        codes, masks = record[2 * G : 3 * G], record[3 * G :]
        times = np.where(codes == RUNNING, t_now, record[G : 2 * G])
        return [outcome_of(codes[g], masks[g], times[g], self.n) for g in range(G)]


def outcome_of(code: float, mask: float, t: float, n: int) -> tuple[float, StopOutcome]:
    """(t, verdict) of one goal's record entries (its code, joint mask and stop time t)."""
    return float(t), _outcome(int(code), int(mask), float(t), n)


def _outcome(code: int, mask: int, t: float, n: int) -> StopOutcome:
    """The StopOutcome (reason text as StopRules') of a code, joint mask and time."""
    joints = [j for j in range(n) if mask >> j & 1]
    if code == AT_REST:
        return StopOutcome(False, "at rest", True)
    if code == NON_FINITE:
        return StopOutcome(True, f"non-finite state at t = {t:.4f} s")
    if code == ANGLE_LIMIT:
        return StopOutcome(True, f"joint angle limit violated at {joints}, t = {t:.4f} s")
    if code == VELOCITY_LIMIT:
        return StopOutcome(True, f"joint velocity limit violated at {joints}, t = {t:.4f} s")
    return StopOutcome()
