"""Runners behind the CLI: simulate a scenario (linearizing one: primo.analysis.linearization)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.validation import CheckInitialPositions, ValidateScenario
from primo.diagrams.wall_time import AttachWallTimeLimit, CheckWallTimeLimit
from primo.systems.core.errors import ConfigError, SimulationError


def OutDir(out: str | Path | None, name: str) -> Path:
    """The output folder ``--out`` (default ``out/<name>``), created; a file there is an error."""
    path = Path(out) if out is not None else Path("out") / name
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {str(path)!r} is an existing file, not a folder", key="out")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out {str(path)!r}: cannot create the folder ({error})", key="out")
    return path


def BuildScenario(entry, name: str, scenario, **options):
    """``entry.build(scenario, **options)``; Drake's refusal of a value becomes a ConfigError.

    Drake's builders check physical parameters themselves (a negative dissipation, say) and
    throw a RuntimeError; that is bad input, reported in one line (the CLI adds the settings
    in effect), not an internal error.
    """
    try:
        return entry.build(scenario, **options)
    except RuntimeError as error:
        reason = " ".join(str(error).split())
        raise ConfigError(f"scenario {name!r} could not be built: {reason}") from None


def ConfigFile(config) -> Path | None:
    """The ``--config`` file as a Path (None: the scenario's shipped YAML)."""
    if config is None:
        return None
    path = Path(config)
    if not path.is_file():
        raise ConfigError(f"--config {str(path)!r}: no such file", key="config", value=str(path))
    return path


def json_safe(value, reasons: dict | None = None, path: str = ""):
    """``value`` with every non-finite float replaced by None (strict JSON has no NaN/inf).

    ``reasons`` (when given) collects ``{dotted path: "not finite (nan)"}`` (or inf, -inf) for
    each replacement, so a reader learns why a number is missing.
    """
    if isinstance(value, dict):
        return {
            k: json_safe(v, reasons, f"{path}.{k}" if path else str(k)) for k, v in value.items()
        }
    if isinstance(value, (list, tuple)):
        return [json_safe(v, reasons, f"{path}[{k}]") for k, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist(), reasons, path)
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        if reasons is not None:
            reasons[path] = f"not finite ({float(value)})"
        return None
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_json(path: Path, data: dict) -> None:
    """Writes ``data`` as strict JSON (non-finite numbers → null, listed under ``missing``)."""
    reasons: dict = {}
    safe = json_safe(data, reasons)
    if reasons:
        safe.setdefault("missing", {})
        safe["missing"].update({k: v for k, v in reasons.items() if k not in safe["missing"]})
    Path(path).write_text(json.dumps(safe, indent=2, allow_nan=False))


def SimulateBuilt(built, duration: float, *, progress: bool = False, realtime_report: bool = True):
    """Simulates a built diagram from its initial state; returns (simulator, wall time [s])."""
    simulator = Simulator(built.diagram)
    built.configure_integrator(simulator)
    built.set_initial_state(simulator.get_mutable_context())
    AttachWallTimeLimit(simulator, built.diagram)
    try:
        return _advance(simulator, duration, progress)
    except RuntimeError as error:  # Drake's integrator / solver failures
        time_reached = simulator.get_context().get_time()
        CheckWallTimeLimit(time_reached)  # the monitor of a batch case's timeout stopped it
        raise SimulationError(time_reached, str(error).splitlines()[0]) from None


def _advance(simulator, duration: float, progress: bool):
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


def SimulateScenarioMetrics(
    name: str,
    *,
    overrides=(),
    duration: float | None = None,
    rerun_path: str | Path | None = None,
    progress: bool = False,
    allow_unstable: bool = False,
    config: str | Path | None = None,
):
    """Loads, builds and simulates scenario ``name``; its metrics without plots or files.

    The core of :func:`RunSimulation` (which adds the figures and ``metrics.json``) and of the
    batch runs (:mod:`primo.analysis.batch.run`). ``rerun_path``: record there (None: no recording,
    whatever the scenario's ``logger.rerun``).

    Returns:
        (entry, built, scenario, context, metrics): metrics is a plain dict with
        ``wall_time`` [s] (simulating), ``build_time`` [s], ``realtime_factor`` and, for metrics the
        run could not compute,
        ``missing`` {key: why}.

    Raises:
        ConfigError, SimulationError: as :func:`RunSimulation`.
    """
    entry = get_scenario(name)
    if rerun_path is None:
        overrides = list(overrides) + ["logger.rerun=false"]
    scenario = load_scenario(name, overrides, ConfigFile(config), allow_unstable=allow_unstable)
    if duration is not None:
        scenario.duration = duration
        ValidateScenario(scenario, allow_unstable=allow_unstable)
    start = time.perf_counter()
    built = BuildScenario(entry, name, scenario, rerun_path=str(rerun_path) if rerun_path else None)
    CheckInitialPositions(built, allow_unstable=allow_unstable)
    build_time = time.perf_counter() - start  # [s] building the diagram (the batch overhead)
    simulator, wall = SimulateBuilt(built, scenario.duration, progress=progress)
    if "rerun" in built.loggers:
        built.loggers["rerun"].close()
    context = simulator.get_context()
    metrics = entry.metrics(built, scenario, context)
    ended = f" (the run ended at t = {context.get_time():g} s)"
    missing = {key: why + ended for key, why in getattr(metrics, "missing", {}).items()}
    metrics = dict(metrics)
    if missing:
        metrics["missing"] = missing
    metrics["wall_time"] = wall  # [s] simulating
    metrics["build_time"] = build_time  # [s]
    metrics["realtime_factor"] = context.get_time() / wall if wall > 0 else None
    return entry, built, scenario, context, metrics


def RunSimulation(
    name: str,
    *,
    overrides=(),
    duration: float | None = None,
    out: str | Path | None = None,
    progress: bool = True,
    quiet: bool = False,
    allow_unstable: bool = False,
    config: str | Path | None = None,
) -> dict:
    """Simulates scenario ``name`` and writes ``recording.rrd``, ``metrics.json`` and plots.

    Args:
        name: a registered scenario name.
        overrides: ``key=value`` overrides of the scenario's fields.
        duration: the simulated time [s] (default: the scenario's).
        out: the output folder (default ``out/<name>``).
        progress: show a progress bar on a terminal.
        quiet: print nothing.
        allow_unstable: accept negative gains and initial positions outside the joint limits.
        config: a user's scenario YAML to load instead of the shipped one (same schema).

    Returns:
        The metrics dict (also written to ``<out>/metrics.json``, strict JSON).

    Raises:
        ConfigError: an invalid scenario value (named by its key), before anything is built.
        SimulationError: the integrator or the plant failed during the run.
    """
    out_dir = OutDir(out, name)
    rerun_path = out_dir / "recording.rrd"
    entry, built, scenario, context, metrics = SimulateScenarioMetrics(
        name,
        overrides=overrides,
        duration=duration,
        rerun_path=rerun_path,
        progress=progress,
        allow_unstable=allow_unstable,
        config=config,
    )
    missing = metrics.get("missing", {})
    simulated = context.get_time()  # [s] a stop rule may end the run early
    figures = entry.plots(built, scenario, context, out_dir)
    metrics["files"] = {
        "recording": str(rerun_path) if rerun_path.exists() else None,
        "figures": [str(p) for p in figures],
    }
    write_json(out_dir / "metrics.json", metrics)
    if not quiet:
        print(
            f"scenario {name}: simulated {simulated:g} s in {metrics['wall_time']:.2f} s "
            f"(real-time factor {metrics['realtime_factor'] or float('inf'):.2f})"
            + (
                f"; stopped early, of {scenario.duration:g} s"
                if simulated < scenario.duration
                else ""
            )
        )
        for key, value in metrics.items():
            if key in missing:
                print(f"  {key}: missing, {missing[key]}")
            elif key not in ("files", "missing") and not isinstance(value, (list, dict)):
                print(f"  {key}: {value:.6g}" if isinstance(value, float) else f"  {key}: {value}")
        print(
            f"  wrote {out_dir / 'metrics.json'}, {', '.join(metrics['files']['figures'])}"
            + (f", {rerun_path}" if metrics["files"]["recording"] else "")
        )
    return metrics
