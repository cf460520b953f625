"""``primo learn EXPERIMENT --status``: a run's progress read from its results file, read only.

The reference is the learning job itself: its summary (best costs and λ per trial) and the
results file's own lines. The file must come out of every read byte for byte unchanged.
"""

import json
import shutil

import pytest
from test_learning import EPISODES, TRIALS, fast_experiment

from primo.analysis.learning.errors import ResultsFileError, ResumeMismatchError
from primo.analysis.learning.loop import RESUME_RTOL, run_learning
from primo.analysis.learning.progress import check_replay, format_progress, read_progress
from primo.analysis.learning.results_log import ResultsLog
from primo.diagrams.cli import main
from primo.systems.core.errors import ConfigError


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished short job (2 episodes × 2 trials, in-process): (experiment, result, folder)."""
    experiment = fast_experiment()
    out = tmp_path_factory.mktemp("progress")
    result = run_learning(
        experiment, episodes=EPISODES, trials=TRIALS, workers=1, out_dir=out, progress=False
    )
    return experiment, result, out


def test_progress_of_a_finished_run_equals_its_summary(finished):
    """Per trial: all episodes, the summary's best cost, λ and episode; the totals at 100 %."""
    experiment, result, out = finished
    path = out / "results.jsonl"
    before = path.read_bytes()
    progress = read_progress(path, experiment, episodes=EPISODES, trials=TRIALS)
    assert path.read_bytes() == before
    popsize = experiment.population_size()
    assert progress.planned_rollouts == EPISODES * TRIALS * popsize == progress.rollouts
    assert progress.tests == len(before.splitlines()) - 1 - progress.rollouts > 0
    assert not progress.cut_last_line
    for trial, summary in zip(progress.trials, result["trials_results"], strict=True):
        assert trial.episodes_done == EPISODES and trial.rollouts == EPISODES * popsize
        assert trial.best_cost == summary["best_train_cost"]
        assert list(trial.best_lam) == summary["best_lam"]
        assert trial.best_episode == summary["best_episode"]
    table = format_progress(progress, experiment.objective_names)
    assert f"{progress.rollouts} of {progress.planned_rollouts} training roll-outs (100.0 %)" in (
        table
    )
    assert len(table.splitlines()) == 1 + TRIALS + 1


def test_progress_of_an_interrupted_run(finished, tmp_path):
    """A run cut after 1.5 episodes of trial 0, its last line half written: counted, unchanged."""
    experiment, _, out = finished
    lines = (out / "results.jsonl").read_bytes().split(b"\n")
    popsize = experiment.population_size()
    kept = lines[: 1 + popsize + popsize // 2]
    rollouts = [json.loads(line) for line in kept[1:]]
    cut = b"\n".join([*kept, lines[1 + len(rollouts)][:25]])  # a line cut mid-write
    path = tmp_path / "results.jsonl"
    path.write_bytes(cut)
    progress = read_progress(path, experiment, episodes=EPISODES, trials=TRIALS)
    assert path.read_bytes() == cut
    assert progress.cut_last_line
    first, second = progress.trials
    assert (first.episodes_done, first.rollouts) == (1, len(rollouts))
    assert (second.episodes_done, second.rollouts, second.best_lam) == (0, 0, ())
    best = min(rollouts, key=lambda r: r["cost"])
    assert first.best_cost == best["cost"] and list(first.best_lam) == best["lam"]
    table = format_progress(progress, experiment.objective_names)
    assert "the last line is incomplete" in table
    # A corrupt line before the last one is an error, not a count.
    corrupt = b"\n".join([kept[0], b"{not json", *kept[1:]])
    path.write_bytes(corrupt)
    with pytest.raises(ResultsFileError, match="line 2 is corrupt"):
        read_progress(path, experiment, episodes=EPISODES, trials=TRIALS)
    path.write_bytes(b"\n".join([kept[0], b'{"kind": "rollout"}', *kept[1:]]))
    with pytest.raises(ResultsFileError, match="line 2 is not a roll-out"):
        read_progress(path, experiment, episodes=EPISODES, trials=TRIALS)
    with pytest.raises(ConfigError, match="episodes must be ≥ 1") as info:
        read_progress(path, experiment, episodes=0, trials=TRIALS)
    assert info.value.key == "episodes"


def test_resume_reads_what_status_reads(finished, tmp_path):
    """``ResultsLog`` (resume) and ``read_progress`` parse one file alike (one parser).

    A cut last line: both read the same roll-outs, the log truncates the file to the complete
    lines and status leaves it alone. A corrupt line or a JSON line that is not a roll-out
    before the last one: the same ``ResultsFileError`` from both, naming the line.
    """
    experiment, _, out = finished
    lines = (out / "results.jsonl").read_bytes().split(b"\n")
    popsize = experiment.population_size()
    kept = lines[: 1 + popsize + 1]
    path = tmp_path / "results.jsonl"
    path.write_bytes(b"\n".join([*kept, lines[len(kept)][:30]]))
    progress = read_progress(path, experiment, episodes=EPISODES, trials=TRIALS)
    log = ResultsLog(path, experiment.fingerprint(), resume=True)
    log.close()
    assert path.read_bytes() == b"\n".join(kept) + b"\n"
    assert len(log.rollouts) == progress.rollouts == popsize + 1 and not log.tests
    best = min(log.rollouts.values(), key=lambda r: r.cost)
    assert best.cost == progress.trials[0].best_cost
    # A complete last record without its newline gets one; nothing is dropped.
    path.write_bytes(b"\n".join(kept))
    ResultsLog(path, experiment.fingerprint(), resume=True).close()
    assert path.read_bytes() == b"\n".join(kept) + b"\n"
    for bad, message in ((b"{not json", "line 2 is corrupt"), (b'{"kind": 1}', "not a roll-out")):
        path.write_bytes(b"\n".join([kept[0], bad, *kept[1:]]))
        for read in (
            lambda: read_progress(path, experiment, episodes=EPISODES, trials=TRIALS),
            lambda: ResultsLog(path, experiment.fingerprint(), resume=True),
        ):
            with pytest.raises(ResultsFileError, match=message):
                read()


def test_progress_refuses_another_experiments_file_and_a_missing_one(finished, tmp_path):
    """Another popsize's file: ResumeMismatchError naming the key; no file: ResultsFileError."""
    experiment, _, out = finished
    other = fast_experiment(popsize=experiment.population_size() + 1)
    with pytest.raises(ResumeMismatchError, match="popsize"):
        read_progress(out / "results.jsonl", other, episodes=EPISODES, trials=TRIALS)
    with pytest.raises(ResultsFileError, match="no results yet"):
        read_progress(tmp_path / "results.jsonl", experiment, episodes=EPISODES, trials=TRIALS)


def test_cli_status_prints_the_table_and_errors_in_one_line(tmp_path, capsys):
    """``primo learn toy_reach --status``: the table, or one error line and exit code 2."""
    short = ["--episodes", "1", "--trials", "1"]
    assert main(["learn", "toy_reach", "--out", str(tmp_path), "--status"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("primo: error:") and "no results yet" in error
    assert len(error.splitlines()) == 1
    out = tmp_path / "run"
    assert main(["learn", "toy_reach", *short, "--workers", "1", "--out", str(out)]) == 0
    capsys.readouterr()
    before = (out / "results.jsonl").read_bytes()
    assert main(["learn", "toy_reach", *short, "--out", str(out), "--status"]) == 0
    printed = capsys.readouterr().out
    assert "training roll-outs (100.0 %)" in printed and str(out / "results.jsonl") in printed
    assert (out / "results.jsonl").read_bytes() == before
    shutil.rmtree(out)


def test_check_replay_agrees_with_what_resume_replays(finished, tmp_path):
    """A cut file: check_replay's count = the roll-outs ``--resume`` replays (not simulates)."""
    experiment, result, out = finished
    lines = (out / "results.jsonl").read_bytes().split(b"\n")
    popsize = experiment.population_size()
    # trial 0 whole, trial 1's first episode and half of its second: what a kill leaves
    kept = lines[: 1 + EPISODES * popsize + popsize + popsize // 2]
    path = tmp_path / "results.jsonl"
    path.write_bytes(b"\n".join(kept) + b"\n")
    before = path.read_bytes()
    replayed = check_replay(path, experiment)
    assert path.read_bytes() == before  # read only
    assert replayed == len(kept) - 1
    resumed = run_learning(
        experiment,
        episodes=EPISODES,
        trials=TRIALS,
        workers=1,
        out_dir=tmp_path,
        resume=True,
        progress=False,
    )
    assert resumed["replayed_rollouts"] == replayed
    assert resumed["improvement"] == result["improvement"]
    assert check_replay(path, experiment) == EPISODES * TRIALS * popsize  # the finished file


def test_check_replay_refuses_a_changed_lambda_and_a_gap(finished, tmp_path):
    """A λ 2·RESUME_RTOL off, or a roll-out missing before later ones: ResumeMismatchError.

    The changed λ is named by its episode and candidate; the gap is not a file one run writes.
    """
    experiment, _, out = finished
    lines = (out / "results.jsonl").read_bytes().split(b"\n")
    popsize = experiment.population_size()
    path = tmp_path / "results.jsonl"
    record = json.loads(lines[3])
    record["lam"][0] *= 1.0 + 2.0 * RESUME_RTOL  # beyond what another BLAS kernel gives
    path.write_bytes(b"\n".join([*lines[:3], json.dumps(record).encode(), *lines[4:]]))
    with pytest.raises(ResumeMismatchError, match=f"episode {record['episode']}, candidate"):
        check_replay(path, experiment)
    gap = [line for number, line in enumerate(lines) if number != 2]  # episode 0 incomplete
    path.write_bytes(b"\n".join(gap))
    with pytest.raises(ResumeMismatchError, match="stored after the incomplete episode 0"):
        check_replay(path, experiment)
    assert popsize > 1  # the gap leaves episode 1's roll-outs after an incomplete episode 0
