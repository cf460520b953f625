"""Timing of controller ticks, shared by the benchmarks (``primo bench``).

:func:`time_controller_ticks` times one controller alone; :func:`time_interleaved` several tick
functions in interleaved blocks (``primo bench peers``: primo against TSID), with
:func:`primo_tick` (a primo controller's tick: a new state in, the torque out) and
:func:`compare` / :func:`compare_in_place` (medians and ratios).
"""

from __future__ import annotations

import time
from collections.abc import Callable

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


def compare_in_place(in_place_ns: np.ndarray, tsid_ns: np.ndarray) -> dict:
    """``primo_in_place_median_us`` and ``ratio_in_place`` (the in-place state write's tick)."""
    median = float(np.median(in_place_ns)) / 1e3
    return {
        "primo_in_place_median_us": median,
        "ratio_in_place": median / (float(np.median(tsid_ns)) / 1e3),
    }


def time_interleaved(
    ticks: dict[str, Callable[[int], object]], count: int, *, blocks: int = 10, warmup: int = 200
) -> dict[str, np.ndarray]:
    """Per-tick wall times [ns] of each named tick function on the states 0..count−1.

    ``ticks[name](k)`` runs one tick on state k. Every function first runs ``warmup`` untimed
    ticks; then the states are split into ``blocks`` consecutive blocks and each block is run
    by every function in turn, the order reversed from one block to the next (so slow periods
    of the shared machine fall on all of them), each tick timed on its own.
    """
    names = list(ticks)
    for name in names:
        for k in range(min(warmup, count)):
            ticks[name](k)
    times = {name: np.empty(count, dtype=np.int64) for name in names}
    bounds = np.linspace(0, count, max(1, min(blocks, count)) + 1).astype(int)
    for b in range(len(bounds) - 1):
        for name in names if b % 2 == 0 else names[::-1]:
            tick, out = ticks[name], times[name]
            for k in range(bounds[b], bounds[b + 1]):
                start = time.perf_counter_ns()
                tick(k)
                out[k] = time.perf_counter_ns() - start
    return times


def compare(primo_ns: np.ndarray, tsid_ns: np.ndarray) -> dict:
    """Medians/p90 [µs] of both and ``ratio`` = primo median / TSID median."""
    primo_median, tsid_median = float(np.median(primo_ns)) / 1e3, float(np.median(tsid_ns)) / 1e3
    return {
        "primo_median_us": primo_median,
        "tsid_median_us": tsid_median,
        "ratio": primo_median / tsid_median,
        "primo_p90_us": float(np.percentile(primo_ns, 90)) / 1e3,
        "tsid_p90_us": float(np.percentile(tsid_ns, 90)) / 1e3,
    }


def primo_tick(
    controller, context, *, in_place: bool = False
) -> Callable[[np.ndarray], np.ndarray]:
    """One primo tick: a new state on ``state`` + Eval of ``torque``.

    ``in_place=False``: ``FixValue`` of the state (a new fixed value per tick). ``in_place=True``:
    the state port is fixed once on a clone of ``context``, and each tick writes the new state
    into that fixed value (``FixedInputPortValue.GetMutableData``, which invalidates everything
    that depends on the port, as a new ``FixValue`` does) — what a loop that keeps its context
    does. The clone keeps the fixed value alive; it must not be fixed again (the held value
    would dangle).
    """
    state_port, torque_port = controller.get_state_input_port(), controller.get_torque_output_port()
    if not in_place:

        def tick(x: np.ndarray) -> np.ndarray:
            state_port.FixValue(context, x)
            return torque_port.Eval(context)

        return tick
    own = context.Clone()
    fixed = state_port.FixValue(own, np.zeros(state_port.size()))

    def tick_in_place(x: np.ndarray) -> np.ndarray:
        fixed.GetMutableData().get_mutable_value().SetFromVector(x)
        return torque_port.Eval(own)

    tick_in_place.context = own  # keeps the clone (and its fixed value) alive with the tick
    return tick_in_place
