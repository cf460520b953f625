"""The extended Stack of Tasks of thesis ch. 4 (eq. 4.4 with the shaped nullspaces of eq. 4.24).

:data:`ExtendedStackOfTasks`: τ = h + Σ_i N'_i J_iᵀ T_i F_i with the shaped augmented
nullspaces N'_i of eq. 4.24 and task-direction shaping T_i = diag(a_i) (sec. 4.1.6, QRD basis);
the per-dimension activations a ∈ [0, 1]^H come from the input ``activations``. Tasks, ports,
the tick and the interference outputs are those of
:mod:`primo.systems.controllers.dynghc.prioritized` (h is added outside the prioritized sum).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.dynghc.prioritized import _PrioritizedTaskControllerMixin
from primo.systems.controllers.dynghc.projectors import DEFAULT_EPS, shaped_augmented_nullspaces
from primo.systems.controllers.dynghc.shaped_projectors import task_shaping_direction
from primo.systems.controllers.dynghc.task_inertia import task_inertia_pinv
from primo.systems.controllers.dynghc.task_spec import TaskSpec
from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.tasks import (
    task_inertia,
)
from primo.systems.core.errors import ConfigError, PortSizeError, PrimoError
from primo.systems.core.scalar import values_of
from primo.systems.numerics import linalg

__all__ = ["ExtendedStackOfTasks", "ExtendedStackOfTasks_", "SHAPINGS", "ShapingError"]

# "wrench": eq. 4.24 as printed, T shapes the wrench (eq. 4.4, 4.16);
# "acceleration": T shapes the task acceleration (eq. 4.17) in the tasks and the nullspaces.
SHAPINGS = ("wrench", "acceleration")


class ShapingError(PrimoError, ValueError):
    """An activation (per-dimension shaping a ∈ [0, 1], sec. 4.1.6) outside [0, 1] or NaN.

    Attributes:
        system, port: where it came from.
        index: the first bad entry; value: its value.
    """

    def __init__(self, system: str, port: str, values):
        values = np.asarray(values, dtype=float).reshape(-1)
        bad = np.flatnonzero(~((values >= 0.0) & (values <= 1.0)))
        self.system, self.port = system, port
        self.index = int(bad[0]) if bad.size else None
        self.value = float(values[bad[0]]) if bad.size else None
        super().__init__(
            f"system {system!r}, port {port!r}: activations must lie in [0, 1]; bad entries at "
            f"indices {bad.tolist()}: {values[bad].tolist()}"
        )


@TemplateSystem.define("ExtendedStackOfTasks_")
def ExtendedStackOfTasks_(T):
    """Template over the scalar type; use :data:`ExtendedStackOfTasks` for float."""

    class Impl(LeafSystem_[T], _PrioritizedTaskControllerMixin, TorqueControllerMixin):
        """Extended Stack of Tasks, thesis eq. 4.4 with the shaped augmented nullspaces eq. 4.24.

            τ = h + Σ_i N'_i J_iᵀ T_i F_i,   T_i = diag(a_i)   (task-direction shaping, 4.1.6)
            N'_1 = I,  N'_i = I − J_aug,iᵀ blockdiag(T_1 … T_{i−1}) (J_aug,i^{W,+})ᵀ

        Tasks are in strict priority order (task 1 highest). An activation a_{i,k} ∈ [0, 1]
        scales dimension k of task i: 1 is the classical SoT (T_i = I, eq. 2.29 with weighting
        W), 0 removes that dimension from task i *and* from the nullspace of the lower tasks, so
        the released degree of freedom goes to the next level (sec. 4.3). With
        ``weighting="inverse_inertia"`` W = M⁻¹ (the dynamically consistent hierarchy of
        sec. 4.3.1), ``"identity"`` W = I. h is added outside the sum (module docstring).

        .. pydrake_system::

            name: ExtendedStackOfTasks
            input_ports:
            - state
            - activations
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

        - ``activations`` (H = Σ m_i): a stacked in task order; unconnected: the default.
        - ``<task>.*_desired``: the task reference (unconnected: the spec's ``target``, at rest).

        Args:
            plant: the controller's own finalized model plant (float), fixed base, nq = nv = nu.
            tasks: the K :class:`TaskSpec`, highest priority first.
            activations: the default activations (H entries in [0, 1]; default all ones).
            weighting: ``"inverse_inertia"`` (W = M⁻¹) or ``"identity"`` (W = I).
            eps: the rank threshold of the pseudoinverses (:data:`DEFAULT_EPS`).
            shaping: ``"wrench"``: eq. 4.24 and τ_i = J_iᵀ T_i F_i as printed (T shapes the
                wrench, eq. 4.16); ``"acceleration"``: T shapes the task acceleration (eq. 4.17,
                sec. 4.1.8) in the task, τ_i = J_iᵀ Λ_i T_i ẍ_i, and in the nullspaces,
                N'_i = I − J_augᵀ (J_aug W J_augᵀ)⁻¹ T_aug J_aug W; with W = M⁻¹ the active
                dimensions of the higher tasks are then exactly decoupled (eq. 4.31: the
                induced acceleration is (I − T) J M⁻¹ τ), which sec. 4.3 names as the way to
                "dynamic consistency in a subset of all DOFs". PD tasks only; the stacked
                J_aug must have full row rank.
            damping: z ≥ 0 [√(1/kg) for position tasks]: every task inertia and the inverse in
                the nullspaces become damped least squares, (J M⁻¹ Jᵀ + z² I)⁻¹ (eq. 2.31 with
                Z = z² I; N'_i = I − J_augᵀ (J_aug W J_augᵀ + z² I)⁻¹ T_aug J_aug W, resp.
                with T_aug in front for ``"wrench"``). This bounds Λ ≤ I / z² near kinematic
                singularities of the stacked J_aug (which conflicting targets drive the arm
                into) at the price of O(z²/σ²) coupling for singular values σ² of J W Jᵀ.
                0 (default): exact inverses (pseudoinverses for rank-deficient tasks).

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: bad task specs or weighting. ShapingError: an activation ∉ [0, 1].
        """

        def _construct(
            self,
            plant: MultibodyPlant,
            tasks: Sequence[TaskSpec] = (),
            activations: Sequence[float] | None = None,
            weighting: str = "inverse_inertia",
            eps: float = DEFAULT_EPS,
            shaping: str = "wrench",
            damping: float = 0.0,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("extended_sot")
            if not (np.isfinite(damping) and damping >= 0.0):
                raise ConfigError(
                    f"damping must be a finite z >= 0, got {damping!r}",
                    key="damping",
                    value=damping,
                )
            if shaping not in SHAPINGS:
                raise ConfigError(
                    f"shaping must be one of {SHAPINGS}, got {shaping!r}",
                    key="shaping",
                    value=shaping,
                )
            self._shaping = shaping
            self._wrench = shaping == "wrench"  # else "acceleration"
            if shaping == "acceleration" and any(t.law != "pd" for t in tasks):
                raise ConfigError("acceleration shaping (eq. 4.17) needs PD tasks", key="shaping")
            self._init_tasks(T, plant, tasks, weighting)
            self._damping = float(damping)
            self._eps = float(eps)
            default = np.ones(self.H) if activations is None else activations
            self._default_activations = self._check_activations(default, "activations (default)")
            self._activations = self.DeclareVectorInputPort("activations", self.H)
            self._init_outputs()

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._plant_float,
                other._specs,
                other._default_activations,
                other._weighting,
                other._eps,
                other._shaping,
                other._damping,
                converter=converter,
            )
            self.set_name(other.get_name())

        def get_activations_input_port(self):
            """Input ``activations`` (H)."""
            return self._activations

        def default_activations(self) -> np.ndarray:
            """The activations used while ``activations`` is unconnected."""
            return self._default_activations.copy()

        def _check_activations(self, values, port: str):
            a = np.asarray(values).reshape(-1)
            if a.size != self.H:
                raise PortSizeError(self.get_name(), port, self.H, a.size)
            checked = values_of(a)
            if checked is not None and not np.all((checked >= 0.0) & (checked <= 1.0)):
                raise ShapingError(self.get_name(), port, checked)
            return a if a.dtype == object else a.astype(float)

        def _shapings(self, context) -> list[np.ndarray]:
            if self._activations.HasValue(context):
                a = self._check_activations(self._eval(self._activations, context), "activations")
            else:
                a = self._default_activations
            o = self._offsets
            return [task_shaping_direction(a[o[i] : o[i + 1]]) for i in range(self.K)]

        def _projectors(self, context, tick):
            shapings = self._shapings(context)
            W = tick.M_inv if self._inverse_inertia else None
            J = [s.J for s in tick.states]
            if self._wrench and self._damping == 0.0:
                return shapings, shaped_augmented_nullspaces(J, shapings, W, eps=self._eps)
            # Acceleration shaping (sec. 4.1.8, eq. 4.17) inside eq. 4.24:
            # N'_i = I − J_augᵀ (J_aug W J_augᵀ)⁺ T_aug J_aug W, so that
            # J_aug M⁻¹ N'_i = (I − T_aug) J_aug M⁻¹ for W = M⁻¹ (eq. 4.31 for the stack) when
            # J_aug has full row rank; (·)⁺ keeps it defined at rank-deficient stacks.
            N = [None] * self.K
            eye = np.eye(self.nv)
            W_inv = tick.M if W is not None else eye
            W = tick.M_inv if W is not None else eye
            for i in range(self.K):
                if i == 0:
                    N[i] = eye
                    continue
                T_aug = linalg.block_diag(shapings[:i])
                J_aug = np.vstack(J[:i])
                if self._damping > 0.0:  # eq. 2.31: (J_aug W J_augᵀ + z² I)⁻¹
                    Lambda_aug = task_inertia(J_aug, W, self._damping)
                else:
                    Lambda_aug = task_inertia_pinv(J_aug, W, W_inv, eps=self._eps, floor=True)
                if self._wrench:  # eq. 4.24 with the damped J_aug^{W,+}
                    N[i] = eye - J_aug.T @ (T_aug @ (Lambda_aug @ (J_aug @ W)))
                else:
                    N[i] = eye - J_aug.T @ (Lambda_aug @ (T_aug @ (J_aug @ W)))
            return shapings, N

        def _shaped_torques(self, context, tick) -> np.ndarray:
            shapings, N = self._projectors(context, tick)
            zero_h = tick.v * 0.0
            columns = []
            for i, (state, spec) in enumerate(zip(tick.states, self._specs)):
                if self._wrench:  # eq. 4.4: N'_i J_iᵀ T_i F_i
                    F = self._task_force(state, spec, tick.M_inv, zero_h, tick.M)
                    columns.append(N[i] @ (state.J.T @ (shapings[i] @ F)))
                else:  # eq. 4.17: N'_i J_iᵀ Λ_i T_i ẍ_i (ẍ_i = the PD command − J̇ q̇)
                    Lambda = self._task_inertia(state.J, tick.M_inv, tick.M)
                    xdd = state.acceleration_command() - state.Jdot_v
                    columns.append(N[i] @ (state.J.T @ (Lambda @ (shapings[i] @ xdd))))
            return np.column_stack(columns)

        def _combine(self, context, tick):
            tick.projected = self._shaped_torques(context, tick)  # the projectors are formed
            return tick.projected.sum(axis=1)

        def _project_each(self, context, tick):
            return self._shaped_torques(context, tick)

    return Impl


ExtendedStackOfTasks = ExtendedStackOfTasks_[None]
"""The float ExtendedStackOfTasks."""
