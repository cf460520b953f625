"""The registry entries of the ch. 5 PIDC experiments (wiping, hand): ``SCENARIOS``."""

from __future__ import annotations

from primo.diagrams.contact.build import MakeContactDiagram
from primo.diagrams.contact.metrics import (
    CONTACT_METRIC_SPECS,
    REGRASP_METRIC_SPECS,
    contact_metrics,
    regrasp_metrics,
)
from primo.diagrams.contact.plots import contact_plots, regrasp_plots
from primo.diagrams.contact.regrasp import MakeHandRegraspDiagram
from primo.diagrams.contact.schema import HandRegraspScenario, HandScenario, WipingScenario
from primo.diagrams.registry import ScenarioEntry

_DESCRIPTIONS = {
    "lwr_wiping": "LWR wipes a table with 5 N, PIDC vs Stack-of-Tasks (sec. 5.1)",
    "hand_box_circle": "4-arm hand lifts the 9.2 kg box and tracks a circle (sec. 5.4.2)",
    "hand_cylinder_mass_change": "hand holds the cylinder; +3 kg, model updated (sec. 5.4.3)",
    "hand_gravity_assist": "hand in assisted gravity compensation, pushed (sec. 5.4.4)",
}

SCENARIOS: dict[str, ScenarioEntry] = {
    name: ScenarioEntry(
        schema=WipingScenario if name == "lwr_wiping" else HandScenario,
        filename=f"{name}.yaml",
        build=MakeContactDiagram,
        metrics=contact_metrics,
        plots=contact_plots,
        description=description,
        metric_specs=CONTACT_METRIC_SPECS,
    )
    for name, description in _DESCRIPTIONS.items()
}
SCENARIOS["hand_regrasp"] = ScenarioEntry(
    schema=HandRegraspScenario,
    filename="hand_regrasp.yaml",
    build=MakeHandRegraspDiagram,
    metrics=regrasp_metrics,
    plots=regrasp_plots,
    description="hand: one finger releases, moves away and re-places; faded vs hard (issue 16)",
    metric_specs=REGRASP_METRIC_SPECS,
)
