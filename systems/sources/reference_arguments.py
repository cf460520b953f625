"""Checks of the reference sources' constructor arguments (finite vectors and scalars).

Shared by :mod:`primo.systems.sources.ruckig_source`, :mod:`primo.systems.sources.toppra_source`
and :mod:`primo.systems.sources.closed_form_references`: each raises
:class:`primo.systems.core.errors.ConfigError` naming the offending key.
"""

from __future__ import annotations

import numpy as np

from primo.systems.core.errors import ConfigError


def _vector(value, n: int | None, key: str, *, positive: bool = False) -> np.ndarray:
    """Returns ``value`` as a finite float vector of size n (a scalar is broadcast), or raises."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0 and n is not None:
        array = np.full(n, float(array))
    if array.ndim != 1 or (n is not None and array.size != n):
        raise ConfigError(
            f"{key} must be a vector of size {n}, got shape {array.shape}", key=key, value=value
        )
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{key} must be finite, got {array}", key=key, value=value)
    if positive and not np.all(array > 0.0):
        raise ConfigError(f"{key} must be > 0 componentwise, got {array}", key=key, value=value)
    return array


def _scalar(value, key: str, *, positive: bool = False) -> float:
    """Returns ``value`` as a finite float (> 0 if asked), or raises ConfigError."""
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{key} must be a number, got {value!r}", key=key, value=value) from error
    if not np.isfinite(number) or (positive and number <= 0.0):
        raise ConfigError(
            f"{key} must be finite{' and > 0' if positive else ''}, got {number}",
            key=key,
            value=value,
        )
    return number
