"""A batch's results as one self-contained HTML page with figures (``report.html``).

:func:`WriteBatchReport` writes what ``primo batch compare`` and ``primo batch show`` print, for
a reader in a browser: the verdict, the counts and the provenance of the results (and of the
golden metrics); with comparisons, every compared metric's change relative to its tolerance
(|now − golden| / tolerance, log axis, 1 = the tolerance) and the tables of the quantities that
are not ok and of all of them; for sampled cases (ids ``<case>/000`` …) each study's success
rate with its 95 % Wilson interval (:func:`primo.analysis.batch.run.study`), the distributions of
its
success-criterion metrics with their bounds, each drawn parameter against the first criterion
metric, and the worst run; the rows whose status is not ``ok`` with their error text.

The page needs nothing else: inline CSS, no script, figures as base64 PNGs (matplotlib, Agg).
Every piece of text from the rows is escaped (``html.escape``).
"""

from __future__ import annotations

import base64
import functools
import html
import io
import math
import re
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

#: Metrics per panel of the change figure: the largest ratios are shown, the rest in the tables.
MAX_METRICS_PER_FIGURE = 40

_STATUSES = ("ok", "failed", "diverged", "timeout")
_PROVENANCE_KEYS = ("commit", "dirty", "drake", "numpy", "python", "host", "cpu")
_DIRECTIONS = {"higher": "higher is worse", "lower": "lower is worse", "both": "either way"}
_COLORS = {"REGRESSION": "#d62728", "improved": "#2ca02c", "ok": "#1f77b4"}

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
        body += _studies_section(rows, studies, suite, unit_of)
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
    from primo.analysis.batch.suite import load_suite
    from primo.systems.core.errors import PrimoError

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
        from primo.diagrams.registry import get_scenario

        return tuple(get_scenario(scenario).metric_specs)
    except Exception:  # an unknown scenario or a registry that fails to import: no units
        return ()


# --- small helpers ------------------------------------------------------------------------------


def _e(value) -> str:
    """Escaped text of any value (for HTML text and attribute values)."""
    return html.escape(str(value), quote=True)


def _fmt(x) -> str:
    """A number with 6 significant digits, '-' for None, else the value as text."""
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float)):
        return f"{x:.6g}"
    return "-" if x is None else str(x)


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _verdict(c) -> str:
    """A comparison's verdict ('' until the comparison fills it: ok if ok, else REGRESSION)."""
    return c.verdict or ("ok" if c.ok else "REGRESSION")


def _wrap(name: str, width: int = 42) -> str:
    """A long metric name on several lines, broken after '.', '_' or ' ' where possible."""
    if len(name) <= width:
        return name
    lines, line = [], ""
    for token in re.findall(r"[^._ ]+[._ ]?|[._ ]", name):
        if line and len(line) + len(token) > width:
            lines.append(line)
            line = ""
        while len(token) > width:  # one token longer than a line: cut it
            lines.append(token[:width])
            token = token[width:]
        line += token
    return "\n".join(lines + ([line] if line else []))


def _label(name: str, unit: str) -> str:
    """``name [unit]``; a ratio's ``1`` and an unknown ``?`` unit are left out."""
    return f"{name} [{unit}]" if unit and unit not in ("1", "?") else name


def _png(fig) -> str:
    """The figure as an <img> with an inline base64 PNG (the figure is closed)."""
    import matplotlib.pyplot as plt

    titles = [fig.get_suptitle()]
    titles += [ax.get_title() for ax in fig.axes]
    alt = next((t for t in titles if t), "figure")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'


def _table(
    header: list[str],
    rows: list[list],
    *,
    classes: list[str] | None = None,
    column_class: dict[int, str] | None = None,
) -> str:
    """An HTML table; cells are escaped; numbers right-aligned; row and column CSS classes."""
    out = ["<table><thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead>"]
    out.append("<tbody>")
    for k, row in enumerate(rows):
        cls = f' class="{_e(classes[k])}"' if classes and classes[k] else ""
        cells = []
        for j, cell in enumerate(row):
            if isinstance(cell, (int, float)) and not isinstance(cell, bool):
                cells.append(f'<td class="num">{_e(_fmt(cell))}</td>')
            elif column_class and j in column_class:
                cells.append(f'<td class="{column_class[j]}">{_e(_fmt(cell))}</td>')
            else:
                cells.append(f"<td>{_e(_fmt(cell))}</td>")
        out.append(f"<tr{cls}>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


# --- header -------------------------------------------------------------------------------------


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


# --- comparisons --------------------------------------------------------------------------------


def _ratio(c) -> float | None:
    """|now − golden| / tolerance of a numeric comparison (0 same, ∞ beyond an exact one).

    A status counts as an exact quantity (0 unchanged, ∞ changed): the figures show it too.
    """
    if c.metric == "status":
        return 0.0 if c.ok else math.inf
    if not isinstance(c.golden, (int, float)):
        return None
    if c.now is None or not isinstance(c.now, (int, float)):
        return math.inf
    delta = abs(float(c.now) - float(c.golden))
    if not math.isfinite(delta):  # ∞ or NaN golden or now: same (ok) or not
        return 0.0 if c.ok else math.inf
    if not c.tolerance:  # compared exactly
        return 0.0 if delta == 0 else math.inf
    return delta / c.tolerance


def _comparison_section(comparisons, scenario_of, unit_of) -> list[str]:
    def unit(c):
        known = "" if c.unit in ("", "?") else c.unit
        return known or unit_of(scenario_of.get(c.case, ""), c.metric)

    out = ["<h2>Comparison with the golden metrics</h2>"]
    numeric = [(c, r) for c in comparisons if (r := _ratio(c)) is not None]
    if numeric:
        out += _ratio_figure(numeric, unit)
    header = ["case", "metric", "unit", "golden", "now", "delta", "tolerance", "direction"]
    header.append("verdict")

    def line(c):
        if c.metric == "status":
            direction = "must be unchanged"
        else:
            direction = _DIRECTIONS.get(c.regression, c.regression)
            direction += "" if getattr(c, "declared", True) else " (undeclared)"
        return [
            c.case,
            c.metric,
            unit(c) if c.metric != "status" else "",
            c.golden,
            c.now,
            c.delta,
            c.tolerance,
            direction,
            _verdict(c),
        ]

    not_ok = [c for c in comparisons if _verdict(c) != "ok"]
    out.append(f"<h3>Not ok ({len(not_ok)})</h3>")
    if not_ok:
        out.append(_table(header, [line(c) for c in not_ok], classes=[_verdict(c) for c in not_ok]))
    else:
        out.append('<p class="note">every quantity is within its tolerance</p>')
    out.append(f"<details><summary>All {len(comparisons)} compared quantities</summary>")
    out.append(
        _table(header, [line(c) for c in comparisons], classes=[_verdict(c) for c in comparisons])
    )
    out.append("</details>")
    return out


def _ratio_scale(numeric) -> tuple[float, float]:
    """Where a figure draws a ratio of 0 (floor) and of ∞ (ceiling): decades past the data."""
    finite = [r for _, r in numeric if 0 < r < math.inf]
    floor = min(1e-2, min(finite) / 10) if finite else 1e-2
    ceiling = max(10.0, max(finite) * 10) if finite else 10.0
    return 10.0 ** math.floor(math.log10(floor)), 10.0 ** math.ceil(math.log10(ceiling))


def _draw_ratios(ax, points, floor, ceiling):
    """Dots at (ratio, y) coloured by verdict; 0 at the floor (hollow), ∞ at the ceiling (▶)."""
    import numpy as np

    zero = [y for y, r, _ in points if r == 0]
    if zero:
        ax.plot(
            [floor] * len(zero),
            zero,
            "o",
            mfc="none",
            color="#999",
            label="equal to golden (0)",
            markersize=6,
        )
    for kind, name in (
        ("ok", "within tolerance"),
        ("improved", "improved"),
        ("REGRESSION", "regression"),
    ):
        pts = [(y, r) for y, r, v in points if v == kind and 0 < r < math.inf]
        if pts:
            py, pr = np.array(pts).T
            ax.plot(pr, py, "o", color=_COLORS[kind], label=name, markersize=6, alpha=0.85)
    inf = [y for y, r, _ in points if r == math.inf]
    if inf:
        ax.plot(
            [ceiling] * len(inf),
            inf,
            ">",
            color=_COLORS["REGRESSION"],
            markersize=8,
            label="missing, non-finite, or an exact metric changed",
            clip_on=False,
        )
    ax.axvline(1.0, color="k", linestyle="--", linewidth=1, label="tolerance (ratio 1)")
    ax.set_xscale("log")
    ax.set_xlim(floor / 2, ceiling * 2)
    from matplotlib.ticker import FuncFormatter, LogFormatterSciNotation

    decade = LogFormatterSciNotation()

    def tick(x, pos):  # the two ends are not ratios: they read 0 and ∞
        if math.isclose(x, floor):
            return "0"
        if math.isclose(x, ceiling):
            return "∞"
        return decade(x, pos)

    ax.xaxis.set_major_formatter(FuncFormatter(tick))
    ax.grid(axis="x", which="major", alpha=0.3)
    ax.set_xlabel(
        "|now − golden| / tolerance  (log scale, 0 and ∞ at the ends; > 1 is outside the tolerance)"
    )


def _layout_with_legend(fig, ax):
    """tight_layout, then the legend in a strip under the axes (never over a point)."""
    strip = 0.45 / fig.get_figheight()  # [figure fraction] for two legend lines
    fig.tight_layout(rect=(0, strip, 1, 1))
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=3,
        fontsize=8,
        frameon=False,
    )


def _ratio_figure(numeric, unit) -> list[str]:
    """Two figures of |now − golden| / tolerance: every metric per case, the largest labelled.

    The overview draws every compared numeric metric as a dot on its case's row (≤ 40 cases a
    figure); the detail labels the :data:`MAX_METRICS_PER_FIGURE` metrics that moved most
    (regressions first), grouped by case.
    """
    import matplotlib.pyplot as plt

    n = len(numeric)
    identical = sum(r == 0 for _, r in numeric)
    if identical == n:
        return [
            f'<p class="note">all {n} compared quantities (metrics, statuses) equal their golden '
            "values exactly (|now − golden| = 0): nothing to draw.</p>"
        ]
    floor, ceiling = _ratio_scale(numeric)
    out = []
    cases = list(dict.fromkeys(c.case for c, _ in numeric))
    for start in range(0, len(cases), MAX_METRICS_PER_FIGURE):
        page = cases[start : start + MAX_METRICS_PER_FIGURE]
        row = {case: k for k, case in enumerate(page)}
        points = [(row[c.case], r, _verdict(c)) for c, r in numeric if c.case in row]
        counts = {case: sum(c.case == case for c, _ in numeric) for case in page}
        fig, ax = plt.subplots(figsize=(11, 1.6 + 0.32 * len(page)))
        _draw_ratios(ax, points, floor, ceiling)
        ax.set_yticks(range(len(page)))
        ax.set_yticklabels([f"{_wrap(case, 40)} ({counts[case]})" for case in page], fontsize=8)
        ax.set_ylim(len(page) - 0.5, -0.5)
        part = (
            ""
            if len(cases) <= MAX_METRICS_PER_FIGURE
            else (f", cases {start + 1}–{start + len(page)} of {len(cases)}")
        )
        ax.set_title(f"Every compared quantity, one row per case (quantities per case){part}")
        _layout_with_legend(fig, ax)
        out.append(_png(fig))

    # Regressions first, then by ratio: the figure never hides a regression behind a large ok.
    moved = [k for k in range(n) if numeric[k][1] > 0]
    moved.sort(key=lambda k: (_verdict(numeric[k][0]) != "REGRESSION", -numeric[k][1]))
    shown = sorted(moved[:MAX_METRICS_PER_FIGURE])  # back in the comparisons' (case) order
    labels, ys, bold, points = [], [], [], []
    case, y = None, 0
    for k in shown:
        c, r = numeric[k]
        if c.case != case:
            case = c.case
            labels.append(_wrap(case, 48))
            bold.append(True)
            ys.append(y)
            y += 1
        labels.append(_wrap(_label(c.metric, unit(c)), 48))
        bold.append(False)
        ys.append(y)
        points.append((y, r, _verdict(c)))
        y += 1
    height = 1.6 + sum(label.count("\n") + 1 for label in labels) * 0.24
    fig, ax = plt.subplots(figsize=(11, max(2.4, height)))
    for yy, r, verdict in points:  # a stem from the floor: the length reads as the change
        if 0 < r < math.inf:
            ax.hlines(yy, floor, r, color=_COLORS[verdict], linewidth=1.5, alpha=0.5)
    _draw_ratios(ax, points, floor, ceiling)
    ax.set_yticks(ys)
    ax.set_yticklabels(labels, fontsize=8)
    for tick, is_case in zip(ax.get_yticklabels(), bold):
        if is_case:
            tick.set_fontweight("bold")
            tick.set_fontsize(9)
    for y_case, is_case in zip(ys, bold):
        if is_case and y_case:
            ax.axhline(y_case - 0.5, color="#ccc", linewidth=0.8)
    ax.set_ylim(y - 0.5, -0.5)  # first case on top
    what = (
        f"the {len(shown)} largest of {len(moved)}"
        if len(moved) > len(shown)
        else f"all {len(moved)}"
    )
    ax.set_title(f"Metrics that moved, by case ({what} with |now − golden| > 0)")
    _layout_with_legend(fig, ax)
    out.append(_png(fig))
    notes = [f"{identical} of {n} compared quantities equal their golden values exactly."]
    regressions = sum(_verdict(c) == "REGRESSION" for c, _ in numeric)
    if regressions > len(shown):
        notes.append(
            f"Labelled: the {len(shown)} largest of the {regressions} regressions; the other "
            f"{len(moved) - len(shown)} quantities that moved are in the overview and the tables."
        )
    elif len(moved) > len(shown):
        notes.append(
            f"{len(moved) - len(shown)} quantities that moved less are not labelled (every "
            "regression is); all are in the overview and in the table below."
        )
    out.append(f'<p class="note">{_e(" ".join(notes))}</p>')
    return out


# --- studies ------------------------------------------------------------------------------------


def _criteria(study_id, runs, suite) -> tuple[list[dict], bool]:
    """The study's criteria ({metric, min, max, inferred}) and whether they come from the suite."""
    declared = suite_criteria(suite, study_id)
    if declared is not None:
        return [dict(c, inferred=False) for c in declared], True
    names = []
    for r in runs:
        for m in r.get("unmet", []):
            if m not in names:
                names.append(m)
    criteria = []
    for m in names:
        ok = [r for r in runs if r["status"] == "ok" and _finite(r["metrics"].get(m))]
        passed = [r["metrics"][m] for r in ok if m not in r.get("unmet", [])]
        failed = [r["metrics"][m] for r in ok if m in r.get("unmet", [])]
        low, high = -math.inf, math.inf
        if passed and failed and max(passed) < min(failed):
            high = (max(passed), min(failed))  # the bound lies in between
        elif passed and failed and min(passed) > max(failed):
            low = (max(failed), min(passed))
        criteria.append({"metric": m, "min": low, "max": high, "inferred": True})
    return criteria, False


def _is_sample(case: str) -> bool:
    """A sampled run's id (``<case>/007``), not a bisection's (``<case>/bisect/r01p2``)."""
    return "/" in case and "/bisect/" not in case


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _bound_value(bound) -> float:
    """A bound as a number (an inferred one, a (pass, fail) interval, at its middle)."""
    return 0.5 * (bound[0] + bound[1]) if isinstance(bound, tuple) else bound


def _margin(run, criteria) -> float:
    """How close a successful run is to failing: its smallest distance to a bound.

    Relative to the bound's size (max(|bound|, 1e-12)), as
    :func:`primo.analysis.batch.run.violation`
    measures a miss; ∞ without a finite bound.
    """
    margin = math.inf
    for c in criteria:
        value = run["metrics"].get(c["metric"])
        if not _finite(value):
            continue
        for bound, distance in ((c["min"], value - c["min"]), (c["max"], c["max"] - value)):
            if math.isfinite(bound):
                margin = min(margin, distance / max(abs(bound), 1e-12))
    return margin


def _scalar_parameters(runs) -> list[tuple[str, list]]:
    """(name, values per run) of each drawn scalar (vector components as ``key[i]``)."""
    names: list[str] = []
    values: list[dict] = []
    for r in runs:
        flat = {}
        for key, value in (r.get("parameters") or {}).items():
            if isinstance(value, (list, tuple)):
                if len(value) == 1:
                    flat[key] = value[0]
                else:
                    flat.update({f"{key}[{i}]": v for i, v in enumerate(value)})
            else:
                flat[key] = value
        values.append(flat)
        names += [k for k in flat if k not in names]
    out = []
    for name in names:
        column = [v.get(name) for v in values]
        numbers = [x for x in column if _finite(x)]
        if len(set(numbers)) > 1:  # a constant component (a 0 z force) says nothing
            out.append((name, column))
    return out


def _studies_section(rows, studies, suite, unit_of) -> list[str]:
    from primo.analysis.batch.run import study

    summaries, details = [], []
    for name in studies:
        runs = [r for r in rows if r["case"].split("/")[0] == name and _is_sample(r["case"])]
        criteria, from_suite = _criteria(name, runs, suite)
        # The suite's criteria rank the failures as `primo batch show` does (batch_run.violation).
        summaries.append(study(rows, name, criteria if from_suite else None))
        details.append((runs, criteria, from_suite))
    out = ["<h2>Sampled studies</h2>"]
    bisections = sum("/bisect/" in r["case"] for r in rows)
    if bisections:
        out.append(f'<p class="note">{bisections} bisection runs are not part of the studies.</p>')
    out.append(_rate_figure(summaries))
    table = []
    for s in summaries:
        low, high = s["wilson95"]
        table.append(
            [
                s["case"],
                s["runs"],
                s["successes"],
                _pct(s["rate"]),
                _pct(low),
                _pct(high),
                f"{s['rate']:.4f} [{low:.4f}, {high:.4f}]",
            ]
        )
    header = ["study", "runs", "successes", "rate", "Wilson 95 % low", "high", "as fractions"]
    out.append(_table(header, table))
    for s, (runs, criteria, from_suite) in zip(summaries, details):
        out += _study_detail(s, runs, criteria, from_suite, unit_of)
    return out


def _breaking_points_section(rows, suite) -> list[str]:
    """The suite's breaking-point searches: the bracket per search and its evaluated points."""
    from primo.analysis.batch.bisect import breaking_point

    searches = [c for c in (suite.cases if suite is not None else []) if c.is_search]
    results = [breaking_point(case, rows) for case in searches]
    results = [r for r in results if r["evaluations"] or r["bracket_ok"] is not None]
    if not results:
        return []
    out = ["<h2>Breaking points</h2>"]
    out.append(
        '<p class="note">Each search bisects one key between a value that succeeds and one that '
        "fails (the case's success criteria), several points a round; the breaking point lies "
        "between the last success and the first failure.</p>"
    )
    table = []
    for r in results:
        if r["bracket_ok"] is False:
            verdict = "the ends did not bracket a failure"
        elif not r["finished"]:
            verdict = "unfinished"
        else:
            verdict = "ok" if r["monotone"] else "not monotone: first crossing kept"
        table.append(
            [r["case"], r["parameter"], r["survives"], r["fails"], r["width"], r["rounds"],
             r["evaluations"], verdict]
        )  # fmt: skip
    header = ["search", "parameter", "survives", "fails", "width", "rounds", "runs", "verdict"]
    out.append(_table(header, table))
    out.append(_breaking_points_figure(results))
    return out


def _breaking_points_figure(results) -> str:
    """Per search, the evaluated values (green: succeeded, red: failed) by round."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(9, 1.6 + 1.1 * len(results)), squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        for k, point in enumerate(r["points"]):
            round_ = int(point["run"].split("/r")[-1].split("p")[0])
            ax.plot(
                point["value"], round_, "o" if point["succeeded"] else "X",
                color="#2ca02c" if point["succeeded"] else "#d62728", markersize=7,
            )  # fmt: skip
        if r["bracket_ok"]:
            ax.axvspan(min(r["survives"], r["fails"]), max(r["survives"], r["fails"]),
                       color="#ff7f0e", alpha=0.3, lw=0)  # fmt: skip
        ax.set_title(f"{r['case']}: {r['parameter']}", fontsize=9)
        ax.set_ylabel("round")
        ax.invert_yaxis()
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("searched value (o succeeded, x failed; band: the final bracket)")
    fig.tight_layout()
    return _png(fig)


def _rate_figure(summaries) -> str:
    """Success rate per study with its Wilson 95 % interval (dot and whisker)."""
    import matplotlib.pyplot as plt

    n = len(summaries)
    fig, ax = plt.subplots(figsize=(10, 1.3 + 0.45 * n))
    for k, s in enumerate(summaries):
        low, high = s["wilson95"]
        if not s["runs"]:
            continue
        ax.plot([100 * low, 100 * high], [k, k], color="#1f77b4", linewidth=2.5)
        ax.plot([100 * low] * 2, [k - 0.15, k + 0.15], color="#1f77b4", linewidth=2)
        ax.plot([100 * high] * 2, [k - 0.15, k + 0.15], color="#1f77b4", linewidth=2)
        ax.plot(100 * s["rate"], k, "o", color="#1f77b4", markersize=9)
        text = f"{s['successes']}/{s['runs']} = {100 * s['rate']:.1f} %"
        text += f"  [{100 * low:.1f}, {100 * high:.1f}]"
        ax.annotate(
            text,
            (100 * s["rate"], k),
            xytext=(0, 9),
            textcoords="offset points",
            ha="center",
            fontsize=8,
        )
    ax.set_yticks(range(n))
    ax.set_yticklabels([_wrap(s["case"], 40) for s in summaries], fontsize=9)
    ax.set_ylim(n - 0.4, -0.7)
    ax.set_xlim(-2, 102)
    ax.set_xlabel("success rate [%]  (dot: rate; bar: 95 % Wilson interval)")
    ax.set_title("Success rate per study")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _study_detail(s, runs, criteria, from_suite, unit_of) -> list[str]:
    low, high = s["wilson95"]
    out = [f"<h3>Study <code>{_e(s['case'])}</code></h3>"]
    out.append(
        f"<p>{s['successes']}/{s['runs']} runs succeeded: {_e(_pct(s['rate']))} "
        f"(95 % Wilson interval {_e(_pct(low))} – {_e(_pct(high))})</p>"
    )
    scenario = runs[0].get("scenario", "") if runs else ""
    if criteria:
        described = []
        for c in criteria:
            lo, hi = c["min"], c["max"]
            if isinstance(lo, tuple) or isinstance(hi, tuple):
                b = lo if isinstance(lo, tuple) else hi
                side = "≥" if isinstance(lo, tuple) else "≤"
                described.append(f"{c['metric']} {side} a bound in [{b[0]:.4g}, {b[1]:.4g}]")
            elif math.isfinite(lo) and math.isfinite(hi):
                described.append(f"{lo:.4g} ≤ {c['metric']} ≤ {hi:.4g}")
            elif math.isfinite(lo):
                described.append(f"{c['metric']} ≥ {lo:.4g}")
            elif math.isfinite(hi):
                described.append(f"{c['metric']} ≤ {hi:.4g}")
            else:
                described.append(f"{c['metric']} (no bound)")
        source = "the suite" if from_suite else "inferred from the rows' unmet lists"
        out.append(
            f'<p class="note">success criteria ({_e(source)}): {_e("; ".join(described))}</p>'
        )
    else:
        out.append(
            '<p class="note">no success criteria known (every run met them, and no suite was '
            "given): no distributions drawn.</p>"
        )
    success = [bool(r.get("success")) and r["status"] == "ok" for r in runs]
    if criteria:
        out.append(_histograms(s["case"], runs, success, criteria, scenario, unit_of))
        params = _scalar_parameters(runs)
        if params:
            out.append(_scatter(s["case"], runs, success, criteria[0], params, scenario, unit_of))
    out += _worst(s, runs, criteria if from_suite else [])
    return out


def _panels(n, width=4.2, height=3.2, ncols=3):
    import matplotlib.pyplot as plt

    ncols = min(ncols, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(width * ncols, height * nrows + 0.6), squeeze=False
    )
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def _draw_bounds(ax, criterion, *, vertical: bool):
    """The criterion's bounds on an axis: lines, or a band for an inferred (pass, fail) one."""
    line, span = (ax.axvline, ax.axvspan) if vertical else (ax.axhline, ax.axhspan)
    for key, sign in (("min", "≥"), ("max", "≤")):
        bound = criterion[key]
        if isinstance(bound, tuple):
            span(
                bound[0],
                bound[1],
                color="orange",
                alpha=0.3,
                zorder=0,
                label="bound (inferred range)",
            )
        elif math.isfinite(bound):
            line(bound, color="k", linestyle="--", linewidth=1.2, label="criterion bound")
            # The value on the line itself: one legend serves panels with different bounds.
            if vertical:
                xy, transform, ha, va = (bound, 0.98), ax.get_xaxis_transform(), "left", "top"
            else:
                xy, transform, ha, va = (0.01, bound), ax.get_yaxis_transform(), "left", "bottom"
            ax.text(
                *xy,
                f" {sign} {bound:.4g}",
                transform=transform,
                ha=ha,
                va=va,
                fontsize=8,
                bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1},
            )


def _bin_edges(values, criterion):
    """Histogram bins with a finite criterion bound on an edge (no bin straddles it)."""
    import numpy as np

    bins = min(20, max(5, len(values) // 2))
    low, high = min(values), max(values)
    bounds = [_bound_value(criterion[k]) for k in ("min", "max")]
    bounds = [b for b in bounds if math.isfinite(b)]
    if bounds:
        low, high = min(low, *bounds), max(high, *bounds)
    if high == low:
        return np.array([low - 0.5, low + 0.5])
    width = (high - low) / bins
    if not bounds:
        return np.linspace(low, high, bins + 1)
    anchor = bounds[0]
    start = anchor - math.ceil((anchor - low) / width - 1e-9) * width
    count = math.ceil((high - start) / width - 1e-9)
    return start + width * np.arange(max(count, 1) + 1)


def _figure_legend(fig, axes):
    """One legend for all panels, under them (it never hides a point)."""
    handles = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        fig.legend(
            handles.values(),
            handles.keys(),
            loc="lower center",
            fontsize=8,
            ncol=min(6, len(handles)),
            frameon=False,
            bbox_to_anchor=(0.5, -0.01),
        )


def _sci(ax, axis="both"):
    """Tick labels as plain numbers with a ×10ⁿ offset (no 0.00010 strings)."""
    from matplotlib.ticker import ScalarFormatter

    for name in ("x", "y") if axis == "both" else (axis,):
        scale = (ax.get_xscale if name == "x" else ax.get_yscale)()
        if scale != "linear":
            continue
        formatter = ScalarFormatter(useMathText=True)
        formatter.set_powerlimits((-3, 4))
        (ax.xaxis if name == "x" else ax.yaxis).set_major_formatter(formatter)


def _histograms(study_id, runs, success, criteria, scenario, unit_of) -> str:
    """Per criterion metric: the ok runs' values, successes and failures stacked, bounds drawn."""
    fig, axes = _panels(len(criteria))
    for ax, c in zip(axes, criteria):
        m = c["metric"]
        good = [r["metrics"].get(m) for r, ok in zip(runs, success) if ok]
        bad = [
            r["metrics"].get(m) for r, ok in zip(runs, success) if not ok and r["status"] == "ok"
        ]
        good_f = [x for x in good if _finite(x)]
        bad_f = [x for x in bad if _finite(x)]
        dropped = len(good) + len(bad) - len(good_f) - len(bad_f)
        values = good_f + bad_f
        if values:
            edges = _bin_edges(values, c)
            ax.hist(
                [good_f, bad_f],
                bins=edges,
                stacked=True,
                color=["#2ca02c", "#d62728"],
                label=["success", "failure"],
            )
        else:
            ax.text(0.5, 0.5, "no finite value", transform=ax.transAxes, ha="center")
        _draw_bounds(ax, c, vertical=True)
        name = _label(m, unit_of(scenario, m))
        ax.set_xlabel(_wrap(name, 40), fontsize=9)
        ax.set_ylabel("runs")
        note = f" ({dropped} non-finite not drawn)" if dropped else ""
        ax.set_title(_wrap(f"{m}{note}", 45), fontsize=9)
        ax.tick_params(labelsize=8)
        ax.yaxis.get_major_locator().set_params(integer=True)
        _sci(ax, "x")
    fig.suptitle(f"{study_id}: distribution of each success-criterion metric (ok runs)")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    _figure_legend(fig, axes)
    return _png(fig)


def _scatter(study_id, runs, success, criterion, params, scenario, unit_of) -> str:
    """Each drawn scalar parameter vs the first criterion metric; failures and non-ok runs."""
    import numpy as np

    m = criterion["metric"]
    y = np.array(
        [r["metrics"].get(m, math.nan) if r["status"] == "ok" else math.nan for r in runs],
        dtype=float,
    )
    finite = y[np.isfinite(y)]
    log = finite.size > 1 and finite.min() > 0 and finite.max() / finite.min() > 100
    fig, axes = _panels(len(params))
    for ax, (name, column) in zip(axes, params):
        x = np.array([v if _finite(v) else math.nan for v in column], dtype=float)
        ok = np.array(success)
        status_ok = np.array([r["status"] == "ok" for r in runs])
        pick = np.isfinite(y)
        ax.plot(x[ok & pick], y[ok & pick], "o", color="#2ca02c", label="success", alpha=0.8)
        fail = ~ok & status_ok & pick
        ax.plot(x[fail], y[fail], "X", color="#d62728", label="failure", markersize=8)
        if log:
            ax.set_yscale("log")
        _draw_bounds(ax, criterion, vertical=False)
        broken = ~status_ok | (status_ok & ~pick)
        if broken.any():  # no metric value: a rug at the bottom of the panel
            ax.plot(
                x[broken],
                np.zeros(broken.sum()),
                "v",
                color="k",
                markersize=8,
                transform=ax.get_xaxis_transform(),
                clip_on=False,
                label="not ok / no value",
            )
        ax.set_xlabel(_wrap(name, 40), fontsize=9)
        ax.set_ylabel(_wrap(_label(m, unit_of(scenario, m)), 36), fontsize=9)
        ax.tick_params(labelsize=8)
        _sci(ax)
    fig.suptitle(f"{study_id}: each drawn parameter vs {m}")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    _figure_legend(fig, axes)
    return _png(fig)


def _worst(s, runs, criteria) -> list[str]:
    """The study's worst run (:func:`~primo.analysis.batch.run.study`), parameters and values.

    When every run succeeds: the run closest to a bound (:func:`_margin`), if bounds are known.
    """
    worst = s["worst"]
    if worst is not None:
        run = next(r for r in runs if r["case"] == worst["run"])
        if run["status"] != "ok":
            how = f"status {run['status']}"
        elif worst.get("violation") is not None:
            how = f"largest normalized violation {worst['violation']:.3g}"
        else:
            how = f"{len(worst['unmet'])} criteria unmet"
        title = "Worst run"
    else:
        margins = [(_margin(r, criteria), k) for k, r in enumerate(runs) if r["status"] == "ok"]
        if not criteria or not margins or min(margins)[0] == math.inf:
            return ['<p class="note">every run succeeded (no bounds to rank them by)</p>']
        margin, k = min(margins)
        run = runs[k]
        how = f"every run succeeded; smallest normalized margin to a bound {margin:.3g}"
        title = "Closest run"
    out = [f"<p><b>{title}</b> <code>{_e(run['case'])}</code>: {_e(how)}"]
    if run.get("unmet"):
        out[-1] += f"; unmet {_e(', '.join(run['unmet']))}"
    out[-1] += "</p>"
    table = [
        ["parameter", key, _fmt_value(value)]
        for key, value in (run.get("parameters") or {}).items()
    ]
    names = list(dict.fromkeys([c["metric"] for c in criteria] + list(run.get("unmet", []))))
    table += [["metric", m, _fmt_value(run.get("metrics", {}).get(m))] for m in names]
    if run.get("error"):
        table.append(["error", "", run["error"]])
    out.append(_table(["", "name", "value"], table, column_class={2: "err"}))
    return out


def _fmt_value(value) -> str:
    """A drawn parameter or metric as text: 6 significant digits, lists as [a, b, c]."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return _fmt(value)


# --- rows ---------------------------------------------------------------------------------------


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
