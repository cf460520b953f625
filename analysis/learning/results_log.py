"""The append-only results file ``results.jsonl`` of a learning run, and reading it back.

A header line holds the experiment's fingerprint
(:meth:`~primo.analysis.learning.experiment.Experiment.fingerprint`); every finished roll-out is
appended as one JSON line (flushed and fsync'ed before the run goes on) with its trial, episode,
candidate index k, λ, cost and per-goal scores and components; the test-set evaluations too.
JSON writes floats with ``repr``, which round-trips exactly. :func:`read_results` is the one
parser of the file (for resume and for ``--status``); resuming drops a last line cut by a kill;
a file of another experiment is a :class:`~primo.analysis.learning.errors.ResumeMismatchError`.
The replay of CMA-ES against the stored roll-outs is in :mod:`primo.analysis.learning.loop`.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from primo.analysis.learning.errors import ResultsFileError, ResumeMismatchError
from primo.analysis.learning.rollouts import Rollout, _lam_key

logger = logging.getLogger(__name__)


def check_header(path: Path, header: dict, fingerprint: dict) -> None:
    """Raises unless ``header`` is a header line holding the run's ``fingerprint``.

    Raises:
        ResultsFileError: not a header line.
        ResumeMismatchError: the file belongs to another experiment (names the differing keys).
    """
    if not isinstance(header, dict) or header.get("kind") != "header" or "experiment" not in header:
        raise ResultsFileError(f"{path}: missing header line")
    stored = header["experiment"]
    if stored != fingerprint:
        differing = sorted(
            k for k in set(stored) | set(fingerprint) if stored.get(k) != fingerprint.get(k)
        )
        raise ResumeMismatchError(f"{path} belongs to another experiment (differs in {differing})")


@dataclass
class StoredResults:
    """What a results file holds (:func:`read_results`).

    Attributes:
        rollouts: the training and test roll-outs, in file order.
        cut_at: the byte offset of a last line cut by a kill (or still being written), or
            ``None`` when every line is complete.
        cut_line: that line's number (1-based; 0 when there is none).
        missing_newline: the last record is complete but lacks its newline.
    """

    rollouts: list[Rollout] = field(default_factory=list)
    cut_at: int | None = None
    cut_line: int = 0
    missing_newline: bool = False


def read_results(path: Path, fingerprint: dict) -> StoredResults:
    """Parses a results file without changing it: the one parser of ``results.jsonl``.

    Only the last non-blank line may be incomplete (a kill in the middle of a write, or a write
    in progress); it is reported in :attr:`StoredResults.cut_at`, not parsed.

    Args:
        path: the file (it must exist).
        fingerprint: the run's :meth:`Experiment.fingerprint`.

    Raises:
        ResultsFileError: no header line, a corrupt line before the last one, or a line that
            is JSON but not a roll-out (names the line).
        ResumeMismatchError: the file belongs to another experiment.
    """
    data = Path(path).read_bytes()
    pieces = data.split(b"\n")
    try:
        header = json.loads(pieces[0])
    except json.JSONDecodeError:
        raise ResultsFileError(f"{path}: missing header line") from None
    check_header(Path(path), header, fingerprint)
    stored = StoredResults()
    last = max((i for i, piece in enumerate(pieces) if piece.strip()), default=0)
    offset = len(pieces[0]) + 1
    for number, piece in enumerate(pieces[1:], start=1):
        if piece.strip():
            try:
                record = json.loads(piece)
            except json.JSONDecodeError:
                if number != last:
                    raise ResultsFileError(f"{path}: line {number + 1} is corrupt") from None
                stored.cut_at, stored.cut_line = offset, number + 1
                return stored
            try:
                stored.rollouts.append(Rollout.from_json(record))
            except (KeyError, TypeError, ValueError, AttributeError):
                raise ResultsFileError(f"{path}: line {number + 1} is not a roll-out") from None
        offset += len(piece) + 1
    stored.missing_newline = bool(data) and not data.endswith(b"\n")
    return stored


class ResultsLog:
    """The append-only ``results.jsonl`` of a run (header line + one line per roll-out).

    Args:
        path: the file.
        fingerprint: :meth:`Experiment.fingerprint` of the run.
        resume: read and continue an existing file; otherwise an existing non-empty file is an
            error (nothing is overwritten).

    Raises:
        ResultsFileError: the file exists without ``resume``, or a line other than the last
            one is corrupt.
        ResumeMismatchError: the file belongs to another experiment.
    """

    def __init__(self, path: Path, fingerprint: dict, *, resume: bool):
        self.path = Path(path)
        self.rollouts: dict[tuple[int, int, int], Rollout] = {}
        self.tests: dict[tuple[str, ...], Rollout] = {}
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists and not resume:
            raise ResultsFileError(
                f"{self.path} exists; resume the run (--resume) or choose another output folder"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if exists:
            self._read(fingerprint)
        else:
            with open(self.path, "w") as handle:
                handle.write(json.dumps({"kind": "header", "experiment": fingerprint}) + "\n")
        self._handle = open(self.path, "a")

    def _read(self, fingerprint: dict) -> None:
        stored = read_results(self.path, fingerprint)
        if stored.cut_at is not None:
            # The last line was cut by a kill in the middle of a write: drop it.
            logger.warning("%s: dropping the cut last line %d", self.path, stored.cut_line)
            with open(self.path, "r+b") as handle:
                handle.truncate(stored.cut_at)
        elif stored.missing_newline:  # a complete record cut before its newline
            with open(self.path, "ab") as handle:
                handle.write(b"\n")
        for rollout in stored.rollouts:
            if rollout.kind == "rollout":
                self.rollouts[(rollout.trial, rollout.episode, rollout.k)] = rollout
            else:
                self.tests[_lam_key(rollout.lam)] = rollout

    def append(self, rollout: Rollout) -> None:
        """Appends one roll-out and makes it durable (flush + fsync) before returning."""
        self._handle.write(json.dumps(rollout.to_json(), allow_nan=False) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        if rollout.kind == "rollout":
            self.rollouts[(rollout.trial, rollout.episode, rollout.k)] = rollout
        else:
            self.tests[_lam_key(rollout.lam)] = rollout

    def close(self) -> None:
        """Closes the file."""
        self._handle.close()
