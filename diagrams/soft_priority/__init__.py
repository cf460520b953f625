"""Soft-priority scenario family (thesis ch. 3).

Modules by job: ``schema`` (typed config), ``goals`` (goal sets), ``build`` (the diagram),
``equilibrium`` (rest configuration for linearization), ``run`` (simulation with stop rules),
``scores`` (eqs. 3.4–3.6 components), ``goal_simulation`` (the learning workers' goal runs),
``switching`` (sec. 3.5 blends), ``metrics``, ``plots`` and ``entries`` (the registry's).
"""
