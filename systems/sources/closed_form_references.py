"""Closed-form reference sources: a minimum-jerk segment and a circle.

:class:`MinimumJerkSource` and :class:`CircleSource` are templated on the scalar type so that
Drake's ``ToAutoDiffXd()`` / ``Linearize`` can use them. Like every reference source they have
three output ports of size n: ``position`` (x_des [m], or q_des [rad]), ``velocity`` (its time
derivative) and ``acceleration`` (its second time derivative), so a controller's reference
inputs can be wired to any of them.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.math import cos, sin
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from primo.systems.core.errors import ConfigError
from primo.systems.sources.reference_arguments import _scalar, _vector

__all__ = ["CircleSource", "CircleSource_", "MinimumJerkSource", "MinimumJerkSource_"]


def _value(x) -> float:
    """The double value of a float or an AutoDiffXd."""
    return x.value() if isinstance(x, AutoDiffXd) else float(x)


@TemplateSystem.define("MinimumJerkSource_", T_list=[float, AutoDiffXd])
def MinimumJerkSource_(T):
    """The MinimumJerkSource template over the scalar types float and AutoDiffXd."""

    class Impl(LeafSystem_[T]):
        """A minimum-jerk segment from x0 to x1 over a duration, in n dimensions.

        With s = (t − t0)/T_d clamped to [0, 1] and Δ = x1 − x0 (the closed form of the
        minimum-jerk point-to-point motion, zero velocity and acceleration at both ends):

            x(t) = x0 + Δ (10 s³ − 15 s⁴ + 6 s⁵)
            ẋ(t) = Δ/T_d (30 s² − 60 s³ + 30 s⁴)
            ẍ(t) = Δ/T_d² (60 s − 180 s² + 120 s³)

        Before t0 the outputs hold x0, after t0 + T_d they hold x1 (velocity and acceleration
        zero). Templated on the scalar type (float, AutoDiffXd): ``ToAutoDiffXd()`` works, and the
        time derivative of the position carried by an AutoDiffXd time equals ``velocity``.

        .. pydrake_system::

            name: MinimumJerkSource
            output_ports:
            - position
            - velocity
            - acceleration

        Args:
            x0: the start position (size n) [unit].
            x1: the end position (size n) [unit].
            duration: the segment duration T_d [s], > 0.
            t0: the start time [s].

        Raises:
            ConfigError: x0, x1 of different sizes or non-finite, duration ≤ 0.
        """

        def _construct(self, x0, x1, duration: float, t0: float = 0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self._x0 = _vector(x0, None, "x0")  # [unit]
            self._x1 = _vector(x1, self._x0.size, "x1")  # [unit]
            self._duration = _scalar(duration, "duration", positive=True)  # [s]
            self._t0 = _scalar(t0, "t0")  # [s]
            n = self._x0.size
            ticket = {self.time_ticket()}
            self._position = self.DeclareVectorOutputPort(
                "position", n, self._calc_position, prerequisites_of_calc=ticket
            )
            self._velocity = self.DeclareVectorOutputPort(
                "velocity", n, self._calc_velocity, prerequisites_of_calc=ticket
            )
            self._acceleration = self.DeclareVectorOutputPort(
                "acceleration", n, self._calc_acceleration, prerequisites_of_calc=ticket
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self, other._x0, other._x1, other._duration, other._t0, converter=converter
            )

        def get_position_output_port(self):
            """Returns the ``position`` output port."""
            return self._position

        def get_velocity_output_port(self):
            """Returns the ``velocity`` output port."""
            return self._velocity

        def get_acceleration_output_port(self):
            """Returns the ``acceleration`` output port."""
            return self._acceleration

        def _phase(self, context):
            t = context.get_time()
            s = (t - self._t0) / self._duration
            # Clamping keeps the scalar type (an AutoDiffXd constant has zero derivatives).
            if _value(s) <= 0.0:
                return 0.0 * s, False
            if _value(s) >= 1.0:
                return 0.0 * s + 1.0, False
            return s, True

        def _calc_position(self, context, output):
            s, _ = self._phase(context)
            shape = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
            output.SetFromVector(self._x0 + (self._x1 - self._x0) * shape)

        def _calc_velocity(self, context, output):
            s, moving = self._phase(context)
            rate = s**2 * (30.0 - 60.0 * s + 30.0 * s**2) / self._duration
            if not moving:
                rate = 0.0 * rate
            output.SetFromVector((self._x1 - self._x0) * rate)

        def _calc_acceleration(self, context, output):
            s, moving = self._phase(context)
            rate = s * (60.0 - 180.0 * s + 120.0 * s**2) / self._duration**2
            if not moving:
                rate = 0.0 * rate
            output.SetFromVector((self._x1 - self._x0) * rate)

    return Impl


MinimumJerkSource = MinimumJerkSource_[None]
"""The float MinimumJerkSource (``MinimumJerkSource_[float]``)."""


@TemplateSystem.define("CircleSource_", T_list=[float, AutoDiffXd])
def CircleSource_(T):
    """The CircleSource template over the scalar types float and AutoDiffXd."""

    class Impl(LeafSystem_[T]):
        """A circle in 3-D: position, velocity and acceleration in closed form.

        With θ(t) = 2π f t + φ, the center c, radius r and the orthonormal in-plane axes u, w:

            p(t) = c + r (cos θ u + sin θ w)
            ṗ(t) = r ω (−sin θ u + cos θ w),           ω = 2π f
            p̈(t) = −r ω² (cos θ u + sin θ w)

        so the motion is counter-clockwise about u × w for f > 0. Templated on the scalar type
        (float, AutoDiffXd) for ``ToAutoDiffXd()`` / ``Linearize``.

        .. pydrake_system::

            name: CircleSource
            output_ports:
            - position
            - velocity
            - acceleration

        Args:
            center: the center c (size 3) [m].
            radius: the radius r [m], > 0.
            axis_u: the first in-plane unit axis u (size 3), the direction at θ = 0.
            axis_w: the second in-plane unit axis w (size 3), orthogonal to u.
            frequency: revolutions per second f [Hz] (negative: clockwise, 0: at rest).
            phase: the angle φ at t = 0 [rad].

        Raises:
            ConfigError: vectors not of size 3 or non-finite, radius ≤ 0, axes not orthonormal
                (to 1e-9).
        """

        def _construct(
            self,
            center,
            radius: float,
            axis_u=(1.0, 0.0, 0.0),
            axis_w=(0.0, 1.0, 0.0),
            frequency: float = 1.0,
            phase: float = 0.0,
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter)
            self._center = _vector(center, 3, "center")  # [m]
            self._radius = _scalar(radius, "radius", positive=True)  # [m]
            self._axis_u = _vector(axis_u, 3, "axis_u")
            self._axis_w = _vector(axis_w, 3, "axis_w")
            gram = np.array(
                [
                    [self._axis_u @ self._axis_u, self._axis_u @ self._axis_w],
                    [self._axis_w @ self._axis_u, self._axis_w @ self._axis_w],
                ]
            )
            if not np.allclose(gram, np.eye(2), atol=1e-9, rtol=0.0):
                raise ConfigError(
                    f"axis_u and axis_w must be orthonormal, got u = {self._axis_u}, "
                    f"w = {self._axis_w}",
                    key="axis_u/axis_w",
                    value=(self._axis_u, self._axis_w),
                )
            self._frequency = _scalar(frequency, "frequency")  # [Hz]
            self._phase = _scalar(phase, "phase")  # [rad]
            ticket = {self.time_ticket()}
            self._position = self.DeclareVectorOutputPort(
                "position", 3, self._calc_position, prerequisites_of_calc=ticket
            )
            self._velocity = self.DeclareVectorOutputPort(
                "velocity", 3, self._calc_velocity, prerequisites_of_calc=ticket
            )
            self._acceleration = self.DeclareVectorOutputPort(
                "acceleration", 3, self._calc_acceleration, prerequisites_of_calc=ticket
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(
                self,
                other._center,
                other._radius,
                other._axis_u,
                other._axis_w,
                other._frequency,
                other._phase,
                converter=converter,
            )

        def get_position_output_port(self):
            """Returns the ``position`` output port."""
            return self._position

        def get_velocity_output_port(self):
            """Returns the ``velocity`` output port."""
            return self._velocity

        def get_acceleration_output_port(self):
            """Returns the ``acceleration`` output port."""
            return self._acceleration

        def _angle(self, context):
            omega = 2.0 * np.pi * self._frequency  # [rad/s]
            return omega * context.get_time() + self._phase, omega

        def _calc_position(self, context, output):
            theta, _ = self._angle(context)
            radial = cos(theta) * self._axis_u + sin(theta) * self._axis_w
            output.SetFromVector(self._center + self._radius * radial)

        def _calc_velocity(self, context, output):
            theta, omega = self._angle(context)
            output.SetFromVector(
                self._radius * omega * (-sin(theta) * self._axis_u + cos(theta) * self._axis_w)
            )

        def _calc_acceleration(self, context, output):
            theta, omega = self._angle(context)
            output.SetFromVector(
                -self._radius * omega**2 * (cos(theta) * self._axis_u + sin(theta) * self._axis_w)
            )

    return Impl


CircleSource = CircleSource_[None]
"""The float CircleSource (``CircleSource_[float]``)."""
