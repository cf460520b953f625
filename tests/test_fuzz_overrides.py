"""Fuzz (hypothesis, seeded): bad overrides of every numeric and list key of every scenario.

For every registered scenario, hypothesis draws a key (every float, int and list field of the
scenario's dataclass, nested ones by their dotted path) and a bad value for it — NaN, ±inf,
negative, zero, huge, a wrong length, a wrong type, out of the joint limits — and runs
``primo simulate SCENARIO --set KEY=VALUE --duration 0.05`` in-process. The run must end in
one of two ways, within :data:`WALL_LIMIT`:

- exit 0 with strict-JSON metrics (no NaN/Infinity; a number that cannot be computed is null
  with a reason) — the value was legal, the run finite;
- exit 2 with one ``primo: error:`` line naming the key (a refused value names it; a run that
  diverged repeats the settings in effect).

Never a traceback, never exit 1, never a hang. The default suite draws 3 values per scenario;
``-m slow`` draws 40 per scenario.
"""

import dataclasses
import json
import os
import signal
import tempfile
import time
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from primo.diagrams.cli import main
from primo.diagrams.config import _dataclass_of
from primo.diagrams.registry import get_scenario, load_scenario, scenario_names

WALL_LIMIT = 120  # [s] per run (the slowest scenario, lwr_priority_swap, builds ≈ 5 s of runs)
DURATION = "0.05"  # [s] simulated per run (the key `duration` itself is fuzzed without it)


def _numeric_keys(schema, obj, path=""):
    """(dotted key, annotation, current value) of every float/int/list field, nested included."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        value, annotation = getattr(obj, f.name), hints[f.name]
        child = _dataclass_of(annotation)
        if child is not None and dataclasses.is_dataclass(value):
            yield from _numeric_keys(child, value, f"{path}{f.name}.")
        elif annotation in (float, int) or typing.get_origin(annotation) is list:
            if isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
                continue  # lists of dataclasses (lwr11 ramps) are not addressable by --set
            yield f"{path}{f.name}", annotation, value


def _bad_values(annotation, value) -> list[str]:
    """YAML texts of bad values for a field (NaN, ±inf, sign, zero, huge, length, type)."""
    common = [".nan", ".inf", "-.inf", "-1", "-1.0e3", "0", "abc", "{x: 1}", "true"]
    if annotation is int:
        return common + ["2.5", "1.0e12"]
    if annotation is float:
        return common + ["1.0e12"]
    n = len(value) if isinstance(value, list) else 0
    nested = n and isinstance(value[0], list)
    item = value[0] if nested else [0.0] * 7
    return common + [
        "[]",
        "[.nan]",
        "[-1.0e6]",
        "[1.0e12]",
        f"[{', '.join(['10.0'] * (len(item) if nested else max(n, 1)))}]",  # out of limits
        f"[{', '.join(['0.1'] * (n + 3))}]",  # wrong length
        "[a, b]",
        "[[1.0], [2.0]]" if not nested else "[1.0, 2.0]",
    ]


def _cases(name: str) -> list[tuple[str, str]]:
    scenario = load_scenario(name)
    cases = []
    for key, annotation, value in _numeric_keys(get_scenario(name).schema, scenario):
        for bad in _bad_values(annotation, value):
            if key == "duration" and bad == "1.0e12":
                continue  # a legal, very long run: it progresses, but not within WALL_LIMIT
            cases.append((key, bad))
    return cases


CASES = {name: _cases(name) for name in scenario_names()}


class _Timeout(BaseException):  # not an Exception: the CLI's catch-all must not swallow it
    pass


def _alarm(signum, frame):
    raise _Timeout


def run_bad_override(name: str, key: str, value: str) -> None:
    """Runs one fuzzed override and asserts the outcome contract of the module docstring."""
    with tempfile.TemporaryDirectory(prefix="primo-fuzz-") as folder:
        _run_in(Path(folder), name, key, value)


def _run_in(out_dir: Path, name: str, key: str, value: str) -> None:
    import contextlib
    import io

    argv = ["simulate", name, "--set", f"{key}={value}", "--out", str(out_dir), "--no-progress"]
    if key != "duration":
        argv += ["--duration", DURATION]
    stderr = io.StringIO()
    start = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(WALL_LIMIT)
    try:
        with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except _Timeout:
        pytest.fail(f"{name} --set {key}={value}: still running after {WALL_LIMIT} s")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    err = stderr.getvalue().strip()
    if os.environ.get("PRIMO_FUZZ_LOG"):  # outcome counts for a report (one JSON line per run)
        with open(os.environ["PRIMO_FUZZ_LOG"], "a") as log:
            record = {"scenario": name, "key": key, "value": value, "exit": code}
            record.update(seconds=round(time.perf_counter() - start, 2), error=err[:300])
            log.write(json.dumps(record) + "\n")
    assert code in (0, 2), f"{name} --set {key}={value}: exit {code}: {err}"
    if code == 0:

        def refuse(constant):
            raise ValueError(f"metrics.json holds {constant}")

        json.loads((out_dir / "metrics.json").read_text(), parse_constant=refuse)
    else:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("primo: error: "), err
        assert key.split(".")[-1] in lines[0], f"{name} --set {key}={value}: {lines[0]}"


def _fuzz(name, examples):
    @settings(
        max_examples=examples,
        derandomize=True,  # seeded: the same draws on every run and machine
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
    @given(case=st.sampled_from(CASES[name]))
    def run(case):
        run_bad_override(name, *case)

    run()


@pytest.mark.parametrize("name", scenario_names())
def test_fuzz_bad_overrides(name):
    """Three seeded bad overrides per scenario: a finite run or one line naming the key."""
    _fuzz(name, examples=3)


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario_names())
def test_fuzz_bad_overrides_long(name):
    """Forty seeded bad overrides per scenario (``make test-slow``; PRIMO_FUZZ_EXAMPLES=N more)."""
    _fuzz(name, examples=int(os.environ.get("PRIMO_FUZZ_EXAMPLES", "40")))


def test_every_scenario_has_fuzz_cases():
    """Each registered scenario contributes keys, so no scenario escapes the fuzz."""
    for name, cases in CASES.items():
        assert len(cases) >= 10, name
