"""Benchmarks behind ``primo bench`` (numbers for the README; never timed assertions in tests).

- ``controller``: the median (and p99) tick of the eq. 2.12 controller of the demo: one
  ``FixValue`` of a new state on the controller's ``state`` port followed by the ``torque``
  evaluation (model terms on the controller's own plant + the control law) [µs].
- ``demo``: the closed-loop real-time factor (simulated time / wall time) of the demo
  scenario, without the rerun recording and with it, and where the wall time of one 1 ms step
  goes (plant, controller, ruckig source, loggers:
  :func:`primo.analysis.bench.demo_breakdown.demo_step_breakdown`).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys

import numpy as np

from primo.analysis.bench.timing import time_controller_ticks
from primo.analysis.machine import machine_description


def bench_controller_tick(scenario_name: str = "lwr_joint_motion", repeats: int = 2000) -> dict:
    """Median/p99 controller tick [µs] of the scenario's controller on random states."""
    from primo import models
    from primo.diagrams.registry import load_scenario
    from primo.systems.controllers.joint_pd import InverseDynamicsPdController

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


def bench_demo_realtime(
    scenario_name: str = "lwr_joint_motion",
    duration: float | None = None,
    with_rerun: bool = False,
    runs: int = 3,
) -> dict:
    """Real-time factor of simulating the scenario (``duration`` defaults to the scenario's).

    ``runs`` fresh builds are simulated one after the other; the median wall time is reported
    (a slow period of a shared machine falls on one run, not on the number), with the
    factors of every run in ``each_run_realtime_factor``.
    """
    import tempfile

    from primo.diagrams.registry import get_scenario, load_scenario
    from primo.diagrams.simulate import SimulateBuilt

    entry = get_scenario(scenario_name)
    scenario = load_scenario(scenario_name)
    duration = duration or scenario.duration
    walls = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            built = entry.build(scenario, rerun_path=f"{tmp}/bench.rrd" if with_rerun else None)
            _, wall = SimulateBuilt(built, duration)
            if "rerun" in built.loggers:
                built.loggers["rerun"].close()
        walls.append(wall)
    wall = float(np.median(walls))
    return {
        "sim_time_s": duration,
        "wall_time_s": wall,
        "realtime_factor": duration / wall,
        "each_run_realtime_factor": [duration / w for w in walls],
    }


#: Simulated time of a ``--quick`` closed-loop benchmark [s] (a smoke run, not a measurement).
QUICK_DURATION = 0.2


def _bench_pidc(repeats: int, quick: bool = False) -> dict:
    """PIDC projection, hand controller tick, hand and ANYmal real-time factors."""
    from primo.analysis.bench import pidc as bench_pidc

    if quick:
        return bench_pidc.bench_pidc(repeats=repeats, duration=QUICK_DURATION)
    return bench_pidc.bench_pidc()


def _bench_dynghc(repeats: int, quick: bool = False) -> dict:
    from primo.analysis.bench import dynghc as bench_dynghc

    if quick:
        return bench_dynghc.bench_dynghc(repeats=repeats, literal_repeats=repeats, runs=1)
    return bench_dynghc.bench_dynghc(repeats=min(repeats, 3000))


def _bench_forest(repeats: int) -> dict:
    from primo.analysis.bench import forest as bench_forest

    return bench_forest.bench_forest(repeats=repeats)


def _bench_batch(quick: bool = False) -> dict:
    from primo.analysis.bench.batch import run_bench_batch

    return run_bench_batch(repeats=1 if quick else 3, quick=quick)


def _bench_peers(repeats: int, quick: bool = False) -> dict:
    """Ticks of primo vs TSID's (``pip install -e '.[peers]'``; ImportError without it)."""
    from primo.analysis.bench.peers import run_bench_peers

    if quick:
        return run_bench_peers(repeats=repeats, blocks=2, warmup=5)
    return run_bench_peers(repeats=repeats)


def _bench_soft(repeats: int, quick: bool = False) -> dict:
    from primo.analysis.bench.soft import run_bench_soft

    return run_bench_soft(repeats=min(repeats, 40) if quick else repeats)


def _bench_realtime(quick: bool = False) -> dict:
    from primo.analysis.bench.realtime import run_bench_realtime

    return run_bench_realtime(quick=quick)


def _bench_learn(quick: bool = False) -> dict:
    from primo.analysis.bench.learn import run_bench_learn

    if quick:
        from primo.analysis.learning.registry import resolve_experiment

        return run_bench_learn(rollouts=1, experiment=resolve_experiment("toy_reach"))
    return run_bench_learn()


# --- the human-readable table -------------------------------------------------------------

#: One line above each benchmark's table (keys of the results dict).
TITLES = {
    "controller_tick": "eq. 2.12 controller tick on the lwr (FixValue of a new state + torque)",
    "demo": "closed-loop real-time factor of lwr_joint_motion",
    "dynghc": "DynGHC sum of N'_i tau_i: fast kernel vs the literal Alg. 1/2",
    "pidc": "PIDC projection, hand controller tick, hand / ANYmal real-time factors",
    "forest": "kinematic forest (one numba call) vs the pydrake calls it replaces",
    "learn": "goal simulations per second (planar3 reaching; --quick: the toy task)",
    "batch": "primo batch run regression: wall time on 1 and 2 workers (medians of 3)",
    "peers": "primo vs TSID controller ticks, same models and states (ratio = primo / TSID)",
    "soft": "soft-priority controller tick (eq. 2.30) on COMAN: compiled kernel vs classes",
    "realtime": "hand / ANYmal real-time factors at two steps: plant, controller, the rest",
}

#: How an integer key directly below a benchmark reads as a case (``learn``: worker counts).
_INT_KEY_CASES = {"learn": "workers={}"}

_UNITS = {"us": "µs", "ms": "ms", "s": "s", "hz": "Hz"}
_RATIOS = ("realtime_factor", "speedup")
_COLUMNS = ("benchmark", "case", "quantity", "value", "unit", "target", "met")


def quantity_and_unit(key: str) -> tuple[str, str]:
    """The quantity name and unit of a result key (``median_us`` → ``("median", "µs")``).

    ``*_us``/``*_ms``/``*_s`` are times; ``*_per_X`` rates keep their name (``/s``, ``/tick``;
    ``us_per_K``: µs/K); ``realtime_factor``/``speedup``/``*_factor`` are ratios (×); anything
    else has no unit (counts, r², loads).
    """
    key = str(key)
    if key in _RATIOS or key.endswith("_factor"):
        return key, "×"
    head, sep, tail = key.partition("_per_")
    if sep:  # a rate keeps its name (goal_sims_per_s next to the count goal_sims)
        return key, f"{_UNITS[head]}/{tail}" if head in _UNITS else f"/{tail}"
    name, sep, suffix = key.rpartition("_")
    if sep and suffix in _UNITS:
        return name, _UNITS[suffix]
    return key, ""


def format_number(value) -> str:
    """A number with 4 significant digits (integers and values ≥ 10⁴ without a fraction)."""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    value = float(value)
    if not np.isfinite(value):
        return str(value)
    if abs(value) >= 1e4:
        return f"{value:.0f}"
    return f"{value:.4g}"


def _format_value(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, (list, tuple, np.ndarray)):
        items = [_format_value(item) for item in value]
        return ", ".join(items) if items else "—"
    if isinstance(value, (int, float, np.number, np.bool_)):
        return format_number(value)
    return str(value)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.number)) and not isinstance(value, (bool, np.bool_))


def _identifiers(element: dict) -> dict:
    """The integer and text entries of a case (``{"D": 7, "K": 3, "psi": "strict"}``)."""
    return {
        key: value
        for key, value in element.items()
        if isinstance(value, (int, np.integer, str)) and not isinstance(value, bool)
    }


def _target_cells(name: str, entry: dict) -> tuple[str, str]:
    """(``≤ 40``/``≥ 5``, ``yes``/``no``) of a ``{value, target, met}`` summary entry."""
    value, target, met = entry["value"], entry["target"], bool(entry["met"])
    if value is not None and target is not None and value != target:
        at_least = (value > target) == met
    else:
        at_least = any(word in name for word in ("factor", "speedup", "per_s"))
    return f"{'≥' if at_least else '≤'} {format_number(target)}", "yes" if met else "no"


def result_rows(benchmark: str, results) -> list[tuple[str, ...]]:
    """One row (:data:`_COLUMNS`) per measured quantity of one benchmark's nested results.

    Nested dict keys form the case (``no_recording``, ``pidc_projection.point_rows``); a list of
    dicts (``dynghc.cases``) gives each element's rows the case of its identifiers
    (``D=7 K=3 psi=strict``); parallel lists indexed by an integer list (``growth_D18.soft``:
    ``K`` and ``median_us``) give one row per index; a ``{value, target, met}`` dict (the PIDC
    summary) one row with its target.
    """
    rows: list[tuple[str, ...]] = []

    def add(case: str, key, value, target: str = "", met: str = "") -> None:
        quantity, unit = quantity_and_unit(key)
        rows.append((benchmark, case or "-", quantity, _format_value(value), unit, target, met))

    def walk(case: str, value: dict, top: bool = False) -> None:
        lists = {
            k: v
            for k, v in value.items()
            if isinstance(v, (list, tuple)) and len(v) > 1 and all(_is_number(x) for x in v)
        }
        index = next(
            (k for k, v in lists.items() if all(isinstance(x, (int, np.integer)) for x in v)), None
        )
        parallel = [
            k for k, v in lists.items() if k != index and index and len(v) == len(lists[index])
        ]
        for key, child in value.items():
            if top and isinstance(key, (int, np.integer)) and benchmark in _INT_KEY_CASES:
                label = _INT_KEY_CASES[benchmark].format(key)
            else:
                label = str(key)
            path = f"{case}.{label}" if case else label
            if key == index and parallel:
                for i, position in enumerate(child):
                    for name in parallel:
                        add(f"{case} {key}={position}".strip(), name, value[name][i])
            elif key in parallel:
                continue
            elif isinstance(child, dict) and {"value", "target", "met"} <= child.keys():
                add(case, key, child["value"], *_target_cells(str(key), child))
            elif isinstance(child, dict):
                walk(path, child)
            elif (
                isinstance(child, (list, tuple))
                and child
                and all(isinstance(x, dict) for x in child)
            ):
                for i, element in enumerate(child):
                    ids = _identifiers(element)
                    label = " ".join(f"{k}={v}" for k, v in ids.items())
                    rest = {k: v for k, v in element.items() if k not in ids}
                    walk(f"{case} {label}".strip() if label else f"{path}[{i}]", rest)
            else:
                add(case, key, child)

    if isinstance(results, dict):
        walk("", results, top=True)
    else:
        add("", benchmark, results)
    return rows


def format_table(rows, columns=_COLUMNS) -> str:
    """An aligned plain-text table: a header, a rule, the rows; numbers right-aligned.

    Columns that are empty in every row (``target``/``met`` without targets) are left out;
    every line has the same column positions (two spaces between columns).
    """
    keep = [i for i in range(len(columns)) if i < 4 or any(row[i] for row in rows)]
    table = [tuple(columns[i] for i in keep)] + [tuple(row[i] for i in keep) for row in rows]
    widths = [max(len(line[j]) for line in table) for j in range(len(keep))]
    right = {j for j, i in enumerate(keep) if columns[i] == "value"}

    def line(cells) -> str:
        return "  ".join(
            cell.rjust(width) if j in right else cell.ljust(width)
            for j, (cell, width) in enumerate(zip(cells, widths))
        ).rstrip()

    rule = "  ".join("-" * width for width in widths)
    return "\n".join([line(table[0]), rule] + [line(cells) for cells in table[1:]])


def format_results(name: str, results) -> str:
    """One benchmark's title line and table (:func:`result_rows`, :func:`format_table`)."""
    title = TITLES.get(name)
    table = format_table(result_rows(name, results))
    return f"{name}: {title}\n{table}" if title else f"{name}\n{table}"


@contextlib.contextmanager
def _stdout_to_stderr(file_descriptors: bool):
    """Sends what the benchmarks print to stderr (with ``file_descriptors``: also fd 1).

    The fd-level redirection keeps stdout pure for ``--json`` even when C code or worker
    processes (the learn benchmark's pool) write to file descriptor 1.
    """
    sys.stdout.flush()
    saved = None
    if file_descriptors:
        try:
            saved = os.dup(1)
            os.dup2(2, 1)
        except OSError:
            saved = None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        if saved is not None:
            sys.stderr.flush()
            os.dup2(saved, 1)
            os.close(saved)


BENCHMARKS = (
    "controller", "demo", "dynghc", "pidc", "forest", "learn", "batch", "peers", "soft",
    "realtime",
)


def run_bench(
    what: str = "all", repeats: int = 5000, *, as_json: bool = False, quick: bool = False
) -> dict:
    """Runs the named benchmark(s) (``all`` or one of :data:`BENCHMARKS`) and prints the numbers.

    Prints the machine line, then one aligned table per benchmark as it finishes
    (:func:`format_results`); what the benchmarks print themselves goes to stderr. With
    ``as_json``: only the results (machine description inside) as one strict JSON document
    on stdout (non-finite numbers as null, named under ``missing``), nothing else. With
    ``quick``: a smoke run of the same code paths (``repeats`` ticks, 0.2 s simulations, the
    toy learning experiment on one worker and two): it shows that every benchmark runs and
    reports, its numbers are not the ones to quote.

    Returns:
        ``{"machine": description, benchmark key: its nested results, ...}`` (and
        ``skipped``: ``{name: reason}`` for benchmarks whose module is missing, with ``all``).

    Raises:
        UnknownNameError: ``what`` is not a benchmark name.
        ConfigError: ``repeats`` is not a whole number ≥ 1.
    """
    from primo.systems.core.errors import ConfigError, UnknownNameError

    if what != "all" and what not in BENCHMARKS:
        raise UnknownNameError("benchmark", what, ("all",) + BENCHMARKS)
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ConfigError(
            f"--repeats must be a whole number >= 1, got {repeats!r}",
            key="--repeats",
            value=repeats,
        )
    results = {"machine": machine_description()}
    if not as_json:
        print(f"machine: {results['machine']}", flush=True)

    def show(key: str) -> None:
        if not as_json:
            print(f"\n{format_results(key, results[key])}", flush=True)

    duration = QUICK_DURATION if quick else None

    def demo() -> dict:
        from primo.analysis.bench.demo_breakdown import demo_step_breakdown

        return {
            "no_recording": bench_demo_realtime(duration=duration, runs=1 if quick else 3),
            "with_rerun": bench_demo_realtime(
                duration=duration, with_rerun=True, runs=1 if quick else 3
            ),
            "step_breakdown": demo_step_breakdown(
                duration=duration or 2.0, rounds=1 if quick else 5
            ),
        }

    steps = {
        "controller": ("controller_tick", lambda: bench_controller_tick(repeats=repeats)),
        "demo": ("demo", demo),
        "dynghc": ("dynghc", lambda: _bench_dynghc(repeats, quick)),
        "pidc": ("pidc", lambda: _bench_pidc(repeats, quick)),
        "forest": ("forest", lambda: _bench_forest(repeats)),
        "learn": ("learn", lambda: _bench_learn(quick)),
        "batch": ("batch", lambda: _bench_batch(quick)),
        "peers": ("peers", lambda: _bench_peers(repeats, quick)),
        "soft": ("soft", lambda: _bench_soft(repeats, quick)),
        "realtime": ("realtime", lambda: _bench_realtime(quick)),
    }
    optional = ("dynghc", "pidc", "forest", "learn", "batch", "peers", "soft", "realtime")
    for name, (key, function) in steps.items():
        if what not in ("all", name):
            continue
        try:
            with _stdout_to_stderr(file_descriptors=as_json):
                results[key] = function()
        except ImportError as error:  # a benchmark whose module has not landed yet
            if what == name or name not in optional:
                raise
            results.setdefault("skipped", {})[name] = str(error)
            print(f"{name}: skipped ({error})", file=sys.stderr if as_json else sys.stdout)
            continue
        show(key)
    if as_json:
        from primo.diagrams.simulate import json_safe

        reasons: dict = {}
        safe = json_safe(results, reasons)
        if reasons:
            safe["missing"] = reasons
        print(json.dumps(safe, indent=2, allow_nan=False), flush=True)
    return results
