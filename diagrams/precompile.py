"""Compiles primo's numba kernels ahead of the first run (``make demo``/``make test`` do it).

numba compiles a kernel on its first call and caches the machine code next to its module
(``cache=True``), so only the very first hand, ANYmal, LWR or planar3 run after an install would
sit silent for 10–40 s (and two test workers would each compile the same kernel). This runs
one short, unrecorded simulation of each scenario whose controllers call numba kernels, plus a
two-goal batched roll-out, spread over up to two processes, so the install pays that once and
says so. numba writes each cache file atomically, so two processes compiling a kernel they
share both end with a valid cache.

Usage: ``python -m primo.diagrams.precompile [--workers N]`` (prints one line with the time
it took).
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported (and in workers)

from concurrent.futures import ProcessPoolExecutor  # noqa: E402

from primo.diagrams.registry import get_scenario, load_scenario  # noqa: E402
from primo.diagrams.simulate import SimulateBuilt  # noqa: E402

# The scenarios whose controllers/estimators call numba kernels, one of each family:
# PIDC (hand, ANYmal: primo.systems.controllers.pidc.*, .monitors.estimators, the forest),
# soft priorities (planar3, COMAN: .soft.fast_objectives), DynGHC (lwr_priority_swap:
# .dynghc.fast_torque, .forest_task_kernel, .fused_tick) and the joint PD (lwr_joint_motion).
# "batched" is the batched goal roll-out of learning (.soft.batched_objectives,
# .monitors.batched_stop_rules).
SCENARIOS = (
    "hand_box_circle",
    "anymal_circle",
    "coman_force",
    "lwr_priority_swap",
    "planar3_reaching",
    "lwr_joint_motion",
)
BATCHED = "batched"


def _compile_one(name: str, duration: float) -> str:
    """Runs one short simulation of scenario ``name`` (or the batched roll-out)."""
    if name == BATCHED:
        # lazy: only this worker needs the batched learning roll-out
        from primo.diagrams.soft_priority.batched_goals import simulate_reaching_batch

        scenario = load_scenario("planar3_reaching", [f"duration={duration!r}"])
        goal = {"target": list(scenario.reaching.target), "initial_q": list(scenario.initial_q)}
        simulate_reaching_batch(scenario, [scenario.controller.priorities], [goal, goal])
        return name
    scenario = load_scenario(name, ["logger.rerun=false"])
    SimulateBuilt(get_scenario(name).build(scenario), duration)
    return name


def Precompile(duration: float = 0.02, workers: int = 2) -> float:
    """Simulates each of :data:`SCENARIOS` (and the batched roll-out) for ``duration`` [s].

    Args:
        duration: simulated time per scenario [s].
        workers: processes (1: all in this process).

    Returns:
        The wall time [s].
    """
    start = time.perf_counter()
    names = (*SCENARIOS, BATCHED)
    if workers <= 1:
        for name in names:
            _compile_one(name, duration)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            list(pool.map(_compile_one, names, [duration] * len(names)))
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m primo.diagrams.precompile [--workers N]``."""
    argv = sys.argv[1:] if argv is None else argv
    workers = int(argv[argv.index("--workers") + 1]) if "--workers" in argv else 2
    seconds = Precompile(workers=workers)
    print(f"primo: numba kernels ready ({seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
