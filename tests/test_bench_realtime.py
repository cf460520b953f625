"""The real-time breakdown benchmark (``primo.analysis.bench.realtime``) in its quick mode.

No timed assertion: the checks are bookkeeping (the parts sum to the total, in-run timings fit
inside the run) and equalities of results (the replay reproduces the closed loop's plant state;
the timing wrappers change no signal of the scenario).
"""

import json

import numpy as np
import pytest

from primo.analysis.bench.realtime import (
    CASES,
    bench_realtime_case,
    format_realtime,
)
from primo.diagrams.cli import main
from primo.diagrams.registry import get_scenario, load_scenario
from primo.diagrams.simulate import SimulateBuilt

SUM_RTOL = 1e-12  # plant + controller + rest = total (floating-point bookkeeping only)


def test_quick_run_splits_the_total(capsys):
    """Every case: the parts sum to the wall time, in-run timings fit in it, the replay is exact.

    Run as ``primo bench realtime --quick --json`` (the CLI path; its JSON is the results).
    """
    assert main(["bench", "realtime", "--quick", "--json"]) == 0
    results = json.loads(capsys.readouterr().out)["realtime"]
    assert "AMD" in results["machine"] or "cores" in results["machine"]  # CPU and load printed
    assert [(c["scenario"], c["plant_time_step_s"]) for c in results["cases"]] == list(CASES)
    for case in results["cases"]:
        total = case["wall_s"]
        parts = case["plant_s"] + case["controller_s"] + case["rest_s"]
        assert parts == pytest.approx(total, rel=SUM_RTOL)
        rest = case["rest_parts"]
        assert sum(rest.values()) == pytest.approx(case["rest_s"], rel=SUM_RTOL, abs=1e-15)
        # Exclusive times measured inside the run cannot exceed the run's wall time.
        assert 0.0 < case["controller_s"] <= case["timed_in_run_s"] <= total
        assert case["plant_s"] > 0.0
        assert case["counts"]["controller_ticks"] >= case["counts"]["steps"]
        # The plant alone, driven by the recorded torques, ends in the closed loop's state.
        assert case["replay_state_error"] <= 1e-12
        assert case["controller_tick_path"] == "fused"
    assert "anymal_circle" in format_realtime(results)


@pytest.mark.parametrize("name, step", [("hand_box_circle", 0.005), ("anymal_circle", 0.0025)])
def test_timing_changes_no_result(name, step):
    """The timed run's final plant state equals an untimed run's (exactly): timing is inert."""
    duration = 0.05
    timed = bench_realtime_case(name, step, duration)
    scenario = load_scenario(name, [f"time_step={step}", "logger.rerun=false"])
    scenario.duration = duration
    built = get_scenario(name).build(scenario)
    simulator, _ = SimulateBuilt(built, duration)
    plant = built.plant
    context = plant.GetMyContextFromRoot(simulator.get_context())
    np.testing.assert_array_equal(timed["final_state"], plant.GetPositionsAndVelocities(context))
    assert timed["replay_state_error"] == 0.0
