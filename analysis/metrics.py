"""Metrics computed from recorded signals (``VectorLogSink`` logs) of a finished run."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from diagrams.metric_spec import MetricSpec


class Metrics(dict):
    """The metrics of one run, plus why each metric it could not compute is missing.

    A plain ``dict`` of the numbers; :attr:`missing` maps a metric's key to the reason it is
    ``None`` (typically: the run ended before the window the metric needs). The runners write
    it to ``metrics.json`` under ``"missing"``.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.missing: dict[str, str] = {}

    def mark_missing(self, key: str, reason: str) -> None:
        """Sets ``key`` to None and records ``reason``."""
        self[key] = None
        self.missing[key] = reason

    def window(self, key: str, values, reduce: Callable, needs: str) -> None:
        """``self[key] = reduce(values)`` over the last axis, or missing when that axis is empty.

        Args:
            key: the metric's name.
            values: the samples in the metric's window (time along the last axis).
            reduce: e.g. ``np.max``, ``np.mean`` or :func:`rms`; called with ``axis=-1``.
            needs: what the window needs, for the reason ("samples after t = 1 s", ...).
        """
        values = np.asarray(values, dtype=float)
        if values.size == 0 or values.shape[-1] == 0:
            self.mark_missing(key, f"needs {needs}")
            return
        result = reduce(values, axis=-1)
        self[key] = result.tolist() if np.ndim(result) else float(result)


def rms(values, axis=-1):
    """Root mean square along ``axis``."""
    return np.sqrt(np.mean(np.square(values), axis=axis))


def log_arrays(built, name: str, root_context) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], data (n × samples)) of the logger ``name`` of a built diagram."""
    log = built.loggers[name].FindLog(root_context)
    return np.asarray(log.sample_times()), np.asarray(log.data())


def joint_motion_metrics(built, scenario, root_context) -> dict:
    """Tracking and settling errors of a joint-motion run.

    - ``tracking_error_max``/``_rms``: ‖q_des(t) − q(t)‖_∞ over the run [rad] (q_des: ruckig).
    - ``settled_error_max``: the largest |q − q_target| over the last 0.5 s of every segment,
      i.e. after the motion has settled [rad]; the demo's acceptance number (< 1e-3 rad).
    - ``final_error``: ‖q(T) − last target‖_∞ [rad].
    - ``torque_peak`` [N·m] and ``torque_rms`` per joint.
    """
    nq = built.plant.num_positions()
    t, x = log_arrays(built, "state", root_context)
    _, q_des = log_arrays(built, "position_desired", root_context)
    _, u = log_arrays(built, "torque", root_context)
    q = x[:nq]
    n = min(q.shape[1], q_des.shape[1])
    tracking = np.max(np.abs(q_des[:, :n] - q[:, :n]), axis=0)
    targets = built.info["targets"]
    segment = built.info["segment_duration"]
    settled = []
    for k, target in enumerate(targets):
        end = min((k + 1) * segment, t[-1])
        window = (t >= end - 0.5) & (t <= end)
        if np.any(window) and end - 0.5 >= k * segment:
            settled.append(float(np.max(np.abs(q[:, window] - target[:, None]))))
    metrics = Metrics(
        {
            "duration": float(t[-1]),
            "tracking_error_max": float(tracking.max()),
            "tracking_error_rms": float(np.sqrt(np.mean(tracking**2))),
            "settled_error_per_target": settled,
        }
    )
    metrics.window(
        "settled_error_max",
        settled,
        np.max,
        f"a segment of ≥ 0.5 s (motion.segment_duration = {segment:g} s, run {t[-1]:g} s)",
    )
    metrics.update(
        {
            "final_error": float(np.max(np.abs(q[:, -1] - targets[-1]))),
            "torque_peak": np.max(np.abs(u), axis=1).tolist(),
            "torque_rms": np.sqrt(np.mean(u**2, axis=1)).tolist(),
        }
    )
    return metrics


#: How :func:`joint_motion_metrics` are compared (diagrams.metric_spec).
JOINT_MOTION_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("tracking_error_*", "rad", "higher", "‖q_des − q‖∞ (ruckig reference)"),
    MetricSpec("settled_error_max", "rad", "higher", "|q − q_target| after each segment"),
    MetricSpec("final_error", "rad", "higher", "‖q(T) − last target‖∞"),
)


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple:
    """The Wilson score interval of a binomial proportion (95 % for the default z).

    (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n); (nan, nan) for n = 0.
    """
    import math

    if trials <= 0:
        return (math.nan, math.nan)
    n, p = float(trials), successes / trials
    center = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, center - half), min(1.0, center + half))
