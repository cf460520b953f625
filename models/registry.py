"""The model registry: ``name → plant builder``.

Each robot/scene module defines ``MODELS = {name: ModelEntry(add, description)}`` with an *add
function* ``add(plant, **options) -> ModelParts`` that adds its model instances to an
unfinalized ``MultibodyPlant`` and names the frames the experiments use. :data:`MODEL_REGISTRY`
(a :class:`~primo.systems.core.registry.Registry`: the one mechanism of models, scenarios and
experiments) declares which module defines which name. To add a robot: write
``models/<robot>.py`` with its ``MODELS`` and add one line to :data:`MODEL_REGISTRY`.

:func:`load` creates the plant (inside a ``DiagramBuilder`` with a ``SceneGraph`` for
simulation, or standalone for a controller's own model), calls the add function, finalizes and
returns a :class:`RobotModel`.

Example::

    builder = DiagramBuilder()
    sim = primo.models.load("lwr", builder=builder, time_step=1e-3)     # simulated plant
    ctrl = primo.models.load("lwr")                                       # controller's own plant
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import Frame, ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder

from primo.systems.core.errors import UnknownNameError
from primo.systems.core.registry import Registry


@dataclass
class ModelParts:
    """What an add function returns (before the plant is finalized).

    Attributes:
        instances: named model instances, e.g. ``{"lwr": ..}`` or ``{"arm0": .., "object": ..}``.
        frame_names: task-frame name → (body frame name, model instance) resolved after
            finalize into :attr:`RobotModel.frames`; a task frame may be a body frame or a
            ``FixedOffsetFrame`` the add function created.
        default_q: nominal configuration [rad, m] (size nq), e.g. a non-singular home posture.
        description: one line shown by ``primo list``.
    """

    instances: dict[str, ModelInstanceIndex]
    frame_names: dict[str, tuple[str, ModelInstanceIndex]] = field(default_factory=dict)
    default_q: np.ndarray | None = None
    description: str = ""


@dataclass
class RobotModel:
    """A finalized plant with the named instances and frames the experiments use.

    Attributes:
        name: registry name.
        plant: the finalized ``MultibodyPlant``.
        scene_graph: the ``SceneGraph`` it is connected to (``None`` for a standalone plant).
        instances: named model instances.
        frames: named task frames (e.g. ``"ee"``, ``"elbow"``, ``"arm0.fingertip"``).
        default_q: nominal configuration (size nq).
        description: one-line description.
    """

    name: str
    plant: MultibodyPlant
    scene_graph: object | None
    instances: dict[str, ModelInstanceIndex]
    frames: dict[str, Frame]
    default_q: np.ndarray
    description: str

    def frame(self, name: str) -> Frame:
        """The task frame ``name``; raises :class:`UnknownNameError` listing the valid ones."""
        try:
            return self.frames[name]
        except KeyError:
            raise UnknownNameError(f"frame of model {self.name!r}", name, self.frames) from None


AddFunction = Callable[..., ModelParts]


@dataclass(frozen=True)
class ModelEntry:
    """A registered model: its add function and the line ``primo list`` shows.

    Attributes:
        add: ``add(plant, **options) -> ModelParts`` on an unfinalized plant.
        description: one line for ``primo list``.
    """

    add: AddFunction
    description: str = ""


# Module → the models it defines in its ``MODELS`` (one line per module).
MODEL_REGISTRY = Registry(
    "model",
    "MODELS",
    {
        "primo.models.anymal": ("anymal", "anymal_ramp"),
        "primo.models.coman": ("coman_upper",),
        "primo.models.lwr": ("lwr",),
        "primo.models.lwr11": ("lwr11",),
        "primo.models.lwr_hand": ("lwr_hand",),
        "primo.models.planar": ("planar2", "planar3", "planar4"),
    },
)


def register(name: str, add: AddFunction, description: str = "") -> None:
    """Registers ``add(plant, **options) -> ModelParts`` as ``name`` at run time.

    For robots outside primo's own modules (primo's are declared in :data:`MODEL_REGISTRY`).
    """
    MODEL_REGISTRY.register(name, ModelEntry(add, description))


def names() -> list[str]:
    """All registered model names, sorted (imports no model module)."""
    return MODEL_REGISTRY.names()


def describe() -> dict[str, str]:
    """``name → one-line description`` for ``primo list`` (imports every model module)."""
    return {name: entry.description for name, entry in MODEL_REGISTRY.items()}


def get_add_function(name: str) -> AddFunction:
    """The add function registered as ``name`` (raises listing the valid names)."""
    return MODEL_REGISTRY.get(name).add


def load(
    name: str,
    *,
    builder: DiagramBuilder | None = None,
    time_step: float = 0.0,
    discrete_contact_approximation: str = "sap",
    **options,
) -> RobotModel:
    """Builds the model ``name`` and returns the finalized plant with its named parts.

    Args:
        name: a registered model name (see :func:`names`).
        builder: when given, the plant and a SceneGraph are added to it (for simulation);
            otherwise a standalone plant without geometry is made (a controller's own model).
        time_step: plant time step [s]; 0 for a continuous plant.
        discrete_contact_approximation: Drake's discrete contact solver approximation.
        **options: model-specific options passed to the add function (e.g. ``obj="box"``).

    Raises:
        UnknownNameError: ``name`` is not registered; the message lists the valid names.
    """
    entry = MODEL_REGISTRY.get(name)
    add = entry.add
    if builder is not None:
        config = MultibodyPlantConfig(time_step=time_step)
        if time_step > 0:
            config.discrete_contact_approximation = discrete_contact_approximation
        plant, scene_graph = AddMultibodyPlant(config, builder)
    else:
        plant, scene_graph = MultibodyPlant(time_step=time_step), None
    parts = add(plant, **options)
    plant.Finalize()
    frames = {
        key: plant.GetFrameByName(frame_name, instance)
        for key, (frame_name, instance) in parts.frame_names.items()
    }
    default_q = (
        np.asarray(parts.default_q, dtype=float)
        if parts.default_q is not None
        else plant.GetDefaultPositions()
    )
    plant.SetDefaultPositions(default_q)
    plant.set_name(name)
    return RobotModel(
        name=name,
        plant=plant,
        scene_graph=scene_graph,
        instances=parts.instances,
        frames=frames,
        default_q=default_q,
        description=parts.description or entry.description,
    )
