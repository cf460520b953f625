"""Joint-space inverse-dynamics PD control (thesis eq. 2.12)."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.controllers.interface import TorqueControllerMixin
from primo.systems.core.errors import ConfigError, ModelError


def _gain_vector(name: str, value, n: int) -> np.ndarray:
    """A diagonal gain as a size-n vector from a scalar, a 1-vector or an n-vector."""
    gain = np.asarray(value, dtype=float).reshape(-1)
    if gain.size == 1:
        gain = np.full(n, gain[0])
    if gain.shape != (n,):
        raise ConfigError(
            f"gain {name!r} must be a scalar or a vector of size {n}, got {value}",
            key=name,
            value=value,
        )
    if not np.all(np.isfinite(gain)):
        raise ConfigError(f"gain {name!r} must be finite, got {gain}", key=name, value=value)
    return gain


@TemplateSystem.define("InverseDynamicsPdController_")
def InverseDynamicsPdController_(T):
    """Template over the scalar type; use :data:`InverseDynamicsPdController` for float."""

    class Impl(LeafSystem_[T], TorqueControllerMixin):
        """Joint-space inverse-dynamics PD controller, thesis eq. 2.12.

            τ_cmd = M(q) (q̈_des + K (q_des − q) + D (q̇_des − q̇)) + h(q, q̇)

        with diagonal gains K = diag(kp) [1/s²] and D = diag(kd) [1/s] and h = C q̇ − τ_g.
        With an exact model the closed loop is ë + D ė + K e = 0 per joint (e = q_des − q),
        i.e. asymptotically stable for kp, kd > 0. Negative gains are accepted on purpose
        (the stability analysis tests use them to build an unstable loop).

        For fixed-base, fully actuated robots (nq = nv = nu).

        .. pydrake_system::

            name: InverseDynamicsPdController
            input_ports:
            - state
            - position_desired
            - velocity_desired
            - acceleration_desired
            output_ports:
            - torque

        Args:
            plant: the controller's own finalized model plant (float).
            kp: position gain(s) K [1/s²], scalar or size nv.
            kd: velocity gain(s) D [1/s], scalar or size nv.

        Raises:
            ModelError: the plant is not fixed-base and fully actuated.
            ConfigError: a gain has the wrong size or is not finite.
        """

        def _construct(self, plant: MultibodyPlant, kp=100.0, kd=20.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            if not (plant.num_positions() == plant.num_velocities() == plant.num_actuators()):
                raise ModelError(
                    "InverseDynamicsPdController (eq. 2.12) needs nq = nv = nu, got "
                    f"nq={plant.num_positions()}, nv={plant.num_velocities()}, "
                    f"nu={plant.num_actuators()}"
                )
            self._init_controller(T, plant)
            self._kp = _gain_vector("kp", kp, self.nv)  # [1/s²]
            self._kd = _gain_vector("kd", kd, self.nv)  # [1/s]
            self._q_des = self.DeclareVectorInputPort("position_desired", self.nq)  # [rad]
            self._v_des = self.DeclareVectorInputPort("velocity_desired", self.nv)  # [rad/s]
            self._a_des = self.DeclareVectorInputPort("acceleration_desired", self.nv)  # [rad/s²]
            self.set_name("inverse_dynamics_pd")

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._plant_float, other._kp, other._kd, converter=converter)
            self.set_name(other.get_name())

        def gains(self) -> tuple[np.ndarray, np.ndarray]:
            """(kp [1/s²], kd [1/s])."""
            return self._kp.copy(), self._kd.copy()

        def CalcGeneralizedForces(self, context, terms):
            """Eq. 2.12 on the controller's own model."""
            q_des = self._eval(self._q_des, context)
            v_des = self._eval(self._v_des, context)
            a_des = self._eval(self._a_des, context)
            a_cmd = a_des + self._kp * (q_des - terms.q()) + self._kd * (v_des - terms.v())
            return terms.mass_matrix() @ a_cmd + terms.h()

    return Impl


InverseDynamicsPdController = InverseDynamicsPdController_[None]
