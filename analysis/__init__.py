"""Analyses of primo diagrams: linearization and stability, batch runs, learning, benchmarks.

``linearization`` and ``stability_map`` (Drake's ``Linearize``), ``batch/`` (suites, runs,
golden comparison, bisection, reports), ``learning/`` (CMA-ES over goal simulations; new
experiments in ``learning/experiments.py`` and ``learning/registry.py``), ``bench/``
(``primo bench``), ``parallel`` (in-process, pool or Dask), ``machine``, ``metrics``, ``plots``.
"""
