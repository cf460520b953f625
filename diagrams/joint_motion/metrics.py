"""Metrics of ``lwr_joint_motion`` and how the batch compares them."""

from __future__ import annotations

import numpy as np

from primo.diagrams.joint_motion.build import JointMotionBuilt
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.diagrams.metric_spec import MetricSpec
from primo.diagrams.signals import Metrics, log_arrays


def joint_motion_metrics(
    built: JointMotionBuilt, scenario: JointMotionScenario, root_context
) -> dict:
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
    targets = built.targets
    segment = built.segment_duration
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


#: How :func:`joint_motion_metrics` are compared (primo.diagrams.metric_spec).
JOINT_MOTION_METRIC_SPECS = (
    MetricSpec("duration", "s", "both", "simulated time"),
    MetricSpec("tracking_error_*", "rad", "higher", "‖q_des − q‖∞ (ruckig reference)"),
    MetricSpec("settled_error_max", "rad", "higher", "|q − q_target| after each segment"),
    MetricSpec("final_error", "rad", "higher", "‖q(T) − last target‖∞"),
)
