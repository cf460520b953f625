"""The registry entries of the ANYmal scenarios (thesis sec. 5.5, issue 16): ``SCENARIOS``."""

from __future__ import annotations

from primo.diagrams.anymal.build import MakeAnymalDiagram
from primo.diagrams.anymal.foot_lift import MakeAnymalFootLiftDiagram
from primo.diagrams.anymal.metrics import (
    ANYMAL_METRIC_SPECS,
    FOOT_LIFT_METRIC_SPECS,
    anymal_metrics,
    foot_lift_metrics,
)
from primo.diagrams.anymal.plots import plot_anymal, plot_foot_lift
from primo.diagrams.anymal.schema import AnymalFootLiftScenario, AnymalScenario
from primo.diagrams.registry import ScenarioEntry

_COMMON = dict(
    schema=AnymalScenario,
    build=MakeAnymalDiagram,
    metrics=anymal_metrics,
    plots=plot_anymal,
    metric_specs=ANYMAL_METRIC_SPECS,
)

SCENARIOS: dict[str, ScenarioEntry] = {
    "anymal_circle": ScenarioEntry(
        filename="anymal_circle.yaml",
        description="ANYmal torso tracks a horizontal circle, feet push down, push at 18 s "
        "(PIDC eq. 5.7, Fig. 5.11)",
        **_COMMON,
    ),
    "anymal_ramp": ScenarioEntry(
        filename="anymal_ramp.yaml",
        description="ANYmal on the 45° ramp: torso impedance compliant in x, stiff in y/z, "
        "pushed (PIDC eq. 5.7, sec. 5.5.3)",
        **_COMMON,
    ),
    "anymal_foot_lift": ScenarioEntry(
        schema=AnymalFootLiftScenario,
        filename="anymal_foot_lift.yaml",
        build=MakeAnymalFootLiftDiagram,
        metrics=foot_lift_metrics,
        plots=plot_foot_lift,
        metric_specs=FOOT_LIFT_METRIC_SPECS,
        description="ANYmal lifts a foot and puts it back (4→3→4 contacts) under the Ψ-shaped "
        "PIDC; schedule.mode faded (eqs. 4.35–4.36) or hard (issue 16)",
    ),
}
