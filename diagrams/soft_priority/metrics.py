"""Metrics of the chapter-3 runs and how the batch compares them."""

from __future__ import annotations

import numpy as np

from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.signals import log_arrays
from primo.diagrams.soft_priority.build import SoftPriorityBuilt
from primo.diagrams.soft_priority.schema import SoftPriorityScenario
from primo.diagrams.soft_priority.scores import goal_components
from primo.diagrams.soft_priority.switching import run_switching, switching_summary


def torque_shares(built: SoftPriorityBuilt, root_context) -> dict:
    """Per objective: share of Σ_t Σ_j |λ_i τ_i,j| (as Tables 3.2/3.3 "τ" columns) [%]."""
    _, w = log_arrays(built, "weighted_torques", root_context)
    names = built.objective_names
    nv = built.plant.num_velocities()
    totals = np.array([np.sum(np.abs(w[i * nv : (i + 1) * nv])) for i in range(len(names))])
    learned = totals[1:]
    denominator = learned.sum() if learned.sum() > 0 else 1.0
    return {name: float(100 * value / denominator) for name, value in zip(names[1:], learned)}


def soft_priority_metrics(
    built: SoftPriorityBuilt, scenario: SoftPriorityScenario, root_context
) -> dict:
    """Metrics of a chapter-3 run: the goal components, torque shares, switching peaks."""
    error = built.error
    result = goal_components(built, scenario, root_context, error)
    result["torque_share_percent"] = torque_shares(built, root_context)
    result["priorities"] = [float(v) for v in built.priorities]
    result["objectives"] = list(built.objective_names[1:])
    if scenario.kind == "switching":
        this = switching_summary(built, scenario, root_context, error)
        runs = {scenario.switching.blend: this}
        if scenario.switching.compare_blends:
            other = "hard" if scenario.switching.blend == "sigmoid" else "sigmoid"
            runs[other] = run_switching(scenario, other)
        built.switching_runs = runs
        for blend, run in runs.items():
            result[f"peak_torque_rate_{blend}"] = run["peak_torque_rate"]  # [N·m/s]
            result[f"tracking_error_max_{blend}"] = run["components"].get("tracking_error_max")
    return result


#: How the chapter-3 metrics are compared (primo.diagrams.metric_spec). The goal costs of
#: eqs. 3.5 and 3.6 and their terms are higher-is-worse, the score of eq. 3.4 lower-is-worse.
SOFT_PRIORITY_METRIC_SPECS = (
    Exact("failed", "bool", "higher", "a limit violated or a non-finite state"),
    Exact("converged", "bool", "lower", "at rest within converged_distance"),
    Exact("at_rest", "bool", "lower", "the monitor saw the arm at rest"),
    MetricSpec("t_end", "s", "both", "end of the goal run"),
    MetricSpec("d_end", "m", "higher", "‖x_ee(t_end) − target‖"),
    MetricSpec("b", "N·m·s", "higher", "∫ Σ_j |τ_j| dt / D"),
    MetricSpec("score", "1", "lower", "eq. 3.4 goal score (higher is better)"),
    MetricSpec("cost", "1", "higher", "eq. 3.5 / 3.6 goal cost"),
    MetricSpec("*_term", "1", "higher", "a term of the eq. 3.5 / 3.6 cost"),
    MetricSpec("peak_torque_rate_*", "N·m/s", "higher", "peak |τ̇| around the switch"),
    MetricSpec("tracking_error_*", "m", "higher", "end-effector tracking error"),
)

#: planar3_reaching's λ_init run is not smooth in its start: a perturbation of the initial
#: angles by 1e-13 rad moves b by up to 0.037 N·m·s (two clusters, ≈ 1.403 and ≈ 1.437 over
#: the 1 s regression run; the same offset over 4 s), d_end by up to 8.0e-5 m (1 s; 3.2e-5 m
#: over 4 s) and the eq. 3.4 score by 1.8e-4 (eight perturbed runs, 2026-12-20). A bit-level
#: change anywhere in the tick (another summation order, an FMA) does the same, so these
#: three are compared at ≈ 3–6× that spread, not at CONTINUOUS_RTOL. d_end still catches a
#: changed controller: +10 % on λ_EEP or λ_EED moves it by 3.8e-3 / 4.0e-3 m (≈ 19× its
#: tolerance); b (+0.040 / +0.004) and the score are coarse checks only.
PLANAR3_REACHING_METRIC_SPECS = (
    MetricSpec("b", "N·m·s", "higher", "∫ Σ_j |τ_j| dt / D (1e-13 rad spread 0.037)", atol=0.1),
    MetricSpec("d_end", "m", "higher", "‖x_ee(t_end) − target‖ (spread 8e-5 m)", atol=2e-4),
    MetricSpec("score", "1", "lower", "eq. 3.4 goal score (spread 1.8e-4)", atol=1e-3),
    *SOFT_PRIORITY_METRIC_SPECS,
)

#: coman_force over its full 5 s (suite ``full``) is as sensitive: perturbing the 11 initial
#: angles by 1e-13–1e-11 rad (six runs, 2026-12-21) spreads the eq. 3.5 cost over 6.2e-5 and its
#: terms over 1.05e-4 (ee), 6.3e-5 (q), 8.6e-5 (reg), 4.7–58× CONTINUOUS_RTOL; the soft
#: objectives on the forest moved them by at most 4.8e-5. Compared at ≈ 5× that spread.
COMAN_FORCE_METRIC_SPECS = (
    MetricSpec("cost", "1", "higher", "eq. 3.5 goal cost (1e-13 rad spread 6.2e-5)", atol=3e-4),
    MetricSpec("*_term", "1", "higher", "a term of the eq. 3.5 cost (spread ≤ 1.05e-4)", atol=5e-4),
    *SOFT_PRIORITY_METRIC_SPECS,
)

#: The specs of each scenario of the family (the others: SOFT_PRIORITY_METRIC_SPECS).
METRIC_SPECS_OF = {
    "planar3_reaching": PLANAR3_REACHING_METRIC_SPECS,
    "coman_force": COMAN_FORCE_METRIC_SPECS,
}
