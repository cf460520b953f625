"""Registry entries of the soft-priority family (``SCENARIOS``, read by primo.diagrams.registry)."""

from __future__ import annotations

from primo.diagrams.registry import ScenarioEntry
from primo.diagrams.soft_priority.build import MakeSoftPriorityDiagram
from primo.diagrams.soft_priority.metrics import (
    METRIC_SPECS_OF,
    SOFT_PRIORITY_METRIC_SPECS,
    soft_priority_metrics,
)
from primo.diagrams.soft_priority.plots import soft_priority_plots
from primo.diagrams.soft_priority.schema import SoftPriorityScenario

_DESCRIPTIONS = {
    "planar3_reaching": "planar3 reaches a target under soft priorities (sec. 3.2, Tab. 3.1)",
    "coman_force": "COMAN upper body compensates a DMP force, K = 6 (sec. 3.3, Tab. 3.2)",
    "coman_tracking": "COMAN tracks a min-jerk ee trajectory, K = 8 (sec. 3.4, Tab. 3.3)",
    "coman_switching": "COMAN blends tracking/force priorities online (sec. 3.5, eqs 3.8/3.9)",
}

SCENARIOS: dict[str, ScenarioEntry] = {
    name: ScenarioEntry(
        schema=SoftPriorityScenario,
        filename=f"{name}.yaml",
        build=MakeSoftPriorityDiagram,
        metrics=soft_priority_metrics,
        plots=soft_priority_plots,
        metric_specs=METRIC_SPECS_OF.get(name, SOFT_PRIORITY_METRIC_SPECS),
        description=text,
    )
    for name, text in _DESCRIPTIONS.items()
}
