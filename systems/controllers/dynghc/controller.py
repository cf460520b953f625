"""The (Dyn)GHC controller of thesis ch. 4: eq. 4.26 with the shaped projectors of Alg. 1.

:data:`DynGhcController`: τ = h + Σ_i N'_{A_i} τ_i with the shaped projectors of Alg. 1 /
eq. 4.28 for the priority matrix Ψ (eq. 4.25) from the input ``priorities``. Weighting
``"inverse_inertia"`` (W = M⁻¹, DynGHC) or ``"identity"`` (W = I, GHC [43]). The float path is
:class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque` (fast, N'_i never formed),
the AutoDiffXd path the literal Alg. 1 of
:func:`primo.systems.controllers.dynghc.priority_projector.dynghc_projector`. The ``torque``
output of a float forest controller with a one-group Ψ is one compiled call,
:mod:`primo.systems.controllers.dynghc.fused_tick` (chosen at construction:
``fused_tick_reason()``). Tasks, ports, the
tick (also the kinematic-forest tick) and the interference outputs are those of
:mod:`primo.systems.controllers.dynghc.prioritized` (h is added outside the prioritized sum).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.dynghc.fast_torque import DynGhcTorque
from primo.systems.controllers.dynghc.fused_tick import (
    FUSED_OK,
    dynghc_fused_torque_kernel,
    pack_fused_tables,
    pack_single_group,
)
from primo.systems.controllers.dynghc.prioritized import _PrioritizedTaskControllerMixin
from primo.systems.controllers.dynghc.priority_projector import (
    priority_port_check,
)
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.core.scalar import values_of

__all__ = ["DynGhcController", "DynGhcController_"]


@TemplateSystem.define("DynGhcController_")
def DynGhcController_(T):
    """Template over the scalar type; use :data:`DynGhcController` for float."""

    class Impl(LeafSystem_[T], _PrioritizedTaskControllerMixin, TorqueControllerMixin):
        """(Dyn)GHC, thesis eq. 4.26: τ = h + Σ_i N'_{A_i} τ_i with Ψ from an input port.

        N'_{A_i} = (Lᵀ)⁻¹ (I − Q_i A_isr Q_iᵀ) Lᵀ (Alg. 1, eq. 4.28) with W = L Lᵀ, A_i from row i
        of the priority matrix Ψ = [α_{i,j}] (eqs. 4.25, 4.27): α_{i,j} = 1 projects task i into
        the nullspace of task j (j strictly higher), 0 leaves it free (j strictly lower), in
        between is a soft priority; α_{i,i} = 1 removes task i. ``weighting="inverse_inertia"``
        is DynGHC (W = M⁻¹, dynamically consistent: J_j M⁻¹ N'_i = 0 for α_{i,j} = 1),
        ``"identity"`` is GHC [43] (W = I, statically consistent only). τ_i = J_iᵀ F_i with
        eq. 2.13 / 2.16 forces; h outside the sum (module docstring).

        .. pydrake_system::

            name: DynGhcController
            input_ports:
            - state
            - priorities
            - <task>.position_desired
            - <task>.velocity_desired
            - <task>.acceleration_desired
            output_ports:
            - torque
            - <task>.error
            - <task>.acceleration
            - coupling
            - coupling_norms
            - task_torques

        - ``priorities`` (K·K): Ψ row-major (row i = task i); unconnected: the default Ψ.
        - ``<task>.*_desired``: the task reference (unconnected: the spec's ``target``, at rest).

        Args:
            plant: the controller's own finalized model plant (float), fixed base, nq = nv = nu.
            tasks: the K :class:`TaskSpec` (their order is the order of Ψ's rows/columns).
            priorities: the default Ψ (K × K or K² entries in [0, 1]).
            weighting: ``"inverse_inertia"`` (DynGHC) or ``"identity"`` (GHC).
            eps: Alg. 2's ε.

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: bad task specs or weighting.
            PriorityMatrixError: a Ψ entry outside [0, 1] or NaN (names system, port, entry).
        """

        def _construct(
            self,
            plant: MultibodyPlant,
            tasks: Sequence[TaskSpec] = (),
            priorities=None,
            weighting: str = "inverse_inertia",
            eps: float = DEFAULT_EPS,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("dynghc" if weighting == "inverse_inertia" else "ghc")
            self._init_tasks(T, plant, tasks, weighting)
            self._eps = float(eps)
            K = self.K
            default = np.zeros((K, K)) if priorities is None else priorities
            self._default_priorities = self._check_priorities(default, "priorities (default)")
            self._priorities = self.DeclareVectorInputPort("priorities", K * K)
            self._kernel = DynGhcTorque(self.task_dims, self.nv, eps=self._eps)
            self._init_forest_tick()
            self._init_fused_torque()
            self._init_outputs()

        def _init_fused_torque(self) -> None:
            """Chooses (once) whether ``torque`` may take the fused compiled tick, and says why.

            :mod:`primo.systems.controllers.dynghc.fused_tick`: on the forest tick's plants and
            tasks, for a Ψ with one priority group; any other Ψ or a tick the kernel declines
            runs the staged tick (the same equations, tested equal to rounding).
            """
            self._fused = False
            if self._forest is None:
                self._fused_reason = (
                    "staged tick with Drake's model terms: the kinematic forest tick does not "
                    "apply (AutoDiffXd, an orientation task, or a plant the forest does not model)"
                )
                return
            self._fused = True
            packed = pack_fused_tables(
                self._forest,
                self._forest_points,
                self._forest_tables,
                pivot_rtol=self._kernel.pivot_rtol,
                weighted=self._inverse_inertia,
                actuated_v=self._actuated_v,
            )
            self._fused_packed, self._u = packed  # tables, scratch and u; u: a view of its end
            self._single_of = self._single_packed = None  # _packed_single's memo
            self._default_single = self._kernel.single_group(self._default_priorities)
            # The kernel's inputs other than the state, a cache entry of those ports only: a
            # new state alone re-reads none of them (exact: Drake invalidates the entry
            # whenever a reference or the priorities change).
            self._fused_inputs = self.DeclareCacheEntry(
                description="fused tick inputs (references, single priority group)",
                value_producer=ValueProducer(
                    allocate=lambda: AbstractValue.Make(()), calc=self._calc_fused_inputs
                ),
                prerequisites_of_calc={
                    self._references_cache.ticket(),
                    self.input_port_ticket(self._priorities.get_index()),
                },
            )
            if self._default_single is not None:
                # numba loads the cached kernel on its first call (≈ 0.5 s per process): here,
                # at the rest state, rather than in the first control tick (result discarded)
                x = np.zeros(self.nq + self.nv)
                x.setflags(write=False)  # the tick passes a read-only view of the port
                dynghc_fused_torque_kernel(
                    self._fused_packed, x, np.zeros((3, self.H)), self._packed_single(None)
                )
            self._fused_reason = (
                "fused compiled tick (forest M, h, tasks and the single-group Σ N'_i τ_i in one "
                "call) for a Ψ with one priority group; other Ψ: the staged forest tick"
            )

        def fused_tick_reason(self) -> str:
            """Which tick ``torque`` runs, and why (chosen once, at construction)."""
            return self._fused_reason

        def _calc_fused_inputs(self, context, value) -> None:
            """(x_des, ẋ_des, ẍ_des stacked; the single group's rows and −α), or () (no group)."""
            if self._priorities.HasValue(context):
                single = self._kernel.single_group(self._psi(context))
            else:
                single = self._default_single
            references = self._references_cache.Eval(context)
            value.set_value(() if single is None else (references, self._packed_single(single)))

        def _packed_single(self, single):
            """The kernel's packed single group (:func:`pack_single_group`), kept per group."""
            single = self._default_single if single is None else single
            if single is not self._single_of:  # single_group returns the same tuple for a Ψ
                self._single_of, self._single_packed = single, pack_single_group(*single)
            return self._single_packed

        def _calc_torque(self, context, output) -> None:
            # An up-to-date staged tick (an output asked for it at this state first, e.g. a
            # logger at the end of the last step) is reused; else the fused kernel computes u.
            if self._fused and self._tick_cache.is_out_of_date(context):
                inputs = self._fused_inputs.Eval(context)
                if inputs:
                    status = dynghc_fused_torque_kernel(
                        self._fused_packed,  # the packed tables, the scratch and u
                        self._state.EvalBasicVector(context).get_value(),  # a view, read only
                        *inputs,  # the references; the group's rows and −α
                    )
                    if status == FUSED_OK:
                        output.SetFromVector(self._u)
                        return
            # the staged tick (its cache entry; it raises primo's errors for bad input)
            _PrioritizedTaskControllerMixin._calc_torque(self, context, output)

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._plant_float,
                other._specs,
                other._default_priorities,
                other._weighting,
                other._eps,
                converter=converter,
            )
            self.set_name(other.get_name())

        def get_priorities_input_port(self):
            """Input ``priorities`` (K·K, Ψ row-major)."""
            return self._priorities

        def default_priorities(self) -> np.ndarray:
            """The Ψ used while ``priorities`` is unconnected (K × K)."""
            return np.array(self._default_priorities, copy=True)

        def _check_priorities(self, values, port: str):
            Psi = priority_port_check(self.get_name(), port, values, self.K)
            return Psi if Psi.dtype == object else Psi.astype(float)

        def _psi(self, context):
            if not self._priorities.HasValue(context):
                return self._default_priorities
            Psi = self._eval(self._priorities, context).reshape(self.K, self.K)
            values = values_of(Psi)
            if values is not None and not np.all((values >= 0.0) & (values <= 1.0)):
                self._check_priorities(Psi, "priorities")  # raises, naming the entry
            return Psi

        def _weighted_call(self, Psi, tick, torques):
            if self._inverse_inertia:
                return self._kernel(Psi, tick.J_aug, torques, M=tick.M)
            return self._kernel(Psi, tick.J_aug, torques)

        def _combine(self, context, tick):
            return self._weighted_call(self._psi(context), tick, tick.torques)

        def _project_each(self, context, tick):
            # N'_i τ_i by the fast kernel with only column i of the torques; the last one is
            # the sum minus the others (the kernel is linear in the torques).
            Psi = self._psi(context)
            columns = []
            for i in range(self.K - 1):
                mask = np.zeros(self.K)
                mask[i] = 1.0
                columns.append(self._weighted_call(Psi, tick, tick.torques * mask))
            last = tick.combined
            for column in columns:
                last = last - column
            columns.append(last)
            return np.column_stack(columns)

    return Impl


DynGhcController = DynGhcController_[None]
"""The float DynGhcController."""
