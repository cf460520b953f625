"""Breaking points: the largest fault a scenario survives, found by a bisection batch.

A :class:`~primo.analysis.batch.suite.BatchCase` with a ``breaking_point`` (and no random
``parameters``) searches one scenario key between a value where the case succeeds
(``survives``: status ``ok`` and every ``success`` criterion met) and one where it fails
(``fails``). Each round runs ``points_per_round`` equally spaced interior points of the bracket
at once (on as many workers) and keeps the sub-interval between the last success and the first
failure counted from the ``survives`` end, so a round shrinks the bracket by
``points_per_round + 1``; the search stops when the bracket is no wider than ``tolerance`` or
after ``max_rounds``. The ends themselves are run first, in round 0, to check the bracket.

The points depend only on the suite and on earlier rounds' outcomes, never on the number of
workers: the same suite gives the same rows on one worker, several, or a cluster, and a
resumed batch (``--resume``) re-derives the same rounds from its journal and runs only the
missing points. Run ids: ``<case>/bisect/r<round>p<k>``.

The search assumes one crossing (success on the ``survives`` side, failure beyond). A round
whose outcomes alternate (a success past a failure) is reported: ``monotone`` is False in
:func:`breaking_point` and the bracket is the first crossing from ``survives``.
"""

from __future__ import annotations

from primo.analysis.batch.suite import BatchCase, Run


def _run_id(case: BatchCase, round_: int, k: int) -> str:
    return f"{case.id}/bisect/r{round_:02d}p{k}"


def _run(case: BatchCase, round_: int, k: int, value: float) -> Run:
    key = case.breaking_point.parameter
    setting = f"[{value!r}]" if case.breaking_point.as_list else repr(value)
    overrides = list(case.overrides) + [f"{key}={setting}"]
    return Run(_run_id(case, round_, k), case, overrides, {key: value}, round_)


def _succeeded(row: dict) -> bool:
    return row["status"] == "ok" and bool(row.get("success"))


def _search(case: BatchCase, done: dict) -> tuple[list[Run], dict]:
    """Replays the search over the journal ``done``: (the next round's runs, the state).

    The runs are empty when the search has ended (or is waiting for none); the state holds
    the bracket ``(survives, fails)``, the rounds run, the evaluations and the monotonicity.
    """
    spec = case.breaking_point
    state = {
        "survives": spec.survives,
        "fails": spec.fails,
        "rounds": 0,
        "evaluated": [],  # (value, succeeded, run id), in the order of the rounds
        "monotone": True,
        "bracket_ok": None,
    }
    ends = [_run(case, 0, 0, spec.survives), _run(case, 0, 1, spec.fails)]
    missing = [run for run in ends if run.id not in done]
    if missing:
        return missing, state
    ok_end, fail_end = (_succeeded(done[run.id]) for run in ends)
    state["evaluated"] += [(spec.survives, ok_end, ends[0].id), (spec.fails, fail_end, ends[1].id)]
    state["bracket_ok"] = ok_end and not fail_end
    if not state["bracket_ok"]:  # the bracket does not bracket: nothing to bisect
        return [], state
    low, high = spec.survives, spec.fails
    for round_ in range(1, spec.max_rounds + 1):
        if abs(high - low) <= spec.tolerance:
            break
        n = spec.points_per_round
        values = [low + (high - low) * (k + 1) / (n + 1) for k in range(n)]
        runs = [_run(case, round_, k, v) for k, v in enumerate(values)]
        missing = [run for run in runs if run.id not in done]
        if missing:
            return missing, state
        outcomes = [_succeeded(done[run.id]) for run in runs]
        state["evaluated"] += [(v, s, r.id) for v, s, r in zip(values, outcomes, runs)]
        state["rounds"] = round_
        first_failure = outcomes.index(False) if False in outcomes else n
        if any(outcomes[first_failure:]):
            state["monotone"] = False
        if first_failure > 0:
            low = values[first_failure - 1]
        if first_failure < n:
            high = values[first_failure]
        state["survives"], state["fails"] = low, high
    return [], state


def next_runs(case: BatchCase, done: dict) -> list[Run]:
    """The runs of the search's next round (empty: the search is over)."""
    return _search(case, done)[0]


def breaking_point(case: BatchCase, rows: list[dict]) -> dict:
    """The search's result from its rows: the bracket, its width, evaluations, monotonicity.

    ``survives`` is the value nearest the breaking point that still succeeded and ``fails``
    the nearest that failed; ``estimate`` their midpoint. ``bracket_ok`` is False when the
    configured ends did not succeed and fail as declared (then no search ran); ``finished``
    says whether every round has a row.
    """
    done = {r["case"]: r for r in rows if r["case"].startswith(f"{case.id}/bisect/")}
    pending, state = _search(case, done)
    spec = case.breaking_point
    low, high = state["survives"], state["fails"]
    return {
        "case": case.id,
        "parameter": spec.parameter,
        "survives": low,
        "fails": high,
        "estimate": 0.5 * (low + high),
        "width": abs(high - low),
        "rounds": state["rounds"],
        "evaluations": len(state["evaluated"]),
        "monotone": state["monotone"],
        "bracket_ok": state["bracket_ok"],
        "finished": not pending and state["bracket_ok"] is not None,
        "points": [
            {"value": v, "succeeded": s, "run": r} for v, s, r in state["evaluated"]
        ],  # fmt: skip
    }
