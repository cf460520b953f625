"""Metrics computed from recorded signals (``VectorLogSink`` logs) of a finished run.

The helpers every scenario's metrics function uses: :class:`Metrics` (the numbers, and why a
missing one is missing), :func:`log_arrays` (a logger's times and data) and :func:`rms`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


class Metrics(dict):
    """The metrics of one run, plus why each metric it could not compute is missing.

    A plain ``dict`` of the numbers; :attr:`missing` maps a metric's key to the reason it is
    ``None`` (typically: the run ended before the window the metric needs). The runners write
    it to ``metrics.json`` under ``"missing"``.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.missing: dict[str, str] = {}

    def mark_missing(self, key: str, reason: str) -> None:
        """Sets ``key`` to None and records ``reason``."""
        self[key] = None
        self.missing[key] = reason

    def window(self, key: str, values, reduce: Callable, needs: str) -> None:
        """``self[key] = reduce(values)`` over the last axis, or missing when that axis is empty.

        Args:
            key: the metric's name.
            values: the samples in the metric's window (time along the last axis).
            reduce: e.g. ``np.max``, ``np.mean`` or :func:`rms`; called with ``axis=-1``.
            needs: what the window needs, for the reason ("samples after t = 1 s", ...).
        """
        values = np.asarray(values, dtype=float)
        if values.size == 0 or values.shape[-1] == 0:
            self.mark_missing(key, f"needs {needs}")
            return
        result = reduce(values, axis=-1)
        self[key] = result.tolist() if np.ndim(result) else float(result)


def rms(values, axis=-1):
    """Root mean square along ``axis``."""
    return np.sqrt(np.mean(np.square(values), axis=axis))


def log_arrays(built, name: str, root_context) -> tuple[np.ndarray, np.ndarray]:
    """(times [s], data (n × samples)) of the logger ``name`` of a built diagram."""
    log = built.loggers[name].FindLog(root_context)
    return np.asarray(log.sample_times()), np.asarray(log.data())
