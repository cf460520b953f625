"""Breaking-point searches (primo.analysis.batch.bisect): rounds, brackets, resume, determinism."""

import pytest

from primo.analysis.batch import bisect as batch_bisect
from primo.analysis.batch import run as batch_run
from primo.analysis.batch.suite import BatchCase, BatchSuite, BreakingPoint, Criterion, check_suite
from primo.systems.core.errors import ConfigError


def _case(survives=0.0, fails=1.0, tolerance=0.01, points=2, rounds=6, **kwargs):
    return BatchCase(
        id="search",
        scenario="lwr_joint_motion",
        duration=0.1,
        success=[Criterion(metric="final_error", max=1.0)],
        breaking_point=BreakingPoint(
            parameter="joint_pd.kp_scale",
            survives=survives,
            fails=fails,
            tolerance=tolerance,
            points_per_round=points,
            max_rounds=rounds,
        ),
        **kwargs,
    )


def _fake(succeeds, calls):
    """A run_case stand-in: success decided by ``succeeds(value)``; no simulation."""

    def run(case):
        (value,) = case["parameters"].values()
        calls.append((case["id"], value))
        ok = succeeds(value)
        return {
            "case": case["id"], "scenario": case["scenario"], "status": "ok", "error": "",
            "overrides": case["overrides"],
            "parameters": case["parameters"], "metrics": {"final_error": 0.0 if ok else 2.0},
            "success": ok, "unmet": [] if ok else ["final_error"], "wall_time": 0.0,
        }  # fmt: skip

    return run


def test_search_brackets_a_threshold_to_the_tolerance(tmp_path, monkeypatch):
    """A threshold at 0.37 in [0, 1], 2 points a round: (1/3)^k shrinking, 0.37 stays inside.

    Round 0 runs the two ends; each round then two interior points, so 4 rounds give a
    bracket of 1/81 ≈ 0.0123 and the 5th one 1/243 < 0.01 = tolerance: 2 + 5·2 = 12 runs.
    """
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v < 0.37, calls))
    case = _case()
    rows = batch_run.RunBatch(BatchSuite(name="s", cases=[case]), tmp_path)
    result = batch_bisect.breaking_point(case, rows)
    assert result["finished"] and result["bracket_ok"] and result["monotone"]
    assert result["survives"] < 0.37 <= result["fails"]
    assert result["width"] == pytest.approx(3.0**-5, rel=1e-12)
    assert result["width"] <= 0.01 < result["width"] * 3
    assert (result["rounds"], result["evaluations"], len(calls)) == (5, 12, 12)
    assert [c[0] for c in calls[:4]] == [
        "search/bisect/r00p0", "search/bisect/r00p1", "search/bisect/r01p0", "search/bisect/r01p1"
    ]  # fmt: skip
    assert [c[1] for c in calls[2:4]] == pytest.approx([1 / 3, 2 / 3], rel=1e-15)
    assert rows[2]["overrides"] == ["joint_pd.kp_scale=0.3333333333333333"]
    assert len(rows) == 12 and {r["case"] for r in rows} == {c[0] for c in calls}


def test_search_runs_towards_a_negative_fault_and_stops_after_max_rounds(tmp_path, monkeypatch):
    """From survives 0 to fails −1.84 (a mass underestimate): the bracket moves down.

    Three points a round, two rounds at most: the bracket is 1.84 / 16 wide.
    """
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v > -0.97, calls))
    case = _case(survives=0.0, fails=-1.84, tolerance=0.0, points=3, rounds=2)
    rows = batch_run.RunBatch(BatchSuite(name="s", cases=[case]), tmp_path)
    result = batch_bisect.breaking_point(case, rows)
    assert result["fails"] <= -0.97 < result["survives"] <= 0.0
    assert result["width"] == pytest.approx(1.84 / 16, rel=1e-12)  # (3 + 1)² = 16
    assert (result["rounds"], len(calls)) == (2, 2 + 2 * 3)


def test_resumed_search_runs_only_the_missing_points_and_ends_the_same(tmp_path, monkeypatch):
    """A journal cut after 5 rows: --resume re-derives the rounds and runs the other 7."""
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v < 0.37, calls))
    suite = BatchSuite(name="s", cases=[_case()])
    full = batch_run.RunBatch(suite, tmp_path / "a")
    journal = (tmp_path / "a" / batch_run.RESULTS).read_text().splitlines()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / batch_run.RESULTS).write_text("\n".join(journal[:5]) + "\n")
    calls.clear()
    resumed = batch_run.RunBatch(suite, tmp_path / "b", resume=True)
    assert len(calls) == 7
    assert batch_bisect.breaking_point(suite.cases[0], resumed) == batch_bisect.breaking_point(
        suite.cases[0], full
    )


def test_a_non_monotone_round_is_reported_and_the_first_crossing_kept(tmp_path, monkeypatch):
    """Success below 0.3 and again in (0.6, 0.7): round 1 (1/3, 2/3) sees fail then success."""
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v < 0.3 or 0.6 < v < 0.7, calls))
    case = _case(rounds=1)
    result = batch_bisect.breaking_point(
        case, batch_run.RunBatch(BatchSuite(name="s", cases=[case]), tmp_path)
    )
    assert not result["monotone"]
    assert (result["survives"], result["fails"]) == pytest.approx((0.0, 1 / 3), rel=1e-15)


def test_a_bracket_whose_ends_do_not_bracket_runs_no_search(tmp_path, monkeypatch):
    """Both ends succeed: bracket_ok False after round 0; nothing more runs."""
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: True, calls))
    case = _case()
    result = batch_bisect.breaking_point(
        case, batch_run.RunBatch(BatchSuite(name="s", cases=[case]), tmp_path)
    )
    assert result["bracket_ok"] is False and result["finished"] and len(calls) == 2


def test_search_points_do_not_depend_on_the_workers(tmp_path, monkeypatch):
    """The same search on 1 and 2 local workers: the same run ids, values and outcomes.

    Real runs of lwr_joint_motion (0.1 s): the points come from the suite, not the pool.
    """
    case = BatchCase(
        id="segment",
        scenario="lwr_joint_motion",
        duration=0.1,
        success=[Criterion(metric="duration", max=0.05)],  # never met: every run fails
        breaking_point=BreakingPoint(
            parameter="motion.segment_duration", survives=0.5, fails=1.5, max_rounds=1
        ),
    )
    suite = BatchSuite(name="s", cases=[case])
    one = batch_run.RunBatch(suite, tmp_path / "one", workers=1)
    # Both ends fail here, so the bracket is refused after round 0 on either pool.
    two = batch_run.RunBatch(suite, tmp_path / "two", workers=2)
    strip = [(r["case"], r["parameters"], r["status"], r["success"]) for r in one]
    assert strip == [(r["case"], r["parameters"], r["status"], r["success"]) for r in two]
    assert batch_bisect.breaking_point(case, one)["bracket_ok"] is False


@pytest.mark.parametrize(
    "change, match",
    [
        ({"survives": 1.0, "fails": 1.0}, "ends are equal"),
        ({"fails": float("nan")}, "must be finite"),
        ({"tolerance": -1.0}, "tolerance must be"),
        ({"points_per_round": 0}, "points_per_round"),
    ],
)
def test_bad_breaking_points_are_refused_naming_the_case(change, match):
    """Equal or non-finite ends, a negative tolerance, no points: ConfigError naming the case."""
    case = _case()
    for key, value in change.items():
        setattr(case.breaking_point, key, value)
    with pytest.raises(ConfigError, match=match) as error:
        check_suite(BatchSuite(name="s", cases=[case]))
    assert "'search'" in str(error.value)


def test_a_search_with_random_parameters_or_without_criteria_is_refused():
    """A search varies one key and needs success criteria to decide each point."""
    from pydrake.common.schema import Uniform

    case = _case(parameters={"motion.segment_duration": Uniform(0.5, 1.0)})
    with pytest.raises(ConfigError, match="searches one key"):
        check_suite(BatchSuite(name="s", cases=[case]))
    case = _case()
    case.success = []
    with pytest.raises(ConfigError, match="needs success criteria"):
        check_suite(BatchSuite(name="s", cases=[case]))


def test_a_list_key_is_searched_as_one_value_for_every_element(tmp_path, monkeypatch):
    """as_list: the override sets ``key=[value]`` (planar4_ghc's controller_mass_error)."""
    calls = []
    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v < 0.5, calls))
    case = _case(rounds=1)
    case.breaking_point.as_list = True
    rows = batch_run.RunBatch(BatchSuite(name="s", cases=[case]), tmp_path)
    assert rows[1]["overrides"] == ["joint_pd.kp_scale=[1.0]"]


SEARCH_YAML = """
name: search
cases:
- id: search
  scenario: lwr_joint_motion
  duration: 0.1
  breaking_point: {parameter: motion.segment_duration, survives: 0.0, fails: 1.0,
                   tolerance: 0.05, points_per_round: 2, max_rounds: 6}
  success:
  - {metric: final_error, max: 1.0}
"""


def test_show_prints_the_breaking_point_and_the_report_has_its_section(
    tmp_path, monkeypatch, capsys
):
    """`primo batch show --suite … --report …`: the bracket in one line and in report.html."""
    from primo.analysis.batch.suite import load_suite
    from primo.diagrams.cli import main

    monkeypatch.setattr(batch_run, "run_case", _fake(lambda v: v < 0.37, []))
    path = tmp_path / "search.yaml"
    path.write_text(SEARCH_YAML)
    rows = batch_run.RunBatch(load_suite(path), tmp_path / "out")
    expected = batch_bisect.breaking_point(load_suite(path).cases[0], rows)
    assert expected["width"] <= 0.05 and expected["survives"] < 0.37 <= expected["fails"]
    capsys.readouterr()
    page = tmp_path / "report.html"
    assert main(["batch", "show", str(tmp_path / "out"), "--suite", str(path),
                 "--report", str(page)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    line = (
        f"breaking point search: motion.segment_duration survives {expected['survives']:.6g}, "
        f"fails {expected['fails']:.6g} ({expected['evaluations']} runs, 3 rounds)"
    )
    assert line in printed
    text = page.read_text()
    assert "Breaking points" in text and f"{expected['survives']:.6g}" in text
