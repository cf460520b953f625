"""From goal scores to a roll-out's cost (thesis eqs. 3.2, 3.4) and the improvement (sec. 3.1.4).

The goal scores and costs themselves (eqs. 3.4–3.6) are
:mod:`primo.systems.controllers.soft.goal_costs`; this module holds the factors α, β, γ of
eq. 3.4, the "at rest" detection behind its t_end (:class:`RestDetector`), the roll-out cost of
eq. 3.2 (:func:`rollout_cost`) and the improvement measure c_init / c* (:func:`improvement`).

Interpretations of the thesis (documented choices)
--------------------------------------------------
- Eq. 3.4 scores are ≤ 0 (higher is better) while sec. 3.1.4 calls all costs positive and
  CMA-ES minimizes: the roll-out cost is the negated eq. 3.2,
  c = −(median(s) − 0.05·std(s)) = −median(s) + 0.05·std(s) ≥ 0, which penalizes the spread
  of the scores (the reason eq. 3.2 adds it: failed goals). std is the sample standard deviation
  (N − 1, Matlab's ``std``, the thesis' CMA-ES ran in Matlab); 0 for T = 1.
- Eqs. 3.5/3.6 are "integrated over time" as Σ_k c(t_k)(t_k − t_{k−1}) over the sampled steps
  k ≥ 1 (the difference terms need t_{k−1}); the displacement terms are per-step differences
  as printed, so the sample period is part of the cost definition (pass a fixed period).
- t_end "until rest": the first time from which ‖q̇‖∞ stays below a speed tolerance for a hold
  time (:class:`RestDetector`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from primo.analysis.learning.errors import LearningError
from primo.systems.core.errors import ConfigError

# Thesis eq. 3.4 factors.
REACHING_ALPHA = 15.0  # weight of the end-effector distance d_end [1/m]
REACHING_BETA = 1.0  # weight of the time until rest t_end [1/s]
REACHING_GAMMA = 0.005  # weight of the energy b [1/(N·m·s)]
COST_STD_WEIGHT = 0.05  # eq. 3.2


class RestDetector:
    """Online detection of "at rest" for t_end in eq. 3.4.

    The robot is at rest from time t when ‖q̇‖∞ < ``speed_tolerance`` at every sample from t on,
    for at least ``hold`` seconds; :attr:`rest_since` is that t (t_end).

    Args:
        speed_tolerance: joint speed below which a sample counts as at rest [rad/s].
        hold: how long the robot must stay below it [s].
    """

    def __init__(self, speed_tolerance: float, hold: float):
        if not (speed_tolerance > 0 and hold >= 0):
            raise ConfigError(
                f"RestDetector needs speed_tolerance > 0 and hold ≥ 0, got "
                f"{speed_tolerance!r}, {hold!r}"
            )
        self.speed_tolerance = float(speed_tolerance)
        self.hold = float(hold)
        self.rest_since: float | None = None

    def update(self, t: float, v) -> bool:
        """Feeds the sample (t [s], q̇ [rad/s]); True once the robot has rested for ``hold``."""
        if float(np.max(np.abs(v), initial=0.0)) < self.speed_tolerance:
            if self.rest_since is None:
                self.rest_since = float(t)
            return float(t) - self.rest_since >= self.hold
        self.rest_since = None
        return False


def rollout_cost(scores: Sequence[float], *, std_weight: float = COST_STD_WEIGHT) -> float:
    """Roll-out cost c = −(median(s) − 0.05·std(s)) (thesis eq. 3.2, negated for minimizing).

    With scores s ≤ 0 (eq. 3.4) the cost is ≥ 0 and grows with the spread of the scores.
    std is the sample standard deviation (N − 1); 0 for a single goal.

    Raises:
        LearningError: no scores, or a non-finite score.
    """
    s = np.asarray(scores, dtype=float)
    if s.size == 0:
        raise LearningError("a roll-out needs at least one goal score")
    if not np.all(np.isfinite(s)):
        raise LearningError(f"non-finite goal scores: {s.tolist()}")
    std = float(np.std(s, ddof=1)) if s.size > 1 else 0.0
    return -(float(np.median(s)) - std_weight * std)


def improvement(c_init: float, c_best: float) -> float:
    """The improvement measure c_init / c* of sec. 3.1.4 (> 1: λ* is better).

    Raises:
        LearningError: a cost is not positive (the measure assumes positive costs).
    """
    if not (c_init > 0 and c_best > 0):
        raise LearningError(f"improvement needs positive costs, got c_init={c_init}, c*={c_best}")
    return float(c_init) / float(c_best)
