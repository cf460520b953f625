"""Metrics of ``lwr_toppra_motion`` and the tolerances of the scenario's claims.

Time-optimality. toppra's parameterization *is* the time-optimal one along its path under its
constraints (TOPP-RA), so the scenario checks (metrics, tests) that (a) some constraint is
active: the reference's largest ratio max_t (|q̇|/v_max, |q̈|/a_max, |τ_ID|/τ_max) lies in
[0.9, 1 + :data:`SATURATION_MARGIN`] (toppra's constant-acceleration parameterization exceeds a
limit slightly between its grid points); (b) the executed motions take toppra's duration, to
within :data:`DURATION_MARGIN`; (c) the executed motions keep the limits to within
:data:`LIMIT_TOLERANCE`.
"""

from __future__ import annotations

import numpy as np

from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays, rms
from primo.diagrams.toppra.build import RUNS, ToppraBuilt
from primo.diagrams.toppra.schema import ToppraMotionScenario

# The tolerances of the scenario's claims (metrics, tests), with the shipped scenario's numbers:
# toppra's constant-acceleration parameterization may exceed a limit between its grid points
# (measured: 0.26 % in |q̇|, < 0.01 % in |q̈| and |τ|).
SATURATION_MARGIN = 0.02
# Executed |q̇| and |τ| exceed the reference's by the tracking feedback: |ė| ≤ 0.02 rad/s (1 % of
# the smallest v_max), M (K e + D ė) a few N·m at most; measured excess ≤ 0.4 %.
LIMIT_TOLERANCE = 0.02
# Executed |q̈| (differences of the discrete plant's q̇): at every step of toppra's piecewise-
# constant s̈ the eq. 2.12 command adds K e + D ė on top of q̈_des, ≤ (K e_max + D ė_max) / a_max
# = 5.5 % of a_max; measured 3.5 % (eq. 2.12), 3.7 % (DynGHC).
ACCELERATION_TOLERANCE = 0.06
# |T_executed / T_planned − 1|: the executed duration runs from leaving to entering the settle
# band (1e-3 rad), which the motion crosses in √(2·tol/a_max) ≈ 10 ms at each end (ruckig,
# jerk-limited: (6·tol/j_max)^(1/3) ≈ 23 ms); measured 0.7 % (toppra), 1.3 % (ruckig).
DURATION_MARGIN = 0.02
SETTLE_HOLD = 0.1  # [s] the run must go on this long after a motion's end for its duration


def run_arrays(built: ToppraBuilt, run: str, root_context):
    """(t [s], q, q̇, τ) of one run, each (7 × samples)."""
    t, x = log_arrays(built, f"{run}.state", root_context)
    _, u = log_arrays(built, f"{run}.torque", root_context)
    n = min(t.size, u.shape[1])
    nq = x.shape[0] // 2
    return t[:n], x[:nq, :n], x[nq:, :n], u[:, :n]


def reference_of(run: str) -> str:
    """The reference source a run follows: ``"ruckig"`` or ``"toppra"``."""
    return "ruckig" if run.startswith("ruckig") else "toppra"


def _executed_duration(t, q, q_start, q_end, tolerance: float) -> float:
    """From leaving ``q_start`` to staying within ``tolerance`` of ``q_end`` (‖·‖∞) [s]."""
    away = np.max(np.abs(q - q_start[:, None]), axis=0) > tolerance
    outside = np.max(np.abs(q - q_end[:, None]), axis=0) > tolerance
    if not np.any(away) or outside[-1]:
        return float("inf")
    depart = t[np.argmax(away)]
    arrive = t[np.flatnonzero(outside)[-1] + 1] if np.any(outside) else t[0]
    return float(arrive - depart)


def toppra_metrics(built: ToppraBuilt, scenario: ToppraMotionScenario, root_context) -> dict:
    """The plans' durations and peaks, and per run the executed limits, durations and errors.

    Planned (from the build): ``toppra.duration`` (time-optimal under all constraints) and
    ``toppra.duration_without_torque_limit`` [s], their ratio ``toppra.torque_limit_slowdown``,
    the reference's peak ratios ``toppra.peak_{velocity,acceleration,torque}_ratio`` (per joint
    under ``…_per_joint``) and ``toppra.saturation`` (their max, in [0.9, 1 + 2 %] for a
    time-optimal motion), the same for ``ruckig.*`` (its torques relative to toppra's τ_max,
    which ruckig does not know) and ``duration_ratio_ruckig_over_toppra``.

    Executed, for each run in :data:`RUNS`: ``<run>.peak_velocity_ratio`` (max |q̇_j|/v_max,j),
    ``<run>.peak_acceleration_ratio`` (of the finite differences of the logged q̇),
    ``<run>.peak_torque_ratio`` (max |τ_j|/τ_max,j of the command; per joint under
    ``…_per_joint``), ``<run>.tracking_error_max`` / ``_rms`` (‖q_ref − q‖∞ [rad]),
    ``<run>.velocity_error_max`` (‖q̇_ref − q̇‖∞ [rad/s]),
    ``<run>.executed_duration`` (leaving waypoint 0 until staying within ``settle_tolerance``
    of the last waypoint [s]) and ``<run>.duration_ratio`` (that / the planned duration);
    ``toppra_dynghc.ee_error_max`` [m] and ``posture_error_max`` [rad]; and
    ``executed_duration_ratio_ruckig_over_toppra``, ``peak_torque_ruckig_over_toppra``
    (executed, the two eq. 2.12 runs).
    """
    plans = built.plans
    limits = plans["limits"]
    metrics = Metrics()
    planned = {"toppra": plans["duration"], "ruckig": plans["ruckig"]["duration"]}
    metrics["toppra.duration"] = planned["toppra"]
    metrics["toppra.duration_without_torque_limit"] = plans["duration_free"]
    metrics["toppra.torque_limit_slowdown"] = planned["toppra"] / plans["duration_free"]
    metrics["ruckig.duration"] = planned["ruckig"]
    metrics["ruckig.segment_durations"] = plans["ruckig"]["segments"]
    metrics["duration_ratio_ruckig_over_toppra"] = planned["ruckig"] / planned["toppra"]
    for name in ("toppra", "ruckig"):
        peaks = plans[f"{name}_peaks"]
        for kind, values in peaks.items():
            metrics[f"{name}.peak_{kind}_ratio"] = float(np.max(values))
            metrics[f"{name}.peak_{kind}_ratio_per_joint"] = values.tolist()
        metrics[f"{name}.saturation"] = float(max(np.max(v) for v in peaks.values()))

    start = scenario.path.start_time
    waypoints = plans["source"].waypoints()
    for run in RUNS:
        t, q, v, u = run_arrays(built, run, root_context)
        reference = reference_of(run)
        _, q_ref = log_arrays(built, f"{reference}.position", root_context)
        _, v_ref = log_arrays(built, f"{reference}.velocity", root_context)
        n = min(t.size, q_ref.shape[1], v_ref.shape[1])
        error = np.max(np.abs(q_ref[:, :n] - q[:, :n]), axis=0)
        metrics.window(f"{run}.tracking_error_max", error, np.max, "samples")
        metrics.window(f"{run}.tracking_error_rms", error, rms, "samples")
        velocity_error = np.max(np.abs(v_ref[:, :n] - v[:, :n]), axis=0)
        metrics.window(f"{run}.velocity_error_max", velocity_error, np.max, "samples")
        velocity = np.abs(v) / limits["v_max"][:, None]
        metrics.window(f"{run}.peak_velocity_ratio", velocity.reshape(-1), np.max, "samples")
        torque = np.abs(u) / limits["tau_max"][:, None]
        metrics.window(f"{run}.peak_torque_ratio", torque.reshape(-1), np.max, "samples")
        metrics.window(f"{run}.peak_torque_ratio_per_joint", torque, np.max, "samples")
        # The discrete plant's q̇ is piecewise constant per step: its differences are q̈.
        acceleration = np.abs(np.diff(v, axis=1)) / np.diff(t)[None, :] / limits["a_max"][:, None]
        metrics.window(
            f"{run}.peak_acceleration_ratio", acceleration.reshape(-1), np.max, "two samples"
        )
        end = start + planned[reference] + SETTLE_HOLD
        duration = _executed_duration(t, q, waypoints[0], waypoints[-1], scenario.settle_tolerance)
        metrics.window(
            f"{run}.executed_duration",
            t[t >= end],
            lambda _, axis, duration=duration: duration,
            f"samples after t = {end:.3f} s (path.start_time + the {reference} motion's "
            f"{planned[reference]:.3f} s + {SETTLE_HOLD:g} s)",
        )
        executed = metrics[f"{run}.executed_duration"]
        if executed is None:
            why = metrics.missing[f"{run}.executed_duration"]
            metrics.mark_missing(f"{run}.duration_ratio", why)
        else:
            metrics[f"{run}.duration_ratio"] = executed / planned[reference]
    for task in ("ee", "posture"):
        _, e = log_arrays(built, f"toppra_dynghc.{task}.error", root_context)
        norm = np.max(np.abs(e), axis=0) if task == "posture" else np.linalg.norm(e, axis=0)
        metrics.window(f"toppra_dynghc.{task}_error_max", norm, np.max, "samples")
    for key, ratio_key in (
        ("executed_duration", "executed_duration_ratio_ruckig_over_toppra"),
        ("peak_torque_ratio", "peak_torque_ruckig_over_toppra"),
    ):
        ruckig_value, toppra_value = metrics[f"ruckig_pd.{key}"], metrics[f"toppra_pd.{key}"]
        if ruckig_value is None or toppra_value is None:
            why = metrics.missing.get(f"ruckig_pd.{key}") or metrics.missing.get(f"toppra_pd.{key}")
            metrics.mark_missing(ratio_key, why)
        else:
            metrics[ratio_key] = ruckig_value / toppra_value
    return metrics


#: How the toppra/ruckig metrics are compared (primo.diagrams.metric_spec): planned durations
#: and the ratios that define the experiment two-sided; errors and peaks higher-is-worse.
TOPPRA_METRIC_SPECS = (
    MetricSpec("*.duration", "s", "both", "planned motion duration"),
    MetricSpec("*.duration_without_torque_limit", "s", "both", "toppra without τ limits"),
    MetricSpec("*.torque_limit_slowdown", "1", "both", "toppra duration with / without τ"),
    MetricSpec("*duration_ratio*", "1", "both", "executed or planned duration ratio"),
    MetricSpec("*.executed_duration", "s", "higher", "until settled at the last waypoint"),
    MetricSpec("*.saturation", "1", "both", "max of the plan's peak ratios (≈ 1: optimal)"),
    MetricSpec("toppra.peak_*_ratio", "1", "both", "planned peak / limit"),
    MetricSpec("ruckig.peak_*_ratio", "1", "both", "planned peak / limit"),
    MetricSpec("*.peak_*_ratio", "1", "higher", "executed peak / limit"),
    MetricSpec("peak_torque_ruckig_over_toppra", "1", "both", "executed peak τ ratio"),
    MetricSpec("*.tracking_error_*", "rad", "higher", "‖q_ref − q‖∞"),
    MetricSpec("*.velocity_error_max", "rad/s", "higher", "‖q̇_ref − q̇‖∞"),
    MetricSpec("toppra_dynghc.ee_error_max", "m", "higher", "DynGHC end-effector error"),
    MetricSpec("toppra_dynghc.posture_error_max", "rad", "higher", "DynGHC posture error"),
)
