"""Registry entries of the joint-motion family (``SCENARIOS``, read by primo.diagrams.registry)."""

from __future__ import annotations

from primo.diagrams.joint_motion.build import MakeJointMotionDiagram
from primo.diagrams.joint_motion.metrics import JOINT_MOTION_METRIC_SPECS, joint_motion_metrics
from primo.diagrams.joint_motion.plots import plot_joint_motion
from primo.diagrams.joint_motion.schema import JointMotionScenario
from primo.diagrams.registry import ScenarioEntry

SCENARIOS: dict[str, ScenarioEntry] = {
    "lwr_joint_motion": ScenarioEntry(
        schema=JointMotionScenario,
        filename="lwr_joint_motion.yaml",
        build=MakeJointMotionDiagram,
        metrics=joint_motion_metrics,
        metric_specs=JOINT_MOTION_METRIC_SPECS,
        plots=plot_joint_motion,
        description="LWR follows ruckig joint motion through posture targets (eq. 2.12 PD)",
    ),
}
