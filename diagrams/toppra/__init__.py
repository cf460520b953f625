"""Scenario family ``lwr_toppra_motion``: a toppra time-optimal motion.

Modules by job: ``schema`` (typed config), ``planning`` (toppra, ruckig, the end-effector
reference), ``build``, ``metrics``, ``plots`` and ``entries`` (the registry's).
"""
