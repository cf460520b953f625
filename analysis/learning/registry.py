"""The registered learning experiments (thesis ch. 3), and how a run names the one it learns.

:data:`EXPERIMENT_REGISTRY` declares which module defines which experiment (the one
:class:`~primo.systems.core.registry.Registry` mechanism of models and scenarios);
:func:`resolve_experiment` turns a registered name, a ``"module:factory"`` path or an
:class:`~primo.analysis.learning.experiment.Experiment` into the experiment.
"""

from __future__ import annotations

from collections.abc import Callable

from primo.analysis.learning.experiment import Experiment, resolve_function
from primo.systems.core.errors import ConfigError
from primo.systems.core.registry import Registry

# Registered experiments: each module below defines ``EXPERIMENTS: dict[str, factory]`` with
# ``factory() -> Experiment`` (one line per module; tests/test_registry.py checks the lines).
EXPERIMENT_REGISTRY = Registry(
    "experiment",
    "EXPERIMENTS",
    {
        "primo.analysis.learning.toy_goal": ("toy_reach",),
        "primo.analysis.learning.psi_experiments": (
            "planar4_psi", "planar4_psi_short", "planar4_soft", "planar4_soft_short",
        ),
        "primo.analysis.learning.swap_experiments": ("lwr_swap", "lwr_swap_short"),
        "primo.analysis.learning.experiments": (
            "planar3", "planar3_short",
            "coman_force", "coman_force_noreg", "coman_tracking", "coman_tracking_noreg",
            "coman_force_short", "coman_force_noreg_short",
            "coman_tracking_short", "coman_tracking_noreg_short",
        ),
    },
)  # fmt: skip


def register_experiment(name: str, factory: Callable[[], Experiment]) -> None:
    """Registers ``factory() -> Experiment`` as ``name`` (experiments outside primo's modules)."""
    EXPERIMENT_REGISTRY.register(name, factory)


def resolve_experiment(spec) -> Experiment:
    """An :class:`Experiment` from itself, a registered name or a ``"module:factory"`` path.

    Raises:
        UnknownNameError: an unknown name (lists the registered ones).
        ConfigError: the factory does not return an Experiment.
    """
    if isinstance(spec, Experiment):
        return spec
    if isinstance(spec, str) and ":" not in spec:
        factory = EXPERIMENT_REGISTRY.get(spec)  # raises UnknownNameError listing the names
    else:
        factory = resolve_function(spec)
    experiment = factory()
    if not isinstance(experiment, Experiment):
        raise ConfigError(f"{spec!r} returned {type(experiment).__name__}, not an Experiment")
    return experiment
