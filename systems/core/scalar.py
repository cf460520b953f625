"""Scalar-type helpers shared by every templated system (float, AutoDiffXd, Expression)."""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Expression


def is_float_array(array: np.ndarray) -> bool:
    """True when ``array`` holds plain floats (the fast path)."""
    return np.asarray(array).dtype != object


def values_of(array) -> np.ndarray | None:
    """The float values of a float/AutoDiffXd array; ``None`` for symbolic arrays.

    Used for checks (finiteness, rank decisions, thresholds) that must look at the values only.
    """
    array = np.asarray(array)
    if array.dtype != object:
        return array.astype(float, copy=False)
    if array.size == 0:
        return np.zeros(array.shape)
    kinds = {type(value) for value in array.flat}
    if Expression in kinds:
        return None
    # Mixed arrays (floats next to AutoDiffXd entries) are common after numpy arithmetic.
    return np.array(
        [value.value() if isinstance(value, AutoDiffXd) else float(value) for value in array.flat],
        dtype=float,
    ).reshape(array.shape)


def zeros_like_scalar(shape, template: np.ndarray) -> np.ndarray:
    """A zero array of ``shape`` whose dtype matches ``template`` (float or object)."""
    if is_float_array(template):
        return np.zeros(shape)
    result = np.empty(shape, dtype=object)
    result.fill(template.flat[0] * 0.0 if template.size else AutoDiffXd(0.0))
    return result


def scalar_type_of(system) -> type:
    """The scalar type (float, AutoDiffXd or Expression) of a Drake system such as a plant."""
    from pydrake.systems.framework import System_

    for T in (float, AutoDiffXd, Expression):
        if isinstance(system, System_[T]):
            return T
    raise TypeError(f"not a Drake system of a known scalar type: {type(system)}")
