"""Tests of the priority-learning infrastructure (analysis.learning.*, analysis.parallel).

Costs and scores are checked against hand-computed values; the learning loop runs a short
CMA-ES job on the toy reaching experiment (real Drake simulations rebuilt in every worker)
in-process, on local worker processes and on a Dask LocalCluster, and after a kill.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from primo.analysis.learning.costs import RestDetector, improvement, rollout_cost
from primo.analysis.learning.errors import (
    GoalDivergedError,
    LearningError,
    ResultsFileError,
    ResumeMismatchError,
)
from primo.analysis.learning.experiment import GoalResult, check_priorities
from primo.analysis.learning.loop import RESUME_RTOL, _IsolatedNumpyRandom, make_cma, run_learning
from primo.analysis.learning.rollouts import evaluate_goal
from primo.analysis.learning.toy_goal import ToyReachConfig, make_toy_experiment
from primo.analysis.parallel import SchedulerUnreachableError, local_cluster
from primo.systems.core.errors import ConfigError, NonFiniteOutputError

REPO = Path(__file__).resolve().parents[1]
# A coarser plant step and fewer goals than the toy's defaults keep every job here short.
FAST = ToyReachConfig(time_step=0.01)
EPISODES, TRIALS = 2, 2


def fast_experiment(**overrides):
    """The toy experiment with the fast configuration (3 training, 2 test goals)."""
    toy = make_toy_experiment(config=FAST)
    settings = {"train_goals": toy.train_goals[:3], "test_goals": toy.test_goals[:2]}
    return make_toy_experiment(config=FAST, **{**settings, **overrides})


def rollout_lines(out_dir: Path) -> dict:
    """The roll-out and test records of a results file, keyed independently of line order."""
    records = {}
    for line in (out_dir / "results.jsonl").read_text().splitlines()[1:]:
        record = json.loads(line)
        key = (record["kind"], record["trial"], record["episode"], record["k"], record["label"])
        records[key] = record
    return records


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The short learning job run in-process (workers=1): (result, output folder)."""
    out = tmp_path_factory.mktemp("reference")
    result = run_learning(
        fast_experiment(), episodes=EPISODES, trials=TRIALS, workers=1, out_dir=out
    )
    return result, out


# --- goal helpers (the scores and costs: tests/test_goal_costs.py) ----------------------------
def test_rest_detector_reports_start_of_the_hold_window():
    """At rest from the first sample of a run of slow samples lasting ≥ hold; reset on motion."""
    detector = RestDetector(speed_tolerance=0.1, hold=0.2)
    speeds = [1.0, 0.05, 0.05, 0.5, 0.05, 0.05, 0.05, 0.05]  # samples every 0.1 s
    done = [detector.update(0.1 * i, [s, -s]) for i, s in enumerate(speeds)]
    assert done == [False, False, False, False, False, False, True, True]
    assert detector.rest_since == pytest.approx(0.4)
    with pytest.raises(ConfigError):
        RestDetector(0.0, 0.1)


def test_rollout_cost_eq_3_2_hand_computed():
    """Eq. 3.2 negated: scores (−1, −2, −4) → 2 + 0.05·√(7/3) (sample std); one goal → −s."""
    assert rollout_cost([-1.0, -2.0, -4.0]) == pytest.approx(2.0 + 0.05 * math.sqrt(7 / 3))
    assert rollout_cost([-4.0, -1.0, -2.0]) == rollout_cost([-1.0, -2.0, -4.0])
    assert rollout_cost([-3.5]) == 3.5
    with pytest.raises(LearningError):
        rollout_cost([])
    with pytest.raises(LearningError):
        rollout_cost([-1.0, math.nan])


def test_improvement_measure_is_ratio_of_positive_costs():
    """Sec. 3.1.4: c_init / c* = 3 / 2; a non-positive cost is an error."""
    assert improvement(3.0, 2.0) == 1.5
    with pytest.raises(LearningError):
        improvement(1.0, 0.0)


# --- CMA-ES configuration ---------------------------------------------------------------------
def test_population_size_matches_the_thesis_counts():
    """4 + ⌊3 ln K⌋: K = 6 → 9 roll-outs (sec. 3.3), K = 8 → 10 (sec. 3.4), K = 3 → 7."""
    base = fast_experiment()
    for K, expected in ((6, 9), (8, 10), (3, 7)):
        experiment = make_toy_experiment(
            config=FAST, objective_names=tuple(f"o{i}" for i in range(K)), lam_init=(1.0,) * K
        )
        assert experiment.population_size() == expected
    assert make_toy_experiment(config=FAST, popsize=5).population_size() == 5
    assert base.K == 3


def test_cma_sigma_vector_linear_weights_and_lower_bound():
    """σ₀ = 0.2·λ_init per coordinate, linear-decrease weights, all asked λ ≥ 0."""
    experiment = fast_experiment(lam_init=(15.0, 0.01, 1.0), sigma_factor=0.2)
    es = make_cma(experiment, 0)
    np.testing.assert_allclose(es.sigma * es.sigma_vec.scaling, [3.0, 0.002, 0.2], rtol=1e-12)
    np.testing.assert_allclose(es.sp.weights[:3], np.array([2.5, 1.5, 0.5]) / 4.5, rtol=1e-12)
    assert np.all(np.asarray(es.sp.weights[3:]) == 0)
    wide = make_cma(fast_experiment(lam_init=(0.1, 0.1, 0.1), sigma_factor=5.0), 0)
    samples = np.array([x for _ in range(20) for x in wide.ask()])
    assert samples.min() >= 0.0


def test_cma_search_is_immune_to_outside_use_of_numpy_global_random():
    """Consuming np.random between asks (e.g. in-process simulations) leaves the search equal."""

    def asks(disturb):
        rng = _IsolatedNumpyRandom()
        with rng.active():
            es = make_cma(fast_experiment(), 3)
        out = []
        for _ in range(3):
            if disturb:
                np.random.seed(99)
                np.random.rand(17)
            with rng.active():
                X = es.ask()
                es.tell(X, [float(np.sum(x**2)) for x in X])
            out.append(np.array(X))
        return np.array(out)

    np.testing.assert_array_equal(asks(False), asks(True))


# --- bad input before any simulation ----------------------------------------------------------
@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"lam_init": (15.0, -3.0, 1.0)}, "lam_init"),
        ({"lam_init": (15.0, 3.0)}, "lam_init"),
        ({"lam_init": (15.0, 0.0, 1.0)}, "lam_init"),
        ({"train_goals": ()}, "train_goals"),
        ({"test_goals": ()}, "test_goals"),
        ({"simulate_goal": "primo.analysis.learning.toy_goal:no_such_function"}, "simulate_goal"),
        ({"simulate_goal": "no_such_module_xyz:f"}, "simulate_goal"),
        ({"seed": 0}, "seed"),
    ],
)
def test_bad_experiments_fail_before_any_simulation(tmp_path, overrides, key):
    """Negative/zero/wrong-length λ_init, empty goal sets, bad paths → ConfigError, no file."""
    with pytest.raises(ConfigError) as info:
        run_learning(
            fast_experiment(**overrides), episodes=1, trials=1, workers=1, out_dir=tmp_path
        )
    assert info.value.key == key
    assert not (tmp_path / "results.jsonl").exists()


def test_check_priorities_names_the_offending_objective():
    """A negative or wrong-length λ for evaluation is rejected, naming the objective."""
    experiment = fast_experiment()
    with pytest.raises(ConfigError, match="EED"):
        check_priorities(experiment, [1.0, -0.1, 1.0])
    with pytest.raises(ConfigError, match="3 objectives"):
        check_priorities(experiment, [1.0, 1.0])


def test_unreachable_scheduler_is_a_clear_error_before_simulating(tmp_path):
    """A scheduler address nobody listens on → SchedulerUnreachableError; nothing written."""
    start = time.perf_counter()
    with pytest.raises(SchedulerUnreachableError, match="127.0.0.1:1"):
        run_learning(
            fast_experiment(),
            episodes=1,
            trials=1,
            scheduler="tcp://127.0.0.1:1",
            connect_timeout=1.0,
            out_dir=tmp_path,
        )
    # the 1 s connect timeout applies: without it the connect waits for the OS's TCP timeout
    # (minutes). 60 s leaves a loaded machine room; this is no performance claim.
    assert time.perf_counter() - start < 60
    assert not (tmp_path / "results.jsonl").exists()


# --- diverging goal simulations ---------------------------------------------------------------
def diverging_goal(config, lam, goal):
    """Test double: goal 1 diverges (raises), goal 2 returns a NaN score, others simulate."""
    if goal == EXAMPLE_GOALS[1]:
        raise NonFiniteOutputError("toy_reach_controller", "torque", [math.nan, 0.0])
    if goal == EXAMPLE_GOALS[2]:
        return GoalResult(math.nan, {"d_end": 0.0, "t_end": 0.0, "b": 0.0})
    from primo.analysis.learning.toy_goal import simulate_goal

    return simulate_goal(config, lam, goal)


def buggy_goal(config, lam, goal):
    """Test double: a programming error (not a divergence) inside the goal simulation."""
    raise ValueError("bug in the goal simulation")


EXAMPLE_GOALS = fast_experiment().train_goals


def test_diverging_goal_gets_worst_score_and_reason_job_continues(tmp_path):
    """A divergence ends only that goal simulation: worst score, reason stored; job finishes."""
    experiment = fast_experiment(simulate_goal="tests.test_learning:diverging_goal")
    result = run_learning(experiment, episodes=1, trials=1, workers=1, out_dir=tmp_path)
    records = [r for r in rollout_lines(tmp_path).values() if r["kind"] == "rollout"]
    assert len(records) == experiment.population_size()
    for record in records:
        assert record["scores"][1] == experiment.worst_score
        assert record["scores"][2] == experiment.worst_score
        assert record["failed"][:2] == [1, 2]
        assert "NonFiniteOutputError" in record["reasons"]["1"]
        assert "non-finite score" in record["reasons"]["2"]
        assert record["components"]["d_end"][1] == experiment.worst_components["d_end"]
    assert math.isfinite(result["improvement"])


def test_goal_divergence_error_and_bug_are_told_apart():
    """GoalDivergedError → worst score (diverged=True); any other exception propagates."""
    experiment = fast_experiment()
    args = (experiment.config, (1.0, 1.0, 1.0), EXAMPLE_GOALS[0], -7.0, {"d_end": 4.0})
    with pytest.raises(ValueError, match="bug"):
        evaluate_goal("tests.test_learning:buggy_goal", *args)

    result = evaluate_goal("tests.test_learning:raise_diverged", *args)
    assert (result.score, result.failed, result.diverged) == (-7.0, True, True)
    assert "integrator" in result.reason


def dict_goal(config, lam, goal):
    """Test double: a goal simulation reporting a plain dict (with a varying wall time)."""
    return {
        "d_end": 0.5,
        "t_end": 2.0,
        "b": 40.0,
        "score": -9.7,
        "failed": False,
        "reason": "",
        "wall_time": 0.123,
    }


def test_plain_dict_results_are_accepted_without_wall_time():
    """A dict result becomes a GoalResult; numeric entries are components, wall_time is not."""
    result = evaluate_goal("tests.test_learning:dict_goal", None, (1.0, 1.0, 1.0), {}, -50.0, {})
    assert result == GoalResult(-9.7, {"d_end": 0.5, "t_end": 2.0, "b": 40.0}, False, "", False)


def raise_diverged(config, lam, goal):
    """Test double: a simulator failure reported as divergence."""
    raise GoalDivergedError("integrator failed at t = 0.3 s")


def test_limit_violation_gives_the_worst_score_physically():
    """A huge end-effector gain drives planar2 past its 2 rad/s limit: stopped, worst score."""
    from primo.analysis.learning.toy_goal import simulate_goal

    experiment = fast_experiment()
    result = simulate_goal(FAST, np.array([500.0, 0.0, 0.0]), EXAMPLE_GOALS[0])
    assert result.failed and "limit" in result.reason
    assert result.score == experiment.worst_score
    assert dict(result.components) == experiment.worst_components


# --- determinism across backends, outputs, resume ---------------------------------------------
def test_reference_run_outputs_and_improvement(reference):
    """Outputs exist; the improvement is c_init / c* recomputed from the stored test scores."""
    result, out = reference
    for name in ("summary.json", "improvement.csv", "improvement.md", "priorities.md"):
        assert (out / name).is_file()
    assert (out / "learning_curves.png").stat().st_size > 1000
    records = rollout_lines(out)
    popsize = result["popsize"]
    assert sum(r["kind"] == "rollout" for r in records.values()) == TRIALS * EPISODES * popsize
    tests = {r["label"]: r for r in records.values() if r["kind"] == "test"}

    def cost(scores):  # eq. 3.2 negated, written out independently of rollout_cost
        s = np.sort(scores)
        median = s[len(s) // 2] if len(s) % 2 else 0.5 * (s[len(s) // 2 - 1] + s[len(s) // 2])
        return -median + 0.05 * math.sqrt(np.sum((s - s.mean()) ** 2) / (len(s) - 1))

    ratios = [
        cost(tests["init"]["scores"]) / cost(tests[f"best{t}"]["scores"]) for t in range(TRIALS)
    ]
    assert result["improvement"] == pytest.approx(float(np.median(ratios)), rel=1e-12)
    for t, trial in enumerate(result["trials_results"]):
        best = min(
            (r for r in records.values() if r["kind"] == "rollout" and r["trial"] == t),
            key=lambda r: r["cost"],
        )
        assert trial["best_lam"] == best["lam"]
    table = (out / "improvement.csv").read_text().splitlines()
    assert len(table) == 1 + TRIALS + 1 and table[-1].endswith(f"{result['improvement']:.2f}")


def test_local_worker_pool_gives_identical_results(reference, tmp_path):
    """Same seed → bit-identical roll-outs and result on 2 local worker processes, in-process."""
    ref_result, ref_out = reference
    pool = run_learning(
        fast_experiment(), episodes=EPISODES, trials=TRIALS, workers=2, out_dir=tmp_path
    )
    assert "process pool" in pool["evaluator"]
    assert rollout_lines(tmp_path) == rollout_lines(ref_out)
    assert pool["improvement"] == ref_result["improvement"]
    assert [t["best_lam"] for t in pool["trials_results"]] == [
        t["best_lam"] for t in ref_result["trials_results"]
    ]


def test_dask_local_cluster_gives_identical_results(reference, tmp_path):
    """Same seed → bit-identical roll-outs and result on a Dask LocalCluster as run locally."""
    pytest.importorskip("distributed")
    ref_result, ref_out = reference
    with local_cluster(2) as cluster:
        dask = run_learning(
            fast_experiment(),
            episodes=EPISODES,
            trials=TRIALS,
            scheduler=cluster.scheduler_address,
            out_dir=tmp_path,
        )
    assert "dask" in dask["evaluator"]
    assert rollout_lines(tmp_path) == rollout_lines(ref_out)
    assert dask["improvement"] == ref_result["improvement"]
    assert [t["best_lam"] for t in dask["trials_results"]] == [
        t["best_lam"] for t in ref_result["trials_results"]
    ]


_CHILD = """
import sys
from primo.analysis.learning.loop import run_learning
from tests.test_learning import fast_experiment
run_learning(fast_experiment(), episodes={episodes}, trials={trials}, workers=1,
             out_dir=sys.argv[1], progress=False)
"""


def test_killed_run_resumes_to_the_same_result(reference, tmp_path):
    """SIGKILL mid-run, then resume: replays the stored roll-outs, simulates the rest, same end."""
    ref_result, ref_out = reference
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD.format(episodes=EPISODES, trials=TRIALS), str(out)],
        cwd=REPO,
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    results = out / "results.jsonl"
    target = ref_result["popsize"] + 3  # mid-way through trial 0's second episode
    # a guard against a hung child only (no speed claim): generous for a slow, loaded machine
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and child.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 1 + target:
            break
        time.sleep(0.02)
    assert child.poll() is None, child.stderr.read().decode()[-2000:]
    os.killpg(child.pid, signal.SIGKILL)
    child.wait()
    child.stderr.close()
    stored = results.read_text().count("\n") - 1
    assert 0 < stored < len(rollout_lines(ref_out))
    with open(results, "a") as handle:  # a write cut by the kill
        handle.write('{"kind": "rollout", "trial": 0, "epis')

    resumed = run_learning(
        fast_experiment(), episodes=EPISODES, trials=TRIALS, workers=1, out_dir=out, resume=True
    )
    assert resumed["replayed_rollouts"] == stored
    assert resumed["simulated_goals"] > 0
    assert rollout_lines(out) == rollout_lines(ref_out)
    assert resumed["improvement"] == ref_result["improvement"]

    again = run_learning(
        fast_experiment(), episodes=EPISODES, trials=TRIALS, workers=1, out_dir=out, resume=True
    )
    assert again["simulated_goals"] == 0 and again["improvement"] == ref_result["improvement"]


def test_existing_results_need_resume_and_must_match(reference, tmp_path):
    """No overwrite without resume; another experiment or a changed λ is a mismatch error.

    A λ 2·RESUME_RTOL off is refused; one 1e-9 relative off (what another OpenBLAS kernel's
    CMA-ES asks: loop.py's docstring) is accepted, and its stored cost is used, not simulated.
    """
    _, ref_out = reference
    with pytest.raises(ResultsFileError, match="resume"):
        run_learning(fast_experiment(), episodes=1, trials=1, workers=1, out_dir=ref_out)
    with pytest.raises(ResumeMismatchError, match="seed"):
        run_learning(
            fast_experiment(seed=5), episodes=1, trials=1, workers=1, out_dir=ref_out, resume=True
        )
    lines = (ref_out / "results.jsonl").read_text().splitlines()
    tampered = tmp_path / "tampered"
    tampered.mkdir()
    record = json.loads(lines[1])
    record["lam"][0] *= 1.0 + 2.0 * RESUME_RTOL
    (tampered / "results.jsonl").write_text("\n".join([lines[0], json.dumps(record)]) + "\n")
    with pytest.raises(ResumeMismatchError, match="asked"):
        run_learning(
            fast_experiment(), episodes=1, trials=1, workers=1, out_dir=tampered, resume=True
        )
    drifted = tmp_path / "drifted"
    drifted.mkdir()
    records = [json.loads(line) for line in lines[1:]]
    episode0 = [
        r for r in records if r["kind"] == "rollout" and (r["trial"], r["episode"]) == (0, 0)
    ]
    for r in episode0:
        r["lam"] = [value * (1.0 + 1e-9) for value in r["lam"]]
    text = "\n".join([lines[0], *map(json.dumps, episode0)]) + "\n"
    (drifted / "results.jsonl").write_text(text)
    resumed = run_learning(
        fast_experiment(), episodes=1, trials=1, workers=1, out_dir=drifted, resume=True
    )
    assert resumed["replayed_rollouts"] == len(episode0) == fast_experiment().population_size()
    assert resumed["simulated_goals"] == len(fast_experiment().test_goals) * 2  # λ_init, best


def test_dask_worker_without_single_threaded_openblas_is_warned_about(monkeypatch, caplog):
    """A Dask worker that reports OPENBLAS_NUM_THREADS ≠ 1 gets a warning naming it and the fix.

    The worker runs in this process (``processes=False``), so it reports this process's
    environment, set here to 4 (the slow default of a worker not started by a nanny).
    """
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    from primo.analysis.parallel import DaskEvaluator

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        with (
            Client(cluster) as client,
            caplog.at_level("WARNING", logger="primo.analysis.parallel"),
        ):
            evaluator = DaskEvaluator(client)
            evaluator.close()
    warnings = [r.getMessage() for r in caplog.records if "OPENBLAS_NUM_THREADS" in r.getMessage()]
    assert len(warnings) == 1
    assert "'4'" in warnings[0] and "start workers with OPENBLAS_NUM_THREADS=1" in warnings[0]
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    caplog.clear()
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        with (
            Client(cluster) as client,
            caplog.at_level("WARNING", logger="primo.analysis.parallel"),
        ):
            DaskEvaluator(client).close()
    assert not [r for r in caplog.records if "OPENBLAS_NUM_THREADS" in r.getMessage()]
