"""The normal-force command of a contact controller: a ramped reference plus PI feedback."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError

__all__ = ["NormalForceCommand"]


class NormalForceCommand(LeafSystem):
    """The normal-force magnitude for the controller: a ramped reference plus PI feedback.

    f_ref(t) = f_des min(1, t / T_ramp); e = f_ref − f_n with f_n = n·F_meas the measured normal
    force (the surface's force on the tool); f_cmd = max(0, f_ref + k_p e + k_i z), ż = e
    (forward Euler at ``period``, the integral clamped to |k_i z| ≤ f_des). With k_p = k_i = 0
    it is the open-loop (feedforward) force of the thesis' PIDC (eqs. 2.49/2.51).

    .. pydrake_system::

        name: NormalForceCommand
        input_ports:
        - force_measured
        output_ports:
        - force_command

    State: the integral z [N·s] (one discrete state, updated every ``period`` when k_i > 0).

    Args:
        force: f_des [N], ≥ 0.
        ramp: T_ramp [s], ≥ 0 (0: no ramp).
        kp: k_p [-], ≥ 0.
        ki: k_i [1/s], ≥ 0 (0: no integral, no update event).
        period: the integral's update period [s], > 0.
        normal: n, the surface normal in world (3).
        key: the config key naming bad values in errors.

    Raises:
        ConfigError: a negative force, ramp or gain, or a period ≤ 0.
    """

    def __init__(self, force, ramp, kp, ki, period, normal=(0.0, 0.0, 1.0), *, key="force"):
        super().__init__()
        if not (force >= 0 and ramp >= 0 and kp >= 0 and ki >= 0 and period > 0):
            raise ConfigError(
                f"force command: need force, ramp, kp, ki ≥ 0 and period > 0, got "
                f"{(force, ramp, kp, ki, period)}",
                key=key,
            )
        self._force, self._ramp, self._kp, self._ki = float(force), float(ramp), kp, ki
        self._period = float(period)  # [s]
        self._normal = np.asarray(normal, float)
        self._measured = self.DeclareVectorInputPort("force_measured", 3)
        self._integral = self.DeclareDiscreteState(1)  # ∫ e dt [N·s]
        if ki > 0:
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self._command = self.DeclareVectorOutputPort("force_command", 1, self._calc)
        self.set_name("normal_force_command")

    def get_force_measured_input_port(self):
        """Returns the ``force_measured`` input port (F_meas, world, 3) [N]."""
        return self._measured

    def get_force_command_output_port(self):
        """Returns the ``force_command`` output port (f_cmd, 1) [N]."""
        return self._command

    def reference(self, t: float) -> float:
        """f_ref(t) [N]."""
        if self._ramp <= 0:
            return self._force
        return self._force * min(1.0, t / self._ramp)

    def _error(self, context) -> float:
        return self.reference(context.get_time()) - float(
            self._normal @ self._measured.Eval(context)
        )

    def _update(self, context, state):
        z = context.get_discrete_state(self._integral).GetAtIndex(0)
        z = z + self._period * self._error(context)
        bound = self._force / self._ki
        state.get_mutable_vector(self._integral).SetAtIndex(0, min(max(z, -bound), bound))

    def _calc(self, context, output):
        z = context.get_discrete_state(self._integral).GetAtIndex(0)
        f = self.reference(context.get_time())
        if self._kp or self._ki:
            f = f + self._kp * self._error(context) + self._ki * z
        output.SetFromVector([max(f, 0.0)])
