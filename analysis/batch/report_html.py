"""The HTML and figure primitives of the batch report (``report.html``): escaping, numbers, tables.

Shared by the report's modules (:mod:`primo.analysis.batch.report` and its section modules
``report_comparison``, ``report_studies``, ``report_breaking_points``); the underscore names
are the report's own helpers, not an API. Every piece of text is escaped (``html.escape``);
a figure becomes an inline base64 PNG (matplotlib, Agg).
"""

from __future__ import annotations

import base64
import html
import io
import math
import re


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
