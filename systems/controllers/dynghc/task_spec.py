"""Task descriptions of the prioritized controllers: :class:`TaskSpec` and its task term.

A :class:`TaskSpec` names one task of
:data:`primo.systems.controllers.dynghc.controller.DynGhcController` or
:data:`primo.systems.controllers.dynghc.extended_sot.ExtendedStackOfTasks` (kind, frame, gains,
law: PD eq. 2.13 or impedance eq. 2.16); :func:`make_task` builds its task term
(:mod:`primo.systems.controllers.tasks`) on a plant of any scalar type.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from primo.systems.controllers.tasks import (
    CartesianOrientationTask,
    CartesianPositionTask,
    PostureTask,
    TaskTerm,
)
from primo.systems.core.errors import ConfigError

__all__ = ["TaskSpec", "make_task"]

TASK_KINDS = ("position", "orientation", "posture")
TASK_LAWS = ("pd", "impedance")


@dataclass(frozen=True)
class TaskSpec:
    """Description of one task of a prioritized controller (built per scalar type).

    Attributes:
        name: task name, the prefix of its ports (``<name>.error``, ...); unique.
        kind: ``"position"`` (a point of a frame, selected world axes), ``"orientation"``
            (a frame's orientation, reference quaternion (w, x, y, z)) or ``"posture"``
            (joint positions).
        frame: the frame's name in the controller's plant (position/orientation).
        axes: world axes of a position task, e.g. ``"yz"``.
        offset: the point P in the frame, p_FoP_F [m] (position).
        joints: velocity indices of a posture task (empty: all joints).
        kp: K (scalar or per dimension) [1/s²] (``law="impedance"``: stiffness [N/m]).
        kd: D (scalar or per dimension) [1/s] (``law="impedance"``: damping [N·s/m]).
        law: ``"pd"`` (eq. 2.13) or ``"impedance"`` (eq. 2.16), both without the J M⁻¹ h term.
        target: the reference used while ``<name>.position_desired`` is unconnected
            (m entries; 4 for orientation; empty: zeros / identity quaternion).
    """

    name: str
    kind: str = "position"
    frame: str = ""
    axes: str = "xyz"
    offset: tuple = (0.0, 0.0, 0.0)
    joints: tuple = ()
    kp: tuple = (100.0,)
    kd: tuple = (20.0,)
    law: str = "pd"
    target: tuple = ()

    def __post_init__(self):
        for key in ("offset", "joints", "kp", "kd", "target"):
            value = getattr(self, key)
            value = (value,) if np.isscalar(value) else tuple(np.asarray(value).reshape(-1))
            object.__setattr__(self, key, tuple(float(v) for v in value))
        object.__setattr__(self, "joints", tuple(int(j) for j in self.joints))
        if not self.name:
            raise ConfigError(f"task name {self.name!r} must be non-empty", key="name")
        if self.kind not in TASK_KINDS:
            raise ConfigError(
                f"task {self.name!r}: kind must be one of {TASK_KINDS}, got {self.kind!r}",
                key=f"{self.name}.kind",
                value=self.kind,
            )
        if self.law not in TASK_LAWS:
            raise ConfigError(
                f"task {self.name!r}: law must be one of {TASK_LAWS}, got {self.law!r}",
                key=f"{self.name}.law",
                value=self.law,
            )
        if self.kind != "posture" and not self.frame:
            raise ConfigError(f"task {self.name!r}: a {self.kind} task needs a frame", key="frame")


def make_task(plant, spec: TaskSpec) -> TaskTerm:
    """The task term of ``spec`` on ``plant`` (of any scalar type).

    Raises:
        ConfigError: bad axes, joints or gains. RuntimeError: unknown frame (Drake's message).
    """
    make = {
        "position": lambda: CartesianPositionTask(
            spec.name, plant, spec.frame, spec.offset, spec.axes, spec.kp, spec.kd
        ),
        "orientation": lambda: CartesianOrientationTask(
            spec.name, plant, spec.frame, spec.kp, spec.kd
        ),
        "posture": lambda: PostureTask(spec.name, plant, spec.joints or None, spec.kp, spec.kd),
    }
    return make[spec.kind]()  # TaskSpec checked the kind


def reference_size(spec: TaskSpec, task: TaskTerm) -> int:
    """The size of the task's ``position_desired`` port: 4 (a quaternion) or the task's dim."""
    return 4 if spec.kind == "orientation" else task.dim


def default_target(spec: TaskSpec, task: TaskTerm) -> np.ndarray:
    """The reference of an unconnected ``position_desired`` port: the spec's target or zeros.

    An orientation without a target is the identity quaternion (w, x, y, z) = (1, 0, 0, 0).
    """
    size = reference_size(spec, task)
    if not spec.target:
        return np.eye(4)[0] if spec.kind == "orientation" else np.zeros(size)
    target = np.asarray(spec.target, dtype=float)
    if target.shape != (size,):
        raise ConfigError(
            f"task {spec.name!r}: target must have {size} entries, got {target.size}",
            key=f"{spec.name}.target",
            value=list(spec.target),
        )
    return target
