"""Benchmarks behind ``primo bench`` (numbers for the README; never timed assertions in tests).

- ``controller``: the median (and p99) tick of the eq. 2.12 controller of the demo: one
  ``FixValue`` of a new state on the controller's ``state`` port followed by the ``torque``
  evaluation (model terms on the controller's own plant + the control law) [µs].
- ``demo``: the closed-loop real-time factor (simulated time / wall time) of the demo
  scenario, without the rerun recording and with it.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform`` where that file is missing)."""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def openblas_kernels() -> dict[str, str]:
    """The OpenBLAS kernel each loaded OpenBLAS runs (``{library file: core name}``).

    numpy and scipy each bundle an OpenBLAS that picks its kernel from the CPU at load time, or
    from ``OPENBLAS_CORETYPE``; the kernel changes timings and the last bits of results, so a
    benchmark names it. Empty where no OpenBLAS is loaded or the maps are unreadable.
    """
    import ctypes

    import numpy  # noqa: F401 - loads numpy's OpenBLAS
    import scipy.linalg  # noqa: F401 - loads scipy's OpenBLAS

    kernels = {}
    try:
        with open("/proc/self/maps") as handle:
            paths = sorted({line.split()[-1] for line in handle if "openblas" in line.lower()})
    except OSError:
        return kernels
    for path in paths:
        library = ctypes.CDLL(path)
        for symbol in (
            "scipy_openblas_get_corename64_",
            "scipy_openblas_get_corename",
            "openblas_get_corename64_",
            "openblas_get_corename",
        ):
            function = getattr(library, symbol, None)
            if function is not None:
                function.restype = ctypes.c_char_p
                kernels[os.path.basename(path)] = function().decode()
                break
    return kernels


def machine_description() -> str:
    """CPU model, core count, OpenBLAS kernel(s), 1-min load and Python version of this machine."""
    kernels = sorted(set(openblas_kernels().values())) or ["none loaded"]
    coretype = os.environ.get("OPENBLAS_CORETYPE")
    forced = f" (OPENBLAS_CORETYPE={coretype})" if coretype else ""
    return (
        f"{cpu_model()}, {os.cpu_count()} cores, OpenBLAS kernel {'/'.join(kernels)}{forced}, "
        f"load {os.getloadavg()[0]:.2f}, Python {platform.python_version()}"
    )


def bench_controller_tick(scenario_name: str = "lwr_joint_motion", repeats: int = 2000) -> dict:
    """Median/p99 controller tick [µs] of the scenario's controller on random states."""
    import models
    from diagrams.registry import load_scenario
    from systems.joint_pd import InverseDynamicsPdController

    scenario = load_scenario(scenario_name)
    plant = models.load(scenario.model).plant
    controller = InverseDynamicsPdController(
        plant, kp=scenario.controller.kp, kd=scenario.controller.kd
    )
    context = controller.CreateDefaultContext()
    nq, nv = plant.num_positions(), plant.num_velocities()
    rng = np.random.default_rng(0)
    for name, size in (
        ("position_desired", nq),
        ("velocity_desired", nv),
        ("acceleration_desired", nv),
    ):
        controller.GetInputPort(name).FixValue(context, rng.normal(size=size))
    states = rng.normal(scale=0.5, size=(repeats, nq + nv))
    return time_controller_ticks(controller, context, states, warmup=500)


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


def bench_demo_realtime(
    scenario_name: str = "lwr_joint_motion", duration: float | None = None, with_rerun: bool = False
) -> dict:
    """Real-time factor of simulating the scenario (``duration`` defaults to the scenario's)."""
    import tempfile

    from diagrams.registry import get_scenario, load_scenario
    from diagrams.simulate import SimulateBuilt

    entry = get_scenario(scenario_name)
    scenario = load_scenario(scenario_name)
    duration = duration or scenario.duration
    with tempfile.TemporaryDirectory() as tmp:
        built = entry.build(scenario, rerun_path=f"{tmp}/bench.rrd" if with_rerun else None)
        _, wall = SimulateBuilt(built, duration)
        if "rerun" in built.loggers:
            built.loggers["rerun"].close()
    return {"sim_time_s": duration, "wall_time_s": wall, "realtime_factor": duration / wall}


def _print_nested(prefix: str, value) -> None:
    """Prints a nested dict of benchmark numbers, one leaf per line."""
    if isinstance(value, dict):
        for key, child in value.items():
            _print_nested(f"{prefix}.{key}" if prefix else str(key), child)
    elif isinstance(value, float):
        print(f"{prefix}: {value:.4g}")
    else:
        print(f"{prefix}: {value}")


def _bench_pidc(repeats: int) -> dict:
    """PIDC projection, hand controller tick, hand and ANYmal real-time factors."""
    from analysis import bench_pidc

    results = bench_pidc.bench_pidc()
    _print_nested("pidc", results)
    return results


def _bench_dynghc(repeats: int) -> dict:
    from analysis import bench_dynghc

    results = bench_dynghc.bench_dynghc(repeats=min(repeats, 3000))
    _print_nested("dynghc", results)
    return results


def _bench_forest(repeats: int) -> dict:
    from analysis import bench_forest

    results = bench_forest.bench_forest(repeats=repeats)
    _print_nested("forest", results)
    return results


def _bench_learn(repeats: int) -> dict:
    from analysis.bench_learn import run_bench_learn

    return run_bench_learn()


BENCHMARKS = ("controller", "demo", "dynghc", "pidc", "forest", "learn")


def run_bench(what: str = "all", repeats: int = 5000) -> dict:
    """Runs the named benchmark(s) (``all`` or one of :data:`BENCHMARKS`) and prints the numbers.

    Raises:
        UnknownNameError: ``what`` is not a benchmark name.
    """
    from systems.errors import UnknownNameError

    if what != "all" and what not in BENCHMARKS:
        raise UnknownNameError("benchmark", what, ("all",) + BENCHMARKS)
    results = {"machine": machine_description()}
    print(f"machine: {results['machine']}")
    if what in ("all", "controller"):
        tick = bench_controller_tick(repeats=repeats)
        results["controller_tick"] = tick
        print(
            f"controller tick (eq. 2.12, lwr): median {tick['median_us']:.1f} µs, "
            f"p99 {tick['p99_us']:.1f} µs over {tick['repeats']} ticks"
        )
    if what in ("all", "demo"):
        plain = bench_demo_realtime()
        recorded = bench_demo_realtime(with_rerun=True)
        results["demo"] = {"no_recording": plain, "with_rerun": recorded}
        print(
            f"closed-loop real-time factor (lwr_joint_motion, {plain['sim_time_s']:g} s): "
            f"{plain['realtime_factor']:.2f}x without recording, "
            f"{recorded['realtime_factor']:.2f}x with the rerun recording"
        )
    extra = {
        "dynghc": _bench_dynghc,
        "pidc": _bench_pidc,
        "forest": _bench_forest,
        "learn": _bench_learn,
    }
    for name, function in extra.items():
        if what in ("all", name):
            try:
                results[name] = function(repeats)
            except ImportError as error:  # a benchmark whose module has not landed yet
                if what == name:
                    raise
                print(f"{name}: skipped ({error})")
    return results
