"""The thesis's published soft priorities and torque shares (Tables 3.2 and 3.3), for comparison.

N. Dehio, *Prioritized Multi-Objective Robot Control*, sec. 3.3, Table 3.2 (COMAN compensating
external forces) and sec. 3.4, Table 3.3 (COMAN tracking a Cartesian trajectory): per objective
the initial λ and its total torque share τ [%], and the median over twenty trials of the
optimized λ with its τ share, without (γ = 0) and with (γ = 1) the regularization term. Copied
from the thesis text (JV LP / JV LD there are JVLP / JVLD here).

:func:`published` gives the column of a registered experiment (``coman_force`` → Table 3.2,
γ = 1; ``…_noreg`` → γ = 0; ``coman_tracking…`` → Table 3.3; a ``_short`` variant → its full
experiment's); :func:`primo.analysis.learning.experiments.write_report` puts it beside the run's
own median λ and τ.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PublishedRow", "published"]


@dataclass(frozen=True)
class PublishedRow:
    """One objective of a published table (λ dimensionless, τ shares [%])."""

    lam_initial: float
    tau_initial: float
    lam_best: float
    tau_best: float


# objective: (λ, τ initial), (λ, τ without R., γ = 0), (λ, τ with R., γ = 1)
_TABLE_3_2 = {
    "ME": ((0.2, 33.8), (0.0, 0.0), (0.0, 0.0)),
    "JM": ((0.5, 41.9), (368.2, 72.0), (281.2, 82.4)),
    "JALP": ((10.0, 1.6), (3.7, 3.3), (0.0, 0.0)),
    "JALD": ((0.5, 0.5), (2.0, 3.2), (0.7, 1.4)),
    "JVLP": ((15.0, 22.1), (278.2, 21.4), (136.8, 16.1)),
    "JVLD": ((0.1, 0.1), (1.2, 0.1), (0.8, 0.1)),
}
_TABLE_3_3 = {
    "ME": ((0.2, 25.4), (0.1, 48.7), (0.1, 53.1)),
    "JM": ((0.5, 16.6), (0.0, 0.0), (0.7, 7.0)),
    "JALP": ((10.0, 16.7), (5.6, 9.2), (0.0, 0.0)),
    "JALD": ((0.5, 2.4), (0.1, 1.1), (0.0, 0.8)),
    "JVLP": ((15.0, 4.9), (0.4, 0.5), (0.0, 0.0)),
    "JVLD": ((0.1, 0.1), (0.4, 0.1), (0.4, 0.1)),
    "EEP": ((15.0, 30.8), (375.6, 40.3), (365.8, 39.0)),
    "EED": ((0.1, 3.1), (6.8, 0.1), (5.4, 0.0)),
}
# experiment: (label, table, column: 1 = without R. (γ = 0), 2 = with R. (γ = 1))
_COLUMNS = {
    "coman_force": ("Table 3.2, γ = 1", _TABLE_3_2, 2),
    "coman_force_noreg": ("Table 3.2, γ = 0", _TABLE_3_2, 1),
    "coman_tracking": ("Table 3.3, γ = 1", _TABLE_3_3, 2),
    "coman_tracking_noreg": ("Table 3.3, γ = 0", _TABLE_3_3, 1),
}


def published(experiment_name: str) -> tuple[str, dict[str, PublishedRow]] | None:
    """(label, rows by objective) of the experiment's published column, or ``None``."""
    name = experiment_name.removesuffix("_short")
    if name not in _COLUMNS:
        return None
    label, table, column = _COLUMNS[name]
    rows = {
        objective: PublishedRow(*columns[0], *columns[column])
        for objective, columns in table.items()
    }
    return label, rows
