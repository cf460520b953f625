"""Running a batch suite: one row per case, written as cases finish, resumable.

:func:`RunBatch` hands the cases of a :class:`~primo.analysis.batch.suite.BatchSuite` to an
evaluator of :mod:`primo.analysis.parallel` (in-process, local worker processes or a Dask cluster).
Each case runs :func:`run_case` in a worker: the scenario's metrics without plots or recording
(:func:`primo.diagrams.simulate.SimulateScenarioMetrics`). A case never stops the batch: its row
says

- ``ok``: simulated, metrics computed;
- ``diverged``: the integrator or the plant failed (SimulationError); a metric may be ∞ in an
  ``ok`` row (e.g. a settle time of a run too short to settle), compared as such;
- ``failed``: any other exception (its type and message in ``error``, e.g. a bad override);
- ``timeout``: over its ``timeout`` [s] of wall time: the simulation stops at its next step
  (:mod:`primo.diagrams.wall_time`, in any thread: Dask workers too); a worker's main thread also
  arms SIGALRM, which interrupts a diagram build as well.

Rows go to ``<out>/results.jsonl`` as they finish (one JSON line each, flushed): a killed batch
keeps every finished case and ``resume=True`` runs only the others. At the end the rows are
also written as Apache Parquet (``results.parquet``, pyarrow), one column per metric
(``metric.<name>``). Every row carries the provenance: primo's git commit and dirty flag, the
drake / numpy / python versions, the host and its CPU model.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import subprocess
import threading
import time
from pathlib import Path

from primo.analysis.batch.bisect import next_runs
from primo.analysis.batch.suite import BatchSuite, Run, expand_cases
from primo.analysis.machine import cpu_model
from primo.analysis.metrics import wilson_interval
from primo.analysis.parallel import batch_worker_modules, make_evaluator
from primo.diagrams.simulate import SimulateScenarioMetrics
from primo.diagrams.wall_time import WallTimeLimit
from primo.systems.core.errors import ConfigError, SimulationError, WallTimeExceeded

RESULTS = "results.jsonl"
PARQUET = "results.parquet"
REPO = Path(__file__).resolve().parents[2]


#: Per-run timings, kept in the row's own columns (not metrics: they are not compared).
TIMINGS = ("wall_time", "build_time", "realtime_factor")


_INTERRUPTED = False  # set by the batch's SIGINT handler (in-process cases re-raise it)


def _on_sigint(signum, frame):
    global _INTERRUPTED
    _INTERRUPTED = True
    raise KeyboardInterrupt


class CaseTimeout(Exception):
    """A case ran over its wall-time limit."""


def provenance() -> dict:
    """Primo's commit (and whether the tree is dirty), versions, host and CPU model."""
    import numpy


    def _version(package):
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version(package)
        except PackageNotFoundError:
            return "unknown"

    def git(*args):
        try:
            run = subprocess.run(
                ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return run.stdout.strip() if run.returncode == 0 else None

    status = git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": git("rev-parse", "HEAD") or "unknown",
        "dirty": bool(status) if status is not None else None,
        "drake": _version("drake"),
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "host": platform.node(),
        "cpu": cpu_model(),
    }


def _scalar_metrics(metrics: dict) -> dict:
    """The numeric scalar metrics (lists, dicts and file paths are not compared)."""
    out = {}
    for key, value in metrics.items():
        if isinstance(value, bool):
            out[key] = float(value)
        elif isinstance(value, (int, float)) and key not in TIMINGS:
            out[key] = float(value)
    return out


def run_case(case: dict) -> dict:
    """Simulates one case (a :class:`BatchCase` as a dict) and returns its row (never raises)."""
    row = {"case": case["id"], "scenario": case["scenario"], "overrides": case["overrides"]}
    row.update(sample=case.get("sample", 0), parameters=case.get("parameters", {}))
    row.update(status="ok", error="", wall_time=None, realtime_factor=None, metrics={})
    row.update(success=False, unmet=[])
    timeout = float(case.get("timeout") or 0.0)
    alarm = timeout > 0 and threading.current_thread() is threading.main_thread()

    expired_flag = []

    def expired(signum, frame):
        # A signal handler's exception can surface as another one when it interrupts an
        # extension call (nanobind reports "incompatible arguments", an import an ImportError):
        # the flag says what really happened.
        expired_flag.append(True)
        raise CaseTimeout(f"over the case's {timeout:g} s wall-time limit")

    start = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, expired) if alarm else None
    if alarm:
        signal.setitimer(signal.ITIMER_REAL, timeout)
    try:
        with WallTimeLimit(timeout):  # any thread (Dask workers): stops the simulation steps
            *_, metrics = SimulateScenarioMetrics(
                case["scenario"], overrides=case["overrides"], duration=case["duration"] or None
            )
        row["metrics"] = _scalar_metrics(metrics)
        row["realtime_factor"] = metrics.get("realtime_factor")
        row["build_time"] = metrics.get("build_time")  # [s]
        row["simulate_time"] = metrics.get("wall_time")  # [s]
        failed = [
            c["metric"]
            for c in case.get("success", [])
            if not (c["min"] <= row["metrics"].get(c["metric"], math.nan) <= c["max"])
        ]
        row["success"] = not failed
        row["unmet"] = failed
    except (CaseTimeout, WallTimeExceeded) as error:
        row.update(status="timeout", error=str(error))
    except SimulationError as error:
        row.update(status="diverged", error=" ".join(str(error).split()))
    except Exception as error:  # one bad case never stops the batch: it is reported
        if _INTERRUPTED:  # Ctrl-C inside an extension call, re-labelled by it
            raise KeyboardInterrupt from None
        if expired_flag:
            row.update(status="timeout", error=f"over the case's {timeout:g} s wall-time limit")
        else:
            message = " ".join(str(error).split())
            row.update(status="failed", error=f"{type(error).__name__}: {message}")
    finally:
        if alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
    if _INTERRUPTED:  # Ctrl-C that an extension swallowed: the case is not trusted, rerun it
        raise KeyboardInterrupt
    row["wall_time"] = time.perf_counter() - start
    return row


def read_rows(path: Path) -> list[dict]:
    """The rows of a results folder or file (JSONL journal; a line cut by a kill is skipped)."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def write_parquet(rows: list[dict], path: Path) -> None:
    """The rows as one Parquet table: flat columns, ``metric.<name>`` per metric.

    ``param.<key>`` per drawn parameter (JSON text when cases draw it as a number and a vector).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = sorted({k for r in rows for k in r.get("metrics", {})})
    # A parameter drawn as a number in one case and a vector in another (two cases setting the
    # same key) cannot share a typed column: such a column holds JSON text.
    kinds: dict[str, set] = {}
    for r in rows:
        for k, v in r.get("parameters", {}).items():
            kinds.setdefault(k, set()).add(isinstance(v, list))
    mixed = {k for k, seen in kinds.items() if len(seen) > 1}
    flat = []
    for r in rows:
        skip = ("metrics", "overrides", "provenance", "parameters")
        item = {k: v for k, v in r.items() if k not in skip}
        item["overrides"] = json.dumps(r.get("overrides", []))
        item.update({f"provenance.{k}": v for k, v in r.get("provenance", {}).items()})
        item.update(
            {
                f"param.{k}": json.dumps(v) if k in mixed else v
                for k, v in r.get("parameters", {}).items()
            }
        )
        item.update({f"metric.{n}": r.get("metrics", {}).get(n) for n in names})
        flat.append(item)
    # Table.from_pylist takes its columns from the first row: give every row every column.
    columns = list(dict.fromkeys(k for item in flat for k in item))
    pq.write_table(pa.Table.from_pylist([{k: i.get(k) for k in columns} for i in flat]), path)


def RunBatch(
    suite: BatchSuite,
    out: str | Path,
    *,
    workers: int | None = 1,
    scheduler=None,
    resume: bool = False,
    progress: bool = False,
) -> list[dict]:
    """Runs the suite's runs (:func:`~primo.analysis.batch.suite.expand_cases`); all rows, in order.

    Args:
        suite: the cases.
        out: the results folder (``results.jsonl``, ``results.parquet``).
        workers: local worker processes (1: in-process); ignored with ``scheduler``.
        scheduler: a Dask scheduler address (``tcp://host:port``) or ``distributed.Client``.
        resume: keep the rows already in ``out`` and run only the missing cases; without it an
            existing journal is an error (nothing is overwritten).
        progress: a tqdm bar (cases done, failures).

    Raises:
        ConfigError: an existing journal without ``resume``, or bad evaluator options.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / RESULTS
    done: dict[str, dict] = {}
    if journal.exists():
        if not resume:
            raise ConfigError(
                f"{journal} exists: pass --resume to finish that batch, or another --out",
                key="out",
                value=str(out),
            )
        done = {r["case"]: r for r in read_rows(journal)}
    origin = provenance()
    runs = expand_cases(suite)
    tasks = [(_run_dict(run),) for run in runs if run.id not in done]
    searches = [case for case in suite.cases if case.is_search]
    bar = None
    if progress and (tasks or searches):
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), desc=f"batch {suite.name}", unit="case", disable=None)
    global _INTERRUPTED
    _INTERRUPTED = False
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, _on_sigint)
    try:
        with (
            open(journal, "a") as handle,
            make_evaluator(
                workers=workers,
                scheduler=scheduler,
                start_method="forkserver",  # workers fork with Drake and the scenarios imported
                preload=batch_worker_modules(),
            ) as ev,
        ):
            _collect(ev, tasks, handle, done, suite, origin, bar)
            searched = _search_rounds(ev, searches, handle, done, suite, origin, bar)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if bar is not None:
        bar.close()
    rows = [done[run.id] for run in runs if run.id in done]
    rows += [done[run_id] for run_id in searched if run_id in done]
    write_parquet(rows, out / PARQUET)
    return rows


def _search_rounds(ev, searches, handle, done, suite, origin, bar) -> list[str]:
    """Runs the breaking-point searches round by round; the ids of every search run.

    All searches' points of a round run at once; the ids are in search and round order.
    """
    while True:
        pending = [run for case in searches for run in next_runs(case, done)]
        if not pending:
            break
        if bar is not None:
            bar.total += len(pending)
            bar.refresh()
        _collect(ev, [(_run_dict(run),) for run in pending], handle, done, suite, origin, bar)
    prefixes = tuple(f"{case.id}/bisect/" for case in searches)
    return sorted(run_id for run_id in done if run_id.startswith(prefixes))


def _collect(ev, tasks, handle, done, suite, origin, bar) -> int:
    """Journal each row as it arrives; returns the number of rows that are not ok."""
    failures = 0
    for _, row in ev.imap_unordered(run_case, tasks):
        row.update(suite=suite.name, provenance=origin)
        handle.write(json.dumps(row, allow_nan=True) + "\n")
        handle.flush()
        os.fsync(handle.fileno())
        done[row["case"]] = row
        failures += row["status"] != "ok"
        if bar is not None:
            bar.update(1)
            bar.set_postfix(failures=failures)
        if _INTERRUPTED:
            raise KeyboardInterrupt
    return failures


def _run_dict(run: Run) -> dict:
    """A run as the plain dict a worker receives (picklable, no Drake objects)."""
    return {
        "id": run.id,
        "scenario": run.case.scenario,
        "overrides": list(run.overrides),
        "duration": run.case.duration,
        "timeout": run.case.timeout,
        "sample": run.sample,
        "parameters": dict(run.parameters),
        "success": [{"metric": c.metric, "min": c.min, "max": c.max} for c in run.case.success],
    }


def violation(row: dict, criteria: list[dict]) -> float:
    """How far a run misses its success criteria (0 for a success).

    Σ over the criteria of the distance outside [min, max] relative to the bound's size
    (max(|bound|, 1e-12)); ∞ for a run that is not ``ok`` or lacks a criterion's metric.
    """
    if row["status"] != "ok":
        return math.inf
    total = 0.0
    for c in criteria:
        value = row.get("metrics", {}).get(c["metric"])
        if value is None or math.isnan(value):
            return math.inf
        if value < c["min"]:
            total += (c["min"] - value) / max(abs(c["min"]), 1e-12)
        elif value > c["max"]:
            total += (value - c["max"]) / max(abs(c["max"]), 1e-12)
    return total


def study(rows: list[dict], case_id: str, criteria: list[dict] | None = None) -> dict:
    """Success rate of a sampled case's runs with its 95 % Wilson interval, and the worst run.

    A run succeeds when its status is ``ok`` and every criterion holds. ``worst``: the run
    that misses its criteria by the most (:func:`violation`; a failed, diverged or timed-out
    run first), with its drawn parameters, status, unmet criteria and their metric values
    (None if every run succeeds). ``criteria`` are the case's success criteria as dicts
    (``metric``, ``min``, ``max``); without them the unmet metrics' count ranks the runs.
    """
    runs = [r for r in rows if r["case"].split("/")[0] == case_id and "/bisect/" not in r["case"]]
    successes = sum(bool(r.get("success")) and r["status"] == "ok" for r in runs)
    low, high = wilson_interval(successes, len(runs))
    failures = [r for r in runs if not (r.get("success") and r["status"] == "ok")]
    worst = None
    if failures:
        if criteria is not None:
            ranked = max(failures, key=lambda r: violation(r, criteria))
        else:
            ranked = max(
                failures, key=lambda r: math.inf if r["status"] != "ok" else len(r["unmet"])
            )
        worst = {
            "run": ranked["case"],
            "parameters": ranked.get("parameters", {}),
            "status": ranked["status"],
            "unmet": ranked.get("unmet", []),
            "values": {m: ranked.get("metrics", {}).get(m) for m in ranked.get("unmet", [])},
            "violation": violation(ranked, criteria) if criteria is not None else None,
        }
    return {
        "case": case_id,
        "runs": len(runs),
        "successes": successes,
        "rate": successes / len(runs) if runs else math.nan,
        "wilson95": (low, high),
        "worst": worst,
    }
