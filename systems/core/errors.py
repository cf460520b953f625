"""The error classes of primo: one base class, data-carrying subclasses.

Every error primo raises on purpose derives from :class:`PrimoError`, so a caller can catch
all of them at once. Each subclass keeps the offending data as attributes so a program can
react without parsing the message.

- :class:`UnknownNameError` (also a ``ValueError``): an unknown model, scenario, frame, task or
  objective name; lists the valid names.
- :class:`ConfigError` (also a ``ValueError``): a scenario/config value that is out of range or
  inconsistent (a YAML typo is reported by ``yaml_load_typed`` and re-raised as this error).
- :class:`PortSizeError` (also a ``ValueError``): a vector on a system's input port has the
  wrong size.
- :class:`NonFiniteInputError` (also a ``ValueError``): a NaN/inf on an input port (state,
  reference).
- :class:`NonFiniteOutputError` (also an ``ArithmeticError``): a system computed a non-finite
  output (e.g. torque) from finite inputs; raised instead of passing NaN torques on.
- :class:`ModelError`: a model could not be built or is physically invalid.
- :class:`TrajectoryGenerationError`: ruckig or toppra failed (names the system and result).
- :class:`SimulationError`: a simulation stopped (integrator failure, a loop too stiff for the
  integrator); names the simulated time reached.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


class PrimoError(Exception):
    """Base class of every error primo raises on purpose."""


class UnknownNameError(PrimoError, ValueError):
    """A name (model, scenario, frame, objective, ...) that is not one of the valid ones."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(self.valid)}")


class ConfigError(PrimoError, ValueError):
    """A configuration value is invalid (names the key and the value)."""

    def __init__(self, message: str, *, key: str | None = None, value=None):
        self.key = key
        self.value = value
        super().__init__(message)


def _short(values, limit: int = 12) -> str:
    array = np.asarray(values, dtype=object).ravel()
    text = ", ".join(str(v) for v in array[:limit])
    return f"[{text}{', ...' if array.size > limit else ''}]"


class PortSizeError(PrimoError, ValueError):
    """An input port received a vector of the wrong size."""

    def __init__(self, system: str, port: str, expected: int, got: int):
        self.system, self.port, self.expected, self.got = system, port, expected, got
        super().__init__(
            f"system {system!r}, port {port!r}: expected a vector of size {expected}, got {got}"
        )


class NonFiniteInputError(PrimoError, ValueError):
    """An input port carries NaN or inf."""

    def __init__(self, system: str, port: str, values):
        self.system, self.port = system, port
        self.values = np.array(values, dtype=float, copy=True)
        bad = np.flatnonzero(~np.isfinite(self.values))
        super().__init__(
            f"system {system!r}, port {port!r}: non-finite entries at indices {bad.tolist()}; "
            f"values = {_short(self.values)}"
        )


class NonFiniteOutputError(PrimoError, ArithmeticError):
    """A system computed a non-finite output from finite inputs."""

    def __init__(self, system: str, port: str, values, detail: str = ""):
        self.system, self.port = system, port
        self.values = np.array(values, dtype=float, copy=True)
        super().__init__(
            f"system {system!r}, output port {port!r} is non-finite: {_short(self.values)}"
            + (f" ({detail})" if detail else "")
        )


class ModelError(PrimoError):
    """A robot model could not be built, or is physically invalid."""


class TrajectoryGenerationError(PrimoError):
    """A trajectory library (ruckig, toppra) failed to compute a trajectory.

    Attributes:
        system: the name of the source system.
        library: ``"ruckig"`` or ``"toppra"``.
        result: the library's result code or reason (e.g. ``"Result.ErrorInvalidInput"``).
    """

    def __init__(self, system: str, library: str, result: str, detail: str = ""):
        self.system, self.library, self.result = system, library, result
        super().__init__(
            f"system {system!r}: {library} failed with {result}" + (f": {detail}" if detail else "")
        )


class SimulationError(PrimoError):
    """A simulation stopped before its end time; names the simulated time reached.

    Raised when the integrator failed (a step below its minimum: a loop too stiff for it) or the
    plant raised.

    Attributes:
        time: the simulated time reached [s].
        reason: the first line of the underlying error.
    """

    def __init__(self, time: float, reason: str):
        self.time, self.reason = time, reason
        super().__init__(f"the simulation stopped at t = {time:.6g} s: {reason}")


class WallTimeExceeded(PrimoError):
    """A run went over its wall-time limit (a batch case's ``timeout``).

    Attributes:
        limit: the limit [s].
        time: the simulated time reached when it was noticed [s] (None: outside a simulation).
    """

    def __init__(self, limit: float, time: float | None = None):
        self.limit, self.time = limit, time
        where = "" if time is None else f" (stopped at t = {time:.6g} s)"
        super().__init__(f"over the case's {limit:g} s wall-time limit{where}")
