"""The scenario registry: ``name → (schema, default YAML, builder, metrics, plots)``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from diagrams.config import load_config
from systems.errors import UnknownNameError

SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True)
class ScenarioEntry:
    """How to load, build and evaluate one scenario.

    Attributes:
        schema: the dataclass the YAML is loaded into.
        filename: the scenario YAML shipped in ``diagrams/scenarios``.
        build: ``build(scenario, *, rerun_path=None, linearization=False) -> BuiltDiagram``.
        metrics: ``metrics(built, scenario, root_context) -> dict`` from the recorded signals.
        plots: ``plots(built, scenario, root_context, out_dir) -> list[Path]`` (PNG figures).
        description: one line for ``primo list``.
        metric_specs: the :class:`~diagrams.metric_spec.MetricSpec` of every metric ``metrics``
            computes (unit, tolerance, regression direction), declared next to it.
    """

    schema: type
    filename: str
    build: Callable
    metrics: Callable
    plots: Callable
    description: str
    metric_specs: tuple = field(default=())


# Each scenario module exposes ``SCENARIOS: dict[str, ScenarioEntry]``; add one line per module.
SCENARIO_MODULES = [
    "diagrams.joint_motion",
    "diagrams.interference_scenarios",
    "diagrams.soft_priority",
    "diagrams.anymal_scenarios",
    "diagrams.contact_scenarios",
    "diagrams.toppra_scenarios",
]


def _entries() -> dict[str, ScenarioEntry]:
    import importlib

    entries: dict[str, ScenarioEntry] = {}
    for module_name in SCENARIO_MODULES:
        entries.update(importlib.import_module(module_name).SCENARIOS)
    return entries


def scenario_names() -> list[str]:
    """All scenario names, sorted."""
    return sorted(_entries())


def get_scenario(name: str) -> ScenarioEntry:
    """The registry entry of ``name`` (raises listing the valid names)."""
    entries = _entries()
    if name not in entries:
        raise UnknownNameError("scenario", name, entries)
    return entries[name]


def load_scenario(
    name: str, overrides=(), filename: Path | None = None, *, allow_unstable: bool = False
):
    """Loads the typed scenario ``name`` from its YAML (or ``filename``) with overrides.

    The result is checked by :func:`diagrams.validation.ValidateScenario` (finite numbers,
    signs; negative gains only with ``allow_unstable``).

    Raises:
        ConfigError: unknown key, wrong type or invalid value (named by its dotted key).
        UnknownNameError: unknown scenario name.
    """
    from diagrams.validation import ValidateScenario

    entry = get_scenario(name)
    scenario = load_config(
        entry.schema, filename=filename or SCENARIO_DIR / entry.filename, overrides=overrides
    )
    ValidateScenario(scenario, allow_unstable=allow_unstable)
    return scenario
