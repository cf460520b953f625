"""``primo bench batch``: the wall time of the ``regression`` suite on 1 and 2 workers.

Each repeat runs ``primo batch run regression`` as a user does (a fresh process: its start-up,
the suite's imports and the workers' start included) with ``--workers 1`` and ``--workers 2``,
alternately so that the machine's drift hits both alike; the medians give the speed-up. From
the journals it also reports the per-case overhead: building the diagrams (``build_time``)
and computing the metrics (the rest of a case's wall time) against simulating, and the
speed-up of the cases' own work (their summed wall time over the batch's), which leaves out
the fixed start-up that no number of workers shortens.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from primo.analysis.batch.run import read_rows

QUICK_SUITE = """name: bench_quick
cases:
- {id: planar4_ghc, scenario: planar4_ghc, duration: 0.2}
- {id: lwr_joint_motion, scenario: lwr_joint_motion, duration: 0.2}
- {id: coman_force, scenario: coman_force, duration: 0.2}
"""


def _run(suite: str, workers: int, out: Path) -> float:
    """Wall time [s] of one ``primo batch run`` in a fresh process."""
    command = [sys.executable, "-m", "primo.diagrams", "batch", "run", suite, "--workers",
               str(workers), "--out", str(out), "--no-progress"]  # fmt: skip
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def run_bench_batch(repeats: int = 3, *, quick: bool = False) -> dict:
    """Medians over ``repeats`` of 1- and 2-worker runs, the speed-up and the overhead.

    Returns:
        ``{"suite", "repeats", "workers_1": {"wall_time_s", "runs_s"}, "workers_2": {...},
        "speedup", "case_work_speedup", "startup_s", "per_case": {"build_s", "simulate_s",
        "metrics_s", "overhead_fraction"}}`` (per-case sums of the last 1-worker run).
    """
    with tempfile.TemporaryDirectory(prefix="primo-bench-batch-") as folder:
        folder = Path(folder)
        suite = "regression"
        if quick:
            suite = str(folder / "quick.yaml")
            Path(suite).write_text(QUICK_SUITE)
        times: dict[int, list[float]] = {1: [], 2: []}
        rows: dict[int, list[dict]] = {}
        for k in range(repeats):
            for workers in (1, 2):
                out = folder / f"w{workers}_{k}"
                times[workers].append(_run(suite, workers, out))
                rows[workers] = read_rows(out)
    wall = {w: statistics.median(t) for w, t in times.items()}
    work = {w: sum(r["wall_time"] for r in rows[w]) for w in rows}
    build = sum(r.get("build_time") or 0.0 for r in rows[1])
    simulate = sum(r.get("simulate_time") or 0.0 for r in rows[1])
    metrics = work[1] - build - simulate
    return {
        "suite": "regression" if not quick else "bench_quick (--quick)",
        "repeats": repeats,
        "workers_1": {"wall_time_s": wall[1], "runs_s": times[1]},
        "workers_2": {"wall_time_s": wall[2], "runs_s": times[2]},
        "speedup": wall[1] / wall[2],
        # The cases' own work (their 1-worker wall times) over the 2-worker batch net of the
        # fixed start-up (the 1-worker batch's time outside its cases).
        "case_work_speedup": work[1] / (wall[2] - (wall[1] - work[1])),
        "startup_s": wall[1] - work[1],
        "per_case": {
            "build_s": build,
            "simulate_s": simulate,
            "metrics_s": metrics,
            "overhead_fraction": (build + metrics) / work[1],
        },
    }
