"""Registry entries of the toppra family (``SCENARIOS``, read by primo.diagrams.registry)."""

from __future__ import annotations

from primo.diagrams.registry import ScenarioEntry
from primo.diagrams.toppra.build import MakeToppraMotionDiagram
from primo.diagrams.toppra.metrics import TOPPRA_METRIC_SPECS, toppra_metrics
from primo.diagrams.toppra.plots import toppra_plots
from primo.diagrams.toppra.schema import ToppraMotionScenario

SCENARIOS: dict[str, ScenarioEntry] = {
    "lwr_toppra_motion": ScenarioEntry(
        schema=ToppraMotionScenario,
        filename="lwr_toppra_motion.yaml",
        build=MakeToppraMotionDiagram,
        metrics=toppra_metrics,
        plots=toppra_plots,
        metric_specs=TOPPRA_METRIC_SPECS,
        description="toppra time-optimal LWR motion under v/a/τ limits: eq. 2.12, DynGHC, "
        "vs ruckig",
    ),
}
