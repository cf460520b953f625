"""A batch's results as one self-contained HTML page with figures (``report.html``).

:func:`WriteBatchReport` writes what ``primo batch compare`` and ``primo batch show`` print, for
a reader in a browser: the verdict, the counts and the provenance of the results (and of the
golden metrics); with comparisons, every compared metric's change relative to its tolerance
(|now − golden| / tolerance, log axis, 1 = the tolerance) and the tables of the quantities that
are not ok and of all of them (:mod:`primo.analysis.batch.report_comparison`); for sampled
cases (ids ``<case>/000`` …) each study's success rate with its 95 % Wilson interval
(:func:`primo.analysis.batch.run.study`), the distributions of its success-criterion metrics
with their bounds, each drawn parameter against the first criterion metric, and the worst run
(:mod:`primo.analysis.batch.report_studies`); the breaking-point searches
(:mod:`primo.analysis.batch.report_breaking_points`); the rows whose status is not ``ok`` with
their error text.

This module assembles the page (header, provenance, the run tables) and finds its inputs: the
suite of the rows (:func:`suite_of_rows`, :func:`suite_criteria`) and the metrics' units
(:func:`registry_unit`).

The page needs nothing else: inline CSS, no script, figures as base64 PNGs (matplotlib, Agg).
Every piece of text from the rows is escaped (``html.escape``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

from primo.analysis.batch.report_breaking_points import _breaking_points_section
from primo.analysis.batch.report_comparison import _comparison_section, _verdict
from primo.analysis.batch.report_html import _e, _table
from primo.analysis.batch.report_studies import _is_sample, _studies_section
from primo.analysis.batch.suite import load_suite
from primo.diagrams.registry import get_scenario
from primo.systems.core.errors import PrimoError, UnknownNameError
from primo.systems.core.registry import RegistryError

_STATUSES = ("ok", "failed", "diverged", "timeout")
_PROVENANCE_KEYS = ("commit", "dirty", "drake", "numpy", "python", "host", "cpu")

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
  margin:0 auto;max-width:1300px;padding:0 24px 48px;color:#222;line-height:1.4}
h1{margin:24px 0 8px} h2{border-bottom:1px solid #ccc;padding-bottom:4px;margin-top:32px}
.verdict{font-size:1.4em;font-weight:bold;padding:10px 16px;border-radius:6px;margin:12px 0}
.pass{background:#e6f4ea;color:#1e6b34}.fail{background:#fdecea;color:#a01c1c}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3} td.num{text-align:right;font-variant-numeric:tabular-nums;
  font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace}
tr.REGRESSION td{background:#fdecea} tr.improved td{background:#e6f4ea}
td.err{font-family:ui-monospace,Menlo,Consolas,monospace;white-space:pre-wrap;
  word-break:break-word;max-width:760px}
img{max-width:100%;height:auto;display:block;margin:8px 0}
.note{color:#555;font-size:13px} code{background:#f3f3f3;padding:0 3px}
details summary{cursor:pointer;font-weight:bold;margin:8px 0}
.meta td:first-child{font-weight:bold}
"""


def WriteBatchReport(
    path: str | Path,
    rows: list[dict],
    comparisons: list | None = None,
    *,
    title: str,
    golden_path: str | Path | None = None,
    results_path: str | Path | None = None,
    golden: dict | None = None,
    suite=None,
    unit_of: Callable[[str, str], str] | None = None,
) -> Path:
    """Writes the report of a batch's rows (and its comparisons) as one HTML file.

    Args:
        path: the HTML file to write (its folder must exist).
        rows: the batch's rows (:func:`primo.analysis.batch.run.read_rows`).
        comparisons: :func:`primo.analysis.batch.compare.compare_rows` of the rows against golden
            metrics; None: a report of the results alone (e.g. a Monte Carlo study).
        title: the page's title.
        golden_path: the golden YAML (named in the header).
        results_path: the results folder or journal (named in the header).
        golden: the golden dict (:func:`primo.analysis.batch.compare.load_golden`): its
            ``provenance``, if any, is shown next to the results'.
        suite: the :class:`~primo.analysis.batch.suite.BatchSuite` the rows were run from: its
            success criteria (bounds) for the study figures; without it the criteria are the
            metrics named in the rows' ``unmet`` lists, their bounds inferred where the
            passing and failing values are separated.
        unit_of: ``unit_of(scenario, metric) -> unit`` for the axis labels of the studies and
            of comparisons without a unit (e.g. :func:`registry_unit`); "" when unknown.

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")

    path = Path(path)
    unit_of = unit_of or (lambda scenario, metric: "")
    scenario_of = {r["case"]: r.get("scenario", "") for r in rows}
    body = [f"<h1>{_e(title)}</h1>"]
    body += _header(rows, comparisons, golden_path, results_path, golden)
    if comparisons:
        body += _comparison_section(comparisons, scenario_of, unit_of)
    studies = sorted({r["case"].split("/")[0] for r in rows if _is_sample(r["case"])})
    if studies:
        declared = {name: suite_criteria(suite, name) for name in studies}
        body += _studies_section(rows, studies, declared, unit_of)
    body += _breaking_points_section(rows, suite)
    body += _problem_section(rows)
    body += _cases_section(rows)
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
    path.write_text(page, encoding="utf-8")
    return path


def suite_of_rows(rows: list[dict], name_or_path=None):
    """The suite the rows were run from: ``name_or_path``, else their built-in suite; or None.

    The rows carry only the suite's name: a suite run from a user's YAML is found only when
    its path is given. A built-in suite that cannot be loaded is no error (the report then
    infers the criteria).

    Raises:
        ConfigError: ``name_or_path`` given but not a loadable suite.
    """
    if name_or_path:  # asked for: a bad name or file is the user's error, raised
        return load_suite(name_or_path)
    names = sorted({r["suite"] for r in rows if r.get("suite")})
    if len(names) != 1:
        return None
    try:
        return load_suite(names[0])
    except PrimoError:
        return None


def suite_criteria(suite, case_id: str) -> list[dict] | None:
    """A suite case's success criteria as :func:`~primo.analysis.batch.run.study` takes them."""
    for case in suite.cases if suite is not None else ():
        if case.id == case_id:
            return [{"metric": c.metric, "min": c.min, "max": c.max} for c in case.success]
    return None


def registry_unit(scenario: str, metric: str) -> str:
    """The unit a scenario declares for a metric (its first matching MetricSpec), else ""."""
    for spec in _metric_specs(scenario):
        if spec.matches(metric):
            return "" if spec.unit in ("?", "1") else spec.unit
    return ""


@functools.lru_cache(maxsize=None)
def _metric_specs(scenario: str) -> tuple:
    """A scenario's declared MetricSpecs; () when unknown (the report still gets written)."""
    try:
        return tuple(get_scenario(scenario).metric_specs)
    except (UnknownNameError, RegistryError):  # a suite's scenario primo does not know
        return ()


def _header(rows, comparisons, golden_path, results_path, golden) -> list[str]:
    counts = {s: sum(r["status"] == s for r in rows) for s in _STATUSES}
    others = len(rows) - sum(counts.values())
    out = []
    if comparisons:
        verdicts = [_verdict(c) for c in comparisons]
        regressions = verdicts.count("REGRESSION")
        improved = verdicts.count("improved")
        if regressions:
            text = f"{regressions} regression{'s' if regressions > 1 else ''}"
            out.append(f'<div class="verdict fail">{_e(text)}</div>')
        else:
            out.append('<div class="verdict pass">no regression</div>')
        checked = (
            f"{len(comparisons)} quantities checked: {regressions} regression(s), "
            f"{improved} improved, {verdicts.count('ok')} ok"
        )
    else:
        bad = len(rows) - counts["ok"]
        css, text = (
            ("pass", f"all {len(rows)} runs ok")
            if not bad
            else ("fail", f"{bad} of {len(rows)} runs not ok")
        )
        out.append(f'<div class="verdict {css}">{_e(text)} (no golden comparison)</div>')
        checked = ""
    status = ", ".join(f"{v} {k}" for k, v in counts.items()) + (
        f", {others} other" if others else ""
    )
    meta = [["runs", f"{len(rows)} ({status})"]]
    if checked:
        meta.append(["compared", checked])
    if results_path is not None:
        meta.append(["results", str(results_path)])
    if golden_path is not None:
        meta.append(["golden", str(golden_path)])
    suites = sorted({str(r.get("suite", "")) for r in rows if r.get("suite")})
    if suites:
        meta.append(["suite", ", ".join(suites)])
    meta.append(["report written", datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")])
    out.append('<table class="meta">')
    out += [f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in meta]
    out.append("</table>")
    out += _provenance(rows, golden)
    return out


def _provenance(rows, golden) -> list[str]:
    """The results' provenance (each distinct one, with its run count) and the golden's."""
    distinct: list[tuple[dict, int]] = []
    for r in rows:
        p = r.get("provenance") or {}
        for k, (q, n) in enumerate(distinct):
            if q == p:
                distinct[k] = (q, n + 1)
                break
        else:
            distinct.append((p, 1))
    columns = []
    for p, n in distinct:
        if p:
            name = "results" if len(distinct) == 1 else f"results ({n} runs)"
            columns.append((name, p))
    if golden and golden.get("provenance"):
        columns.append(("golden", golden["provenance"]))
    if not columns:
        return ['<p class="note">no provenance recorded</p>']
    keys = list(_PROVENANCE_KEYS) + sorted(
        {k for _, p in columns for k in p} - set(_PROVENANCE_KEYS)
    )
    table = [[k] + [p.get(k, "-") for _, p in columns] for k in keys]
    out = ["<h3>Provenance</h3>", _table(["", *(name for name, _ in columns)], table)]
    if len(columns) > 1:
        differ = [k for k in keys if len({str(p.get(k)) for _, p in columns}) > 1]
        if differ:
            out.append(f'<p class="note">differ: {_e(", ".join(differ))}</p>')
    return out


def _problem_section(rows) -> list[str]:
    bad = [r for r in rows if r["status"] != "ok"]
    if not bad:
        return []
    out = [f"<h2>Runs not ok ({len(bad)})</h2>"]
    table = [
        [r["case"], r.get("scenario", ""), r["status"], r.get("wall_time"), r.get("error", "")]
        for r in bad
    ]
    header = ["case", "scenario", "status", "wall time [s]", "error"]
    out.append(_table(header, table, column_class={4: "err"}))
    return out


def _cases_section(rows) -> list[str]:
    table = []
    for r in rows:
        unmet = ", ".join(r.get("unmet", []))
        success = "yes" if r.get("success") else ("no" if "/" in r["case"] else "")
        table.append(
            [
                r["case"],
                r.get("scenario", ""),
                r["status"],
                r.get("wall_time"),
                r.get("realtime_factor"),
                success,
                unmet,
            ]
        )
    header = ["case", "scenario", "status", "wall time [s]", "realtime factor", "success", "unmet"]
    return [
        f"<details><summary>All {len(rows)} runs</summary>",
        _table(header, table),
        "</details>",
    ]
