"""The primo controller interface, shared by every torque controller.

Every controller in primo (the eq. 2.12 joint PD, the soft-priority mixer, DynGHC, PIDC) is a
Drake ``LeafSystem`` that follows one contract:

- **Input ``state``**: the state x = [q; v] of the robot *as the controller models it*
  (size nq + nv of the controller's plant). For a fixed-base arm this is the simulated plant's
  state port; for a floating-base robot it includes the base pose (quaternion first, Drake's
  order); for the 4×LWR hand an estimator supplies the object's virtual joints.
- **Named command inputs**: references such as ``position_desired``, ``velocity_desired``,
  ``acceleration_desired``, priorities, contact wrenches — each controller documents its own.
- **Output ``torque``**: the actuation u (size nu of the controller's plant, in actuator
  order) that goes to ``MultibodyPlant.get_actuation_input_port()``. Internally a controller
  computes generalized forces τ ∈ R^nv; the output is u = Bᵀτ with B the actuation matrix
  (a selection for the robots here). For an underactuated robot the controller itself must make
  τ lie in range(B) (PIDC does, eq. 5.7); :meth:`unactuated_residual` reports ‖(I − BBᵀ)τ‖.
- **Own model**: the controller owns a standalone ``MultibodyPlant`` (a copy of the robot
  model, built by ``primo.models.load(name)`` without a builder) and a context of it, and evaluates
  all model terms (M, h, J, J̇v) there via :class:`primo.systems.dynamics.model_terms.ModelTerms`.
- **Scalar conversion**: controllers are ``TemplateSystem``s supporting float and AutoDiffXd, so
  Drake's ``Linearize`` works on the closed loop. The float path uses LAPACK; the AutoDiffXd
  path uses the scalar-generic kernels of :mod:`primo.systems.numerics.linalg`.
- **Bad input**: a non-finite state or command raises :class:`NonFiniteInputError`; a computed
  non-finite torque raises :class:`NonFiniteOutputError` (never NaN torques).

:class:`TorqueControllerMixin` implements the common part. A controller class is written as::

    @TemplateSystem.define("MyController_")
    def MyController_(T):
        class Impl(LeafSystem_[T], TorqueControllerMixin):
            def _construct(self, plant, ..., converter=None):
                LeafSystem_[T].__init__(self, converter)
                self._init_controller(T, plant)      # state port, torque port, own context
                ...declare named command inputs...
            def _construct_copy(self, other, converter=None):
                Impl._construct(self, other.float_plant(), ..., converter=converter)
            def CalcGeneralizedForces(self, context, terms):
                ...return τ (nv)...
        return Impl
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant
from pydrake.symbolic import Expression

from primo.systems.core.errors import ModelError, NonFiniteOutputError
from primo.systems.core.ports import EvalFiniteVector
from primo.systems.core.scalar import values_of
from primo.systems.dynamics.model_terms import ModelTerms


def plant_for_scalar(plant_float: MultibodyPlant, T):
    """The controller's model plant converted to scalar ``T`` (float, AutoDiffXd, Expression)."""
    if T is float:
        return plant_float
    if T is AutoDiffXd:
        return plant_float.ToAutoDiffXd()
    if T is Expression:
        return plant_float.ToSymbolic()
    raise ModelError(f"unsupported scalar type {T}")


class TorqueControllerMixin:
    """Common part of every primo controller (see the module docstring for the contract)."""

    def _init_controller(self, T, plant_float: MultibodyPlant) -> None:
        """Creates the own plant of scalar ``T``, its context and the ``state``/``torque`` ports."""
        if not plant_float.is_finalized():
            raise ModelError("the controller's plant must be finalized")
        self._T = T
        self._plant_float = plant_float
        self._plant = plant_for_scalar(plant_float, T)
        self._plant_context = self._plant.CreateDefaultContext()
        self._terms = ModelTerms(self._plant, self._plant_context)
        self.nq = plant_float.num_positions()
        self.nv = plant_float.num_velocities()
        self.nu = plant_float.num_actuators()
        B = plant_float.MakeActuationMatrix()  # (nv × nu), a selection matrix here
        if B.size and not np.all((B == 0) | (B == 1)):
            raise ModelError("primo's controllers expect a 0/1 actuation matrix")
        self._actuated_v = np.argmax(B, axis=0) if self.nu else np.zeros(0, dtype=int)
        self._B = B
        self._state = self.DeclareVectorInputPort("state", self.nq + self.nv)
        self._torque = self.DeclareVectorOutputPort(
            "torque",
            self.nu,
            self._calc_torque,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    # -- public accessors ---------------------------------------------------------------------
    def float_plant(self) -> MultibodyPlant:
        """The controller's model plant (float)."""
        return self._plant_float

    def plant(self):
        """The controller's model plant of this system's scalar type."""
        return self._plant

    def get_state_input_port(self):
        """Input ``state`` (nq + nv)."""
        return self._state

    def get_torque_output_port(self):
        """Output ``torque`` (nu)."""
        return self._torque

    # -- helpers for subclasses -----------------------------------------------------------------
    def _eval(self, port, context) -> np.ndarray:
        """Evaluates a vector input port, raising NonFiniteInputError on NaN/inf."""
        return EvalFiniteVector(self, port, context)

    def unactuated_residual(self, tau) -> float:
        """‖(I − BBᵀ) τ‖, the part of generalized forces τ the actuators cannot produce [N·m]."""
        tau = values_of(tau)
        return float(np.linalg.norm(tau - self._B @ (self._B.T @ tau)))

    def CalcGeneralizedForces(self, context, terms: ModelTerms) -> np.ndarray:
        """Returns the generalized forces τ (nv) [N·m]; implemented by every controller."""
        raise NotImplementedError

    def _calc_torque(self, context, output) -> None:
        x = self._eval(self._state, context)
        self._terms.set_state(x)
        tau = self.CalcGeneralizedForces(context, self._terms)
        self._set_finite_torque(output, np.asarray(tau)[self._actuated_v])

    def _set_finite_torque(self, output, u) -> None:
        """Writes the actuation u to ``output``; NonFiniteOutputError on NaN/inf (never NaN τ)."""
        if u.dtype != object:
            if not math.isfinite(u.sum()) and not np.all(np.isfinite(u)):
                raise NonFiniteOutputError(self.get_name(), "torque", u)
        else:
            checked = values_of(u)
            if checked is not None and not np.all(np.isfinite(checked)):
                raise NonFiniteOutputError(self.get_name(), "torque", checked)
        output.SetFromVector(u)
