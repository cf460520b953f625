"""The batch HTML report: one self-contained file, every regression named, studies' numbers."""

import base64
import html
import json
import math
import re

import numpy as np
import pytest

from primo.analysis.batch import report as batch_report
from primo.analysis.batch.compare import Comparison
from primo.analysis.batch.report_comparison import MAX_METRICS_PER_FIGURE
from primo.analysis.batch.suite import BatchCase, BatchSuite, Criterion
from primo.analysis.metrics import wilson_interval
from primo.diagrams.cli import main

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SCRIPT = "<script>alert('x')</script>"
PROVENANCE = {
    "commit": "abc123",
    "dirty": False,
    "drake": "1.58.0",
    "numpy": "2.5.5",
    "python": "3.12.1",
    "host": "testhost",
    "cpu": "Test CPU",
}


def _row(case, **fields):
    row = {
        "case": case,
        "scenario": "lwr_joint_motion",
        "overrides": [],
        "sample": 0,
        "parameters": {},
        "status": "ok",
        "error": "",
        "wall_time": 1.0,
        "build_time": 0.2,
        "simulate_time": 0.8,
        "realtime_factor": 0.5,
        "metrics": {},
        "success": True,
        "unmet": [],
        "suite": "synthetic",
        "provenance": PROVENANCE,
    }
    row.update(fields)
    return row


def _study_rows(seed=0, runs=20):
    """A sampled study: error = 1 / kp + noise, success when error ≤ 0.01; two runs fail hard."""
    generator = np.random.default_rng(seed)
    rows = []
    for k in range(runs):
        kp = float(generator.uniform(20.0, 300.0))
        error = 1.0 / kp + float(generator.normal(0.0, 1e-3))
        row = _row(f"gain/{k:03d}", sample=k, parameters={"controller.kp": [kp], "mu": kp / 300})
        if k in (3, 11):
            row.update(status="failed", error=f"ConfigError: bad gain {SCRIPT}", success=False)
        else:
            unmet = [] if error <= 0.01 else ["error_max"]
            row.update(metrics={"error_max": error, "peak": kp}, success=not unmet, unmet=unmet)
        rows.append(row)
    return rows


SUITE = BatchSuite(
    name="synthetic",
    cases=[
        BatchCase(
            id="gain",
            scenario="lwr_joint_motion",
            samples=20,
            success=[Criterion(metric="error_max", max=0.01)],
        )
    ],
)


def _comparisons():
    """ok, improved, two regressions (one with verdict '' as before verdicts existed), status."""
    return [
        Comparison("lwr", "status", "ok", "ok", None, True, verdict="ok"),
        Comparison("lwr", "tracking_error_max", 1e-4, 1e-4, 1e-10, True, "rad", "higher", "ok"),
        Comparison("lwr", "final_error", 0.5, 0.45, 5e-7, True, "rad", "higher", "improved"),
        Comparison("lwr", "settled_error_max", 0.4, 0.44, 4e-7, False, "rad", "higher"),
        Comparison("planar4", "status", "ok", "diverged", None, False, verdict="REGRESSION"),
        Comparison("coman", "cost", 1.0, 1.0 + 3e-7, 1e-6, True, "1", "both", "ok"),
        Comparison(
            "coman", "tracking_error_rms", 7e-3, None, 7e-9, False, "m", "higher", "REGRESSION"
        ),
    ]


def _regression_rows():
    return [
        _row("lwr", metrics={"tracking_error_max": 1e-4}),
        _row("planar4", scenario="planar4_ghc", status="diverged", error=f"diverged {SCRIPT}"),
        _row("coman", scenario="coman_force", metrics={"cost": 1.0}),
    ]


def _images(page: str) -> list[bytes]:
    """The decoded PNG of every <img> (asserting each is an inline base64 PNG)."""
    tags = re.findall(r"<img\b[^>]*>", page)
    data = []
    for tag in tags:
        match = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', tag)
        assert match, tag[:120]
        data.append(base64.b64decode(match.group(1), validate=True))
    return data


@pytest.fixture(scope="module")
def compare_page(tmp_path_factory):
    """A comparison report (with a study in the rows) written once."""
    path = tmp_path_factory.mktemp("report") / "report.html"
    golden = {"suite": "synthetic", "provenance": dict(PROVENANCE, commit="golden0")}
    written = batch_report.WriteBatchReport(
        path,
        _regression_rows() + _study_rows(),
        _comparisons(),
        title="synthetic comparison",
        golden_path="golden.yaml",
        results_path="out/batch",
        golden=golden,
        suite=SUITE,
    )
    assert written == path
    return path.read_text(encoding="utf-8")


def test_the_report_is_one_self_contained_html_file(compare_page):
    """No external resource; every <img> an inline base64 PNG (signature checked)."""
    assert compare_page.startswith("<!DOCTYPE html>")
    assert 'src="http' not in compare_page and "<link" not in compare_page
    assert "<script" not in compare_page  # no script, and the rows' <script> text is escaped
    assert "url(" not in compare_page  # no fonts or images pulled in by the CSS
    images = _images(compare_page)
    assert len(images) >= 4  # overview, moved metrics, study rate, histograms, scatter
    assert all(image.startswith(PNG_SIGNATURE) for image in images)


def test_every_regression_is_named_in_the_not_ok_table(compare_page):
    """Each REGRESSION (verdict '' read from ok=False) appears with its case and metric."""
    start = compare_page.index("<h3>Not ok")
    table = compare_page[start : compare_page.index("<details>", start)]
    regressions = [
        c for c in _comparisons() if (c.verdict or ("ok" if c.ok else "REGRESSION")) != "ok"
    ]
    assert len(regressions) == 4
    for c in regressions:
        assert re.search(rf"<td>{re.escape(c.case)}</td><td>{re.escape(c.metric)}</td>", table), (
            c.case,
            c.metric,
        )
    assert table.count('class="REGRESSION"') == 3 and table.count('class="improved"') == 1
    assert "3 regressions" in compare_page  # the header's verdict


def test_the_header_gives_both_provenances(compare_page):
    """The results' and the golden's commits are in the header, with the date written."""
    assert "abc123" in compare_page and "golden0" in compare_page
    assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", compare_page)


def test_study_rate_and_interval_equal_wilson_interval(compare_page):
    """The study's count, rate and 95 % interval are wilson_interval of the synthetic counts."""
    rows = _study_rows()
    successes = sum(r["success"] and r["status"] == "ok" for r in rows)
    low, high = wilson_interval(successes, len(rows))
    assert 0 < successes < len(rows) - 2  # both outcomes, and the two failed runs
    assert f"{successes}/{len(rows)} runs succeeded" in compare_page
    assert f"{successes / len(rows):.4f} [{low:.4f}, {high:.4f}]" in compare_page
    assert f"{100 * low:.1f} % – {100 * high:.1f} %" in compare_page


def test_the_worst_run_is_a_failed_one_then_the_largest_violation(tmp_path):
    """A non-ok run is the worst; without one, the run with the largest error / bound."""
    page = batch_report.WriteBatchReport(
        tmp_path / "a.html", _study_rows(), title="t", suite=SUITE
    ).read_text()
    assert re.search(r"Worst run</b> <code>gain/003</code>: status failed", page)
    rows = [r for r in _study_rows() if r["status"] == "ok"]
    worst = max(rows, key=lambda r: r["metrics"]["error_max"])
    page = batch_report.WriteBatchReport(tmp_path / "b.html", rows, title="t", suite=SUITE)
    violation = (worst["metrics"]["error_max"] - 0.01) / 0.01
    text = page.read_text()
    assert f"<code>{worst['case']}</code>: largest normalized violation {violation:.3g}" in text


def test_error_text_is_escaped(compare_page):
    """An error message with <script> shows as text, never as markup."""
    assert SCRIPT not in compare_page
    assert html.escape(SCRIPT) in compare_page


def test_a_report_without_comparisons_or_suite_infers_the_criteria(tmp_path):
    """Results alone: no comparison section; criteria from the unmet lists, bound inferred."""
    rows = _study_rows(seed=1)
    page = batch_report.WriteBatchReport(tmp_path / "r.html", rows, title="study only")
    text = page.read_text()
    assert "Comparison with the golden metrics" not in text
    assert "(no golden comparison)" in text and "2 of 20 runs not ok" in text
    assert "inferred from the rows&#x27; unmet lists" in text
    assert all(image.startswith(PNG_SIGNATURE) for image in _images(text))
    assert len(_images(text)) == 3  # rate, histogram, scatter (kp and mu)


def test_a_report_of_plain_ok_rows_has_no_figure_and_says_so(tmp_path):
    """Bit-identical comparisons: a note instead of an empty figure."""
    rows = [_row("lwr", metrics={"a": 1.0})]
    same = [Comparison("lwr", "a", 1.0, 1.0, 1e-6, True, "m", "higher", "ok")]
    text = batch_report.WriteBatchReport(tmp_path / "r.html", rows, same, title="t").read_text()
    assert "no regression" in text and "nothing to draw" in text and "<img" not in text


def test_many_moved_metrics_are_capped_per_figure(tmp_path):
    """120 moved metrics, most beyond tolerance: 40 labelled, the note counts the rest."""
    generator = np.random.default_rng(2)
    comparisons = []
    for k in range(120):
        now = 1.0 + float(generator.uniform(1e-9, 4e-6))
        name = f"group.metric_{k:03d}.with_a_rather_long_name_that_must_wrap"
        comparisons.append(Comparison(f"case{k % 3}", name, 1.0, now, 1e-6, now - 1.0 <= 1e-6))
    rows = [_row(f"case{k}") for k in range(3)]
    text = batch_report.WriteBatchReport(tmp_path / "r.html", rows, comparisons, title="t")
    text = text.read_text()
    regressions = sum(not c.ok for c in comparisons)
    cap = MAX_METRICS_PER_FIGURE
    assert regressions > cap and f"{regressions} regressions" in text
    assert f"the {cap} largest of the {regressions} regressions" in text
    assert f"the other {120 - cap} quantities that moved" in text
    assert len(_images(text)) == 2  # the overview (3 cases) and the labelled metrics


def test_cli_batch_show_writes_the_report(tmp_path, capsys, monkeypatch):
    """`primo batch show RESULTS --report PATH` on a tiny journal writes the HTML report."""
    monkeypatch.setattr(batch_report, "registry_unit", lambda scenario, metric: "rad")
    rows = _study_rows(runs=8) + [_row("single", metrics={"x": math.inf})]
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    report = tmp_path / "out.html"
    assert main(["batch", "show", str(tmp_path), "--report", str(report)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {report}" in printed and "study gain:" in printed
    text = report.read_text()
    assert "Study <code>gain</code>" in text and html.escape(SCRIPT) in text
    assert all(image.startswith(PNG_SIGNATURE) for image in _images(text))
