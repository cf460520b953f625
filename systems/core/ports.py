"""Port helpers: connecting and fixing vector ports with primo's own size errors."""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort, PortDataType

from primo.systems.core.errors import NonFiniteInputError, PortSizeError
from primo.systems.core.scalar import values_of


def _is_vector(port) -> bool:
    return port.get_data_type() == PortDataType.kVectorValued


def Connect(builder: DiagramBuilder, source: OutputPort, destination: InputPort) -> None:
    """``builder.Connect`` raising :class:`PortSizeError` (naming both ports) on a size mismatch."""
    if _is_vector(source) and _is_vector(destination) and source.size() != destination.size():
        raise PortSizeError(
            destination.get_system().get_name(),
            f"{destination.get_name()} (from {source.get_system().get_name()}.{source.get_name()})",
            destination.size(),
            source.size(),
        )
    builder.Connect(source, destination)


def FixInput(port: InputPort, context, value) -> None:
    """``port.FixValue`` for a vector port with primo's size and finiteness checks."""
    value = np.asarray(value, dtype=float).reshape(-1)
    if value.size != port.size():
        raise PortSizeError(port.get_system().get_name(), port.get_name(), port.size(), value.size)
    if not np.all(np.isfinite(value)):
        raise NonFiniteInputError(port.get_system().get_name(), port.get_name(), value)
    port.FixValue(context, value)


def EvalFiniteVector(system, port: InputPort, context) -> np.ndarray:
    """Evaluates a vector input port and raises :class:`NonFiniteInputError` on NaN/inf."""
    value = port.Eval(context)
    if value.dtype != object:
        # Fast path: one reduction; the full check only runs when the sum is not finite.
        if not math.isfinite(value.sum()) and not np.all(np.isfinite(value)):
            raise NonFiniteInputError(system.get_name(), port.get_name(), value)
        return value
    checked = values_of(value)
    if checked is not None and not np.all(np.isfinite(checked)):
        raise NonFiniteInputError(system.get_name(), port.get_name(), checked)
    return value
