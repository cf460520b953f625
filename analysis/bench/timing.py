"""Timing of one controller tick, shared by the benchmarks (``primo bench``)."""

from __future__ import annotations

import time

import numpy as np


def time_controller_ticks(controller, context, states: np.ndarray, *, warmup: int = 300) -> dict:
    """Median/p99 [µs] of one controller tick: FixValue of a new ``state`` + ``torque`` Eval.

    Each row of ``states`` is one tick; the first ``warmup`` rows are run untimed first.
    """
    state_port, torque_port = controller.get_state_input_port(), controller.get_torque_output_port()
    repeats = len(states)
    for k in range(min(warmup, repeats)):  # warm-up (caches, allocator, branch predictors)
        state_port.FixValue(context, states[k])
        torque_port.Eval(context)
    times = np.empty(repeats)
    for k in range(repeats):
        start = time.perf_counter()
        state_port.FixValue(context, states[k])
        torque_port.Eval(context)
        times[k] = time.perf_counter() - start
    times *= 1e6
    return {
        "median_us": float(np.median(times)),
        "p99_us": float(np.percentile(times, 99)),
        "repeats": repeats,
    }
