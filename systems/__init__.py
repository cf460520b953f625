"""primo's Drake systems and the numerics they call, grouped by capability.

- ``core/``: error classes, port helpers, scalar types, the one registration mechanism.
- ``numerics/``: each dense building block once (``linalg`` scalar-generic, ``compiled`` numba).
- ``dynamics/``: model terms from a ``MultibodyPlant`` and the compiled kinematic forest.
- ``controllers/``: the controller interface, joint PD, task terms and one subpackage per
  family: ``soft`` (ch. 3), ``dynghc`` (ch. 4), ``pidc`` (ch. 5). A new controller is a
  LeafSystem here with the interface's ports and a port diagram in its docstring.
- ``sources/``: references and forces; ``monitors/``: estimators and meters;
  ``recording/``: the rerun logger.

Every LeafSystem of primo lives here and keeps its state in its context; ``systems`` imports
neither ``diagrams`` nor ``analysis``.
"""
