"""The batch report's sampled studies (ids ``<case>/000`` …): rates, distributions, worst runs.

Per study: its success rate with its 95 % Wilson interval
(:func:`primo.analysis.batch.run.study`), the distributions of its success-criterion metrics
with their bounds, each drawn parameter against the first criterion metric, and the worst run
(or, when every run succeeded, the one closest to a bound). The criteria are the suite's; without
a suite they are the metrics named in the rows' ``unmet`` lists, their bounds inferred where the
passing and failing values are separated.
"""

from __future__ import annotations

import math

from primo.analysis.batch.report_html import _e, _fmt, _label, _pct, _png, _table, _wrap
from primo.analysis.batch.run import study


def _criteria(study_id, runs, declared) -> tuple[list[dict], bool]:
    """The study's criteria ({metric, min, max, inferred}) and whether they come from the suite.

    Args:
        study_id: the study's case id (``<case>`` of its runs ``<case>/000`` …).
        runs: the study's rows.
        declared: the suite's criteria of the case
            (:func:`~primo.analysis.batch.report.suite_criteria`); None: inferred from ``runs``.
    """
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


def _studies_section(rows, studies, declared, unit_of) -> list[str]:
    """The studies' section; ``declared``: study id → the suite's criteria (or None)."""
    summaries, details = [], []
    for name in studies:
        runs = [r for r in rows if r["case"].split("/")[0] == name and _is_sample(r["case"])]
        criteria, from_suite = _criteria(name, runs, declared[name])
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
