"""What ``primo bench`` prints: the machine line, the aligned tables and the ``--json`` document."""

import json
import os
import re

import numpy as np
import pytest

from primo.analysis.bench import runner as bench
from primo.analysis.bench.runner import format_table, result_rows
from primo.analysis.machine import cpu_model, machine_description, openblas_kernels
from primo.diagrams.cli import main


def test_machine_description_names_cpu_cores_and_openblas_kernel():
    """The description holds the CPU model, the core count and each loaded OpenBLAS's kernel."""
    description = machine_description()
    assert cpu_model() and cpu_model() in description
    assert f"{os.cpu_count()} cores" in description
    kernels = openblas_kernels()
    assert kernels, "numpy and scipy wheels bundle OpenBLAS: its kernel must be found"
    for kernel in kernels.values():
        assert kernel and "OpenBLAS kernel" in description and kernel in description


def test_cpu_model_matches_proc_cpuinfo():
    """On Linux the model is /proc/cpuinfo's first "model name" line, verbatim."""
    with open("/proc/cpuinfo") as handle:
        names = [line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")]
    assert cpu_model() == names[0]


SYNTHETIC = {
    "cases": [
        {"D": 7, "K": 3, "psi": "strict", "median_us": 34.36100007547793, "speedup": 21.8333}
    ],
    "growth": {"K": [1, 2], "median_us": [15.04999, 30.1], "r2": 0.987654321},
    "sim": {"wall_time_s": 0.123456789, "realtime_factor": 4.56789, "goal_sims_per_s": 12345.678},
    "summary": {
        "tick_median_us": {"value": 140.04, "target": 150.0, "met": True},
        "hand_realtime_factor": {"value": 4.2, "target": 5.0, "met": False},
    },
    "repeats": 3000,
}


def test_result_rows_have_units_rounded_values_targets_and_case_identifiers():
    """Leaves become rows: unit from the key, 4 significant digits, the case's D/K/psi, targets."""
    rows = result_rows("bench", SYNTHETIC)
    assert rows == [
        ("bench", "D=7 K=3 psi=strict", "median", "34.36", "µs", "", ""),
        ("bench", "D=7 K=3 psi=strict", "speedup", "21.83", "×", "", ""),
        ("bench", "growth K=1", "median", "15.05", "µs", "", ""),
        ("bench", "growth K=2", "median", "30.1", "µs", "", ""),
        ("bench", "growth", "r2", "0.9877", "", "", ""),
        ("bench", "sim", "wall_time", "0.1235", "s", "", ""),
        ("bench", "sim", "realtime_factor", "4.568", "×", "", ""),
        ("bench", "sim", "goal_sims_per_s", "12346", "/s", "", ""),
        ("bench", "summary", "tick_median", "140", "µs", "≤ 150", "yes"),
        ("bench", "summary", "hand_realtime_factor", "4.2", "×", "≥ 5", "no"),
        ("bench", "-", "repeats", "3000", "", "", ""),
    ]


def test_format_table_puts_every_cell_at_the_header_column_positions():
    """Each line splits at the rule's column spans into its cells; values are right-aligned."""
    rows = result_rows("bench", SYNTHETIC)
    lines = format_table(rows).splitlines()
    header, rule, body = lines[0], lines[1], lines[2:]
    spans = [(m.start(), m.end()) for m in re.finditer("-+", rule)]
    assert [header[a:b].strip() for a, b in spans] == [
        "benchmark", "case", "quantity", "value", "unit", "target", "met"
    ]  # fmt: skip
    assert len(body) == len(rows)
    value_end = spans[3][1]
    for line, row in zip(body, rows):
        padded = line.ljust(len(rule))
        assert tuple(padded[a:b].strip() for a, b in spans) == row
        assert all(padded[b : b + 2] == "  " for _, b in spans[:-1])  # gaps between columns
        assert padded[value_end - 1] != " "  # numbers end at the column's right edge
    # Without targets the target/met columns are left out.
    assert format_table(result_rows("bench", SYNTHETIC["sim"])).splitlines()[0].split() == [
        "benchmark", "case", "quantity", "value", "unit"
    ]  # fmt: skip


def _strict_loads(text: str):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_bench_controller_json_prints_one_strict_json_document(capsys):
    """``primo bench controller --json``: stdout is only the results as strict JSON."""
    assert main(["bench", "controller", "--repeats", "50", "--json"]) == 0
    out = capsys.readouterr().out
    results = _strict_loads(out)
    assert results["machine"].startswith(f"{cpu_model()}, {os.cpu_count()} cores")
    tick = results["controller_tick"]
    assert tick["repeats"] == 50 and 0 < tick["median_us"] <= tick["p99_us"]


def test_bench_json_keeps_benchmark_prints_off_stdout_and_nan_as_null(capsys, monkeypatch):
    """A benchmark's own prints go to stderr; NaN becomes null, named under ``missing``."""

    def noisy_tick(repeats):
        print("progress line of a sub-benchmark")
        return {"median_us": float("nan"), "p99_us": 1.0, "repeats": repeats}

    monkeypatch.setattr(bench, "bench_controller_tick", noisy_tick)
    results = bench.run_bench("controller", repeats=7, as_json=True)
    captured = capsys.readouterr()
    document = _strict_loads(captured.out)
    assert document["controller_tick"] == {"median_us": None, "p99_us": 1.0, "repeats": 7}
    assert "controller_tick.median_us" in document["missing"]
    assert "progress line" in captured.err and "progress line" not in captured.out
    assert np.isnan(results["controller_tick"]["median_us"])  # the returned dict is untouched


def test_bench_prints_the_machine_line_first_then_one_table(capsys, monkeypatch):
    """Without ``--json``: the machine line, the benchmark's title and its aligned table."""
    monkeypatch.setattr(
        bench, "bench_controller_tick", lambda repeats: {"median_us": 42.123456, "repeats": 7}
    )
    bench.run_bench("controller", repeats=7)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"machine: {cpu_model()}, {os.cpu_count()} cores")
    assert lines[2].startswith("controller_tick: ") and lines[3].split()[:4] == [
        "benchmark", "case", "quantity", "value"
    ]  # fmt: skip
    assert lines[5].split() == ["controller_tick", "-", "median", "42.12", "µs"]


def _positive_finite(values) -> bool:
    return all(np.isfinite(v) and v > 0 for v in values)


def test_bench_dynghc_quick_runs_every_case_and_the_growth_fit(capsys):
    """``primo bench dynghc --quick``: all 9 (D, K, Ψ) cases and both K-growth fits, timed."""
    assert main(["bench", "dynghc", "--quick", "--repeats", "3", "--json"]) == 0
    result = _strict_loads(capsys.readouterr().out)["dynghc"]
    cases = result["cases"]
    assert {(c["D"], c["K"], c["psi"]) for c in cases} == {
        (D, K, psi) for D, K in ((7, 3), (18, 4), (34, 4))
        for psi in ("strict", "soft", "soft_new_order")
    }  # fmt: skip
    assert _positive_finite(c["median_us"] for c in cases)
    assert _positive_finite(c["literal_median_us"] for c in cases)
    for c in cases:  # the speed-up is the ratio of the two medians it is reported with
        assert c["speedup"] == pytest.approx(c["literal_median_us"] / c["median_us"], rel=1e-9)
    assert result["repeats"] == 3 and set(result["growth_D18"]) == {"strict", "soft"}
    assert result["growth_D18"]["soft"]["K"] == list(range(1, 9))


def test_bench_pidc_quick_reports_every_target(capsys):
    """``primo bench pidc --quick``: projection, tick and both real-time factors with verdicts."""
    assert main(["bench", "pidc", "--quick", "--repeats", "5", "--json"]) == 0
    result = _strict_loads(capsys.readouterr().out)["pidc"]
    from primo.analysis.bench.pidc import TARGETS

    assert set(result["summary"]) == set(TARGETS)
    for name, entry in result["summary"].items():
        assert entry["target"] == TARGETS[name] and entry["value"] > 0
        better = entry["value"] >= entry["target"] if "factor" in name else (
            entry["value"] <= entry["target"])  # fmt: skip
        assert entry["met"] == better
    assert result["hand_box_circle_realtime"]["simulated_s"] == pytest.approx(0.2)
    assert result["hand_controller_tick"]["repeats"] == 5


def test_bench_learn_quick_times_one_and_two_workers(capsys):
    """``primo bench learn --quick``: goal simulations per second in-process and on 2 workers."""
    assert main(["bench", "learn", "--quick", "--json"]) == 0
    result = _strict_loads(capsys.readouterr().out)["learn"]
    assert set(result) == {"1", "2"}
    for entry in result.values():
        assert entry["goal_sims"] > 0
        assert entry["goal_sims_per_s"] == pytest.approx(
            entry["goal_sims"] / entry["wall_time_s"], rel=1e-9
        )
    assert "2 worker" in result["2"]["evaluator"] or "pool" in result["2"]["evaluator"]


def test_bench_forest_and_demo_quick_run(capsys):
    """``primo bench forest`` and ``demo --quick`` run and report positive timings."""
    assert main(["bench", "forest", "--repeats", "5", "--json"]) == 0
    forest = _strict_loads(capsys.readouterr().out)["forest"]
    models = {k: v for k, v in forest.items() if isinstance(v, dict)}
    assert {"lwr_hand", "anymal"} <= set(models)
    for entry in models.values():
        assert _positive_finite([entry["forest_kernel_median_us"], entry["drake_calls_median_us"]])
        assert entry["speedup"] == pytest.approx(
            entry["drake_calls_median_us"] / entry["forest_kernel_median_us"], rel=1e-9
        )
    assert main(["bench", "demo", "--quick", "--json"]) == 0
    demo = _strict_loads(capsys.readouterr().out)["demo"]
    for case in ("no_recording", "with_rerun"):
        entry = demo[case]
        assert entry["sim_time_s"] == pytest.approx(0.2) and entry["realtime_factor"] > 0
    # The step breakdown: the parts are differences of nested variants, so they add up to the
    # full loop's time per step by construction; the real-time factor is 1 ms over it.
    breakdown = demo["step_breakdown"]
    parts = ("plant_us", "controller_us", "ruckig_us", "changing_references_us", "loggers_us")
    assert sum(breakdown[key] for key in parts) == pytest.approx(breakdown["total_us"], rel=1e-9)
    assert _positive_finite([breakdown["plant_us"], breakdown["total_us"]])
    assert _positive_finite([breakdown["ruckig_us"], breakdown["controller_tick_us"]])
    assert breakdown["realtime_factor"] == pytest.approx(
        breakdown["time_step_s"] * 1e6 / breakdown["total_us"], rel=1e-9
    )


def test_bench_refuses_a_repeat_count_below_one(capsys):
    """``--repeats 0`` would time nothing (a NaN median): one line naming the option, exit 2."""
    assert main(["bench", "controller", "--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_bench_batch_quick_times_one_and_two_workers(capsys):
    """``primo bench batch --quick``: a 3-case suite on 1 and 2 workers, the ratios consistent.

    speedup = median 1-worker wall / median 2-worker wall; the overhead fraction is built +
    metrics time over the cases' wall time (the journal's own columns).
    """
    assert main(["bench", "batch", "--quick", "--json"]) == 0
    result = _strict_loads(capsys.readouterr().out)["batch"]
    one, two = result["workers_1"]["wall_time_s"], result["workers_2"]["wall_time_s"]
    assert _positive_finite([one, two]) and result["repeats"] == 1
    assert result["speedup"] == pytest.approx(one / two, rel=1e-12)
    case = result["per_case"]
    work = case["build_s"] + case["simulate_s"] + case["metrics_s"]
    assert case["overhead_fraction"] == pytest.approx(
        (case["build_s"] + case["metrics_s"]) / work, rel=1e-9
    )
    assert result["startup_s"] == pytest.approx(one - work, rel=1e-9)


def test_bench_soft_quick_times_the_coman_ticks(capsys):
    """``primo bench soft --quick``: compiled and class ticks of both COMAN controllers (11 DOF)."""
    assert main(["bench", "soft", "--quick", "--repeats", "40", "--json"]) == 0
    result = _strict_loads(capsys.readouterr().out)["soft"]
    names, paths = ("coman_force", "coman_tracking"), ("compiled", "classes")
    assert set(result) == {f"{name}_{path}" for name in names for path in paths}
    for key, entry in result.items():
        assert entry["dof"] == 11 and entry["compiled"] == key.endswith("compiled")
        assert _positive_finite([entry["median_us"], entry["p99_us"]])
