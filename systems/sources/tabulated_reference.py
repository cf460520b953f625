"""Reference sources sampled once into Drake's compiled ``TrajectorySource`` systems.

:func:`MakeTabulatedReference` samples any reference source (or a Diagram of them) with the
three outputs ``position``, ``velocity``, ``acceleration`` into C++ sources: exact at the
knots, no Python per simulation step.
"""

from __future__ import annotations

import numpy as np

from primo.systems.core.errors import ConfigError

__all__ = ["MakeTabulatedReference"]


def MakeTabulatedReference(source, times, *, name: str = "tabulated_reference"):
    """A Diagram reproducing ``source``'s reference outputs with Drake's compiled sources.

    ``source`` is a System with the three reference outputs of a reference source (``position``,
    ``velocity``, ``acceleration``, no inputs), e.g. a Diagram of closed-form Python sources. It
    is evaluated once at ``times`` (increasing [s]); the returned Diagram (same three output
    ports) holds position and velocity as the piecewise cubic Hermite polynomial through the
    samples (p and ṗ exact at the knots, C¹ between) and the acceleration as the piecewise
    linear interpolation of the sampled p̈ (exact at the knots), both in C++
    ``TrajectorySource`` systems, so a simulation evaluates no Python per step. With the knots
    at the controller's sample times (multiples of its period) the controller sees the exact
    reference; between knots the interpolation error is O(h⁴ p⁽⁴⁾) in p and O(h p⁽³⁾) in p̈.
    Outside [times[0], times[-1]] Drake holds each output at its end-knot value (also the
    velocity and acceleration, so they no longer match the position): cover the whole run.

    Raises:
        ConfigError: fewer than 2 times, times not increasing or not finite, or a source
            without the three outputs.
    """
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Demultiplexer, TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    times = np.asarray(times, dtype=float).reshape(-1)
    if times.size < 2 or not np.all(np.isfinite(times)) or not np.all(np.diff(times) > 0):
        raise ConfigError(
            f"{name}: times must be ≥ 2 finite increasing values [s], got {times.size} values",
            key="times",
        )
    try:
        ports = [source.GetOutputPort(port) for port in ("position", "velocity", "acceleration")]
    except RuntimeError as error:
        raise ConfigError(
            f"{name}: source {source.get_name()!r} needs outputs position, velocity and "
            f"acceleration ({error})",
            key="source",
        ) from None
    context = source.CreateDefaultContext()
    samples = []
    for t in times:
        context.SetTime(float(t))
        samples.append(np.concatenate([np.asarray(port.Eval(context), float) for port in ports]))
    samples = np.array(samples).T  # (3n × k)
    n = ports[0].size()
    if not np.all(np.isfinite(samples)):
        raise ConfigError(f"{name}: the source's samples are not finite", key="source")
    builder = DiagramBuilder()
    motion = builder.AddSystem(
        TrajectorySource(
            PiecewisePolynomial.CubicHermite(times, samples[:n], samples[n : 2 * n]),
            output_derivative_order=1,
        )
    )
    motion.set_name("position_velocity")
    acceleration = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, samples[2 * n :]))
    )
    acceleration.set_name("acceleration")
    split = builder.AddSystem(Demultiplexer([n, n]))
    builder.Connect(motion.get_output_port(), split.get_input_port())
    builder.ExportOutput(split.get_output_port(0), "position")
    builder.ExportOutput(split.get_output_port(1), "velocity")
    builder.ExportOutput(acceleration.get_output_port(), "acceleration")
    diagram = builder.Build()
    diagram.set_name(name)
    return diagram
