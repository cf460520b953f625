"""Scenario family ``lwr_joint_motion``: ruckig joint motion under joint PD.

Modules by job: ``schema`` (typed config, with the configs every family shares), ``build``,
``metrics``, ``plots`` and ``entries`` (the registry's).
"""
