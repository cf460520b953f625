"""The soft-priority controller of G goals simulated side by side (thesis eq. 2.30).

:class:`BatchedSoftPriorityController` is the ch. 3 reaching controller
(:data:`~primo.systems.controllers.soft.mixer.SoftPriorityController` with a constant reaching
target and constant priorities) for G goals that are G copies of one arm in one
``MultibodyPlant``: one LeafSystem, one compiled call per tick
(:func:`~primo.systems.controllers.soft.batched_objectives.batched_objectives_tick`), so the
per-step Python and framework cost is paid once for G goals. Every goal has its own priorities
λ_g and target; they are numeric parameters, set per context (:meth:`set_goals`), so one built
diagram serves any batch of goals of its size.

Differences from the single-goal controller, all by design: a reaching target is a per-goal
parameter with a zero EE velocity reference, or (``reference_ports=True``, a tracked path
shared by every goal: thesis sec. 3.4) the EE position and velocity references are two input
ports read by all G goals; a goal whose
``active`` input is 0 (its stop rules fired) gets τ = 0; the state is not checked for NaN here
(one goal's non-finite state must not end the others' runs: the stop rules stop that goal).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from primo.systems.controllers.soft.batched_objectives import BatchedObjectives
from primo.systems.controllers.soft.mixer import check_priorities
from primo.systems.controllers.soft.objectives import ObjectiveParameters
from primo.systems.core.errors import ConfigError, PortSizeError

__all__ = ["BatchedSoftPriorityController"]


class BatchedSoftPriorityController(LeafSystem):
    """Eq. 2.30 (GC weight 1) for G reaching goals of one arm (module docstring).

    .. pydrake_system::

        name: BatchedSoftPriorityController
        input_ports:
        - state
        - active
        - ee_position_desired (reference_ports only)
        - ee_velocity_desired (reference_ports only)
        output_ports:
        - torque
        - regularization

    ``state``: the plant state, all q then all v (2 G n); ``active``: G flags (the stop
    rules'); ``ee_position_desired``, ``ee_velocity_desired``: the m-vectors x_des [m], ẋ_des
    [m/s] every goal tracks; ``torque``: G n actuations, goal-major [N·m]; ``regularization``:
    Σ_i λ_gi ‖τ_gi‖ per goal [N·m].

    Args:
        plant: one arm's float plant (the controller's model).
        objectives: the K learned objectives, in λ order.
        parameters: the objective parameters (impedance EE terms).
        goals: G.
        reference_ports: the EE references come from the two input ports (shared by all
            goals) instead of the per-goal targets (:meth:`set_goals`).

    Raises:
        ModelError: the arm or the parameters are outside the compiled kernel.
        ConfigError: G < 1, or ``reference_ports`` without EE objectives.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        objectives: Sequence[str],
        parameters: ObjectiveParameters,
        goals: int,
        *,
        reference_ports: bool = False,
    ):
        super().__init__()
        self.set_name("batched_soft_priority")
        self._kernel = BatchedObjectives(plant, objectives, parameters, goals)
        G, n, K, m = self._kernel.goals, self._kernel.n, self._kernel.K, self._kernel.m
        self.goals, self.n, self.K, self.m = G, n, K, m
        self._objective_names = tuple(objectives)
        self._lam = self.DeclareNumericParameter(BasicVector(np.zeros(G * K)))
        self._target = self.DeclareNumericParameter(BasicVector(np.zeros(max(G * m, 1))))
        self._state = self.DeclareVectorInputPort("state", 2 * G * n)
        self._active = self.DeclareVectorInputPort("active", G)
        self._references = None
        if reference_ports:
            if m == 0:
                raise ConfigError(
                    f"system {self.get_name()!r}: reference_ports needs an EE objective "
                    f"(EEP/EED), objectives {list(objectives)}",
                    key="controller.objectives",
                    value=list(objectives),
                )
            self._references = (
                self.DeclareVectorInputPort("ee_position_desired", m),
                self.DeclareVectorInputPort("ee_velocity_desired", m),
            )
        self._tick = self.DeclareCacheEntry(
            description="batched soft priority tick",
            value_producer=self._tick_producer(),
            prerequisites_of_calc={self.all_input_ports_ticket(), self.all_parameters_ticket()},
        )
        ticket = {self._tick.ticket()}
        self._torque = self.DeclareVectorOutputPort(
            "torque", G * n, self._calc_torque, prerequisites_of_calc=ticket
        )
        self._regularization = self.DeclareVectorOutputPort(
            "regularization", G, self._calc_regularization, prerequisites_of_calc=ticket
        )

    def _tick_producer(self) -> ValueProducer:
        return ValueProducer(
            allocate=lambda: AbstractValue.Make((None, None)), calc=self._calc_tick
        )

    # -- ports and parameters ---------------------------------------------------------------
    def get_state_input_port(self):
        """Input ``state`` (2 G n)."""
        return self._state

    def get_active_input_port(self):
        """Input ``active`` (G)."""
        return self._active

    def get_ee_reference_input_ports(self) -> dict:
        """``{"position": …, "velocity": …}`` input ports (``reference_ports`` only, else {})."""
        if self._references is None:
            return {}
        return dict(zip(("position", "velocity"), self._references, strict=True))

    def get_torque_output_port(self):
        """Output ``torque`` (G n) [N·m]."""
        return self._torque

    def get_regularization_output_port(self):
        """Output ``regularization`` (G) [N·m]."""
        return self._regularization

    def objective_names(self) -> list[str]:
        """The K objectives λ weights."""
        return list(self._objective_names)

    def set_goals(self, context, priorities, targets) -> None:
        """Writes the G priority vectors (G × K) and EE targets (G × m) [m] into ``context``.

        Raises:
            PortSizeError, NegativePriorityError: a λ of the wrong size or a bad entry.
            ConfigError: targets of the wrong shape or not finite.
        """
        G, K, m = self.goals, self.K, self.m
        rows = list(priorities)
        if len(rows) != G:
            raise PortSizeError(self.get_name(), "priorities (rows)", G, len(rows))
        lam = np.array(
            [check_priorities(row, K, system=self.get_name()) for row in rows], dtype=float
        )
        target = np.asarray(targets, dtype=float)
        if target.shape != (G, m) or not np.all(np.isfinite(target)):
            raise ConfigError(
                f"system {self.get_name()!r}: targets must be a finite {G} × {m} array, "
                f"got shape {target.shape}",
                key="reaching.target",
                value=target.tolist(),
            )
        context.get_mutable_numeric_parameter(self._lam).SetFromVector(lam.reshape(-1))
        if m:
            context.get_mutable_numeric_parameter(self._target).SetFromVector(target.reshape(-1))

    # -- computation ------------------------------------------------------------------------
    def _calc_tick(self, context, value) -> None:
        G, K, m = self.goals, self.K, self.m
        lam = context.get_numeric_parameter(self._lam).get_value().reshape(G, K)
        target = context.get_numeric_parameter(self._target).get_value()[: G * m].reshape(G, m)
        x = self._state.Eval(context)
        active = self._active.Eval(context)
        if self._references is None:
            value.set_value(self._kernel.evaluate(x, lam, target, active))
            return
        position, velocity = (port.Eval(context) for port in self._references)
        value.set_value(
            self._kernel.evaluate(
                x, lam, np.tile(position, (G, 1)), active, np.tile(velocity, (G, 1))
            )
        )

    def _calc_torque(self, context, output) -> None:
        output.SetFromVector(self._tick.Eval(context)[0].reshape(-1))

    def _calc_regularization(self, context, output) -> None:
        output.SetFromVector(self._tick.Eval(context)[1])
