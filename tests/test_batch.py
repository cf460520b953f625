"""Batch regression simulations: suites, runs (one row per case, resumable), golden metrics."""

import json

import pytest
import yaml

from primo.analysis.batch import compare as batch_compare
from primo.analysis.batch import run as batch_run
from primo.analysis.batch.suite import BatchCase, BatchSuite, check_suite, expand_cases, load_suite
from primo.diagrams.cli import main
from primo.diagrams.registry import scenario_names
from primo.systems.core.errors import ConfigError

MINI = BatchSuite(
    name="mini",
    cases=[
        BatchCase(id="planar4", scenario="planar4_ghc", duration=0.3),
        BatchCase(id="bad", scenario="planar4_ghc", duration=0.3, overrides=["nope=1"]),
        BatchCase(id="lwr", scenario="lwr_joint_motion", duration=0.3),
    ],
)


def test_regression_and_full_suites_have_every_registered_scenario():
    """A scenario registered but missing from `regression` or `full` fails here (and vice versa)."""
    suite = load_suite("regression")
    assert sorted({c.scenario for c in suite.cases}) == sorted(scenario_names())
    assert all(0 < c.duration <= 1.0 for c in suite.cases)  # short: inside make test's budget
    full = load_suite("full")
    assert sorted(c.scenario for c in full.cases) == sorted(scenario_names())
    assert all(c.duration == 0.0 for c in full.cases)  # each scenario's own (full) length


@pytest.mark.parametrize(
    "case, match",
    [
        (BatchCase(id="", scenario="planar4_ghc"), "needs an id"),
        (BatchCase(id="a", scenario="nope"), "unknown scenario 'nope'"),
        (BatchCase(id="a", scenario="planar4_ghc", duration=-1.0), "duration must be"),
        (BatchCase(id="a", scenario="planar4_ghc", timeout=float("nan")), "timeout must be"),
    ],
)
def test_bad_cases_are_refused_by_name(case, match):
    """Each invalid case field raises ConfigError naming the case and the key."""
    with pytest.raises(ConfigError, match=match):
        check_suite(BatchSuite(name="s", cases=[case]))


def test_duplicate_ids_unknown_suites_and_keys_are_refused(tmp_path):
    """Two cases with one id, an unknown suite name, an unknown YAML key: ConfigError."""
    case = BatchCase(id="a", scenario="planar4_ghc")
    with pytest.raises(ConfigError, match="duplicate case id 'a'"):
        check_suite(BatchSuite(name="s", cases=[case, case]))
    with pytest.raises(ConfigError, match="unknown batch suite 'nope'"):
        load_suite("nope")
    path = tmp_path / "s.yaml"
    path.write_text("name: s\ncases:\n- {id: a, scenario: planar4_ghc, durations: 1}\n")
    with pytest.raises(ConfigError, match="durations"):
        load_suite(path)


@pytest.fixture(scope="module")
def mini_run(tmp_path_factory):
    """The mini suite run once in-process: one ok planar4, one bad override, one ok lwr."""
    out = tmp_path_factory.mktemp("batch")
    return out, batch_run.RunBatch(MINI, out)


def test_each_case_gets_a_row_and_a_bad_case_does_not_stop_the_batch(mini_run):
    """Rows in suite order; the bad override is 'failed' with its ConfigError; provenance."""
    out, rows = mini_run
    assert [r["case"] for r in rows] == ["planar4", "bad", "lwr"]
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert "ConfigError" in rows[1]["error"] and "nope" in rows[1]["error"]
    assert rows[2]["metrics"]["final_error"] > 0 and rows[2]["wall_time"] > 0
    assert rows[0]["provenance"]["drake"] != "unknown" and len(rows[0]["provenance"]["commit"]) >= 7
    journal = batch_run.read_rows(out)  # as they finished: the same three rows
    assert sorted(r["case"] for r in journal) == sorted(r["case"] for r in rows)


def test_results_are_parquet_with_a_column_per_metric(mini_run):
    """results.parquet: one row per case, metric.<name> columns, the provenance columns."""
    import pyarrow.parquet as pq

    out, rows = mini_run
    table = pq.read_table(out / batch_run.PARQUET).to_pylist()
    assert [r["case"] for r in table] == ["planar4", "bad", "lwr"]
    assert table[2]["metric.final_error"] == pytest.approx(rows[2]["metrics"]["final_error"])
    assert table[1]["metric.final_error"] is None and table[0]["provenance.cpu"]


def test_resume_runs_only_the_missing_cases(mini_run, tmp_path, monkeypatch):
    """A journal cut after two cases (and a half-written line): --resume runs the third only.

    Without --resume an existing journal is refused.
    """
    out, rows = mini_run
    lines = (out / batch_run.RESULTS).read_text().splitlines()
    kept = [line for line in lines if json.loads(line)["case"] != "lwr"]
    (tmp_path / batch_run.RESULTS).write_text("\n".join(kept) + '\n{"case": "lw')
    ran = []
    original = batch_run.run_case
    monkeypatch.setattr(
        batch_run, "run_case", lambda case: ran.append(case["id"]) or original(case)
    )
    with pytest.raises(ConfigError, match="--resume"):
        batch_run.RunBatch(MINI, tmp_path)
    resumed = batch_run.RunBatch(MINI, tmp_path, resume=True)
    assert ran == ["lwr"] and [r["status"] for r in resumed] == ["ok", "failed", "ok"]
    assert resumed[2]["metrics"] == pytest.approx(rows[2]["metrics"], rel=1e-12)


def test_a_case_over_its_time_limit_is_a_timeout():
    """Timeout = 0.05 s on a 3 s simulation: status 'timeout', the batch goes on."""
    slow = BatchCase(id="slow", scenario="lwr_joint_motion", duration=3.0, timeout=0.05)
    row = batch_run.run_case(batch_run._run_dict(expand_cases(BatchSuite(cases=[slow]))[0]))
    assert row["status"] == "timeout" and "0.05 s" in row["error"]


def test_a_case_over_its_time_limit_is_a_timeout_in_a_worker_thread_too():
    """A timeout in a thread (as on Dask, where SIGALRM cannot be armed) is a timeout.

    The simulator's wall-time monitor stops a 60 s simulation (≥ 10 s of wall time at the
    demo's real-time factor of ≤ 6) with a 0.5 s limit, status
    'timeout', within a few steps of the limit (build ≈ 0.1 s: it stops mid-simulation).
    """
    import threading

    slow = BatchCase(id="slow", scenario="lwr_joint_motion", duration=60.0, timeout=0.5)
    task = batch_run._run_dict(expand_cases(BatchSuite(cases=[slow]))[0])
    result = {}
    thread = threading.Thread(target=lambda: result.update(batch_run.run_case(task)))
    thread.start()
    thread.join(timeout=60)
    assert not thread.is_alive()
    assert result["status"] == "timeout" and "0.5 s wall-time limit" in result["error"]
    # The monitor (not SIGALRM) ended it, mid-simulation:
    reached = float(result["error"].split("stopped at t = ")[1].split(" s")[0])
    assert 0.0 < reached < 60.0


def test_a_wall_time_limit_applies_to_its_own_thread_only():
    """A limit set in one thread leaves another thread's simulations alone, and ends."""
    import threading

    from primo.diagrams.wall_time import CheckWallTimeLimit, WallTimeLimit
    from primo.systems.core.errors import WallTimeExceeded

    seen = []
    with WallTimeLimit(1e-9):
        with pytest.raises(WallTimeExceeded, match="1e-09 s wall-time limit"):
            CheckWallTimeLimit()
        other = threading.Thread(target=lambda: seen.append(CheckWallTimeLimit()))
        other.start()
        other.join()
    assert seen == [None]
    CheckWallTimeLimit()  # the limit ended with its block


def test_bless_then_compare_passes_and_a_moved_metric_fails(mini_run, tmp_path, capsys):
    """Bless → compare is clean (exit 0); a moved golden value or a missing case is not.

    A golden error lowered by 1e-4 relative (so the run's is higher: worse) is a regression
    (exit 1), shown in the table and report.md; so is a golden case missing from the results.
    """
    out, _ = mini_run
    golden = tmp_path / "golden.yaml"
    assert main(["batch", "bless", str(out), "--to", str(golden)]) == 0
    assert main(["batch", "compare", str(golden), str(out)]) == 0
    data = yaml.safe_load(golden.read_text())
    data["cases"]["lwr"]["metrics"]["final_error"] *= 1 - 1e-4
    data["cases"]["ghost"] = {"scenario": "planar4_ghc", "status": "ok", "metrics": {}}
    golden.write_text(yaml.safe_dump(data))
    capsys.readouterr()
    assert main(["batch", "compare", str(golden), str(out)]) == 1
    printed = capsys.readouterr().out
    assert "final_error" in printed and "REGRESSION" in printed and "ghost" in printed
    assert "2 regression(s)" in (out / "report.md").read_text()


def test_compare_tolerance_is_atol_plus_rtol_times_the_golden_value():
    """|now − golden| ≤ atol + rtol |golden|: inside passes, outside fails; ∞ must stay ∞."""
    golden = {
        "cases": {"c": {"scenario": "s", "status": "ok", "metrics": {"m": 2.0, "t": float("inf")}}}
    }
    row = {"case": "c", "status": "ok", "metrics": {"m": 2.0 + 1.9e-6, "t": float("inf")}}
    result = batch_compare.compare_rows(golden, [row], rtol=1e-6, atol=0.0)
    assert [c.ok for c in result] == [True, True, True]
    row["metrics"]["m"] = 2.0 + 2.1e-6
    row["metrics"]["t"] = 3.0
    assert [c.ok for c in batch_compare.compare_rows(golden, [row], rtol=1e-6, atol=0.0)] == [
        True, False, False
    ]  # fmt: skip


def _one_metric(golden_value, now, scenario="lwr_joint_motion", metric="final_error"):
    golden = {"cases": {"c": {"scenario": scenario, "status": "ok",
                              "metrics": {metric: golden_value}}}}  # fmt: skip
    row = {"case": "c", "status": "ok", "metrics": {metric: now}}
    return batch_compare.compare_rows(golden, [row])[1]


def test_compare_reads_a_change_by_the_declared_direction_and_tolerance():
    """final_error (rad, higher is worse, rtol 1e-6 + atol 1e-9): its declared spec decides.

    Within the tolerance: ok; lower by more: improved (not a failure); higher: REGRESSION.
    `kept_contact` (exact, lower is worse): any drop fails, a rise is an improvement.
    A metric no spec covers is compared two-sided and marked undeclared.
    """
    from primo.diagrams.metric_spec import FindMetricSpec
    from primo.diagrams.registry import get_scenario

    spec = FindMetricSpec(get_scenario("lwr_joint_motion").metric_specs, "final_error")
    assert (spec.unit, spec.regression, spec.rtol, spec.atol) == ("rad", "higher", 1e-6, 1e-9)
    tolerance = 1e-9 + 1e-6 * 0.01
    inside = _one_metric(0.01, 0.01 + 0.9 * tolerance)
    assert (inside.verdict, inside.ok, inside.unit) == ("ok", True, "rad")
    assert inside.tolerance == pytest.approx(tolerance, rel=1e-15)
    better = _one_metric(0.01, 0.01 - 1.1 * tolerance)
    assert (better.verdict, better.ok) == ("improved", True)
    worse = _one_metric(0.01, 0.01 + 1.1 * tolerance)
    assert (worse.verdict, worse.ok) == ("REGRESSION", False)
    assert _one_metric(0.01, None).verdict == "REGRESSION"
    assert _one_metric(0.01, float("nan")).verdict == "REGRESSION"
    dropped = _one_metric(1.0, 0.0, "anymal_circle", "kept_contact")
    assert (dropped.verdict, dropped.tolerance, dropped.unit) == ("REGRESSION", 0.0, "bool")
    assert _one_metric(0.0, 1.0, "anymal_circle", "kept_contact").verdict == "improved"
    ghost = _one_metric(1.0, 1.0 - 1e-3, metric="ghost_metric")
    assert (ghost.verdict, ghost.declared, ghost.regression) == ("REGRESSION", False, "both")
    # --rtol / --atol replace the declared tolerance for every metric.
    golden = {"cases": {"c": {"scenario": "lwr_joint_motion", "status": "ok",
                              "metrics": {"final_error": 0.01}}}}  # fmt: skip
    row = {"case": "c", "status": "ok", "metrics": {"final_error": 0.0101}}
    assert batch_compare.compare_rows(golden, [row], rtol=0.02)[1].verdict == "ok"


@pytest.mark.parametrize("golden_name", ["regression", "full"])
def test_every_golden_metric_is_declared_by_its_scenario(golden_name):
    """Each metric the committed golden files hold is covered by its scenario's MetricSpec."""
    from pathlib import Path

    from primo.diagrams.metric_spec import FindMetricSpec
    from primo.diagrams.registry import get_scenario

    path = Path(__file__).resolve().parents[1] / "analysis" / "golden" / f"{golden_name}.yaml"
    golden = batch_compare.load_golden(path)
    undeclared = [
        f"{entry['scenario']}: {metric}"
        for entry in golden["cases"].values()
        for metric in entry.get("metrics", {})
        if FindMetricSpec(get_scenario(entry["scenario"]).metric_specs, metric) is None
    ]
    assert undeclared == []


def test_regression_suite_matches_its_golden_metrics(tmp_path):
    """`primo batch run regression` (2 workers) matches analysis/golden/regression.yaml.

    Every scenario ok, every golden metric within atol 1e-9 + rtol 1e-6 (the measured spread:
    bit-identical on 1 and 2 workers, ≤ 7.3e-8 relative under another OpenBLAS kernel).

    A change that moves a number fails here; bless the new values in their own commit
    (`primo batch bless`) with the reason each number moved.
    """
    from pathlib import Path

    golden = Path(__file__).resolve().parents[1] / "analysis" / "golden" / "regression.yaml"
    assert (
        main(
            [
                "batch",
                "run",
                "regression",
                "--workers",
                "2",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    assert main(["batch", "compare", str(golden), str(tmp_path)]) == 0


SAMPLED_YAML = """
name: sampled
cases:
- id: segment
  scenario: lwr_joint_motion
  duration: 0.3
  parameters: {motion.segment_duration: !Uniform {min: 0.6, max: 1.0}}
  samples: 3
  seed: 5
"""


def test_random_parameters_are_drawn_from_the_seed_before_running(tmp_path):
    """!Uniform parameters: three runs with Drake's draws from RandomGenerator(5), in order.

    The ids are segment/000…002; the values (checked with an independent generator here) go
    into the runs' overrides.
    """
    import pydrake.common.schema as schema
    from pydrake.common import RandomGenerator

    path = tmp_path / "sampled.yaml"
    path.write_text(SAMPLED_YAML)
    runs = expand_cases(load_suite(path))
    generator = RandomGenerator(5)
    expected = [schema.Uniform(min=0.6, max=1.0).Sample(generator) for _ in range(3)]
    assert [r.id for r in runs] == ["segment/000", "segment/001", "segment/002"]
    assert [r.parameters["motion.segment_duration"] for r in runs] == expected
    assert runs[1].overrides == [f"motion.segment_duration={expected[1]!r}"]
    assert len(set(expected)) == 3 and all(0.6 <= v <= 1.0 for v in expected)


def test_same_suite_same_seed_same_numbers_on_1_2_workers_and_dask(tmp_path):
    """1 worker, 2 local workers, a 2-worker Dask LocalCluster: the same rows.

    The same parameters and bit-identical metrics (wall-time columns aside); a case over its
    time limit is a timeout everywhere (on Dask by the simulator's monitor: no SIGALRM there).
    """
    pytest.importorskip("distributed")
    from primo.analysis.parallel import local_cluster

    path = tmp_path / "sampled.yaml"
    path.write_text(
        SAMPLED_YAML + "- {id: slow, scenario: lwr_joint_motion, duration: 60.0, timeout: 0.5}\n"
    )
    suite = load_suite(path)
    results = [
        batch_run.RunBatch(suite, tmp_path / "one", workers=1),
        batch_run.RunBatch(suite, tmp_path / "two", workers=2),
    ]
    with local_cluster(2) as cluster:
        results.append(
            batch_run.RunBatch(suite, tmp_path / "dask", scheduler=cluster.scheduler_address)
        )
    reference = [(r["case"], r["parameters"], r["metrics"], r["status"]) for r in results[0]]
    assert [r[3] for r in reference] == ["ok", "ok", "ok", "timeout"]
    for rows in results[1:]:
        assert [(r["case"], r["parameters"], r["metrics"], r["status"]) for r in rows] == reference


def test_wilson_interval_equals_scipys():
    """The 95 % Wilson score interval against scipy's binomtest(...).proportion_ci (1e-12)."""
    from scipy.stats import binomtest

    from primo.analysis.metrics import wilson_interval

    for k, n in ((45, 50), (50, 50), (0, 50), (7, 13), (1, 1)):
        expected = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        low, high = wilson_interval(k, n)
        assert low == pytest.approx(expected.low, abs=1e-12)
        assert high == pytest.approx(expected.high, abs=1e-12)


def test_success_criteria_and_the_study_summary(tmp_path):
    """Criteria on metrics decide each run's success; the study counts them.

    With the Wilson interval, and the worst run named with its drawn parameters, unmet
    criterion and its value; the violation is the relative distance outside the bound.
    """
    path = tmp_path / "study.yaml"
    path.write_text(
        SAMPLED_YAML
        + "  success:\n  - {metric: final_error, max: 1.0e+9}\n  - {metric: duration, min: 0.31}\n"
    )
    rows = batch_run.RunBatch(load_suite(path), tmp_path / "out")
    assert all(r["status"] == "ok" and not r["success"] for r in rows)  # duration 0.3 < 0.31
    assert rows[0]["unmet"] == ["duration"]
    summary = batch_run.study(rows, "segment")
    assert (summary["runs"], summary["successes"], summary["rate"]) == (3, 0, 0.0)
    assert summary["wilson95"][1] == pytest.approx(0.5614970317550454, rel=1e-9)  # 0/3
    worst = summary["worst"]
    assert worst["unmet"] == ["duration"] and worst["values"] == {"duration": 0.3}
    by_run = {r["case"]: r for r in rows}
    assert worst["parameters"] == by_run[worst["run"]]["parameters"]
    criteria = [{"metric": "duration", "min": 0.31, "max": float("inf")}]
    ranked = batch_run.study(rows, "segment", criteria)["worst"]
    assert ranked["violation"] == pytest.approx((0.31 - 0.3) / 0.31, rel=1e-12)
    # A run that did not finish is worse than any run that missed a bound.
    rows[2] = dict(rows[2], status="diverged", success=False)
    assert batch_run.study(rows, "segment", criteria)["worst"]["run"] == "segment/002"
    assert batch_run.violation(rows[2], criteria) == float("inf")


def test_ctrl_c_keeps_the_finished_cases_and_resume_finishes(tmp_path):
    """SIGINT to `primo batch run` after its first case: exit 130 and how to continue.

    One line says how many cases are kept and gives the command; that command runs the rest.
    """
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    suite = tmp_path / "three.yaml"
    suite.write_text(
        "name: three\ncases:\n"
        + "".join(
            f"- {{id: c{k}, scenario: lwr_joint_motion, duration: {d}}}\n"
            for k, d in enumerate((0.2, 15.0, 0.2))
        )
    )
    out = tmp_path / "out"
    command = [sys.executable, "-m", "primo.diagrams", "batch", "run", str(suite)]
    command += ["--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(repo), "OPENBLAS_NUM_THREADS": "1"}
    child = subprocess.Popen(
        command + ["--no-progress"], cwd=repo, env=env, stderr=subprocess.PIPE, text=True
    )
    journal = out / batch_run.RESULTS
    deadline = time.monotonic() + 300  # a hang guard, no speed claim
    while time.monotonic() < deadline and child.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 1:
            break
        time.sleep(0.05)
    time.sleep(0.5)  # now inside the 15 s case (≥ 1 s of wall time at the demo's 10–15×)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 130, err
    assert "1 finished cases are kept" in err and "--resume" in err
    assert [r["case"] for r in batch_run.read_rows(out)] == ["c0"]
    resumed = subprocess.run(
        command + ["--resume", "--no-progress"], cwd=repo, env=env, capture_output=True, text=True
    )
    assert resumed.returncode == 0, resumed.stderr
    assert sorted(r["case"] for r in batch_run.read_rows(out)) == ["c0", "c1", "c2"]


def test_a_killed_dask_worker_loses_no_case(tmp_path):
    """A real loopback cluster loses no case when a worker is killed mid-batch.

    `dask scheduler` and two `dask worker` processes; one worker is killed (SIGKILL, by its
    PID, with its nanny) after the first finished case. Dask reruns its cases on the other,
    and every case ends in the journal exactly once, ok.
    """
    pytest.importorskip("distributed")
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).with_name("dask"))
    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(repo), "OPENBLAS_NUM_THREADS": "1"}
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=tmp_path)
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], **quiet
    )
    workers = [
        subprocess.Popen(
            [dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
            **quiet,
        )
        for _ in range(2)
    ]
    suite = BatchSuite(
        name="cluster",
        cases=[BatchCase(id=f"c{k}", scenario="lwr_joint_motion", duration=1.5) for k in range(6)],
    )
    journal = tmp_path / "out" / batch_run.RESULTS
    import threading

    killed = {}

    def kill_one_worker():
        deadline = time.monotonic() + 300  # a hang guard only
        while time.monotonic() < deadline and not (journal.exists() and journal.read_text()):
            time.sleep(0.05)
        children = _children(workers[0].pid)  # the nanny's worker process
        os.kill(workers[0].pid, signal.SIGKILL)
        for child in children:
            os.kill(child, signal.SIGKILL)
        killed["rows_done"] = len(journal.read_text().splitlines())
        killed["dead"] = workers[0].wait(timeout=30) is not None

    try:
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            killer = threading.Thread(target=kill_one_worker)
            killer.start()
            rows = batch_run.RunBatch(suite, tmp_path / "out", scheduler=client)
            killer.join()
    finally:
        for process in [*workers, scheduler]:
            if process.poll() is None:
                process.kill()
            process.wait(timeout=30)
    assert killed["dead"] and 0 < killed["rows_done"] < 6  # killed while cases were left
    journaled = [r["case"] for r in batch_run.read_rows(tmp_path / "out")]
    assert sorted(journaled) == [f"c{k}" for k in range(6)]  # each case once, none lost
    assert [r["status"] for r in rows] == ["ok"] * 6


def _children(pid: int) -> list[int]:
    """The PIDs of a process's children (Linux /proc), for killing a nanny's worker."""
    import os

    children = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    if int(handle.read().rsplit(")", 1)[1].split()[1]) == pid:
                        children.append(int(entry))
            except (OSError, ValueError, IndexError):
                continue
    return children


def test_parquet_holds_a_parameter_drawn_as_a_number_and_as_a_vector(tmp_path):
    """Two cases drawing one key as a float and as a list: a JSON text column, read back."""
    import pyarrow.parquet as pq

    rows = [
        {"case": "a/000", "status": "ok", "parameters": {"k": 1.5}, "metrics": {"m": 1.0}},
        {"case": "b/000", "status": "ok", "parameters": {"k": [1.0, 2.0]}, "metrics": {}},
        {"case": "c", "status": "ok", "parameters": {"j": [3.0]}, "metrics": {"m": 2.0}},
    ]
    batch_run.write_parquet(rows, tmp_path / "r.parquet")
    table = pq.read_table(tmp_path / "r.parquet").to_pylist()
    assert [json.loads(t["param.k"]) if t["param.k"] else None for t in table] == [
        1.5, [1.0, 2.0], None
    ]  # fmt: skip
    assert table[2]["param.j"] == [3.0] and [t["metric.m"] for t in table] == [1.0, None, 2.0]
