"""The batch report's breaking-point searches: each search's bracket and its evaluated points.

A search (:func:`primo.analysis.batch.bisect.breaking_point`) bisects one key between a value
that succeeds and one that fails; the section tabulates the final bracket per search and draws
the values evaluated in each round.
"""

from __future__ import annotations

from primo.analysis.batch.bisect import breaking_point
from primo.analysis.batch.report_html import _png, _table


def _breaking_points_section(rows, suite) -> list[str]:
    """The suite's breaking-point searches: the bracket per search and its evaluated points."""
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
