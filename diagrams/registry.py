"""The scenario registry: ``name → (schema, default YAML, builder, metrics, plots)``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from primo.diagrams.config import load_config
from primo.systems.core.errors import UnknownNameError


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


# Each scenario module exposes ``SCENARIOS: dict[str, ScenarioEntry]``; list it here with the
# names it registers (one line per module). The names are listed so that `primo list`, suite
# checks and the batch's main process know every scenario without importing the modules
# (Drake, numba and the kernels: ≈ 2.8 s); a module is imported when one of its scenarios is
# used. tests/test_registry.py checks that each list equals its module's SCENARIOS keys.
SCENARIO_MODULES: dict[str, tuple[str, ...]] = {
    "primo.diagrams.joint_motion.scenario": ("lwr_joint_motion",),
    "primo.diagrams.interference.scenario": (
        "planar2_shaping", "planar4_ghc", "lwr_priority_swap", "lwr11_extended_sot",
    ),
    "primo.diagrams.soft_priority.scenario": (
        "planar3_reaching", "coman_force", "coman_tracking", "coman_switching",
    ),
    "primo.diagrams.anymal.scenario": ("anymal_circle", "anymal_ramp"),
    "primo.diagrams.contact.scenario": (
        "lwr_wiping", "hand_box_circle", "hand_cylinder_mass_change", "hand_gravity_assist",
    ),
    "primo.diagrams.toppra.scenario": ("lwr_toppra_motion",),
}  # fmt: skip


def _module_of(name: str) -> str:
    for module_name, names in SCENARIO_MODULES.items():
        if name in names:
            return module_name
    raise UnknownNameError("scenario", name, scenario_names())


def scenario_names() -> list[str]:
    """All scenario names, sorted (no scenario module is imported)."""
    return sorted(name for names in SCENARIO_MODULES.values() for name in names)


def get_scenario(name: str) -> ScenarioEntry:
    """The registry entry of ``name`` (raises listing the valid names); imports its module."""
    return importlib.import_module(_module_of(name)).SCENARIOS[name]


def scenario_yaml(name: str) -> Path:
    """The path of the YAML shipped with scenario ``name`` (in its family's folder)."""
    module = importlib.import_module(_module_of(name))
    return Path(module.__file__).parent / module.SCENARIOS[name].filename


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
    from primo.diagrams.validation import ValidateScenario

    entry = get_scenario(name)
    scenario = load_config(
        entry.schema, filename=filename or scenario_yaml(name), overrides=overrides
    )
    ValidateScenario(scenario, allow_unstable=allow_unstable)
    return scenario
