"""Benchmark of the ANYmal closed loop: real-time factor of the PIDC scenario (target ≥ 3×).

``bench_anymal_realtime`` simulates the ``anymal_circle`` scenario as its YAML configures it
(SAP plant step ``time_step`` = 2.5 ms, PIDC of eq. 5.7 evaluated once per plant step, i.e.
400 Hz) for a few seconds and reports simulated time / wall time with those settings, and
separately the median controller tick (one ``torque`` evaluation at a new state). The former
configuration (1 ms plant, 400 Hz behind a zero-order hold) is
``overrides=["time_step=0.001", "controller.period=0.0025"]``. A benchmark, never a timed
assertion in a test.

OpenBLAS must run single-threaded: on the 2-core VM a multi-threaded OpenBLAS makes the small
triangular solves of the PIDC kernels take milliseconds (thread wake-ups). The variable only
acts before numpy is first imported, so this module sets it on import and the result records
the value the process runs with.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.simulate import SimulateBuilt

TARGET_REALTIME_FACTOR = 3.0  # issue 5: `primo bench pidc` target on the ANYmal scenario


def bench_controller_tick_anymal(built, repeats: int = 300, seed: int = 0) -> dict:
    """Median/p90 [µs] of one PIDC ``torque`` evaluation on perturbed standing states."""
    diagram_context = built.diagram.CreateDefaultContext()
    built.set_initial_state(diagram_context)
    plant, controller = built.plant, built.controller
    plant_context = plant.GetMyMutableContextFromRoot(diagram_context)
    controller_context = controller.GetMyContextFromRoot(diagram_context)
    x0 = plant.GetPositionsAndVelocities(plant_context).copy()
    nq = plant.num_positions()
    rng = np.random.default_rng(seed)
    port = controller.get_torque_output_port()
    states = np.repeat(x0[None, :], repeats, axis=0)
    states[:, nq + 6 :] += 0.05 * rng.normal(size=(repeats, plant.num_velocities() - 6))
    for k in range(min(50, repeats)):  # warm-up
        plant.SetPositionsAndVelocities(plant_context, states[k])
        port.Eval(controller_context)
    times = np.empty(repeats)
    for k in range(repeats):
        plant.SetPositionsAndVelocities(plant_context, states[k])
        start = time.perf_counter()
        port.Eval(controller_context)
        times[k] = time.perf_counter() - start
    return {
        "median_us": float(np.median(times) * 1e6),
        "p90_us": float(np.percentile(times, 90) * 1e6),
        "repeats": repeats,
        # one fused compiled call ("fused") or the staged pipeline (chosen at construction)
        "tick_path": controller.fused_tick_reason().split(":")[0],
    }


def bench_anymal_realtime(
    scenario_name: str = "anymal_circle",
    duration: float = 6.0,
    *,
    with_rerun: bool = False,
    overrides=(),
) -> dict:
    """Closed-loop real-time factor of an ANYmal scenario (simulated s per wall-clock s).

    Args:
        scenario_name: ``anymal_circle`` (default) or ``anymal_ramp``.
        duration: simulated time [s] (the push of ``anymal_circle`` at 18 s is not reached by
            the default 6 s; the circle is tracked after a 2 s blend-in).
        with_rerun: also write the rerun recording (to a temporary folder).
        overrides: ``key=value`` scenario overrides (e.g. ``controller.period=0.001``).

    Returns:
        ``sim_time_s``, ``wall_time_s``, ``realtime_factor``, ``target`` (3×), ``meets_target``,
        the scenario's settings (``control_period_s``, ``plant_time_step_s``,
        ``signal_period_s``, ``overrides``), ``controller_tick`` (median/p90 µs) and
        ``openblas_threads`` (the process's OPENBLAS_NUM_THREADS).
    """
    import tempfile

    entry = get_scenario(scenario_name)
    scenario = load_scenario(scenario_name, list(overrides))
    with tempfile.TemporaryDirectory() as tmp:
        built = entry.build(scenario, rerun_path=f"{tmp}/bench.rrd" if with_rerun else None)
        SimulateBuilt(built, min(0.2, duration))  # warm-up (imports, allocations, caches)
        _, wall = SimulateBuilt(built, duration)
        if "rerun" in built.loggers:
            built.loggers["rerun"].close()
    tick = bench_controller_tick_anymal(entry.build(scenario))
    factor = duration / wall
    return {
        "scenario": scenario_name,
        "sim_time_s": duration,
        "wall_time_s": wall,
        "realtime_factor": factor,
        "target": TARGET_REALTIME_FACTOR,
        "meets_target": bool(factor >= TARGET_REALTIME_FACTOR),
        # The controller runs every plant step when controller.period is 0 (the YAML default).
        "control_period_s": scenario.controller.period or scenario.time_step,
        "plant_time_step_s": scenario.time_step,
        "signal_period_s": scenario.logger.signal_period,
        "overrides": list(overrides),
        "with_rerun": with_rerun,
        "controller_tick": tick,
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_anymal_realtime(), indent=1))
