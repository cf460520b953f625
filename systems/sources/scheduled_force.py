"""A scheduled external force on a body: F_W(t), the sum of constant pieces on time windows.

One implementation for every push and load of the scenarios: the ANYmal torso push (one
window), the hand's object push and its extra mass (m_add·g from a time on, an open window).
The pushes' F_W come from :func:`primo.systems.sources.disturbances.PushForce`.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError

__all__ = ["ScheduledForceSource"]


class ScheduledForceSource(LeafSystem):
    """F_W(t) = Σ F_i over the pieces i with t_start,i ≤ t < t_end,i, at a point of a body.

    .. pydrake_system::

        name: ScheduledForceSource
        output_ports:
        - spatial_forces
        - force

    - ``spatial_forces``: [ExternallyAppliedSpatialForce] for
      ``MultibodyPlant.get_applied_spatial_force_input_port()`` (zero outside every window);
    - ``force`` (3): the applied F_W [N], for logging.

    The outputs depend on the time only (no state).

    Args:
        frame: a frame fixed in the body; its origin P is the point of application (a body
            frame: the body origin Bo).
        pieces: (t_start [s], t_end [s], F_W (3) [N]) with 0 ≤ t_start ≤ t_end (t_end may be
            inf: from t_start on; t_end = t_start: never active).
        name: the system's name.
        keys: the config key of each piece, naming it in errors (default ``pieces[i]``).

    Raises:
        ConfigError: a force that is not a finite 3-vector (key ``<key>.force``) or a window
            without 0 ≤ t_start ≤ t_end (key ``<key>``).
    """

    def __init__(self, frame, pieces, *, name: str = "scheduled_force", keys=None):
        super().__init__()
        pieces = list(pieces)
        keys = list(keys) if keys is not None else [f"pieces[{i}]" for i in range(len(pieces))]
        self._pieces = []  # (t_start [s], t_end [s], F_W [N])
        for (start, end, force), key in zip(pieces, keys, strict=True):
            force_W = np.asarray(force, dtype=float).reshape(-1)
            if force_W.shape != (3,) or not np.all(np.isfinite(force_W)):
                raise ConfigError(
                    f"{key}.force must be a finite 3-vector [N], got {force!r}",
                    key=f"{key}.force",
                    value=force,
                )
            if not (math.isfinite(start) and 0 <= start <= end and not math.isnan(end)):
                raise ConfigError(
                    f"{key} window must have start ≥ 0 and an end ≥ start [s], got {start}, {end}",
                    key=key,
                    value=(start, end),
                )
            self._pieces.append((float(start), float(end), force_W))
        self._body_index = frame.body().index()
        self._p_BoBq_B = np.asarray(frame.GetFixedPoseInBodyFrame().translation(), dtype=float)
        ticket = {self.time_ticket()}
        self._spatial = self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_spatial,
            prerequisites_of_calc=ticket,
        )
        self._force = self.DeclareVectorOutputPort(
            "force", 3, self._calc_force, prerequisites_of_calc=ticket
        )
        self.set_name(name)

    def force_at(self, t: float) -> np.ndarray:
        """F_W(t) [N]: the sum of the pieces active at ``t`` (zeros if none)."""
        total = None
        for start, end, force_W in self._pieces:
            if start <= t < end:
                total = force_W.copy() if total is None else total + force_W
        return np.zeros(3) if total is None else total

    def get_spatial_forces_output_port(self):
        """Returns the ``spatial_forces`` output port."""
        return self._spatial

    def get_force_output_port(self):
        """Returns the ``force`` output port."""
        return self._force

    def _calc_spatial(self, context, output) -> None:
        applied = ExternallyAppliedSpatialForce()
        applied.body_index = self._body_index
        applied.p_BoBq_B = self._p_BoBq_B
        applied.F_Bq_W = SpatialForce(np.zeros(3), self.force_at(context.get_time()))
        output.set_value([applied])

    def _calc_force(self, context, output) -> None:
        output.SetFromVector(self.force_at(context.get_time()))
