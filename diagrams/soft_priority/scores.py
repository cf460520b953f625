"""Score components of a finished chapter-3 goal simulation (eqs. 3.4–3.6).

:func:`goal_components` turns the recorded signals of one run into the terms of the reaching
score (eq. 3.4: d_end, t_end, b) or of the COMAN costs (eq. 3.5: force compensation, eq. 3.6:
tracking); the terms themselves are :mod:`primo.systems.controllers.soft.goal_costs`.
"""

from __future__ import annotations

import weakref

import numpy as np

from primo.diagrams.signals import log_arrays
from primo.diagrams.soft_priority.build import SoftPriorityBuilt
from primo.diagrams.soft_priority.schema import ScoreConfig, SoftPriorityScenario
from primo.systems.controllers.soft.goal_costs import (
    DisplacementTerm,
    EnergyTerm,
    ReachingScore,
    RegularizationTerm,
    TrackingTerm,
)
from primo.systems.controllers.soft.objectives import make_ee_task
from primo.systems.dynamics.forest_series import drake_point_series, point_series
from primo.systems.dynamics.forest_topology import UnsupportedForestError
from primo.systems.dynamics.kinematic_forest import KinematicForest

# The kinematic forest of each controller model scored so far (None: outside the forest), by
# id with a weak reference to the model (an id is reused only after its model is gone).
_FORESTS: dict[int, tuple[weakref.ref, KinematicForest | None]] = {}


def _forest_of(model) -> KinematicForest | None:
    """The controller model's forest, extracted once per model; ``None`` outside the forest."""
    entry = _FORESTS.get(id(model))
    if entry is not None and entry[0]() is model:
        return entry[1]
    try:
        forest = KinematicForest.from_plant(model.plant, include_damping=True)
    except UnsupportedForestError:
        forest = None
    for key in [key for key, (ref, _) in _FORESTS.items() if ref() is None]:
        del _FORESTS[key]
    _FORESTS[id(model)] = (weakref.ref(model), forest)
    return forest


def _point_series(built, frame, p_FoP_F, q, v=None, vdot=None):
    """A point's x (, ẋ, ẍ) over samples: one compiled call, or Drake's outside the forest.

    :func:`~primo.systems.dynamics.forest_series.point_series` on the controller model's
    forest; :func:`~primo.systems.dynamics.forest_series.drake_point_series` for a plant the
    forest does not model.
    """
    model = built.ctrl_model
    forest = _forest_of(model)
    if forest is None:
        return drake_point_series(model.plant, frame, p_FoP_F, q, v, vdot)
    return point_series(forest, forest.points([frame], [p_FoP_F]), q, v, vdot)


def ee_series(
    built: SoftPriorityBuilt, q: np.ndarray, v: np.ndarray, vdot: np.ndarray | None = None
):
    """x, ẋ (and ẍ when v̇ is given) of the EE task point over samples (columns) [m, m/s, m/s²].

    x = p_WP, ẋ = J_P v, ẍ = J_P v̇ + J̇_P v of the task point, its rows (:func:`_point_series`).
    """
    task = make_ee_task(built.ctrl_model.plant, built.ee_parameters)
    rows = list(task.rows)
    series = _point_series(built, task.frame, task.p_FoP_F, q, v, vdot)
    return tuple(part[rows] for part in series)


def full_ee_series(built: SoftPriorityBuilt, q: np.ndarray, frame_key: str = "ee"):
    """World position of a model frame's origin over samples (3 × samples) [m]."""
    return _point_series(built, built.ctrl_model.frame(frame_key), np.zeros(3), q)


def goal_components(
    built: SoftPriorityBuilt, scenario: SoftPriorityScenario, root_context, error: str = ""
) -> dict:
    """Score components of one finished goal simulation (plain floats/bools/str).

    - reaching: ``d_end`` ‖x_ee(t_end) − target‖ [m], ``t_end`` [s], ``b`` = ∫ Σ_j |τ_j| dt / D
      [N·m·s], ``converged`` (at rest within ``converged_distance``);
    - force (eq. 3.5): ``ee_term`` = Σ_t α ‖x(t) − x(t−1)‖ Δt, ``q_term`` = Σ_t β/D ‖q(t) −
      q(t−1)‖ Δt, ``reg_term`` = Σ_t 1/D Σ_i λ_i ‖τ_i(t)‖ Δt, ``cost`` = ee + q + γ reg;
    - tracking/switching (eq. 3.6): ``tracking_term`` = Σ_t α ‖x_des − x‖ Δt, ``jerk_term`` =
      Σ_t β/D ‖ẍ(t) − ẍ(t−1)‖ Δt, ``reg_term`` as above, ``cost`` = tracking + jerk + γ reg;

    with Δt the logging period (the costs c(t) are integrated over time) and D = nv; every kind
    also gives ``failed``, ``reason`` and ``t_end``.
    """
    t, x = log_arrays(built, "state", root_context)
    monitor = built.stop_rules
    # The stop rules' verdict on the final state (what stopped the run); an error ended it
    # mid-step instead, where there is no verdict.
    outcome = None
    if monitor is not None and not error:
        outcome = monitor.outcome(monitor.GetMyContextFromRoot(root_context))
    failed = bool(error) or (outcome is not None and outcome.failed)
    reason = error or (outcome.reason if outcome is not None else "")
    kind = scenario.kind
    if kind == "reaching":
        u = log_arrays(built, "torque", root_context)[1] if t.size >= 2 else None
        at_rest = outcome is not None and outcome.at_rest
        return reaching_components(
            built, scenario, np.asarray(built.ee_target), t, x, u, failed, reason, at_rest
        )
    if t.size < 2:
        return cost_components(built, scenario, t, x, None, failed, reason)
    _, reg = log_arrays(built, "regularization", root_context)
    if kind == "force":
        return cost_components(built, scenario, t, x, reg[0], failed, reason)
    _, a = log_arrays(built, "acceleration", root_context)
    _, x_des = log_arrays(built, "ee_position_desired", root_context)
    return cost_components(built, scenario, t, x, reg[0], failed, reason, a, x_des)


def cost_components(
    built, scenario: SoftPriorityScenario, t, x, reg, failed: bool, reason: str, a=None, x_des=None
) -> dict:
    """Eq. 3.5 (force) or 3.6 (tracking/switching) components of one run from its samples.

    Args:
        built: what the EE series needs (``ctrl_model``, ``ee_parameters``, ``nq``; a
            :class:`SoftPriorityBuilt` or a batch's equivalent).
        scenario: the goal's scenario (its kind and score weights).
        t: the sample times [s].
        x: the states (nq + nv × samples).
        reg: Σ_i λ_i ‖τ_i‖ per sample [N·m] (``None`` with fewer than two samples).
        failed: the stop rules' (or an error's) verdict.
        reason: why the run stopped ("" when it went on to the end).
        a: tracking: the generalized accelerations (nv × samples) [rad/s²].
        x_des: tracking: the EE position reference per sample (m × samples) [m].

    Returns:
        ``failed``, ``reason``, ``t_end``, ``cost`` and the terms (:func:`goal_components`).
    """
    nq = built.nq
    D = x.shape[0] - nq
    q, v = x[:nq], x[nq:]
    result = _verdict(t, x, failed, reason)
    score = scenario.score
    if t.size < 2:
        result["cost"] = score.cost_max
        return result
    dt = float(np.median(np.diff(t)))
    reg_term = RegularizationTerm(reg, dt, D)
    if scenario.kind == "force":
        x_ee = full_ee_series(built, q)
        ee_term = DisplacementTerm(x_ee, dt, score.alpha_ee)
        q_term = DisplacementTerm(q, dt, score.beta_q / D)
        result.update(ee_term=ee_term, q_term=q_term, reg_term=reg_term)
        result["cost"] = ee_term + q_term + score.gamma_regularization * reg_term
        if failed:
            result["cost"] = score.cost_max
        return result
    # tracking / switching
    x_ee, _, xdd = ee_series(built, q, v, a)
    n = min(x_ee.shape[1], x_des.shape[1])
    error_norm = np.linalg.norm(x_des[:, :n] - x_ee[:, :n], axis=0)
    tracking_term = TrackingTerm(error_norm, dt, score.alpha_tracking)
    jerk_term = DisplacementTerm(xdd, dt, score.beta_jerk / D)
    result.update(
        tracking_term=tracking_term,
        jerk_term=jerk_term,
        reg_term=reg_term,
        tracking_error_max=float(error_norm.max()),
        tracking_error_rms=float(np.sqrt(np.mean(error_norm**2))),
    )
    result["cost"] = tracking_term + jerk_term + score.gamma_regularization * reg_term
    if failed:
        result["cost"] = score.cost_max
    return result


def _verdict(t, x, failed: bool, reason: str) -> dict:
    """``failed``, ``reason``, ``t_end`` of a finished run.

    A non-finite state fails it, and so does a run that ended before its second sample (the
    caller then gives the worst values).
    """
    if not np.all(np.isfinite(x)):
        failed, reason = True, reason or "non-finite state"
    result = {"failed": failed, "reason": reason, "t_end": float(t[-1]) if t.size else 0.0}
    if t.size < 2:
        result.update(failed=True, reason=reason or "no samples")
    return result


def reaching_components(
    built, scenario: SoftPriorityScenario, target, t, x, u, failed: bool, reason: str, at_rest
) -> dict:
    """Eq. 3.4's components of one reaching run from its samples (one goal's signals).

    Args:
        built: what the EE series needs (``ctrl_model``, ``ee_parameters``, ``nq``; a
            :class:`SoftPriorityBuilt` or a batch's equivalent).
        scenario: the goal's scenario (its score and reaching settings).
        target: the goal's EE target [m].
        t: the sample times [s].
        x: the states (nq + nv × samples).
        u: the torques (nv × samples) [N·m], ``None`` with fewer than two samples.
        failed: the stop rules' (or an error's) verdict.
        reason: why the run stopped ("" when it went on to the end).
        at_rest: the run stopped at rest.

    Returns:
        ``failed``, ``reason``, ``t_end``, ``d_end``, ``b``, ``at_rest``, ``converged``,
        ``score`` (module :func:`goal_components`).
    """
    nq = built.nq
    D = x.shape[0] - nq
    q, v = x[:nq], x[nq:]
    result = _verdict(t, x, failed, reason)
    score = scenario.score
    if t.size < 2:
        result.update(d_end=score.d_max, b=0.0, at_rest=False, converged=False)
        result["score"] = reaching_score(result, score)
        return result
    dt = float(np.median(np.diff(t)))
    finite = np.all(np.isfinite(x), axis=0)
    k_end = int(np.flatnonzero(finite)[-1])
    x_ee, _ = ee_series(built, q[:, k_end : k_end + 1], v[:, k_end : k_end + 1])
    d_end = float(np.linalg.norm(x_ee[:, 0] - np.asarray(target)))
    b = EnergyTerm(u[:, : k_end + 1], dt, D)
    result.update(
        d_end=d_end,
        t_end=float(t[k_end]),
        b=b,
        at_rest=bool(at_rest),
        converged=bool(at_rest and d_end <= scenario.reaching.converged_distance),
    )
    result["score"] = reaching_score(result, score)
    return result


def reaching_score(result: dict, score: ScoreConfig) -> float:
    """Goal score s = −α d_end − β t_end − γ b (eq. 3.4) with the thesis' special cases.

    A failed run (limit violation) gets the worst score −α d_max − β t_max − γ b_max; a run that
    did not converge (not at rest near the target by t_max) uses d_end = d_max.
    """
    weights = dict(alpha=score.alpha_distance, beta=score.beta_duration, gamma=score.gamma_energy)
    if result["failed"]:
        return ReachingScore(score.d_max, score.t_max, score.b_max, **weights)
    d = result["d_end"] if result.get("converged") else score.d_max
    return ReachingScore(d, result["t_end"], result["b"], **weights)
