"""Compiles primo's numba kernels ahead of the first run (``make demo``/``make test`` do it).

numba compiles a kernel on its first call and caches the machine code next to its module
(``cache=True``), so only the very first hand, ANYmal or planar3 run after an install would
sit silent for 30–40 s. This runs one short, unrecorded simulation of each scenario whose
controllers call numba kernels, so the install pays that once and says so.

Usage: ``python -m primo.diagrams.precompile`` (prints one line with the time it took).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy is imported

from primo.diagrams.registry import get_scenario, load_scenario  # noqa: E402
from primo.diagrams.simulate import SimulateBuilt  # noqa: E402

# The scenarios whose controllers/estimators call numba kernels
# (primo.systems.controllers.pidc.contact, .estimators,
# .kinematic_forest, .objectives): one of each family reaches all of them.
SCENARIOS = ("hand_box_circle", "anymal_circle", "planar3_reaching", "coman_force")


def Precompile(duration: float = 0.02) -> float:
    """Simulates each of :data:`SCENARIOS` for ``duration`` [s]; returns the wall time [s]."""
    start = time.perf_counter()
    for name in SCENARIOS:
        scenario = load_scenario(name, ["logger.rerun=false"])
        built = get_scenario(name).build(scenario)
        SimulateBuilt(built, duration)
    return time.perf_counter() - start


def main() -> int:
    """Entry point of ``python -m primo.diagrams.precompile``."""
    seconds = Precompile()
    print(f"primo: numba kernels ready ({seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
