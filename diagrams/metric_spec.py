"""How a scenario's metrics are compared against golden values: name, unit, tolerance, direction.

Each scenario module declares, next to the function that computes its metrics, a tuple of
:class:`MetricSpec` (``ScenarioEntry.metric_specs``). A spec covers the metric names that match
its ``pattern`` (``fnmatch``: ``*`` stands for any run label, e.g. ``*.error_final``); the first
matching spec of a scenario wins. ``primo batch compare`` checks

    |now − golden| ≤ atol + rtol · |golden|

and reads a change outside the tolerance by the spec's ``regression`` direction:

- ``"higher"``: a larger value is worse (errors, drift, peak torques); a smaller one beyond the
  tolerance is reported as ``improved`` (no failure, but re-bless to keep the gate tight);
- ``"lower"``: a smaller value is worse (margins, success flags, counts of converged goals);
- ``"both"``: any change is a regression (durations, ratios that define the experiment).

Tolerances are justified by the spread measured on the ``regression`` suite (README, "Batch
regression"): 1 vs 2 workers and a Dask cluster give bit-identical metrics; another OpenBLAS
kernel (Prescott vs SkylakeX) or numba compiled for another CPU moves continuous metrics by at
most 7.3e-8 relative. :data:`CONTINUOUS` (rtol 1e-6) leaves a factor ≥ 13 over that; flags,
counts and times quantized by the logger period are compared exactly (:data:`EXACT`) or to one
period. A metric no spec covers is compared two-sided with the defaults and reported as
``undeclared`` (a test requires every scenario to declare all the metrics it computes).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

DIRECTIONS = ("higher", "lower", "both")

#: rtol / atol of a continuous metric: ≥ 13× the largest cross-CPU spread measured (7.3e-8).
CONTINUOUS_RTOL = 1e-6
CONTINUOUS_ATOL = 1e-9


@dataclass(frozen=True)
class MetricSpec:
    """One metric (or a family of them, by ``pattern``) of a scenario.

    Attributes:
        pattern: the metric name, or an ``fnmatch`` pattern (``*.peak_torque``).
        unit: SI unit (``m``, ``rad``, ``N``, ``N·m``, ``N·m/s``, ``s``, ``kg``), ``1`` for a
            ratio or score, ``bool`` for a flag (1.0 true, 0.0 false).
        regression: which change is a regression: ``higher``, ``lower`` or ``both``.
        rtol, atol: the tolerance (module docstring) [unit for atol].
        doc: what the metric is (one line).
    """

    pattern: str
    unit: str
    regression: str
    doc: str = ""
    rtol: float = CONTINUOUS_RTOL
    atol: float = CONTINUOUS_ATOL

    def __post_init__(self):
        if self.regression not in DIRECTIONS:
            raise ValueError(
                f"MetricSpec {self.pattern!r}: regression must be one of {DIRECTIONS}, "
                f"got {self.regression!r}"
            )
        if not (self.rtol >= 0 and self.atol >= 0):
            raise ValueError(f"MetricSpec {self.pattern!r}: tolerances must be ≥ 0")

    def matches(self, name: str) -> bool:
        """Whether this spec covers the metric ``name``."""
        return fnmatch.fnmatchcase(name, self.pattern)


def Exact(pattern: str, unit: str, regression: str, doc: str = "") -> MetricSpec:
    """A metric compared exactly (flags, counts, configured durations)."""
    return MetricSpec(pattern, unit, regression, doc, rtol=0.0, atol=0.0)


#: The spec of a metric that no declaration covers (compared two-sided, reported undeclared).
UNDECLARED = MetricSpec("*", "?", "both", "undeclared")


def FindMetricSpec(specs, name: str) -> MetricSpec | None:
    """The first spec of ``specs`` that covers ``name`` (None: undeclared)."""
    for spec in specs:
        if spec.matches(name):
            return spec
    return None
