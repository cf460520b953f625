"""The learning runs kept in the repository resume on any checkout.

A thesis protocol (100 episodes × 20 trials, sec. 3.3/3.4) runs for hours, longer than a work
session, and every session may start on a fresh machine; so its ``results.jsonl`` is kept in
``analysis/runs/NAME/`` and committed as it grows, and ``primo learn NAME --out
analysis/runs/NAME --resume`` continues it anywhere. Here each kept file is checked against the
experiment its folder names *as that experiment is defined today*: a change to its goals,
configuration or CMA-ES settings makes the kept file another experiment's (``--resume`` would
refuse it), and the file must be whole — a header, roll-outs within the protocol, each trial's
episodes filled in order, no corrupt or cut line — and CMA-ES, re-created here, must ask the
stored λ (to ``RESUME_RTOL``: bit for bit on the machine that wrote them, to rounding drift
under another BLAS kernel; what ``--resume`` replays before it simulates anything).
"""

from pathlib import Path

import pytest

from primo.analysis.learning.progress import check_replay, read_progress
from primo.analysis.learning.registry import resolve_experiment

RUNS = Path(__file__).resolve().parents[1] / "analysis" / "runs"
KEPT = sorted(path.parent.name for path in RUNS.glob("*/results.jsonl"))


@pytest.mark.parametrize("name", KEPT)
def test_kept_run_resumes_on_this_checkout(name):
    """Today's experiment's fingerprint; counts within the protocol; CMA-ES replays every λ."""
    experiment = resolve_experiment(name)  # the folder names a registered experiment
    popsize = experiment.population_size()
    progress = read_progress(  # raises ResumeMismatchError for a stale kept run
        RUNS / name / "results.jsonl",
        experiment,
        episodes=experiment.episodes,
        trials=experiment.trials,
    )
    assert not progress.cut_last_line, "commit a kept run only with whole lines"
    assert len(progress.trials) == experiment.trials
    assert progress.rollouts <= progress.planned_rollouts
    assert progress.tests <= progress.planned_tests
    for trial in progress.trials:
        # CMA-ES asks an episode only after the previous one is told: a trial holds its
        # finished episodes and at most one part of the next one.
        partial = trial.rollouts - trial.episodes_done * popsize
        assert 0 <= partial < popsize or trial.rollouts == experiment.episodes * popsize
    started = [trial.trial for trial in progress.trials if trial.rollouts]
    assert started == list(range(len(started))), "trials run in order (loop.py)"
    # The first and the last trial begun (≈ 2 s each): a pycma that asks differently, or a
    # file cut or stitched wrongly, fails here.
    chosen = {started[0], started[-1]}
    expected = sum(progress.trials[t].rollouts for t in chosen)
    assert check_replay(RUNS / name / "results.jsonl", experiment, trials=chosen) == expected


def test_the_kept_runs_are_found():
    """The glob above sees the kept runs (an empty parametrization would test nothing)."""
    assert "coman_force" in KEPT
