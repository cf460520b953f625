"""A reference that switches from one source to another at a fixed time."""

from __future__ import annotations

from pydrake.systems.framework import LeafSystem

__all__ = ["SwitchedReference"]

_SIGNALS = ("position", "velocity", "acceleration")


class SwitchedReference(LeafSystem):
    """Position/velocity/acceleration of source ``a`` before ``t_switch``, of ``b`` after.

    .. pydrake_system::

        name: SwitchedReference
        input_ports:
        - a_position
        - a_velocity
        - a_acceleration
        - b_position
        - b_velocity
        - b_acceleration
        output_ports:
        - position
        - velocity
        - acceleration

    The outputs depend on the time and the inputs only (no state).

    Args:
        n: the size of each signal.
        t_switch: the switching time [s]; ``b`` from it on.
    """

    def __init__(self, n: int, t_switch: float):
        super().__init__()
        self._t_switch = float(t_switch)  # [s]
        self._inputs = {}
        for source in ("a", "b"):
            for name in _SIGNALS:
                key = f"{source}_{name}"
                self._inputs[key] = self.DeclareVectorInputPort(key, n)
        for name in _SIGNALS:
            self.DeclareVectorOutputPort(name, n, self._calc(name))
        self.set_name("reference_switch")

    def _calc(self, name):
        def calc(context, output):
            source = "a" if context.get_time() < self._t_switch else "b"
            output.SetFromVector(self._inputs[f"{source}_{name}"].Eval(context))

        return calc
