"""Soft prioritization (thesis eq. 2.30) and online priority blending (eqs. 3.7–3.9).

- :func:`soft_priority_mix`: the kernel τ = τ_GC + Σ_i λ_i τ_i (eq. 2.30 with the gravity
  compensation's weight fixed to 1, sec. 3.2) and the stacked weighted torques.
- :data:`SoftPriorityController`: the controller (primo controller interface) that owns the
  objective controllers of :mod:`primo.systems.controllers.soft.objectives`, reads the priorities λ
  from an input port
  (so they can change during a run; default from the construction arguments when the port is
  unconnected) and outputs the total torque, every objective's weighted torque and the
  regularization term Σ_i λ_i ‖τ_i‖ of eqs. 3.5/3.6.
- :data:`PolicySelector`: the policy selector of Fig. 3.7, λ(t) = (1 − σ(t)) λ_A + σ(t) λ_B
  (eq. 3.7) chained over a schedule of switches, with a hard switch (eq. 3.8) or a sigmoid
  (eq. 3.9).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.controllers.soft.fast_objectives import FastObjectives
from primo.systems.controllers.soft.objectives import (
    GRAVITY_COMPENSATION,
    EndEffectorReference,
    ObjectiveParameters,
    ObjectiveTerms,
    make_objectives,
)
from primo.systems.core.errors import (
    ConfigError,
    ModelError,
    NonFiniteOutputError,
    PortSizeError,
    PrimoError,
)
from primo.systems.core.scalar import values_of
from primo.systems.numerics import linalg

BLENDS = ("hard", "sigmoid")


class NegativePriorityError(PrimoError, ValueError):
    """A priority vector with a negative (or non-finite) entry (names system, port, indices)."""

    def __init__(self, system: str, port: str, values):
        self.system, self.port = system, port
        self.values = np.array(values, dtype=float, copy=True)
        bad = np.flatnonzero(~(self.values >= 0))
        super().__init__(
            f"system {system!r}, port {port!r}: priorities must be finite and >= 0; "
            f"bad entries at indices {bad.tolist()}: {self.values[bad].tolist()}"
        )


def check_priorities(values, size: int, *, system: str, port: str = "priorities") -> np.ndarray:
    """λ as a float vector of ``size`` entries, all finite and ≥ 0.

    Raises:
        PortSizeError: wrong length.
        NegativePriorityError: a negative or non-finite entry.
    """
    lam = np.asarray(values, dtype=float).reshape(-1)
    if lam.size != size:
        raise PortSizeError(system, port, size, lam.size)
    if not np.all(lam >= 0):
        raise NegativePriorityError(system, port, lam)
    return lam


def soft_priority_mix(priorities: np.ndarray, torques: Sequence[np.ndarray]):
    """Eq. 2.30 with GC first at weight 1: returns (τ, weighted (K+1, nv), Σ_i λ_i ‖τ_i‖).

    Args:
        priorities: λ (K), for ``torques[1:]``.
        torques: [τ_GC, τ_1, ..., τ_K], each of size nv.
    """
    if all(tau.dtype != object for tau in torques):
        stacked = np.array(torques)
        lam = np.asarray(priorities, dtype=float)
        stacked[1:] *= lam[:, None]
        norms = np.sqrt(np.einsum("ij,ij->i", stacked[1:], stacked[1:]))  # = λ_i ‖τ_i‖, λ ≥ 0
        return stacked.sum(axis=0), stacked, float(norms.sum())
    weighted = [torques[0]] + [lam * tau for lam, tau in zip(priorities, torques[1:])]
    total = weighted[0]
    for tau in weighted[1:]:
        total = total + tau
    regularization = 0.0 * total[0]  # an object zero: some torque is AutoDiffXd here
    for lam, tau in zip(priorities, torques[1:]):
        regularization = regularization + lam * linalg.norm(tau)
    return total, np.array(weighted), regularization


@TemplateSystem.define("SoftPriorityController_")
def SoftPriorityController_(T):
    """Template over the scalar type; use :data:`SoftPriorityController` for float."""

    class Impl(LeafSystem_[T], TorqueControllerMixin):
        """Soft-priority torque controller, thesis eq. 2.30: τ = τ_GC + Σ_{i=1}^K λ_i τ_i.

        Owns the objective controllers (GC first, then ``objectives`` in the given order; see
        :mod:`primo.systems.controllers.soft.objectives` for each formula), evaluated on the
        controller's own model.

        .. pydrake_system::

            name: SoftPriorityController
            input_ports:
            - state
            - priorities
            - ee_position_desired
            - ee_velocity_desired
            - ee_acceleration_desired
            output_ports:
            - torque
            - weighted_torques
            - regularization

        - ``priorities`` (K): λ in the order of ``objectives``; when unconnected the default
          ``priorities`` given at construction is used. A negative entry at run time raises
          :class:`NegativePriorityError`.
        - ``ee_*_desired`` (m = len(ee_axes)): only when EEP or EED is configured [m, m/s,
          m/s²].
        - ``weighted_torques`` ((K+1)·nv): [τ_GC; λ_1 τ_1; ...; λ_K τ_K] stacked (names from
          :meth:`objective_names`) [N·m].
        - ``regularization`` (1): Σ_{i=1}^K λ_i ‖τ_i‖ (GC excluded), the sum inside the γ
          term of eqs. 3.5/3.6 (divide by D there) [N·m].

        Args:
            plant: the controller's own finalized model plant (float), fixed base, nq = nv = nu.
            objectives: the learned objective names (subset of LEARNED_OBJECTIVES, ordered).
            priorities: the default λ (K entries, ≥ 0).
            parameters: the objective parameters (:class:`ObjectiveParameters`).
            fast: float only: evaluate the objectives with the compiled kernel
                (:class:`~primo.systems.controllers.soft.fast_objectives.FastObjectives`) when
                the model supports it.

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            UnknownNameError: an unknown objective name or EE frame.
            ConfigError: bad objective parameters, a repeated objective name.
            PortSizeError: ``priorities`` of the wrong length.
            NegativePriorityError: a negative default priority.
        """

        def _construct(
            self,
            plant: MultibodyPlant,
            objectives: Sequence[str] = (),
            priorities: Sequence[float] = (),
            parameters: ObjectiveParameters | None = None,
            fast: bool = True,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            if not (plant.num_positions() == plant.num_velocities() == plant.num_actuators()):
                raise ModelError(
                    "SoftPriorityController needs nq = nv = nu, got "
                    f"nq={plant.num_positions()}, nv={plant.num_velocities()}, "
                    f"nu={plant.num_actuators()}"
                )
            self.set_name("soft_priority")
            self._objective_names = tuple(objectives)
            self._parameters = parameters or ObjectiveParameters()
            K = len(self._objective_names)
            self._default_priorities = check_priorities(
                priorities, K, system=self.get_name(), port="priorities (default)"
            )
            self._init_controller(T, plant)
            self._objectives = make_objectives(self._plant, self._objective_names, self._parameters)
            # Float: all objectives of a tick in one compiled kernel when the model allows it
            # (primo.systems.controllers.soft.fast_objectives.FastObjectives, on the kinematic
            # forest; same formulas, tested against the classes).
            self._fast = None
            if T is float and fast:
                try:
                    self._fast = FastObjectives(
                        self._plant, self._objective_names, self._parameters
                    )
                except ModelError:
                    self._fast = None
            self._has_ee = bool({"EEP", "EED"} & set(self._objective_names))
            nv = self.nv
            self._priorities = self.DeclareVectorInputPort("priorities", K)
            self._ee_ports = ()
            if self._has_ee:
                m = len(self._parameters.ee_axes)
                self._ee_ports = tuple(
                    self.DeclareVectorInputPort(f"ee_{kind}_desired", m)
                    for kind in ("position", "velocity", "acceleration")
                )
            self._mix_cache = self.DeclareCacheEntry(
                description="soft priority mix",
                value_producer=ValueProducer(
                    allocate=lambda: AbstractValue.Make((None, None, None)), calc=self._calc_mix
                ),
                prerequisites_of_calc={self.all_input_ports_ticket()},
            )
            ticket = {self._mix_cache.ticket()}
            self._weighted = self.DeclareVectorOutputPort(
                "weighted_torques", (K + 1) * nv, self._calc_weighted, prerequisites_of_calc=ticket
            )
            self._regularization = self.DeclareVectorOutputPort(
                "regularization", 1, self._calc_regularization, prerequisites_of_calc=ticket
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._plant_float,
                other._objective_names,
                other._default_priorities,
                other._parameters,
                other._fast is not None,
                converter=converter,
            )
            self.set_name(other.get_name())

        # -- accessors ------------------------------------------------------------------------
        def objective_names(self) -> list[str]:
            """["GC", *objectives]: the row names of ``weighted_torques``."""
            return [GRAVITY_COMPENSATION, *self._objective_names]

        def learned_objective_names(self) -> list[str]:
            """The K objective names the ``priorities`` port weights."""
            return list(self._objective_names)

        def default_priorities(self) -> np.ndarray:
            """The default λ (used while ``priorities`` is unconnected)."""
            return self._default_priorities.copy()

        def parameters(self) -> ObjectiveParameters:
            """The objective parameters."""
            return self._parameters

        def uses_fast_kernel(self) -> bool:
            """True when the float ticks use the compiled kernel (FastObjectives)."""
            return self._fast is not None

        def get_priorities_input_port(self):
            """Input ``priorities`` (K)."""
            return self._priorities

        def get_weighted_torques_output_port(self):
            """Output ``weighted_torques`` ((K+1)·nv)."""
            return self._weighted

        def get_regularization_output_port(self):
            """Output ``regularization`` (1)."""
            return self._regularization

        # -- computation ----------------------------------------------------------------------
        def _current_priorities(self, context) -> np.ndarray:
            if not self._priorities.HasValue(context):
                return self._default_priorities
            lam = self._eval(self._priorities, context)
            values = values_of(lam)
            if values is not None and not np.all(values >= 0):
                raise NegativePriorityError(self.get_name(), "priorities", values)
            return lam

        def _calc_mix(self, context, value) -> None:
            x = self._eval(self._state, context)
            lam = self._current_priorities(context)
            if self._fast is not None:  # the kernel needs x_des, ẋ_des only (no feedforward)
                reference = None
                if self._has_ee:
                    position, velocity, _ = self._ee_ports
                    reference = EndEffectorReference(
                        self._eval(position, context), self._eval(velocity, context), None
                    )
                value.set_value(self._fast.evaluate(x, lam, reference))
                return
            self._terms.set_state(x)
            reference = None
            if self._has_ee:
                reference = EndEffectorReference(
                    *(self._eval(port, context) for port in self._ee_ports)
                )
            tick = ObjectiveTerms(self._terms, reference)
            torques = [objective.torque(tick) for objective in self._objectives]
            value.set_value(soft_priority_mix(lam, torques))

        def CalcGeneralizedForces(self, context, terms):
            """Eq. 2.30 (GC weight 1) on the controller's own model."""
            return self._mix_cache.Eval(context)[0]

        def _calc_torque(self, context, output) -> None:
            if self._fast is None:
                TorqueControllerMixin._calc_torque(self, context, output)
                return
            # The kernel works from the state port alone: no model context to set.
            u = self._mix_cache.Eval(context)[0][self._actuated_v]
            if not math.isfinite(u.sum()) and not np.all(np.isfinite(u)):
                raise NonFiniteOutputError(self.get_name(), "torque", u)
            output.SetFromVector(u)

        def _calc_weighted(self, context, output) -> None:
            output.SetFromVector(self._mix_cache.Eval(context)[1].reshape(-1))

        def _calc_regularization(self, context, output) -> None:
            output.SetFromVector(np.array([self._mix_cache.Eval(context)[2]]))

    return Impl


SoftPriorityController = SoftPriorityController_[None]


def sigmoid(t, t_star: float, k: float):
    """σ(t) = 1 / (1 + exp(−k (t − t*))) (eq. 3.9), overflow-safe, float or AutoDiffXd t."""
    z = -k * (t - t_star)
    z_value = float(values_of(np.array([z]))[0]) if not isinstance(z, float) else z
    if z_value > 0:  # 1/(1 + e^z) = e^−z / (1 + e^−z) keeps exp's argument ≤ 0
        e = np.exp(-z)
        return e / (1.0 + e)
    return 1.0 / (1.0 + np.exp(z))


def blend_weight(t, t_star: float, blend: str, k: float):
    """σ(t) of eq. 3.8 (``"hard"``: 0 before t*, 1 from t* on) or eq. 3.9 (``"sigmoid"``)."""
    if blend == "hard":
        t_value = float(values_of(np.array([t]))[0]) if not isinstance(t, float) else t
        return 0.0 * t + (1.0 if t_value >= t_star else 0.0)
    return sigmoid(t, t_star, k)


@TemplateSystem.define("PolicySelector_")
def PolicySelector_(T):
    """Template over the scalar type; use :data:`PolicySelector` for float."""

    class Impl(LeafSystem_[T]):
        """Policy selector (Fig. 3.7): blends priority sets over time, eqs. 3.7–3.9.

        With the initial set λ_0 and switches (t*_j, λ_j), j = 1..J (t* increasing):

            λ(t) = λ_0 + Σ_j σ_j(t) (λ_j − λ_{j−1})

        so that between switches far apart compared with 1/k, λ(t) = (1 − σ_j) λ_{j−1} + σ_j λ_j
        (eq. 3.7). σ_j is the hard switch of eq. 3.8 or the sigmoid of eq. 3.9 centred at t*_j
        with slope k [1/s] (the thesis' k = 0.06 is per 1 ms control step, i.e. 60 /s). The
        selector is told the switch times (the thesis assumes a perfect classification of the
        disturbance).

        .. pydrake_system::

            name: PolicySelector
            output_ports:
            - priorities

        Args:
            initial: λ_0 (K, ≥ 0).
            switches: [(t*_j [s], λ_j (K, ≥ 0)), ...] with increasing t*.
            blend: ``"hard"`` (eq. 3.8) or ``"sigmoid"`` (eq. 3.9).
            k: the sigmoid slope k > 0 [1/s].

        Raises:
            ConfigError: unknown blend, k ≤ 0, unsorted or non-finite switch times.
            PortSizeError / NegativePriorityError: a priority set of the wrong size or < 0.
        """

        def _construct(
            self, initial, switches=(), blend: str = "sigmoid", k: float = 60.0, converter=None
        ):
            LeafSystem_[T].__init__(self, converter)
            self.set_name("policy_selector")
            if blend not in BLENDS:
                raise ConfigError(
                    f"blend must be one of {BLENDS}, got {blend!r}", key="blend", value=blend
                )
            if not (np.isfinite(k) and k > 0):
                raise ConfigError(f"sigmoid slope k must be > 0 [1/s], got {k}", key="k", value=k)
            self._initial = np.asarray(initial, dtype=float).reshape(-1)
            K = self._initial.size
            check_priorities(self._initial, K, system=self.get_name(), port="initial")
            self._switches = []
            previous = -np.inf
            for j, (t_star, lam) in enumerate(switches):
                t_star = float(t_star)
                if not np.isfinite(t_star) or t_star <= previous:
                    raise ConfigError(
                        f"switch times must be finite and increasing, got {t_star} at {j}",
                        key="switches",
                        value=t_star,
                    )
                lam = check_priorities(lam, K, system=self.get_name(), port=f"switches[{j}]")
                self._switches.append((t_star, lam))
                previous = t_star
            self._blend, self._k = blend, float(k)
            self._output = self.DeclareVectorOutputPort(
                "priorities", K, self._calc, prerequisites_of_calc={self.time_ticket()}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other._initial, other._switches, other._blend, other._k, converter=converter
            )
            self.set_name(other.get_name())

        def get_priorities_output_port(self):
            """Output ``priorities`` (K)."""
            return self._output

        @property
        def blend(self) -> str:
            """``"hard"`` or ``"sigmoid"``."""
            return self._blend

        def priorities_at(self, t):
            """λ(t) (K) for a float or AutoDiffXd time t [s]."""
            lam = self._initial + 0.0 * t
            previous = self._initial
            for t_star, target in self._switches:
                lam = lam + blend_weight(t, t_star, self._blend, self._k) * (target - previous)
                previous = target
            return lam

        def _calc(self, context, output) -> None:
            output.SetFromVector(self.priorities_at(context.get_time()))

    return Impl


PolicySelector = PolicySelector_[None]
