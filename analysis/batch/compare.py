"""Golden metrics: bless a batch's results, compare a batch against them.

The golden file is YAML that diffs well in review: per case its status and its metrics, one
per line, sorted, with the provenance it was produced with (``bless_rows``). ``compare_rows``
checks every golden metric of every golden case: |now − golden| ≤ atol + rtol |golden|, the
case's status unchanged, nothing missing. Tolerance, unit and the direction that counts as a
regression come from the scenario's declared :class:`~primo.diagrams.metric_spec.MetricSpec`: a
change
beyond the tolerance the good way is ``improved`` (not a failure), the bad way (or either way
for ``both``) a ``REGRESSION``. The defaults (:data:`RTOL`, :data:`ATOL`), for a metric no spec
covers, are those of a continuous metric: the ``regression`` suite's 315 metrics were
bit-identical on 1 and 2 workers, and under another OpenBLAS kernel (Prescott vs SkylakeX) 181
differed in their last bits, at most 7.3e-8 relative (a 6e-9 yaw error) and 2e-16 absolute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from primo.diagrams.metric_spec import FindMetricSpec
from primo.diagrams.registry import get_scenario
from primo.systems.core.errors import UnknownNameError

RTOL = 1e-6  # relative tolerance of a metric against its golden value
ATOL = 1e-9  # absolute tolerance (metrics that are 0 in the golden run)


@dataclass
class Comparison:
    """One checked quantity: a case's metric (or its status, ``metric="status"``)."""

    case: str
    metric: str
    golden: object
    now: object
    tolerance: float | None
    ok: bool
    unit: str = ""  # the metric's unit (MetricSpec), "" for the status
    regression: str = "both"  # which change counts as a regression: higher / lower / both
    verdict: str = ""  # "ok", "improved" (beyond the tolerance, the good way) or "REGRESSION"
    declared: bool = True  # False: no MetricSpec covers the metric (defaults used)

    @property
    def delta(self):
        """Now − golden for two numbers, else None."""
        if isinstance(self.golden, float) and isinstance(self.now, float):
            return self.now - self.golden
        return None


def bless_rows(rows: list[dict], suite: str) -> str:
    """The golden YAML text of a batch's rows (ok cases keep their metrics)."""
    cases = {}
    for row in sorted(rows, key=lambda r: r["case"]):
        entry = {"scenario": row["scenario"], "status": row["status"]}
        if row["status"] == "ok":
            entry["metrics"] = {k: float(v) for k, v in sorted(row["metrics"].items())}
        cases[row["case"]] = entry
    provenance = rows[0].get("provenance", {}) if rows else {}
    header = (
        "# Golden metrics of a batch suite (primo batch bless); compared by primo batch compare.\n"
    )
    return header + yaml.safe_dump(
        {"suite": suite, "provenance": provenance, "cases": cases},
        sort_keys=False,
        default_flow_style=False,
        width=100,
    )


def load_golden(path: str | Path) -> dict:
    """The golden YAML (``bless_rows``) as a dict."""
    return yaml.safe_load(Path(path).read_text())


def _specs(scenario: str) -> tuple:
    """The scenario's declared metric specs (none for an unknown scenario)."""
    try:
        return get_scenario(scenario).metric_specs
    except UnknownNameError:
        return ()


def _verdict(delta: float, tolerance: float, regression: str) -> str:
    """``ok`` within the tolerance, else ``improved`` or ``REGRESSION`` by the direction."""
    if abs(delta) <= tolerance:
        return "ok"
    if (regression == "higher" and delta < 0) or (regression == "lower" and delta > 0):
        return "improved"
    return "REGRESSION"


def compare_rows(
    golden: dict, rows: list[dict], *, rtol: float | None = None, atol: float | None = None
) -> list[Comparison]:
    """Every golden case and metric against the rows (see the module docstring).

    Each metric is compared with its scenario's :class:`~primo.diagrams.metric_spec.MetricSpec`
    (tolerance, direction); ``rtol`` / ``atol`` (when given) replace every declared tolerance.
    A metric no spec covers uses :data:`RTOL` / :data:`ATOL`, two-sided, ``declared=False``.
    """
    by_case = {r["case"]: r for r in rows}
    result = []
    for case, entry in golden["cases"].items():
        row = by_case.get(case)
        status = row["status"] if row else "missing"
        same = status == entry["status"]
        result.append(
            Comparison(
                case, "status", entry["status"], status, None, same,
                verdict="ok" if same else "REGRESSION",
            )  # fmt: skip
        )
        if row is None or entry["status"] != "ok" or status != "ok":
            continue
        specs = _specs(entry.get("scenario", row.get("scenario", "")))
        for metric, value in entry.get("metrics", {}).items():
            spec = FindMetricSpec(specs, metric)
            declared = spec is not None
            m_rtol = rtol if rtol is not None else (spec.rtol if declared else RTOL)
            m_atol = atol if atol is not None else (spec.atol if declared else ATOL)
            regression = spec.regression if declared else "both"
            unit = spec.unit if declared else "?"
            now = row["metrics"].get(metric)
            value = float(value)
            if not math.isfinite(value):  # ∞ (e.g. never settled) must stay the same ∞
                ok = now is not None and (now == value or (math.isnan(value) and math.isnan(now)))
                verdict = "ok" if ok else "REGRESSION"
                tolerance = 0.0
            elif now is None or not math.isfinite(now):
                ok, verdict = False, "REGRESSION"
                tolerance = m_atol + m_rtol * abs(value)
            else:
                tolerance = m_atol + m_rtol * abs(value)
                verdict = _verdict(now - value, tolerance, regression)
                ok = verdict != "REGRESSION"
            result.append(
                Comparison(
                    case, metric, value, now, tolerance, ok,
                    unit=unit, regression=regression, verdict=verdict, declared=declared,
                )  # fmt: skip
            )
    return result


def format_comparison(comparisons: list[Comparison], *, only_failures: bool = False) -> str:
    """An aligned table: case, metric, golden, now, delta, tolerance, verdict."""
    header = ("case", "metric", "golden", "now", "delta", "tolerance", "verdict")
    lines = []
    for c in comparisons:
        if only_failures and c.verdict == "ok":
            continue

        def fmt(x):
            return f"{x:.6g}" if isinstance(x, float) else ("-" if x is None else str(x))

        lines.append(
            (
                c.case,
                c.metric + (f" [{c.unit}]" if c.unit else ""),
                fmt(c.golden),
                fmt(c.now),
                fmt(c.delta),
                fmt(c.tolerance),
                c.verdict + ("" if c.declared else " (undeclared)"),
            )  # fmt: skip
        )
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h)
              for i, h in enumerate(header)]  # fmt: skip
    text = [" ".join(h.ljust(w) for h, w in zip(header, widths))]
    text += [" ".join(v.ljust(w) for v, w in zip(line, widths)) for line in lines]
    return "\n".join(text)


def summary(comparisons: list[Comparison]) -> str:
    """``N quantities checked, R regressions, I improved, U undeclared``."""
    count = len(comparisons)
    regressions = sum(not c.ok for c in comparisons)
    improved = sum(c.verdict == "improved" for c in comparisons)
    undeclared = sum(not c.declared for c in comparisons)
    return (
        f"{count} quantities checked, {regressions} regressions, {improved} improved, "
        f"{undeclared} undeclared"
    )


def comparison_markdown(comparisons: list[Comparison], golden_path, results_path) -> str:
    """report.md: the verdict, the counts and every checked quantity."""
    failed = [c for c in comparisons if not c.ok]
    lines = [
        "# Batch comparison",
        "",
        f"golden `{golden_path}` vs results `{results_path}`: "
        + ("**no regression**" if not failed else f"**{len(failed)} regression(s)**"),
        f"({summary(comparisons)})",
        "",
        "| case | metric | golden | now | delta | tolerance | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        cells = [c.case, c.metric + (f" [{c.unit}]" if c.unit else "")] + [
            f"{x:.6g}" if isinstance(x, float) else ("-" if x is None else str(x))
            for x in (c.golden, c.now, c.delta, c.tolerance)
        ]
        verdict = f"**{c.verdict}**" if c.verdict == "REGRESSION" else c.verdict
        lines.append("| " + " | ".join(cells + [verdict]) + " |")
    return "\n".join(lines) + "\n"
