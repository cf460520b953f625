"""Imports every model module so that each registers itself (see ``primo.models.registry``)."""

# Each import registers one or more models; keep one line per module.
from primo.models import (
    anymal,  # noqa: F401
    coman,  # noqa: F401
    lwr,  # noqa: F401
    lwr11,  # noqa: F401
    lwr_hand,  # noqa: F401
    planar,  # noqa: F401
)
