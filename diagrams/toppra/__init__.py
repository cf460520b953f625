"""Scenario family ``lwr_toppra_motion``: a toppra time-optimal motion."""
