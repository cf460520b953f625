"""Blending a moving reference in from rest with a quintic smoothstep."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from primo.systems.core.errors import ConfigError

__all__ = ["BlendFromRest", "smoothstep5"]


def smoothstep5(s: float) -> tuple[float, float, float]:
    """σ(s) = 10s³ − 15s⁴ + 6s⁵ on [0, 1] (clamped) and its first two derivatives in s."""
    if s <= 0.0:
        return 0.0, 0.0, 0.0
    if s >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        s**3 * (10.0 - 15.0 * s + 6.0 * s**2),
        30.0 * s**2 * (1.0 - s) ** 2,
        60.0 * s * (1.0 - s) * (1.0 - 2.0 * s),
    )


class BlendFromRest(LeafSystem):
    """Blends a reference c(t) in from a rest point p₀: p = p₀ + σ(t/T)(c − p₀) (and derivatives).

    With the quintic σ (σ̇ = σ̈ = 0 at both ends):

        p = p₀ + σ (c − p₀),   ṗ = σ̇ (c − p₀) + σ ċ,   p̈ = σ̈ (c − p₀) + 2 σ̇ ċ + σ c̈

    (σ̇ = dσ/dt = σ'(s)/T, σ̈ = σ''(s)/T²), so a reference that starts at p₀ with a nonzero
    velocity (a circle) is entered from rest: ṗ(0) = 0.

    .. pydrake_system::

        name: BlendFromRest
        input_ports:
        - position_in
        - velocity_in
        - acceleration_in
        output_ports:
        - position
        - velocity
        - acceleration

    The outputs depend on the time and the inputs only (no state).

    Args:
        p0: the rest point p₀ [m] (3).
        ramp_time: T [s], > 0.
        key: the config key of ``ramp_time``, naming it in errors.

    Raises:
        ConfigError: ramp_time ≤ 0 or a non-finite p₀.
    """

    def __init__(self, p0, ramp_time: float, *, key: str = "ramp_time"):
        super().__init__()
        p0_array = np.asarray(p0, dtype=float).reshape(-1)
        if p0_array.shape != (3,) or not np.all(np.isfinite(p0_array)):
            raise ConfigError(f"p0 must be a finite 3-vector, got {p0!r}", key="p0", value=p0)
        self._p0 = p0_array  # [m]
        if not (np.isfinite(ramp_time) and ramp_time > 0):
            raise ConfigError(f"{key} must be > 0 [s], got {ramp_time}", key=key, value=ramp_time)
        self._T = float(ramp_time)  # [s]
        self._inputs = [
            self.DeclareVectorInputPort(name, 3)
            for name in ("position_in", "velocity_in", "acceleration_in")
        ]
        for name, calc in (
            ("position", self._calc_position),
            ("velocity", self._calc_velocity),
            ("acceleration", self._calc_acceleration),
        ):
            self.DeclareVectorOutputPort(name, 3, calc)
        self.set_name("blend_from_rest")

    def _sigma(self, context):
        s0, s1, s2 = smoothstep5(context.get_time() / self._T)
        return s0, s1 / self._T, s2 / self._T**2

    def _calc_position(self, context, output):
        sigma, _, _ = self._sigma(context)
        c = self._inputs[0].Eval(context)
        output.SetFromVector(self._p0 + sigma * (c - self._p0))

    def _calc_velocity(self, context, output):
        sigma, sigma_dot, _ = self._sigma(context)
        c, c_dot = self._inputs[0].Eval(context), self._inputs[1].Eval(context)
        output.SetFromVector(sigma_dot * (c - self._p0) + sigma * c_dot)

    def _calc_acceleration(self, context, output):
        sigma, sigma_dot, sigma_ddot = self._sigma(context)
        c, c_dot, c_ddot = (port.Eval(context) for port in self._inputs)
        output.SetFromVector(sigma_ddot * (c - self._p0) + 2.0 * sigma_dot * c_dot + sigma * c_ddot)
