"""Scenarios: typed config → Diagram, their metrics and plots, the runners and the CLI.

The framework modules sit here (``config``, ``validation``, ``registry``, ``built``,
``metric_spec``, ``signals``, ``simulate``, ``wall_time``, ``precompile``, ``cli``); each
scenario family is a subpackage (``joint_motion``, ``soft_priority``, ``interference``,
``contact``, ``anymal``, ``toppra``) with ``schema``, ``build``, ``metrics``, ``plots``,
``entries`` and its YAML files. A new scenario goes into its family's modules plus one name on
the family's line of ``registry.SCENARIO_MODULES``.
"""
