"""The registry entries of the interference family: ``SCENARIOS`` (thesis ch. 4).

primo.diagrams.registry imports this module when one of its scenarios is used.
"""

from __future__ import annotations

from primo.diagrams.interference.build import (
    MakeLwr11ExtendedSotDiagram,
    MakeLwrPrioritySwapDiagram,
    MakePlanar2ShapingDiagram,
    MakePlanar4GhcDiagram,
)
from primo.diagrams.interference.metrics import (
    LWR11_METRIC_SPECS,
    LWR_SWAP_METRIC_SPECS,
    PLANAR2_METRIC_SPECS,
    PLANAR4_METRIC_SPECS,
    lwr11_metrics,
    lwr_metrics,
    planar2_metrics,
    planar4_metrics,
)
from primo.diagrams.interference.plots import lwr11_plots, lwr_plots, planar2_plots, planar4_plots
from primo.diagrams.interference.schema import (
    Lwr11ExtendedSotScenario,
    LwrPrioritySwapScenario,
    Planar2ShapingScenario,
    Planar4GhcScenario,
)
from primo.diagrams.registry import ScenarioEntry

SCENARIOS: dict[str, ScenarioEntry] = {
    "planar2_shaping": ScenarioEntry(
        schema=Planar2ShapingScenario,
        filename="planar2_shaping.yaml",
        build=MakePlanar2ShapingDiagram,
        metrics=planar2_metrics,
        metric_specs=PLANAR2_METRIC_SPECS,
        plots=planar2_plots,
        description="projection shaping H_α,⊥, H_α,∠, H^W_β on planar2 (sec. 4.2, Fig. 4.1)",
    ),
    "planar4_ghc": ScenarioEntry(
        schema=Planar4GhcScenario,
        filename="planar4_ghc.yaml",
        build=MakePlanar4GhcDiagram,
        metrics=planar4_metrics,
        metric_specs=PLANAR4_METRIC_SPECS,
        plots=planar4_plots,
        description="GHC vs DynGHC, α_AB ∈ {0, 0.5, 1}, planar4 (sec. 4.4.4, Fig. 4.7)",
    ),
    "lwr_priority_swap": ScenarioEntry(
        schema=LwrPrioritySwapScenario,
        filename="lwr_priority_swap.yaml",
        build=MakeLwrPrioritySwapDiagram,
        metrics=lwr_metrics,
        metric_specs=LWR_SWAP_METRIC_SPECS,
        plots=lwr_plots,
        description="LWR swaps A ▷ B → B ▷ A in 0.1/1/4 s, DynGHC vs GHC (Fig. 4.8)",
    ),
    "lwr11_extended_sot": ScenarioEntry(
        schema=Lwr11ExtendedSotScenario,
        filename="lwr11_extended_sot.yaml",
        build=MakeLwr11ExtendedSotDiagram,
        metrics=lwr11_metrics,
        metric_specs=LWR11_METRIC_SPECS,
        plots=lwr11_plots,
        description="extended SoT with per-dimension deactivation on lwr11 (Figs. 4.3-4.4)",
    ),
}
