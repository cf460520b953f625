"""Metrics of the interference scenarios (thesis ch. 4) and how the batch compares them.

Each ``*_metrics(built, scenario, root_context)`` computes a scenario's numbers from the
recorded signals of its build (primo.diagrams.interference.build); each ``*_METRIC_SPECS``
declares their units, tolerances and regression directions (primo.diagrams.metric_spec).
Projector residuals (≈ 1e-16) are covered by the absolute 1e-9; settle times are threshold
crossings on the 1 ms log, compared to one logger sample.
"""

from __future__ import annotations

import numpy as np

from primo.diagrams.built import BuiltDiagram
from primo.diagrams.interference.build import (
    Lwr11ExtendedSotBuilt,
    LwrPrioritySwapBuilt,
    Planar4GhcBuilt,
)
from primo.diagrams.interference.schema import (
    Lwr11ExtendedSotScenario,
    LwrPrioritySwapScenario,
    Planar2ShapingScenario,
    Planar4GhcScenario,
)
from primo.diagrams.interference.shaping import planar2_analysis
from primo.diagrams.interference.tasks import AXIS_INDEX, LWR11_TASKS, lwr11_ramps
from primo.diagrams.metric_spec import Exact, MetricSpec
from primo.diagrams.signals import Metrics


def recorded(built: BuiltDiagram, name: str, root_context) -> tuple[np.ndarray, np.ndarray]:
    """(sample times [s], data (size × samples)) of the logger ``name`` of a run."""
    log = built.loggers[name].FindLog(root_context)
    return np.asarray(log.sample_times()), np.asarray(log.data())


def settle_time(t: np.ndarray, error_norm: np.ndarray, tolerance: float) -> float:
    """The first time after which ‖e‖ stays below ``tolerance`` (inf if it never does) [s]."""
    above = np.flatnonzero(error_norm >= tolerance)
    if above.size == 0:
        return float(t[0])
    if above[-1] == t.size - 1:
        return float("inf")
    return float(t[above[-1] + 1])


def torque_rate(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """max_k |Δu_k / Δt| per sample interval [N·m/s]."""
    return np.max(np.abs(np.diff(u, axis=1)), axis=0) / np.diff(t)


def coupling_norm_series(built: Planar4GhcBuilt, label: str, root_context):
    """(t, ‖ẍ_{i→j}‖ as an array (K, K, samples)) of one planar4 run."""
    t, norms = recorded(built, f"{label}.coupling_norms", root_context)
    return t, norms.reshape(2, 2, -1)


# =============================================================================================
# planar2_shaping (sec. 4.2, Fig. 4.1)


def planar2_metrics(built: BuiltDiagram, scenario: Planar2ShapingScenario, root_context) -> dict:
    """Fig. 4.1's numbers: J_x, J_y, the α = 0 and β = −0.17 projections of τ and the checks."""
    result = planar2_analysis(built, scenario, root_context)
    tau = result["tau"]
    metrics = {
        "J_x": result["J_xy"][0].tolist(),
        "J_y": result["J_xy"][1].tolist(),
        "beta_star": result["beta_star"],
        "H_perp_alpha0_tau": (result["H_perp"][-1] @ tau).tolist(),
        "N_perp_alpha0_tau": (tau - result["H_perp"][-1] @ tau).tolist(),
        "H_obl_alpha0_tau": (result["H_obl"][-1] @ tau).tolist(),
        "N_obl_alpha0_tau": (tau - result["H_obl"][-1] @ tau).tolist(),
        "H_beta_last_tau": (result["H_beta"][-1] @ tau).tolist(),
    }
    metrics.update(result["checks"])
    return metrics


PLANAR2_METRIC_SPECS = (
    MetricSpec("beta_star", "1", "both", "β of W_β nearest the oblique projector (eq. 4.23)"),
    MetricSpec("idempotence_defect_mid", "1", "both", "max |H H − H| for 0 < α < 1 (expected ≠ 0)"),
    MetricSpec("obl_asymmetry_mid", "1", "both", "max |H − Hᵀ| of H_α,∠, 0 < α < 1 (≠ 0)"),
    MetricSpec("*", "1", "higher", "a residual of eqs. 4.18–4.23 (≈ 0)"),
)


# =============================================================================================
# planar4_ghc (secs. 4.4.3–4.4.4, Fig. 4.7)


def planar4_run_metrics(
    built: Planar4GhcBuilt, scenario: Planar4GhcScenario, root_context, label: str
) -> dict:
    """Coupling, settling and joint-limit numbers of one planar4 run."""
    t, norms = coupling_norm_series(built, label, root_context)
    _, e_a = recorded(built, f"{label}.A.error", root_context)
    _, e_b = recorded(built, f"{label}.B.error", root_context)
    _, x = recorded(built, f"{label}.state", root_context)
    _, u = recorded(built, f"{label}.torque", root_context)
    err_a, err_b = np.linalg.norm(e_a, axis=0), np.linalg.norm(e_b, axis=0)
    instance = built.instances[label]
    plant = built.plant
    nq = plant.num_positions(instance)
    limit = float(plant.GetPositionUpperLimits()[0])  # planar4: ±π on every joint
    effort_limit = float(plant.GetEffortUpperLimits()[0])  # [N·m], the same on every joint
    q = x[:nq]
    start = t <= 0.1
    settle_a = settle_time(t, err_a, scenario.settle_tolerance)
    settle_b = settle_time(t, err_b, scenario.settle_tolerance)
    return {
        "coupling_A_to_B_max": float(norms[0, 1].max()),  # ‖J_B M⁻¹ N'_A τ_A‖ [m/s²]
        "coupling_B_to_A_max": float(norms[1, 0].max()),  # ‖J_A M⁻¹ N'_B τ_B‖ [m/s²]
        "coupling_A_to_B_start": float(norms[0, 1][start].max()),  # max over t ≤ 0.1 s
        "coupling_B_to_A_start": float(norms[1, 0][start].max()),
        "own_A_max": float(norms[0, 0].max()),
        "own_B_max": float(norms[1, 1].max()),
        "settle_time_A": settle_a,
        "settle_time_B": settle_b,
        "settle_time": max(settle_a, settle_b),
        "final_error_A": float(err_a[-1]),
        "final_error_B": float(err_b[-1]),
        "max_abs_q": float(np.abs(q).max()),
        "joint_limit_margin": float(limit - np.abs(q).max()),  # < ~0: at/over the ±π limit
        "hits_joint_limits": bool(np.abs(q).max() >= limit - 1e-3),
        "peak_joint_speed": float(np.linalg.norm(x[nq:], axis=0).max()),
        "peak_torque": float(np.abs(u).max()),  # commanded [N·m]
        "torque_clamped": bool(np.abs(u).max() > effort_limit),  # the plant clamped it
    }


def planar4_metrics(built: Planar4GhcBuilt, scenario: Planar4GhcScenario, root_context) -> dict:
    """Per run ``<label>.<metric>`` (see planar4_run_metrics) and the Fig. 4.7 claims."""
    metrics: dict = {}
    per_run = {}
    for weighting, alpha, label in built.runs:
        per_run[label] = planar4_run_metrics(built, scenario, root_context, label)
        for key, value in per_run[label].items():
            metrics[f"{label}.{key}"] = value
    # The strict-priority decoupling of DynGHC (eq. 4.30): the lower task's acceleration in the
    # higher task's space, B→A for α_AB = 0 (A ▷ B) and A→B for α_AB = 1 (B ▷ A).
    for weighting in ("dynghc", "ghc"):
        values = []
        for w, alpha, label in built.runs:
            if w == weighting and alpha in (0.0, 1.0):
                key = "coupling_B_to_A_max" if alpha == 0.0 else "coupling_A_to_B_max"
                values.append(per_run[label][key])
        if values:
            metrics[f"{weighting}.strict_lower_to_higher_coupling_max"] = float(max(values))
    return metrics


PLANAR4_METRIC_SPECS = (
    Exact("*.hits_joint_limits", "bool", "higher", "some |q| reached the ±π limit"),
    Exact("*.torque_clamped", "bool", "higher", "the plant clamped a torque"),
    MetricSpec("*coupling*", "m/s²", "higher", "‖J_j M⁻¹ N'_i τ_i‖ of one task on another"),
    MetricSpec("*.own_*_max", "m/s²", "both", "a task's own acceleration peak"),
    MetricSpec("*.settle_time*", "s", "higher", "‖e‖ stays below settle_tolerance", atol=1e-3),
    MetricSpec("*.final_error_*", "m", "higher", "‖e‖ at the end"),
    MetricSpec("*.max_abs_q", "rad", "both", "max |q|"),
    MetricSpec("*.joint_limit_margin", "rad", "lower", "π − max |q|"),
    MetricSpec("*.peak_joint_speed", "rad/s", "higher", "max ‖q̇‖"),
    MetricSpec("*.peak_torque", "N·m", "higher", "max |τ| commanded"),
)


# =============================================================================================
# lwr_priority_swap (sec. 4.4.5, Fig. 4.8)


def lwr_metrics(
    built: LwrPrioritySwapBuilt, scenario: LwrPrioritySwapScenario, root_context
) -> dict:
    """Per run: peak ‖q̇‖, peak torque rate, task errors before the swap and at the end."""
    metrics: dict = {}
    t1 = scenario.transition_start
    for weighting, duration, label in built.runs:
        t, x = recorded(built, f"{label}.state", root_context)
        _, u = recorded(built, f"{label}.torque", root_context)
        nq = built.plant.num_positions(built.instances[label])
        speed = np.linalg.norm(x[nq:], axis=0)
        rate = torque_rate(t, u)
        metrics[f"{label}.peak_joint_speed"] = float(speed.max())  # [rad/s]
        metrics[f"{label}.peak_torque_rate"] = float(rate.max())  # [N·m/s]
        metrics[f"{label}.final_joint_speed"] = float(speed[-1])
        for task in ("A", "B", "C"):
            _, e = recorded(built, f"{label}.{task}.error", root_context)
            norm = np.linalg.norm(e, axis=0)
            metrics[f"{label}.{task}.error_before"] = float(norm[np.searchsorted(t, t1) - 1])
            metrics[f"{label}.{task}.error_final"] = float(norm[-1])
    return metrics


LWR_SWAP_METRIC_SPECS = (
    MetricSpec("*.C.error_*", "rad", "higher", "posture task error ‖e_C‖"),
    MetricSpec("*.error_*", "m", "higher", "end-effector (A) or elbow (B) error ‖e‖"),
    MetricSpec("*joint_speed", "rad/s", "higher", "‖q̇‖ (peak, final)"),
    MetricSpec("*.peak_torque_rate", "N·m/s", "higher", "max |τ̇| through the swap"),
)


# =============================================================================================
# lwr11_extended_sot (sec. 4.3, Figs. 4.3–4.4)


def lwr11_phases(scenario: Lwr11ExtendedSotScenario, duration: float) -> list[tuple[float, float]]:
    """The constant-activation phases [t_a, t_b] between ramps (times scaled)."""
    ramps = lwr11_ramps(scenario)
    edges = sorted({0.0, duration, *(t for r in ramps for t in (r.t1, r.t2) if t < duration)})
    active = [(r.t1, r.t2) for r in ramps]
    phases = []
    for a, b in zip(edges[:-1], edges[1:]):
        if not any(t1 < b and a < t2 for t1, t2 in active):  # no ramp running inside
            phases.append((a, b))
    return phases


def lwr11_metrics(
    built: Lwr11ExtendedSotBuilt, scenario: Lwr11ExtendedSotScenario, root_context
) -> dict:
    """Per constant phase: RMS error per task and axis; torque continuity; hand-over ratios.

    ``phase<k>.<task>.<axis>_rms`` is the RMS of the error over the phase without its first
    ``phase_skip`` seconds (the transient after a ramp). ``handover.*`` is the ratio of an
    error RMS after a deactivation to before it (< 1: the dimension went to the next task).
    Torque continuity: the peak |Δu|/Δt inside ramps and outside them (after 0.5 s).
    """
    t, _ = recorded(built, "state", root_context)
    duration = float(t[-1])
    phases = lwr11_phases(scenario, duration)
    errors = {name: recorded(built, f"sot.{name}.error", root_context)[1] for name in LWR11_TASKS}
    skip = scenario.phase_skip * scenario.time_scale
    metrics = Metrics(phases=[list(p) for p in phases])
    rms = {}
    for k, (a, b) in enumerate(phases):
        window = (t >= min(a + skip, 0.5 * (a + b))) & (t <= b)
        for name in LWR11_TASKS:
            for axis, i in AXIS_INDEX.items():
                value = float(np.sqrt(np.mean(errors[name][i, window] ** 2)))
                rms[(k, name, axis)] = value
                metrics[f"phase{k}.{name}.{axis}_rms"] = value
    # Hand-over: for each ramp to 0, the next task's same-axis error before vs after.
    for ramp in built.ramps:
        if ramp.target != 0.0:
            continue
        task_index, axis_index = divmod(ramp.index, 3)
        if task_index + 1 >= len(LWR11_TASKS):
            continue
        axis = "xyz"[axis_index]
        before = max((k for k, (a, b) in enumerate(phases) if b <= ramp.t1 + 1e-9), default=None)
        after = min((k for k, (a, b) in enumerate(phases) if a >= ramp.t2 - 1e-9), default=None)
        if before is None or after is None:
            continue
        own, nxt = LWR11_TASKS[task_index], LWR11_TASKS[task_index + 1]
        ratio = rms[(after, nxt, axis)] / max(rms[(before, nxt, axis)], 1e-12)
        metrics[f"handover.{own}_{axis}_to_{nxt}_{axis}"] = ratio
        metrics[f"handover.{own}_{axis}_own_after_over_before"] = rms[(after, own, axis)] / max(
            rms[(before, own, axis)], 1e-12
        )
    _, u = recorded(built, "sot.torque", root_context)
    rate = torque_rate(t, u)
    mid = 0.5 * (t[1:] + t[:-1])
    in_ramp = np.zeros(mid.size, dtype=bool)
    for ramp in built.ramps:
        in_ramp |= (mid >= ramp.t1) & (mid <= ramp.t2)
    settled = mid > 0.5
    needs = "samples inside an activation ramp"
    metrics.window("torque_rate_max_in_ramps", rate[in_ramp], np.max, needs)
    needs = "samples after 0.5 s outside the activation ramps"
    metrics.window("torque_rate_max_outside", rate[settled & ~in_ramp], np.max, needs)
    step = np.abs(np.diff(u, axis=1))[:, settled].ravel()
    metrics.window("torque_step_max", step, np.max, "samples after 0.5 s")
    # Boundedness: the commanded torque against the plant's effort limits (which a discrete
    # plant clamps to), and the peak rate after the initial transient [N·m], [N·m/s].
    limits = built.plant.GetEffortUpperLimits()
    metrics["peak_torque"] = float(np.abs(u).max())
    metrics["peak_torque_over_effort_limit"] = float(np.max(np.abs(u).max(axis=1) / limits))
    metrics.window("torque_rate_max", rate[settled], np.max, "samples after 0.5 s")
    metrics["time_of_peak_torque"] = float(t[np.argmax(np.max(np.abs(u) / limits[:, None], 0))])
    return metrics


LWR11_METRIC_SPECS = (
    MetricSpec("phase*_rms", "m", "higher", "a task axis' RMS error over a constant phase"),
    MetricSpec("handover.*", "1", "both", "error RMS after / before a deactivation"),
    MetricSpec("peak_torque", "N·m", "higher", "max |τ|"),
    MetricSpec("peak_torque_over_effort_limit", "1", "higher", "max |τ_j| / τ_max,j"),
    MetricSpec("time_of_peak_torque", "s", "both", "when the peak |τ|/τ_max occurs", atol=1e-3),
    MetricSpec("torque_rate_max*", "N·m/s", "higher", "peak |Δu|/Δt (in / outside ramps)"),
    MetricSpec("torque_step_max", "N·m", "higher", "peak |Δu| between samples"),
)
