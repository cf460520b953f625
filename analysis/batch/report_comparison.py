"""The batch report's comparison with the golden metrics: change figures and tables.

Every compared metric's change relative to its tolerance (|now − golden| / tolerance, log axis,
1 = the tolerance; an exact quantity 0 or ∞): an overview figure with one row per case, a detail
figure labelling the metrics that moved most (regressions first), and the tables of the
quantities that are not ok and of all of them
(:func:`primo.analysis.batch.compare.compare_rows` makes the comparisons).
"""

from __future__ import annotations

import math

from primo.analysis.batch.report_html import _e, _label, _png, _table, _wrap

#: Metrics per panel of the change figure: the largest ratios are shown, the rest in the tables.
MAX_METRICS_PER_FIGURE = 40

_DIRECTIONS = {"higher": "higher is worse", "lower": "lower is worse", "both": "either way"}
_COLORS = {"REGRESSION": "#d62728", "improved": "#2ca02c", "ok": "#1f77b4"}


def _verdict(c) -> str:
    """A comparison's verdict ('' until the comparison fills it: ok if ok, else REGRESSION)."""
    return c.verdict or ("ok" if c.ok else "REGRESSION")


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
