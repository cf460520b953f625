"""How far a learning run has come, read from its ``results.jsonl`` without touching it.

The thesis's COMAN protocols (100 episodes × 20 trials, sec. 3.3/3.4) run for hours and are
continued with ``--resume`` across interruptions. :func:`read_progress` reads the results file
of a run — possibly while the run is still appending to it — and gives per trial the finished
episodes, the roll-outs, the best training cost so far and its λ; :func:`format_progress` is
the table ``primo learn EXPERIMENT --status`` prints. The file is only read: a last line cut
by a kill (or still being written) is ignored here and dropped by the next ``--resume``
(:class:`~primo.analysis.learning.results_log.ResultsLog`). :func:`check_replay` replays CMA-ES
against the stored roll-outs without simulating (what ``--resume`` does first): the check that a
run kept in the repository (``analysis/runs/``) resumes on this checkout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from primo.analysis.learning.errors import ResultsFileError
from primo.analysis.learning.experiment import Experiment
from primo.analysis.learning.loop import replay_trial
from primo.analysis.learning.results_log import read_results
from primo.analysis.learning.rollouts import Rollout
from primo.systems.core.errors import ConfigError

__all__ = ["RunProgress", "TrialProgress", "check_replay", "format_progress", "read_progress"]


@dataclass
class TrialProgress:
    """One trial's state in the results file.

    Attributes:
        trial: the trial index (CMA-ES seed ``experiment.seed + trial``).
        episodes_done: episodes with all ``popsize`` roll-outs in the file.
        rollouts: training roll-outs in the file.
        best_cost: the lowest training cost so far (``inf`` before the first roll-out).
        best_episode: the episode of that roll-out (−1 before the first).
        best_lam: its λ (empty before the first).
    """

    trial: int
    episodes_done: int = 0
    rollouts: int = 0
    best_cost: float = float("inf")
    best_episode: int = -1
    best_lam: tuple[float, ...] = ()


@dataclass
class RunProgress:
    """A run's state: its trials, its generalization-test roll-outs and the planned totals.

    Attributes:
        path: the results file.
        trials: per trial in the file or planned, in trial order.
        tests: test-set roll-outs in the file (λ_init and each trial's best).
        planned_rollouts: episodes × trials × popsize.
        planned_tests: 1 + trials (λ_init and each trial's best; a λ that two trials share is
            tested once, so a finished run can show fewer).
        cut_last_line: the last line is incomplete (a kill, or a write in progress).
    """

    path: Path
    trials: list[TrialProgress] = field(default_factory=list)
    tests: int = 0
    planned_rollouts: int = 0
    planned_tests: int = 0
    cut_last_line: bool = False

    @property
    def rollouts(self) -> int:
        """Training roll-outs in the file."""
        return sum(trial.rollouts for trial in self.trials)


def read_progress(
    path: str | Path, experiment: Experiment, *, episodes: int, trials: int
) -> RunProgress:
    """Reads ``path`` (a run's ``results.jsonl``) read-only (module docstring).

    Args:
        path: the results file.
        experiment: the run's experiment (its fingerprint must match the file's header).
        episodes: the run's episodes per trial (for the planned totals).
        trials: the run's trials.

    Raises:
        ConfigError: ``episodes`` or ``trials`` below 1.
        ResultsFileError: no file, no header line, or a corrupt line before the last one.
        ResumeMismatchError: the file belongs to another experiment.
    """
    for key, value in (("episodes", episodes), ("trials", trials)):
        if value < 1:
            raise ConfigError(f"{key} must be ≥ 1, got {value}", key=key, value=value)
    rollouts, tests, cut = _read_records(Path(path), experiment)
    popsize = experiment.population_size()
    progress = RunProgress(
        path=Path(path),
        trials=[TrialProgress(t) for t in range(trials)],
        planned_rollouts=episodes * trials * popsize,
        planned_tests=1 + trials,
    )
    progress.tests, progress.cut_last_line = tests, cut
    per_episode: dict[tuple[int, int], int] = {}
    for rollout in rollouts:
        while rollout.trial >= len(progress.trials):  # a file of more trials than asked for
            progress.trials.append(TrialProgress(len(progress.trials)))
        trial = progress.trials[rollout.trial]
        trial.rollouts += 1
        key = (rollout.trial, rollout.episode)
        per_episode[key] = per_episode.get(key, 0) + 1
        if rollout.cost < trial.best_cost:
            trial.best_cost = rollout.cost
            trial.best_episode = rollout.episode
            trial.best_lam = tuple(rollout.lam)
    for (t, _), count in per_episode.items():
        if count >= popsize:
            progress.trials[t].episodes_done += 1
    return progress


def _read_records(path: Path, experiment: Experiment) -> tuple[list[Rollout], int, bool]:
    """The training roll-outs, the number of test roll-outs, and whether the last line is cut.

    Raises:
        ResultsFileError: no file, no header line, or a corrupt line before the last one.
        ResumeMismatchError: the file belongs to another experiment.
    """
    if not path.exists() or path.stat().st_size == 0:
        raise ResultsFileError(f"{path}: no results yet (start the run with primo learn)")
    stored = read_results(path, experiment.fingerprint())
    rollouts = [rollout for rollout in stored.rollouts if rollout.kind == "rollout"]
    tests = len(stored.rollouts) - len(rollouts)
    return rollouts, tests, stored.cut_at is not None


def check_replay(path: str | Path, experiment: Experiment, *, trials=None) -> int:
    """Replays CMA-ES against the training roll-outs of ``path``, read only, simulating nothing.

    What ``--resume`` does first (:func:`primo.analysis.learning.loop.replay_trial` per trial):
    a file that passes resumes on this checkout. A full 100-episode trial takes ≈ 2 s (pycma's
    ask/tell).

    Args:
        path: the results file.
        experiment: the run's experiment.
        trials: the trial indices to replay (default: every trial in the file).

    Returns:
        The number of those trials' training roll-outs replayed (every one in the file).

    Raises:
        ResultsFileError: no file, no header line, or a corrupt line before the last one.
        ResumeMismatchError: another experiment's file, an asked λ that differs from the
            stored one, or roll-outs stored beyond an incomplete episode.
    """
    rollouts, _, _ = _read_records(Path(path), experiment)
    stored = {(r.trial, r.episode, r.k): r for r in rollouts}
    chosen = sorted({r.trial for r in rollouts} if trials is None else set(trials))
    return sum(replay_trial(experiment, trial, stored) for trial in chosen)


def format_progress(progress: RunProgress, objective_names) -> str:
    """The ``--status`` table: one line per trial, then the totals."""
    names = list(objective_names)
    header = ["trial", "episodes", "roll-outs", "best cost", "at episode", *names]
    rows = []
    for trial in progress.trials:
        if trial.rollouts == 0:
            rows.append([str(trial.trial + 1), "0", "0", "-", "-", *["-"] * len(names)])
            continue
        rows.append(
            [
                str(trial.trial + 1),
                str(trial.episodes_done),
                str(trial.rollouts),
                f"{trial.best_cost:.4g}",
                str(trial.best_episode + 1),
                *[f"{value:.4g}" for value in trial.best_lam],
            ]
        )
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(cell.rjust(width) for cell, width in zip(row, widths)) for row in
             [header, *rows]]  # fmt: skip
    share = progress.rollouts / progress.planned_rollouts if progress.planned_rollouts else 0.0
    lines.append(
        f"{progress.rollouts} of {progress.planned_rollouts} training roll-outs "
        f"({100.0 * share:.1f} %), {progress.tests} of {progress.planned_tests} test roll-outs "
        f"in {progress.path}"
        + ("; the last line is incomplete (a write in progress, or a kill)"
           if progress.cut_last_line else "")
    )  # fmt: skip
    return "\n".join(lines)
