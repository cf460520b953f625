"""The errors of priority learning (thesis sec. 3.1): one base class, one subclass per cause.

A ``simulate_goal`` raises :class:`GoalDivergedError` when its simulation diverges (the worker
turns it into the worst score, :func:`primo.analysis.learning.rollouts.evaluate_goal`); the
results file raises the other two (:class:`primo.analysis.learning.results_log.ResultsLog`).
"""

from __future__ import annotations

from primo.systems.core.errors import PrimoError


class LearningError(PrimoError):
    """Base class of the learning errors."""


class GoalDivergedError(LearningError, ArithmeticError):
    """A goal simulation diverged (non-finite state, integrator failure); carries the reason."""


class ResumeMismatchError(LearningError):
    """The results file does not belong to this run (other experiment, other λ sequence)."""


class ResultsFileError(LearningError):
    """The results file exists (without ``resume``) or is corrupt."""
