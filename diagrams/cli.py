"""primo: prioritized multi-objective robot control on Drake (command-line interface).

Commands:
  primo list                                  models and scenarios
  primo simulate SCENARIO [--config FILE] [--duration S] [--set key=value ...] [--out DIR]
  primo linearize SCENARIO [--set key=value ...] [--out DIR] [--equilibrium-tolerance X]
  primo learn EXPERIMENT [--episodes N] [--trials N] [--workers N] [--scheduler ADDR]
              [--out DIR] [--resume] [--status]     CMA-ES priority learning (thesis ch. 3)
  primo analyze stability-map SCENARIO [--alphas N] [--out DIR]
                                              spectral abscissa over a priority sweep
  primo bench [WHAT] [--json]                 benchmarks (numbers for the README)
"""

from __future__ import annotations

import os

# Before numpy loads: the controllers' small LAPACK calls run 10–100× slower when OpenBLAS
# spreads them over threads (measured: a 12×12 triangular solve took 5 ms instead of 5 µs).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402

from primo.systems.core.errors import PrimoError  # noqa: E402


def _cmd_list(args) -> int:
    from primo import models
    from primo.diagrams.registry import get_scenario, scenario_names

    print("models:")
    for name, description in models.describe().items():
        print(f"  {name:14s} {description}")
    print("scenarios:")
    for name in scenario_names():
        print(f"  {name:20s} {get_scenario(name).description}")
    return 0


def _cmd_simulate(args) -> int:
    from primo.diagrams.simulate import RunSimulation

    RunSimulation(
        args.scenario,
        overrides=args.set,
        duration=args.duration,
        out=args.out,
        progress=not args.no_progress,
        allow_unstable=args.allow_unstable,
        config=args.config,
    )
    return 0


def _cmd_linearize(args) -> int:
    from primo.analysis.linearization import RunLinearize

    RunLinearize(
        args.scenario,
        overrides=args.set,
        out=args.out,
        equilibrium_tolerance=args.equilibrium_tolerance,
        allow_unstable=args.allow_unstable,
        config=args.config,
    )
    return 0


def _cmd_learn(args) -> int:
    if args.status:
        return _learn_status(args)
    from primo.analysis.learning.loop import run_learning

    result = run_learning(
        args.experiment,
        episodes=args.episodes,
        trials=args.trials,
        workers=args.workers,
        scheduler=args.scheduler,
        out_dir=args.out,
        resume=args.resume,
        progress=False if args.no_progress else None,  # None: bars only on a terminal
    )
    print(f"improvement: {result['improvement']:.2f}")
    return 0


def _learn_status(args) -> int:
    """``primo learn EXPERIMENT --status``: the run's progress from its results file."""
    from pathlib import Path

    from primo.analysis.learning.loop import default_out_dir
    from primo.analysis.learning.progress import format_progress, read_progress
    from primo.analysis.learning.registry import resolve_experiment

    experiment = resolve_experiment(args.experiment)
    out = Path(args.out) if args.out else default_out_dir(experiment)
    progress = read_progress(
        out / "results.jsonl",
        experiment,
        episodes=experiment.episodes if args.episodes is None else args.episodes,
        trials=experiment.trials if args.trials is None else args.trials,
    )
    print(format_progress(progress, experiment.objective_names))
    return 0


def _cmd_analyze(args) -> int:
    from primo.analysis.stability_map import run_stability_map

    if args.analysis != "stability-map":
        from primo.systems.core.errors import UnknownNameError

        raise UnknownNameError("analysis", args.analysis, ["stability-map"])
    run_stability_map(args.scenario, out=args.out, alphas=args.alphas, overrides=args.set)
    return 0


def _cmd_batch(args) -> int:
    from pathlib import Path

    if args.action == "run" and args.scheduler is None and (args.workers or 0) > 1:
        # Workers fork from a server that imports Drake and the scenarios now, on the other
        # core, while this process loads the suite (README, "Batch regression").
        from primo.analysis.parallel import StartForkserver, batch_worker_modules

        StartForkserver(batch_worker_modules())
    from primo.analysis.batch import compare as batch_compare
    from primo.analysis.batch import run as batch_run
    from primo.analysis.batch.suite import load_suite

    if args.action == "run":
        suite = load_suite(args.suite)
        out = Path(_batch_out(args))
        rows = batch_run.RunBatch(
            suite,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=not args.no_progress,
        )
        counts = {
            s: sum(r["status"] == s for r in rows) for s in ("ok", "failed", "diverged", "timeout")
        }
        print(
            f"batch {suite.name}: {len(rows)} cases, "
            + ", ".join(f"{v} {k}" for k, v in counts.items())
        )
        print(f"  wrote {out / batch_run.RESULTS}, {out / batch_run.PARQUET}")
        return 0
    if args.action == "show":
        from primo.analysis.batch import report as batch_report

        rows = batch_run.read_rows(Path(args.results))
        suite = batch_report.suite_of_rows(rows, args.suite)
        for row in rows:
            wall = f"{row['wall_time']:.2f} s" if row.get("wall_time") is not None else "-"
            print(f"{row['case']:<28} {row['status']:<9} {wall:>9}  {row.get('error', '')}")
        sampled = {r["case"] for r in rows if "/" in r["case"] and "/bisect/" not in r["case"]}
        for case in sorted({name.split("/")[0] for name in sampled}):
            s = batch_run.study(rows, case, batch_report.suite_criteria(suite, case))
            low, high = s["wilson95"]
            rate = f"{100 * s['rate']:.1f} %"
            interval = f"{100 * low:.1f}–{100 * high:.1f} %"
            count = f"{s['successes']}/{s['runs']}"
            print(f"study {case}: {count} succeeded ({rate}, 95 % Wilson {interval})")
            if s["worst"]:
                w = s["worst"]
                print(f"  worst run {w['run']}: {w['status']}, unmet {w['unmet']} {w['values']}")
                print(f"    parameters {w['parameters']}")
        for case in suite.cases if suite is not None else []:
            if case.is_search:
                from primo.analysis.batch.bisect import breaking_point

                b = breaking_point(case, rows)
                state = "" if b["finished"] else " (unfinished)"
                if b["bracket_ok"] is False:
                    state = " (the ends do not bracket a failure)"
                elif not b["monotone"]:
                    state += " (not monotone: the first crossing is kept)"
                print(
                    f"breaking point {case.id}: {b['parameter']} survives {b['survives']:.6g}, "
                    f"fails {b['fails']:.6g} ({b['evaluations']} runs, {b['rounds']} rounds)"
                    + state
                )
        if args.report:
            page = batch_report.WriteBatchReport(
                args.report,
                rows,
                title=f"Batch results: {args.results}",
                results_path=args.results,
                suite=suite,
                unit_of=batch_report.registry_unit,
            )
            print(f"wrote {page}")
        return 0
    if args.action == "bless":
        rows = batch_run.read_rows(Path(args.results))
        suite = rows[0]["suite"] if rows else "unknown"
        Path(args.to).write_text(batch_compare.bless_rows(rows, suite))
        print(f"golden metrics of {len(rows)} cases written to {args.to}")
        return 0
    golden = batch_compare.load_golden(args.golden)
    rows = batch_run.read_rows(Path(args.results))
    comparisons = batch_compare.compare_rows(golden, rows, rtol=args.rtol, atol=args.atol)
    print(batch_compare.format_comparison(comparisons, only_failures=not args.all))
    report = Path(args.results)
    report = (report if report.is_dir() else report.parent) / "report.md"
    report.write_text(batch_compare.comparison_markdown(comparisons, args.golden, args.results))
    failed = sum(not c.ok for c in comparisons)
    print(f"{batch_compare.summary(comparisons)}; wrote {report}")
    from primo.analysis.batch import report as batch_report

    page = batch_report.WriteBatchReport(
        report.with_name("report.html"),
        rows,
        comparisons,
        title=f"Batch comparison: {golden.get('suite', args.golden)}",
        golden_path=args.golden,
        results_path=args.results,
        golden=golden,
        suite=batch_report.suite_of_rows(rows),
        unit_of=batch_report.registry_unit,
    )
    print(f"wrote {page}")
    return 1 if failed else 0


def _cmd_bench(args) -> int:
    from primo.analysis.bench.runner import run_bench

    run_bench(args.what, repeats=args.repeats, as_json=args.json, quick=args.quick)
    return 0


_ALLOW_UNSTABLE = (
    "accept negative gains and initial positions outside the joint limits (a study of "
    "unstable loops); refused otherwise"
)


_CONFIG = (
    "your own scenario YAML instead of the shipped one (same schema and checks; start from a "
    "copy of diagrams/FAMILY/SCENARIO.yaml)"
)


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``primo`` command."""
    parser = argparse.ArgumentParser(
        prog="primo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list models and scenarios").set_defaults(func=_cmd_list)

    simulate = sub.add_parser("simulate", help="simulate a scenario")
    simulate.add_argument("scenario")
    simulate.add_argument("--duration", type=float, default=None, help="[s]")
    simulate.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (dotted keys, YAML values)",
    )
    simulate.add_argument("--out", default=None, help="output folder (default out/SCENARIO)")
    simulate.add_argument("--no-progress", action="store_true", help="no progress bar")
    simulate.add_argument("--allow-unstable", action="store_true", help=_ALLOW_UNSTABLE)
    simulate.add_argument("--config", default=None, metavar="FILE", help=_CONFIG)
    simulate.set_defaults(func=_cmd_simulate)

    linearize = sub.add_parser("linearize", help="linearize a scenario at its equilibrium")
    linearize.add_argument("scenario")
    linearize.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    linearize.add_argument("--out", default=None)
    linearize.add_argument(
        "--equilibrium-tolerance",
        type=float,
        default=1e-6,
        help="largest max |ẋ| accepted at the linearization state (default 1e-6)",
    )
    linearize.add_argument("--allow-unstable", action="store_true", help=_ALLOW_UNSTABLE)
    linearize.add_argument("--config", default=None, metavar="FILE", help=_CONFIG)
    linearize.set_defaults(func=_cmd_linearize)

    learn = sub.add_parser("learn", help="learn soft priorities with CMA-ES (thesis ch. 3)")
    learn.add_argument("experiment", help="a registered experiment (e.g. planar3)")
    learn.add_argument("--episodes", type=int, default=None, help="CMA-ES episodes per trial")
    learn.add_argument("--trials", type=int, default=None, help="independent trials (seeds)")
    learn.add_argument("--workers", type=int, default=None, help="local worker processes")
    learn.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://host:port")
    learn.add_argument("--out", default=None, help="output folder (default out/learn/EXPERIMENT)")
    learn.add_argument("--resume", action="store_true", help="continue an interrupted run")
    learn.add_argument("--no-progress", action="store_true", help="no progress bars")
    learn.add_argument(
        "--status",
        action="store_true",
        help="print the run's progress from its results file (read only; simulates nothing)",
    )
    learn.set_defaults(func=_cmd_learn)

    batch = sub.add_parser("batch", help="batch regression simulations (run, show, compare, bless)")
    actions = batch.add_subparsers(dest="action", required=True)
    run = actions.add_parser("run", help="run a suite (built-in name or YAML path)")
    run.add_argument("suite")
    run.add_argument("--workers", type=int, default=1, help="local worker processes")
    run.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://host:port")
    run.add_argument("--out", default=None, help="results folder (default out/batch/SUITE)")
    run.add_argument("--resume", action="store_true", help="run only the cases not yet in --out")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    show = actions.add_parser("show", help="print a results table (and write an HTML report)")
    show.add_argument("results")
    show.add_argument("--report", default=None, metavar="PATH", help="write report.html here")
    show.add_argument("--suite", default=None, help="the suite (criteria) if not a built-in one")
    compare = actions.add_parser(
        "compare", help="compare results with golden metrics (exit 1 on a regression)"
    )
    compare.add_argument("golden")
    compare.add_argument("results")
    compare.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="relative tolerance of every metric (default: each metric's declared one)",
    )
    compare.add_argument(
        "--atol",
        type=float,
        default=None,
        help="absolute tolerance of every metric (default: declared)",
    )
    compare.add_argument(
        "--all", action="store_true", help="print every quantity, not only failures"
    )
    bless = actions.add_parser("bless", help="write the golden metrics of a results folder")
    bless.add_argument("results")
    bless.add_argument("--to", required=True, help="the golden YAML to write")
    batch.set_defaults(func=_cmd_batch)

    analyze = sub.add_parser("analyze", help="analyses (stability-map)")
    analyze.add_argument("analysis", help="stability-map")
    analyze.add_argument("scenario", help="e.g. planar4")
    analyze.add_argument("--alphas", type=int, default=21, help="number of α_AB values in [0, 1]")
    analyze.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    analyze.add_argument("--out", default=None)
    analyze.set_defaults(func=_cmd_analyze)

    bench = sub.add_parser("bench", help="benchmarks")
    bench.add_argument(
        "what",
        nargs="?",
        default="all",
        help="all | controller | demo | dynghc | pidc | forest | learn | batch | peers | soft "
        "| realtime",
    )
    bench.add_argument("--repeats", type=int, default=5000, help="controller ticks to time")
    bench.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: short simulations, the toy learning task (numbers not to quote)",
    )
    bench.add_argument(
        "--json",
        action="store_true",
        help="print only the results (machine description inside) as one JSON document",
    )
    bench.set_defaults(func=_cmd_bench)
    return parser


def _one_line(error: BaseException) -> str:
    """The error's message on one line (Drake's messages can span several), led by its key.

    A ConfigError whose message uses a math name (α_AB) rather than the key gets the key in
    front, so every refused value is named as the user typed it.
    """
    text = " ".join(str(error).split())
    key = getattr(error, "key", None)
    if key and key not in text:
        text = f"{key}: {text}"
    return text


def _settings(args, error: PrimoError) -> str:
    """The settings in effect, unless the error already names the one it is about.

    A value refused by its own key needs nothing more; an error elsewhere (a run that
    diverged, an initial state a huge gain drove to a joint limit) does not know which override
    caused it, so the line repeats them.
    """
    given = [item.split("=", 1)[0].strip() for item in getattr(args, "set", None) or []]
    key = getattr(error, "key", None)
    if key is not None and any(key == g or key.startswith((g + "[", g + ".")) for g in given):
        return ""
    settings = [f"--set {item}" for item in getattr(args, "set", None) or []]
    if getattr(args, "duration", None) is not None and key != "duration":
        settings.append(f"--duration {args.duration:g}")
    return f" (with {' '.join(settings)})" if settings else ""


def _interrupted(args) -> str:
    """The one line printed on Ctrl-C: what is kept and how to continue."""
    command = getattr(args, "command", None)
    if command == "learn":
        from primo.analysis.learning.loop import default_out_dir

        out = args.out or str(default_out_dir(args.experiment))
        return _kept_line(out, "roll-outs", f"primo learn {args.experiment}")
    if command == "batch" and getattr(args, "action", None) == "run":
        return _kept_line(_batch_out(args), "cases", f"primo batch run {args.suite}")
    return "primo: interrupted"


def _kept_line(out: str, what: str, rerun: str) -> str:
    """'N finished <what> are kept in <out>/results.jsonl; continue with: <rerun> --resume'."""
    results = os.path.join(out, "results.jsonl")
    done = 0
    if os.path.exists(results):
        with open(results) as handle:
            done = sum(1 for line in handle if line.strip())
    return (
        f"primo: interrupted; {done} finished {what} are kept in {results}; continue "
        f"with: {rerun} --resume --out {out}"
    )


def _batch_out(args) -> str:
    """The results folder of ``primo batch run``: --out, else out/batch/<suite name>."""
    if args.out:
        return str(args.out)
    from primo.analysis.batch.suite import load_suite

    return f"out/batch/{load_suite(args.suite).name}"


def main(argv=None) -> int:
    """Entry point of the ``primo`` console script.

    Exit codes: 0 success, 2 a PrimoError (bad input, a failed simulation: one line naming the
    cause), 130 Ctrl-C, 1 an unexpected exception (a bug: one line, ``PRIMO_TRACEBACK=1``
    shows the traceback).
    """
    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except PrimoError as error:
        print(f"primo: error: {_one_line(error)}{_settings(args, error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted(args), file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `primo list | head`: the reader is gone; say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except Exception as error:  # a bug, not bad input: one line unless asked for more
        if os.environ.get("PRIMO_TRACEBACK"):
            raise
        print(
            f"primo: internal error (please report it): {type(error).__name__}: "
            f"{str(error).splitlines()[0] if str(error) else ''} "
            "(PRIMO_TRACEBACK=1 shows the traceback)",
            file=sys.stderr,
        )
        return 1
