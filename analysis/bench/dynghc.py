"""Benchmark of the DynGHC torque kernel (``primo bench dynghc``; numbers, never assertions).

Times one control tick of :class:`primo.systems.controllers.dynghc.fast_torque.DynGhcTorque` — the
projectors of thesis Alg. 1 / eq. 4.28 for all K tasks and τ = Σ N'_i τ_i (eq. 4.26), weighting W =
M⁻¹ — on random SPD M and random Jacobians (task dimensions 6, 3, 6, 3, …, with a posture task of
dimension D last), for (D, K) = (7, 3), (18, 4), (34, 4), the growth with K at D = 18, and the
speed-up over the literal Alg. 1/2
(:func:`primo.systems.controllers.dynghc.priority_projector.dynghc_projector` per task, then Σ N'_i
τ_i).

Three kinds of priority matrix per case: ``strict`` (a stack in task order, eq. 4.34's
pattern: one shared factorization, Ψ constant), ``soft`` (random α_{i,j} ∈ ]0, 1[ whose values
change every tick with unchanged sort orders, as during a priority transition (eq. 4.35): K
distinct orders, so K factorizations, cached plan) and ``soft_new_order`` (a fresh random Ψ every
tick: the worst case, the plan of sort orders is rebuilt every tick). The growth with K at
D = 18 is reported for ``strict`` and ``soft``.

Timings are noisy on a shared machine: each fast-path number is the minimum over ``runs``
repetitions of the median over ``repeats`` ticks, and the 1-minute load average before and after
is part of the result. Run with ``OPENBLAS_NUM_THREADS=1`` (set before numpy is imported).
"""

from __future__ import annotations

import os
import time

import numpy as np

from primo.systems.controllers.dynghc.priority_projector import dynghc_projector

CASES = ((7, 3), (18, 4), (34, 4))
KINDS = ("strict", "soft", "soft_new_order")
PROBLEMS = 512  # distinct random (M, J, τ, Ψ) per case, cycled through the timed ticks


def _task_dims(D: int, K: int) -> list[int]:
    """Operational-space tasks of dimension 6, 3, 6, … and a posture task (D) last."""
    return [6 if k % 2 == 0 else 3 for k in range(K - 1)] + [D]


def _problem(rng: np.random.Generator, D: int, K: int, count: int):
    dims = _task_dims(D, K)
    H = sum(dims)
    Ms, Js, Ts = [], [], []
    for _ in range(count):
        A = rng.normal(size=(D, D))
        Ms.append(A @ A.T / D + 0.5 * np.eye(D))
        Js.append(rng.normal(size=(H, D)))
        Ts.append(rng.normal(size=(D, K)))
    return dims, Ms, Js, Ts


def _psis(rng: np.random.Generator, K: int, count: int, kind: str) -> list[np.ndarray]:
    """Priority matrices, one per tick (see the module docstring for the kinds)."""
    if kind == "strict":
        base = np.tril(np.ones((K, K)), -1)  # α_{i,j} = 1 for j < i: task order = stack order
        return [base.copy() for _ in range(count)]
    if kind == "soft":  # values change every tick, the sort orders do not (a common scale)
        base = rng.uniform(0.05, 0.9, size=(K, K))
        return [base * (1.0 + 0.05 * np.sin(0.1 * k)) for k in range(count)]
    return [rng.uniform(0.05, 0.95, size=(K, K)) for _ in range(count)]  # "soft_new_order"


def _time_fast(dims, D, Ms, Js, Ts, Psis, repeats: int) -> np.ndarray:
    from primo.systems.controllers.dynghc.fast_torque import DynGhcTorque  # lazy: numba start-up

    engine = DynGhcTorque(dims, D)
    count = len(Ms)
    for k in range(min(200, repeats)):  # warm-up
        j = k % count
        engine(Psis[j], Js[j], Ts[j], M=Ms[j])
    engine.fallbacks = 0
    times = np.empty(repeats)
    for k in range(repeats):
        j = k % count
        start = time.perf_counter()
        engine(Psis[j], Js[j], Ts[j], M=Ms[j])
        times[k] = time.perf_counter() - start
    return times * 1e6, engine.fallbacks / repeats


def _time_literal(dims, D, Ms, Js, Ts, Psis, repeats: int) -> np.ndarray:
    count = len(Ms)
    times = np.empty(repeats)
    for k in range(repeats):
        j = k % count
        start = time.perf_counter()
        W = np.linalg.inv(Ms[j])
        tau = np.zeros(D)
        for i in range(len(dims)):
            tau += dynghc_projector(W, Psis[j][i], Js[j], dims) @ Ts[j][:, i]
        times[k] = time.perf_counter() - start
    return times * 1e6


def _stats(times: np.ndarray) -> dict:
    return {"median_us": float(np.median(times)), "p99_us": float(np.percentile(times, 99))}


def _best_fast(dims, D, Ms, Js, Ts, Psis, repeats: int, runs: int):
    """The run with the smallest median of ``runs`` timing runs: (times [µs], fallback rate)."""
    best = None
    for _ in range(max(1, runs)):
        times, rate = _time_fast(dims, D, Ms, Js, Ts, Psis, repeats)
        if best is None or np.median(times) < np.median(best[0]):
            best = (times, rate)
    return best


def bench_dynghc(
    repeats: int = 3000, literal_repeats: int = 100, seed: int = 0, runs: int = 3
) -> dict:
    """Timings [µs] of the fast DynGHC Σ N'_i τ_i and of the literal Alg. 1/2.

    Returns:
        ``{"cases": [{D, K, task_dims, psi, median_us, p99_us, literal_median_us, speedup,
        exact_route_groups_per_tick}],
        "growth_D18": {psi: {"K": [...], "median_us": [...], "us_per_K": slope, "r2": R²}},
        "repeats": repeats, "runs": runs, "load_average": [before, after],
        "openblas_num_threads": the environment's value}``; median_us is the minimum over
        ``runs`` of the per-run median.
    """
    load_before = os.getloadavg()[0]
    rng = np.random.default_rng(seed)
    cases = []
    for D, K in CASES:
        dims, Ms, Js, Ts = _problem(rng, D, K, PROBLEMS)
        for kind in KINDS:
            Psis = _psis(rng, K, PROBLEMS, kind)
            times, fallback_rate = _best_fast(dims, D, Ms, Js, Ts, Psis, repeats, runs)
            fast = _stats(times)
            literal = _stats(_time_literal(dims, D, Ms, Js, Ts, Psis, literal_repeats))
            cases.append(
                {
                    "D": D,
                    "K": K,
                    "task_dims": dims,
                    "psi": kind,
                    **fast,
                    "literal_median_us": literal["median_us"],
                    "speedup": literal["median_us"] / fast["median_us"],
                    "exact_route_groups_per_tick": fallback_rate,
                }
            )
    growth = {}
    D = 18
    for kind in ("strict", "soft"):
        Ks = list(range(1, 9))
        medians = []
        for K in Ks:
            dims, Ms, Js, Ts = _problem(rng, D, K, PROBLEMS)
            Psis = _psis(rng, K, PROBLEMS, kind)
            times = _best_fast(dims, D, Ms, Js, Ts, Psis, repeats, runs)[0]
            medians.append(_stats(times)["median_us"])
        slope, intercept = np.polyfit(Ks, medians, 1)
        fit = slope * np.asarray(Ks) + intercept
        y = np.asarray(medians)
        r2 = 1.0 - float(np.sum((y - fit) ** 2) / np.sum((y - y.mean()) ** 2))
        growth[kind] = {
            "K": Ks,
            "median_us": medians,
            "us_per_K": float(slope),
            "intercept_us": float(intercept),
            "r2": r2,
        }
    return {
        "cases": cases,
        "growth_D18": growth,
        "repeats": repeats,
        "runs": runs,
        "load_average": [load_before, os.getloadavg()[0]],
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
