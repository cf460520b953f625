"""The goal scores and costs of chapter 3 (eqs. 3.4–3.6): one definition, used by every run.

The thesis experiments (``primo.diagrams.soft_priority.scores.goal_components``), the toy
learning task (``primo.analysis.learning.toy_goal``) and the tests all call these functions, so
what is tested is what runs.
Signals are sampled uniformly every Δt (the logger period): a signal is an array with one
column per sample, and a cost rate c(t) is integrated as the sum Σ_k c(t_k) Δt over the
samples (a rectangle rule; the thesis writes the costs as sums over time steps):

- eq. 3.4, reaching: s = −(α d_end + β t_end + γ b), with the energy
  b = Σ_k Σ_j |τ_j(t_k)| Δt / D (:func:`ReachingScore`, :func:`EnergyTerm`);
- eq. 3.5, force compensation: c(t) = α ‖x(t) − x(t−1)‖ + (β/D) ‖q(t) − q(t−1)‖ + γ r(t)
  (:func:`DisplacementTerm` for the first two, weight α and β/D);
- eq. 3.6, trajectory tracking: c(t) = α ‖x_des(t) − x(t)‖ + (β/D) ‖ẍ(t) − ẍ(t−1)‖ + γ r(t)
  (:func:`TrackingTerm`, :func:`DisplacementTerm` of ẍ: the jerk);

with the regularization r(t) = (1/D) Σ_i λ_i ‖τ_i(t)‖ (:func:`RegularizationTerm` of its logged
Σ_i λ_i ‖τ_i‖) and D the number of joints. The order of the floating-point operations is part
of the definition: the golden batch metrics were produced with it.
"""

from __future__ import annotations

import numpy as np


def ReachingScore(
    d_end: float, t_end: float, b: float, *, alpha: float, beta: float, gamma: float
) -> float:
    """Goal score s = −(α d_end + β t_end + γ b) of eq. 3.4 (higher is better).

    Args:
        d_end: final end-effector-to-target distance [m].
        t_end: time until the robot is at rest [s].
        b: the energy of :func:`EnergyTerm` [N·m·s].
        alpha: weight of d_end (thesis 15) [1/m].
        beta: weight of t_end (thesis 1) [1/s].
        gamma: weight of b (thesis 0.005) [1/(N·m·s)].
    """
    return -(alpha * d_end + beta * t_end + gamma * b)


def EnergyTerm(torques, dt: float, D: int) -> float:
    """The energy b = Σ_k Σ_j |τ_j(t_k)| Δt / D of eq. 3.4 [N·m·s].

    ``torques``: joints × samples [N·m]; D: the number of joints.
    """
    return float(np.sum(np.abs(np.asarray(torques, dtype=float))) * dt / D)


def DisplacementTerm(signal, dt: float, weight: float) -> float:
    """The term w · Σ_k ‖s(t_k) − s(t_{k−1})‖ Δt over the samples k ≥ 1 (eqs. 3.5, 3.6).

    ``signal`` has one column per sample: the end-effector position (eq. 3.5, w = α), the
    joint angles (eq. 3.5, w = β/D) or the end-effector acceleration (eq. 3.6's jerk, β/D).
    """
    steps = np.linalg.norm(np.diff(np.asarray(signal, dtype=float), axis=1), axis=0)
    return float(weight * np.sum(steps) * dt)


def TrackingTerm(error_norm, dt: float, alpha: float) -> float:
    """The tracking term α · Σ_k ‖x_des(t_k) − x(t_k)‖ Δt of eq. 3.6 (error norms [m])."""
    return float(alpha * np.sum(np.asarray(error_norm, dtype=float)) * dt)


def RegularizationTerm(weighted_norms, dt: float, D: int) -> float:
    """The regularization Σ_k r(t_k) Δt, r = (1/D) Σ_i λ_i ‖τ_i‖ [N·m·s].

    ``weighted_norms``: the logged Σ_i λ_i ‖τ_i‖ per sample [N·m].
    """
    return float(np.sum(np.asarray(weighted_norms, dtype=float)) * dt / D)
