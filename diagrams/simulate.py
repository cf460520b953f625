"""Runners behind the CLI: simulate a scenario, linearize it at its equilibrium."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from diagrams.registry import get_scenario, load_scenario
from systems.errors import ConfigError


def _out_dir(out: str | Path | None, name: str) -> Path:
    path = Path(out) if out is not None else Path("out") / name
    path.mkdir(parents=True, exist_ok=True)
    return path


def SimulateBuilt(built, duration: float, *, progress: bool = False, realtime_report: bool = True):
    """Simulates a built diagram from its initial state; returns (simulator, wall time [s])."""
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    built.set_initial_state(context)
    simulator.Initialize()
    start = time.perf_counter()
    if progress:
        from tqdm import tqdm

        chunks = max(1, int(np.ceil(duration / 0.1)))
        bar_format = (
            "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} sim-s [{elapsed}<{remaining}]"
        )
        # disable=None: no bar when stderr is not a terminal (CI logs, pipes).
        with tqdm(
            total=duration, desc="simulate", leave=False, bar_format=bar_format, disable=None
        ) as bar:
            for k in range(1, chunks + 1):
                target = min(duration, k * duration / chunks)
                simulator.AdvanceTo(target)
                bar.n = target
                bar.refresh()
    else:
        simulator.AdvanceTo(duration)
    return simulator, time.perf_counter() - start


def RunSimulation(
    name: str,
    *,
    overrides=(),
    duration: float | None = None,
    out: str | Path | None = None,
    progress: bool = True,
    quiet: bool = False,
) -> dict:
    """Simulates scenario ``name`` and writes ``recording.rrd``, ``metrics.json`` and plots.

    Returns:
        The metrics dict (also written to ``<out>/metrics.json``).
    """
    entry = get_scenario(name)
    scenario = load_scenario(name, overrides)
    if duration is not None:
        if not duration > 0:
            raise ConfigError(f"duration must be positive, got {duration}", key="duration")
        scenario.duration = float(duration)
    out_dir = _out_dir(out, name)
    rerun_path = out_dir / "recording.rrd"
    built = entry.build(scenario, rerun_path=str(rerun_path))
    simulator, wall = SimulateBuilt(built, scenario.duration, progress=progress)
    if "rerun" in built.loggers:
        built.loggers["rerun"].close()
    context = simulator.get_context()
    metrics = entry.metrics(built, scenario, context)
    metrics["wall_time"] = wall  # [s]
    metrics["realtime_factor"] = scenario.duration / wall if wall > 0 else float("inf")
    figures = entry.plots(built, scenario, context, out_dir)
    metrics["files"] = {
        "recording": str(rerun_path) if rerun_path.exists() else None,
        "figures": [str(p) for p in figures],
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if not quiet:
        print(
            f"scenario {name}: simulated {scenario.duration:g} s in {wall:.2f} s "
            f"(real-time factor {metrics['realtime_factor']:.2f})"
        )
        for key, value in metrics.items():
            if key not in ("files",) and not isinstance(value, list):
                print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
        print(
            f"  wrote {out_dir / 'metrics.json'}, {', '.join(metrics['files']['figures'])}"
            + (f", {rerun_path}" if metrics["files"]["recording"] else "")
        )
    return metrics


def RunLinearize(
    name: str,
    *,
    overrides=(),
    out: str | Path | None = None,
    quiet: bool = False,
    equilibrium_tolerance: float = 1e-6,
):
    """Linearizes scenario ``name`` at its equilibrium; writes eigenvalues and a pole plot.

    ``equilibrium_tolerance`` is the largest ‖ẋ‖∞ accepted at the linearization state.
    """
    from analysis.linearization import AnalyzeStability
    from analysis.plots import plot_poles

    entry = get_scenario(name)
    scenario = load_scenario(name, overrides)
    built = entry.build(scenario, linearization=True)
    context = built.diagram.CreateDefaultContext()
    built.set_initial_state(context)
    report = AnalyzeStability(built.diagram, context, equilibrium_tolerance=equilibrium_tolerance)
    out_dir = _out_dir(out, f"{name}_linearize")
    (out_dir / "eigenvalues.json").write_text(
        json.dumps(
            {
                "eigenvalues_real": report.eigenvalues.real.tolist(),
                "eigenvalues_imag": report.eigenvalues.imag.tolist(),
                "discrete": report.discrete,
                "margin": report.margin,
                "stable": report.stable,
                "max_derivative_at_equilibrium": report.max_derivative_at_equilibrium,
                "equilibrium_tolerance": equilibrium_tolerance,
            },
            indent=2,
        )
    )
    plot_poles(
        report.eigenvalues,
        discrete=report.discrete,
        title=f"{name}: closed-loop poles",
        path=out_dir / "poles.png",
    )
    if not quiet:
        residual = report.max_derivative_at_equilibrium
        where = "its equilibrium" if residual <= 1e-6 else "a near-rest state"
        print(f"scenario {name}: linearized at {where} (max |ẋ| = {residual:.2g})")
        print(f"  {report.verdict()}")
        print(f"  wrote {out_dir / 'eigenvalues.json'}, {out_dir / 'poles.png'}")
    return report
