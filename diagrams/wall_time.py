"""A wall-time limit on the simulations of one thread (a batch case's ``timeout``).

``with WallTimeLimit(seconds):`` sets a deadline for the calling thread; every simulator that
:func:`AttachWallTimeLimit` watches (``primo.diagrams.simulate.SimulateBuilt`` and the chapter-3
runs) stops at its next step after the deadline, and
:class:`~primo.systems.core.errors.WallTimeExceeded`
is raised. Unlike SIGALRM this works in any thread: Dask runs its tasks in worker threads,
where signals cannot be used. It only sees simulation steps (building a diagram is not
interrupted), so a batch run in the main thread of a process also arms SIGALRM.
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from primo.systems.core.errors import PrimoError, WallTimeExceeded

_STATE = threading.local()  # deadline [s of time.perf_counter()], limit [s], expired flag


@contextmanager
def WallTimeLimit(seconds: float):
    """A deadline ``seconds`` from now for this thread's simulations (0 or less: none)."""
    previous = (getattr(_STATE, "deadline", None), getattr(_STATE, "limit", None))
    if seconds > 0:
        _STATE.deadline, _STATE.limit = time.perf_counter() + seconds, float(seconds)
    else:
        _STATE.deadline, _STATE.limit = None, None
    try:
        yield
    finally:
        _STATE.deadline, _STATE.limit = previous


def CheckWallTimeLimit(time_reached: float | None = None) -> None:
    """Raises :class:`WallTimeExceeded` when this thread's deadline has passed."""
    deadline = getattr(_STATE, "deadline", None)
    if deadline is not None and time.perf_counter() > deadline:
        raise WallTimeExceeded(_STATE.limit, time_reached)


def AttachWallTimeLimit(simulator, system) -> bool:
    """Makes ``simulator`` stop at its first step past this thread's deadline.

    Installs a monitor (replacing none: the callers have no other) that returns
    ``EventStatus.Failed`` past the deadline, so ``AdvanceTo`` raises; the caller then calls
    :func:`CheckWallTimeLimit` to turn that into :class:`WallTimeExceeded`. Returns whether a
    deadline is set (no monitor, no per-step cost, otherwise).
    """
    deadline = getattr(_STATE, "deadline", None)
    if deadline is None:
        return False
    clock = time.perf_counter

    def monitor(context):
        if clock() > deadline:
            return EventStatus.Failed(system, "wall-time limit")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    return True


# Errors raised inside a goal simulation that end the run as a failure (non-finite inputs or
# torques, solver failures), not as a bug.
SIMULATION_FAILURES = (PrimoError, RuntimeError, ArithmeticError, ValueError)


def AdvanceOrReport(simulator, t: float, *, initialize: bool) -> str:
    """``simulator.AdvanceTo(t)`` (after ``Initialize()`` if asked); returns "" or the error.

    A :data:`SIMULATION_FAILURES` error ends the run and comes back as
    ``"<ErrorType>: <message>"`` (the goal simulations score it as a failure); a passed
    wall-time deadline is raised as :class:`WallTimeExceeded` instead (a batch timeout, not a
    failure of the run).
    """
    try:
        if initialize:
            simulator.Initialize()
        simulator.AdvanceTo(t)
    except SIMULATION_FAILURES as exc:
        CheckWallTimeLimit(simulator.get_context().get_time())
        return f"{type(exc).__name__}: {exc}"
    return ""


def SimulateOrReport(diagram, context, t: float):
    """A new Simulator of ``diagram`` from ``context``, advanced to ``t`` under the time limit.

    :func:`AttachWallTimeLimit` then :func:`AdvanceOrReport` (with ``Initialize()``), the goal
    simulations' run. Returns ``(simulator, error)``: ``error`` is "" or the message of the
    :data:`SIMULATION_FAILURES` error that ended the run.
    """
    simulator = Simulator(diagram, context)
    AttachWallTimeLimit(simulator, diagram)
    return simulator, AdvanceOrReport(simulator, t, initialize=True)
