"""Fixed soft weights on given task torques: τ = h + Σ_i λ_i τ_i (thesis eq. 2.30).

One job: :class:`SoftTaskWeights`, the soft-priority weighted sum of eq. 2.30 with the
compensation added once at weight one (sec. 3.2; GC := h = C q̇ − τ_g of eq. 2.9),

    τ = h + λ_A τ_A + λ_B τ_B + … ,    λ_i ≥ 0 ,                                      (S.1)

over task torques computed elsewhere (e.g. a
:class:`~primo.systems.controllers.dynghc.controller.DynGhcController`'s ``task_torques`` at
Ψ = 0, the unprojected τ_i; :mod:`primo.diagrams.interference.soft_weights` uses it to compare
learned soft weights with a learned Ψ). The mix is the ch. 3 kernel
:func:`~primo.systems.controllers.soft.mixer.soft_priority_mix`; h comes from the controller's
own model terms. Float and AutoDiffXd.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.soft.mixer import check_priorities, soft_priority_mix

__all__ = ["SoftTaskWeights", "SoftTaskWeights_"]


@TemplateSystem.define("SoftTaskWeights_")
def SoftTaskWeights_(T):
    """Template over the scalar type; use :data:`SoftTaskWeights` for float."""

    class Impl(LeafSystem_[T], TorqueControllerMixin):
        """Eq. S.1: τ = h + Σ_i λ_i τ_i from K given task torques (eq. 2.30, GC := h).

        .. pydrake_system::

            name: SoftTaskWeights
            input_ports:
            - state
            - task_torques
            - priorities
            output_ports:
            - torque

        - ``task_torques`` (K·nv): [τ_1; …; τ_K] [N·m] (a DynGhcController's output at Ψ = 0,
          eq. S.2).
        - ``priorities`` (K): λ ≥ 0; unconnected: the default λ.

        Args:
            plant: the controller's own finalized model plant (float), nq = nv = nu.
            num_tasks: K.
            priorities: the default λ (K entries ≥ 0; None: all ones).

        Raises:
            ModelError: the plant is not fully actuated.
            PortSizeError, NegativePriorityError: a default λ of the wrong size or < 0.
        """

        def _construct(self, plant: MultibodyPlant, num_tasks: int = 1, priorities=None,
                       converter=None):  # fmt: skip
            LeafSystem_[T].__init__(self, converter)
            self.set_name("soft_task_weights")
            self._init_controller(T, plant)
            self.K = int(num_tasks)
            default = np.ones(self.K) if priorities is None else priorities
            self._default_priorities = check_priorities(
                default, self.K, system=self.get_name(), port="priorities (default)"
            )
            self._task_torques = self.DeclareVectorInputPort("task_torques", self.K * self.nv)
            self._priorities = self.DeclareVectorInputPort("priorities", self.K)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other._plant_float, other.K, other._default_priorities, converter=converter
            )
            self.set_name(other.get_name())

        def get_task_torques_input_port(self):
            """Input ``task_torques`` (K·nv)."""
            return self._task_torques

        def get_priorities_input_port(self):
            """Input ``priorities`` (K)."""
            return self._priorities

        def CalcGeneralizedForces(self, context, terms):
            """Eq. S.1 on the own model: soft_priority_mix(λ, [h, τ_1, …, τ_K])."""
            lam = self._default_priorities
            if self._priorities.HasValue(context):
                lam = check_priorities(
                    self._eval(self._priorities, context), self.K, system=self.get_name()
                )
            torques = self._eval(self._task_torques, context).reshape(self.K, self.nv)
            return soft_priority_mix(lam, [terms.h(), *torques])[0]

    return Impl


SoftTaskWeights = SoftTaskWeights_[None]
"""The float SoftTaskWeights."""
