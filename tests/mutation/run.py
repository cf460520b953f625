"""Mutation testing of primo's kernels and controllers with cosmic-ray (``make mutation``).

What it measures: of the mutants cosmic-ray makes of a module (an operator or a number changed,
a comparison flipped, a loop skipped, ...), the fraction the module's tests *kill* (a test fails
or the run times out). A surviving mutant is either a hole in the tests or an *equivalent*
mutant (the program computes the same thing); the equivalent ones are listed, with the argument
why, in ``tests/mutation/equivalent.toml`` and leave the denominator.

How it runs, and why so:

- Each worker is a copy of the tree under test (``/tmp/primo-mutation-<pid>-<i>``; .venv,
  .git and ``out/`` left out) running ``cosmic-ray http-worker``; cosmic-ray writes a mutant
  into that copy, runs the module's tests there (the copy's packages shadow the editable
  install) and restores the file.
- ``NUMBA_DISABLE_JIT=1`` for the tests of ``systems/`` modules: a mutant of
  ``systems/*.py`` changes the source hash that names the numba cache (``systems/numerics/jit.py``),
  so every test process would recompile every kernel (≈ 1 min). Without the JIT the kernels
  run as the Python they are written in, with the mutant in them; the default suite tests the
  compiled kernels against the same references. The cost functions (``diagrams/``) run with
  the JIT and the repository's numba cache.
- Operators: the arithmetic, comparison, boolean, unary, number, loop and exception mutations
  (:data:`OPERATORS`). Bitwise operators (primo has none on floats), variable insertion and
  decorator removal are left out.
- A seeded random sample of the mutants per module (``--sample N``, default 80) gives the score
  with a binomial standard error of ≈ 3.4 % at 90 %; ``--sample 0`` runs them all (hours).

cosmic-ray lives in its own venv (``.venv-mutation``, made by ``make mutation``) so that
primo's ``.venv`` keeps exactly the locked set; the tests run with ``.venv/bin/python``.

Usage::

    .venv-mutation/bin/python tests/mutation/run.py [--modules projectors,dynghc] [--sample 150]
        [--seed 12] [--workers 2] [--out out/mutation] [--rerun-survivors]

It writes ``<out>/<module>.sqlite`` (cosmic-ray's session), ``<out>/report.json`` and
``<out>/report.md`` (scores and the surviving mutants with their source lines).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

HOME = Path(__file__).resolve().parents[2]  # this checkout: its .venv and equivalent.toml
ROOT = HOME  # the tree under test (``--root``: e.g. a git worktree of an older commit)
BIN = Path(sys.executable).parent  # cosmic-ray's venv (.venv-mutation, `make mutation`)
TEST_PYTHON = HOME / ".venv" / "bin" / "python"  # primo's venv: the tests run in it
# The compiled kernels of the unmutated sources (systems/numerics/jit.py names the folder by their
# hash).
NUMBA_CACHE = HOME / "systems" / "__pycache__" / "numba"


@dataclass(frozen=True)
class Target:
    """One module under mutation: its file, the tests that own it, optional line ranges."""

    name: str
    path: str
    tests: tuple[str, ...]
    timeout_s: float  # the least per-mutant test timeout [s]; else 4 × the unmutated run + 10 s
    functions: tuple[str, ...] = ()  # mutate only inside these top-level functions (else all)
    # numba JIT on: only for modules outside systems/, whose mutants leave the kernels' source
    # hash (and so the compiled kernels in the numba cache) unchanged.
    jit: bool = False


# The tests that own the contact kernels (systems/controllers/pidc/contact*.py and the PIDC
# projection modules split from contact.py).
_CONTACT_TESTS = (
    "tests/test_contact.py",
    "tests/test_pidc_fast.py",
    "tests/test_contact_qp.py",
    "tests/test_object_dynamics.py",
    "tests/test_pidc.py",
)

# The test files that own each module, fastest first (pytest -x stops at the first failure).
TARGETS = {
    t.name: t
    for t in (
        Target(
            "projectors",
            "systems/controllers/dynghc/projectors.py",
            ("tests/test_projectors.py", "tests/test_dynghc.py"),
            30,
        ),
        Target(
            "shaped_projectors",
            "systems/controllers/dynghc/shaped_projectors.py",
            ("tests/test_projectors.py", "tests/test_dynghc.py"),
            30,
        ),
        Target(
            "priority_projector",
            "systems/controllers/dynghc/priority_projector.py",
            ("tests/test_projectors.py", "tests/test_dynghc.py"),
            30,
        ),
        Target(
            "fast_torque",
            "systems/controllers/dynghc/fast_torque.py",
            ("tests/test_projectors.py", "tests/test_dynghc.py"),
            30,
        ),
        Target(
            "dynghc",
            "systems/controllers/dynghc/controller.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        Target(
            "extended_sot",
            "systems/controllers/dynghc/extended_sot.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        Target(
            "prioritized",
            "systems/controllers/dynghc/prioritized.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        Target(
            "task_spec",
            "systems/controllers/dynghc/task_spec.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        Target(
            "task_inertia",
            "systems/controllers/dynghc/task_inertia.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        Target(
            "forest_task_kernel",
            "systems/controllers/dynghc/forest_task_kernel.py",
            (
                "tests/test_dynghc.py",
                "tests/test_linearization.py",
                "tests/test_interference_scenarios.py",
            ),
            30,
        ),
        *(
            Target(name, f"systems/controllers/pidc/{name}.py", _CONTACT_TESTS, 30)
            for name in (
                "contact",
                "contact_nullspace",
                "pidc_projection",
                "projection_kernels",
                "contact_set",
                "contact_forces",
            )
        ),
        Target(
            "pidc",
            "systems/controllers/pidc/controller.py",
            ("tests/test_pidc_fast.py", "tests/test_pidc.py"),
            30,
        ),
        Target(
            "objectives",
            "systems/controllers/soft/objectives.py",
            ("tests/test_objectives.py", "tests/test_soft_priority.py"),
            30,
        ),
        Target(
            "soft_priority",
            "systems/controllers/soft/mixer.py",
            (
                # the controller's own tests (mixer, ports, AutoDiffXd derivatives, the policy
                # selector's blends); the scenario runs take ≈ 100 s each without the JIT
                "tests/test_soft_priority.py",
                "tests/test_objectives.py",
            ),
            30,
        ),
        Target(
            "joint_pd",
            "systems/controllers/joint_pd.py",
            ("tests/test_joint_pd.py", "tests/test_registry.py", "tests/test_demo.py"),
            30,
        ),
        Target(
            "goal_costs",
            "systems/controllers/soft/goal_costs.py",
            ("tests/test_goal_costs.py",),
            30,
        ),
        Target(
            "costs",
            "diagrams/soft_priority/scores.py",
            # the goal simulations and their costs (not the CLI, linearization, switching runs)
            ("tests/test_soft_priority_scenarios.py", '-k "cost or goal or initial_policy"'),
            30,
            functions=("goal_components", "reaching_score", "ee_series", "full_ee_series"),
            jit=True,
        ),
    )
}

# cosmic-ray operator names (``cosmic-ray operators``) kept; everything else is skipped.
_ARITH = ("Add", "Sub", "Mul", "Div", "FloorDiv", "Mod", "Pow")
OPERATORS = re.compile(
    "|".join(
        [
            rf"core/ReplaceBinaryOperator_({'|'.join(_ARITH)})_({'|'.join(_ARITH)})$",
            r"core/ReplaceComparisonOperator_.*",
            r"core/ReplaceUnaryOperator_.*",
            r"core/NumberReplacer$",
            r"core/Replace(And|Or)With(And|Or)$",
            r"core/Replace(True|False)With(True|False)$",
            r"core/AddNot$",
            r"core/ZeroIterationForLoop$",
            r"core/ReplaceBreakWithContinue$",
            r"core/ReplaceContinueWithBreak$",
            r"core/ExceptionReplacer$",
        ]
    )
)
# Arithmetic swaps that cosmic-ray makes but that are not useful faults: a swap to ** or % of
# float arrays mostly raises (killed for free), so only the classic pairs are sampled.
_PAIRS = {("Add", "Sub"), ("Sub", "Add"), ("Mul", "Div"), ("Div", "Mul"), ("Add", "Mul"),
          ("Mul", "Add"), ("Sub", "Mul"), ("Div", "Sub"), ("Pow", "Mul"), ("FloorDiv", "Div"),
          ("Mod", "FloorDiv")}  # fmt: skip


def keep_operator(name: str) -> bool:
    """Whether an operator of cosmic-ray's is one this run samples (see :data:`OPERATORS`)."""
    if not OPERATORS.match(name):
        return False
    m = re.match(r"core/ReplaceBinaryOperator_(\w+)_(\w+)$", name)
    return m is None or (m.group(1), m.group(2)) in _PAIRS


def function_spans(path: Path, names: tuple[str, ...]) -> list[tuple[int, int]]:
    """Line spans [first, last] of the named top-level functions of a module."""
    import ast

    tree = ast.parse(path.read_text())
    spans = [
        (node.lineno, node.end_lineno)
        for node in tree.body
        if isinstance(node, ast.FunctionDef) and node.name in names
    ]
    missing = set(names) - {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    if missing:
        raise SystemExit(f"mutation: {path} has no function(s) {sorted(missing)}")
    return spans


def docstring_lines(path: Path) -> set[int]:
    """Lines inside docstrings (cosmic-ray does not mutate strings; numbers in them are safe)."""
    import ast

    lines: set[int] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Expr) and isinstance(getattr(node, "value", None), ast.Constant):
            if isinstance(node.value.value, str):
                lines.update(range(node.lineno, node.end_lineno + 1))
    return lines


def load_equivalent() -> dict[tuple[str, str, str], str]:
    """The argued equivalent mutants: (path, operator, source line, stripped) → why.

    Keyed by the line's text, not its number, so that edits elsewhere in the file keep the
    entries valid; an edit of the line itself voids its entry (re-argue it).
    """
    data = tomllib.loads((HOME / "tests" / "mutation" / "equivalent.toml").read_text())
    entries = data.get("mutant", [])
    return {(e["path"], e["operator"], e["source"].strip()): e["why"] for e in entries}


def is_equivalent(equivalent: dict, path: str, operator: str, source: str) -> str | None:
    """The argument for an equivalent mutant of ``operator`` on the line ``source``, or None."""
    return equivalent.get((path, operator, source.strip()))


@dataclass
class Worker:
    """A ``cosmic-ray http-worker`` process serving mutants in its own copy of the tree."""

    port: int
    directory: Path
    process: subprocess.Popen = field(repr=False)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _copy_tree(destination: Path) -> None:
    if destination.exists():
        shutil.rmtree(destination)
    ignore = shutil.ignore_patterns(".venv*", ".git", "out", "__pycache__", "*.egg-info", "build")
    shutil.copytree(ROOT, destination, ignore=ignore)


def start_workers(count: int) -> list[Worker]:
    """Copy the tree ``count`` times and start a worker in each; wait until they listen."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1",
               NUMBA_CACHE_DIR=str(NUMBA_CACHE))  # fmt: skip
    workers = []
    for i in range(count):
        directory = Path(f"/tmp/primo-mutation-{os.getpid()}-{i}")
        _copy_tree(directory)
        port = _free_port()
        log = open(directory / "worker.log", "w")  # noqa: SIM115 — open for the worker's life
        process = subprocess.Popen(
            [str(BIN / "cosmic-ray"), "http-worker", "--port", str(port)],
            cwd=directory, env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        workers.append(Worker(port, directory, process))
    deadline = time.monotonic() + 60
    for w in workers:
        while True:
            try:
                socket.create_connection(("127.0.0.1", w.port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline or w.process.poll() is not None:
                    raise SystemExit(f"mutation: worker on port {w.port} did not start")
                time.sleep(0.5)
    return workers


def stop_workers(workers: list[Worker]) -> None:
    """Stop the workers (their process groups) and delete their copies."""
    for w in workers:
        try:
            os.killpg(w.process.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    for w in workers:
        w.process.wait(timeout=30)
        shutil.rmtree(w.directory, ignore_errors=True)


def test_command(target: Target) -> str:
    """The pytest run for one mutant: the module's tests, stopping at the first failure."""
    tests = " ".join(target.tests)
    jit = "0" if target.jit else "1"
    return (f"env NUMBA_DISABLE_JIT={jit} {TEST_PYTHON} -m pytest -x -q -p no:cacheprovider "
            f"-W ignore::RuntimeWarning {tests}")  # fmt: skip


def baseline(target: Target, worker: Worker) -> float:
    """Run the module's tests unmutated in a worker's copy; their wall time [s]."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", NUMBA_CACHE_DIR=str(NUMBA_CACHE))
    t0 = time.monotonic()
    run = subprocess.run(shlex.split(test_command(target)), cwd=worker.directory, env=env,
                         capture_output=True, text=True)  # fmt: skip
    if run.returncode != 0:
        tail = "\n".join(run.stdout.splitlines()[-15:])
        raise SystemExit(f"mutation: {target.name}: the unmutated tests fail:\n{tail}")
    return time.monotonic() - t0


def write_config(target: Target, workers: list[Worker], out: Path, timeout_s: float) -> Path:
    """cosmic-ray's TOML for one module: its path, the test command, timeout, worker URLs."""
    command = test_command(target)
    urls = ", ".join(f'"http://127.0.0.1:{w.port}"' for w in workers)
    config = out / f"{target.name}.toml"
    config.write_text(
        "[cosmic-ray]\n"
        f'module-path = "{target.path}"\n'
        f"timeout = {timeout_s:.0f}\n"
        "excluded-modules = []\n"
        f"test-command = {json.dumps(command)}\n\n"
        "[cosmic-ray.distributor]\n"
        'name = "http"\n\n'
        "[cosmic-ray.distributor.http]\n"
        f"worker-urls = [{urls}]\n"
    )
    return config


def select(target: Target, db_path: Path, sample: int, seed: int) -> tuple[int, int]:
    """Skip the mutants this run does not test; returns (all candidates, selected)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    path = ROOT / target.path
    spans = function_spans(path, target.functions) if target.functions else None
    in_docstring = docstring_lines(path)
    source = path.read_text().splitlines()
    candidates, skipped = [], []
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        for item in db.pending_work_items:
            (m,) = item.mutations
            line = m.start_pos[0]
            ok = keep_operator(m.operator_name) and line not in in_docstring
            ok = ok and "pragma: no mutate" not in source[line - 1]
            if spans is not None:
                ok = ok and any(a <= line <= b for a, b in spans)
            (candidates if ok else skipped).append(item)
        candidates.sort(key=lambda i: (i.mutations[0].start_pos, i.mutations[0].operator_name,
                                       i.mutations[0].occurrence))  # fmt: skip
        chosen = candidates
        if sample and len(candidates) > sample:
            chosen = random.Random(f"{seed}:{target.name}").sample(candidates, sample)
        chosen_ids = {i.job_id for i in chosen}
        not_chosen = [i.job_id for i in candidates if i.job_id not in chosen_ids]
        db.set_multiple_results(
            [i.job_id for i in skipped] + not_chosen,
            WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output="not sampled"),
        )
    return len(candidates), len(chosen)


def _snapshot(target: Target, db_path: Path) -> Path:
    """The module's source as it was mutated (saved next to the session at ``init``)."""
    return db_path.with_suffix(".source.py")


def summarize(target: Target, db_path: Path, equivalent: dict) -> dict:
    """Killed / survived / equivalent counts, the score and the surviving mutants of a session.

    A mutant whose worker ended abnormally (a crash of the test process) counts as killed:
    the tests did not pass.
    """
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    source = _snapshot(target, db_path).read_text().splitlines()
    killed = survived = 0
    survivors, equivalents, abnormal = [], [], 0
    with use_db(str(db_path), WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            (m,) = item.mutations
            line = m.start_pos[0]
            entry = {"line": line, "col": m.start_pos[1], "operator": m.operator_name,
                     "occurrence": m.occurrence, "source": source[line - 1].strip()}  # fmt: skip
            why = is_equivalent(equivalent, target.path, m.operator_name, source[line - 1])
            if result.worker_outcome == WorkerOutcome.ABNORMAL:
                abnormal += 1  # the worker died, e.g. a timeout: the tests did not pass
                killed += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                if why:
                    equivalents.append(dict(entry, why=why))
                else:
                    survived += 1
                    survivors.append(entry)
            else:
                killed += 1
        pending = db.num_work_items - db.num_results
    total = killed + survived
    return {
        "module": target.path,
        "tests": list(target.tests),
        "killed": killed,
        "survived": survived,
        "equivalent": len(equivalents),
        "abnormal_or_timeout": abnormal,
        "pending": pending,
        "score": killed / total if total else None,
        "survivors": sorted(survivors, key=lambda e: e["line"]),
        "equivalents": sorted(equivalents, key=lambda e: e["line"]),
    }


def rerun_survivors(db_path: Path) -> int:
    """Forget the results of surviving mutants so that ``exec`` runs them again."""
    import sqlite3

    con = sqlite3.connect(db_path)
    rows = con.execute(
        "SELECT job_id FROM work_results WHERE lower(test_outcome) = 'survived'"
    ).fetchall()
    con.executemany("DELETE FROM work_results WHERE job_id = ?", rows)
    con.commit()
    con.close()
    return len(rows)


def markdown(reports: list[dict], args) -> str:
    """The report: a score table, then the surviving mutants of each module with their lines."""
    lines = [
        "# Mutation score",
        "",
        f"cosmic-ray, sample {args.sample or 'all'} per module (seed {args.seed}), "
        "the JIT off for `systems/` (see tests/mutation/run.py).",
        "",
        "| module | killed | survived | equivalent | score |",
        "|---|---|---|---|---|",
    ]
    for r in reports:
        score = "—" if r["score"] is None else f"{100 * r['score']:.1f} %"
        lines.append(f"| `{r['module']}` | {r['killed']} | {r['survived']} | {r['equivalent']} "
                     f"| {score} |")  # fmt: skip
    for r in reports:
        if r["survivors"]:
            lines += ["", f"## Surviving mutants of `{r['module']}`", ""]
            lines += [f"- {e['line']}: `{e['operator']}` #{e['occurrence']}: `{e['source']}`"
                      for e in r["survivors"]]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Run the named modules' sessions (``--help``) and write the reports."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modules", default=",".join(TARGETS), help="comma-separated names")
    parser.add_argument("--sample", type=int, default=80, help="mutants per module; 0 = all")
    parser.add_argument("--seed", type=int, default=12)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=HOME / "out" / "mutation")
    parser.add_argument("--root", type=Path, default=HOME,
                        help="the tree to mutate and test (default: this checkout)")  # fmt: skip
    parser.add_argument("--rerun-survivors", action="store_true",
                        help="keep the sessions, run the surviving mutants again "
                             "(only while the module's source is unchanged)")  # fmt: skip
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    global ROOT
    ROOT = args.root.resolve()
    args.out = args.out.resolve()  # cosmic-ray runs with the tree under test as cwd
    names = [n.strip() for n in args.modules.split(",") if n.strip()]
    unknown = sorted(set(names) - set(TARGETS))
    if unknown:
        parser.error(f"unknown module(s) {unknown}; known: {sorted(TARGETS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    equivalent = load_equivalent()
    workers = [] if args.report_only else start_workers(args.workers)
    reports = []
    try:
        for name in names:
            target = TARGETS[name]
            db_path = args.out / f"{name}.sqlite"
            if not args.report_only:
                t_base = baseline(target, workers[0])
                timeout_s = max(target.timeout_s, 4 * t_base + 10)
                print(f"mutation: {name}: unmutated tests pass in {t_base:.1f} s; "
                      f"timeout {timeout_s:.0f} s", flush=True)  # fmt: skip
                config = write_config(target, workers, args.out, timeout_s)
                if args.rerun_survivors and db_path.exists():
                    snapshot = _snapshot(target, db_path)
                    if snapshot.read_bytes() != (ROOT / target.path).read_bytes():
                        raise SystemExit(
                            f"mutation: {name}: {target.path} changed since the session was "
                            "made: its mutants are not the file's any more (run it afresh)"
                        )
                    n = rerun_survivors(db_path)
                    print(f"mutation: {name}: running {n} survivors again", flush=True)
                else:
                    db_path.unlink(missing_ok=True)
                    subprocess.run([str(BIN / "cosmic-ray"), "init", str(config), str(db_path)],
                                   cwd=ROOT, check=True)  # fmt: skip
                    shutil.copyfile(ROOT / target.path, _snapshot(target, db_path))
                    n_all, n_chosen = select(target, db_path, args.sample, args.seed)
                    print(f"mutation: {name}: {n_chosen} of {n_all} mutants", flush=True)
                t0 = time.monotonic()
                subprocess.run([str(BIN / "cosmic-ray"), "exec", str(config), str(db_path)],
                               cwd=ROOT, check=True)  # fmt: skip
                print(f"mutation: {name}: {time.monotonic() - t0:.0f} s", flush=True)
            report = summarize(target, db_path, equivalent)
            reports.append(report)
            score = "—" if report["score"] is None else f"{100 * report['score']:.1f} %"
            print(f"mutation: {name}: {report['killed']} killed, {report['survived']} survived, "
                  f"{report['equivalent']} equivalent: {score}", flush=True)  # fmt: skip
            (args.out / "report.json").write_text(json.dumps(reports, indent=1))
            (args.out / "report.md").write_text(markdown(reports, args))
    finally:
        stop_workers(workers)
    print(f"mutation: report in {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
