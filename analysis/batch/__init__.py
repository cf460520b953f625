"""Batch regression simulations: suites, runs, golden comparison, bisection, reports."""
