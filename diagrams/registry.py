"""The scenario registry: ``name → (schema, default YAML, builder, metrics, plots)``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from primo.diagrams.config import load_config
from primo.diagrams.validation import ValidateScenario
from primo.systems.core.registry import Registry


@dataclass(frozen=True)
class ScenarioEntry:
    """How to load, build and evaluate one scenario.

    Attributes:
        schema: the dataclass the YAML is loaded into.
        filename: the scenario YAML, shipped beside the family's modules (``diagrams/<family>/``).
        build: ``build(scenario, *, rerun_path=None, linearization=False) -> BuiltDiagram``.
        metrics: ``metrics(built, scenario, root_context) -> dict`` from the recorded signals.
        plots: ``plots(built, scenario, root_context, out_dir) -> list[Path]`` (PNG figures).
        description: one line for ``primo list``.
        metric_specs: the :class:`~primo.diagrams.metric_spec.MetricSpec` of every metric
        ``metrics``
            computes (unit, tolerance, regression direction), declared next to it.
    """

    schema: type
    filename: str
    build: Callable
    metrics: Callable
    plots: Callable
    description: str
    metric_specs: tuple = field(default=())


# The scenarios of each family: its ``entries`` module defines ``SCENARIOS: dict[str,
# ScenarioEntry]``, declared here with the names it registers (one line per module) so that
# `primo list`, suite checks and the batch's main process know every scenario without importing
# the modules (Drake, numba and the kernels: ≈ 2.8 s); a module is imported when one of its
# scenarios is used. tests/test_registry.py checks each line against its module's SCENARIOS.
SCENARIO_MODULES: dict[str, tuple[str, ...]] = {
    "primo.diagrams.joint_motion.entries": ("lwr_joint_motion",),
    "primo.diagrams.interference.entries": (
        "planar2_shaping", "planar4_ghc", "lwr_priority_swap", "lwr11_extended_sot",
    ),
    "primo.diagrams.soft_priority.entries": (
        "planar3_reaching", "coman_force", "coman_tracking", "coman_switching",
    ),
    "primo.diagrams.anymal.entries": ("anymal_circle", "anymal_ramp", "anymal_foot_lift"),
    "primo.diagrams.contact.entries": (
        "lwr_wiping", "hand_box_circle", "hand_cylinder_mass_change", "hand_gravity_assist",
        "hand_regrasp",
    ),
    "primo.diagrams.toppra.entries": ("lwr_toppra_motion",),
}  # fmt: skip
SCENARIO_REGISTRY = Registry("scenario", "SCENARIOS", SCENARIO_MODULES)


def scenario_names() -> list[str]:
    """All scenario names, sorted (no scenario module is imported)."""
    return SCENARIO_REGISTRY.names()


def get_scenario(name: str) -> ScenarioEntry:
    """The registry entry of ``name`` (raises listing the valid names); imports its module."""
    return SCENARIO_REGISTRY.get(name)


def register_scenario(name: str, entry: ScenarioEntry) -> None:
    """Registers a scenario defined outside primo's families (``entry.filename`` absolute)."""
    SCENARIO_REGISTRY.register(name, entry)


def scenario_yaml(name: str) -> Path:
    """The path of the YAML shipped with scenario ``name`` (beside its family's modules)."""
    filename = Path(get_scenario(name).filename)
    if filename.is_absolute():
        return filename
    module = importlib.import_module(SCENARIO_REGISTRY.module_of(name))
    return Path(module.__file__).parent / filename


def load_scenario(
    name: str, overrides=(), filename: Path | None = None, *, allow_unstable: bool = False
):
    """Loads the typed scenario ``name`` from its YAML (or ``filename``) with overrides.

    The result is checked by :func:`primo.diagrams.validation.ValidateScenario` (finite numbers,
    signs; negative gains only with ``allow_unstable``).

    Raises:
        ConfigError: unknown key, wrong type or invalid value (named by its dotted key).
        UnknownNameError: unknown scenario name.
    """
    entry = get_scenario(name)
    scenario = load_config(
        entry.schema, filename=filename or scenario_yaml(name), overrides=overrides
    )
    ValidateScenario(scenario, allow_unstable=allow_unstable)
    return scenario
