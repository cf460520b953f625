"""The one registration mechanism of primo: models, scenarios and experiments.

A :class:`Registry` maps names to entries that live in modules. Each registering module
exposes one dict under the registry's *table name* (``MODELS`` in a model module, ``SCENARIOS``
in a scenario family's ``entries`` module, ``EXPERIMENTS`` in an experiments module), and the
registry declares, in one table, which module registers which names::

    MODEL_REGISTRY = Registry("model", "MODELS", {
        "primo.models.lwr": ("lwr",),
        "primo.models.planar": ("planar2", "planar3", "planar4"),
    })

so that :meth:`Registry.names` knows every name without importing a module (Drake, numba and
the kernels cost seconds), and :meth:`Registry.get` imports only the module that defines the
entry. A name declared for a module that does not define it, or defined but not declared, is a
bug that :meth:`Registry.mismatches` reports (a test runs it over all three registries).

Code outside the package (a user's robot, scenario or experiment) adds entries at run time with
:meth:`Registry.register`.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping

from primo.systems.core.errors import PrimoError, UnknownNameError


class RegistryError(PrimoError, LookupError):
    """A registry's declared names and its modules' tables disagree, or a name is taken."""


class Registry:
    """Names → entries defined in modules, imported on first use.

    Args:
        kind: what the entries are, for messages (``"model"``, ``"scenario"``).
        table_name: the dict each registering module exposes (``"MODELS"``).
        modules: module path → the names it registers (the declaration table).
    """

    def __init__(self, kind: str, table_name: str, modules: Mapping[str, tuple[str, ...]]):
        self.kind = kind
        self.table_name = table_name
        self.modules = dict(modules)
        self._module_of: dict[str, str] = {}
        for module_name, names in self.modules.items():
            for name in names:
                if name in self._module_of:
                    raise RegistryError(
                        f"{kind} {name!r} is declared by both {self._module_of[name]} "
                        f"and {module_name}"
                    )
                self._module_of[name] = module_name
        self._added: dict[str, object] = {}

    def names(self) -> list[str]:
        """All names, sorted (imports no module)."""
        return sorted([*self._module_of, *self._added])

    def __contains__(self, name: object) -> bool:
        return name in self._module_of or name in self._added

    def module_of(self, name: str) -> str:
        """The module that defines ``name`` (raises :class:`UnknownNameError` listing names)."""
        if name in self._module_of:
            return self._module_of[name]
        raise UnknownNameError(self.kind, name, self.names())

    def get(self, name: str):
        """The entry ``name``; imports its module on first use.

        Raises:
            UnknownNameError: ``name`` is not registered (the message lists the names).
            RegistryError: the declared module does not define ``name``.
        """
        if name in self._added:
            return self._added[name]
        module_name = self.module_of(name)
        table = getattr(importlib.import_module(module_name), self.table_name, {})
        if name not in table:
            raise RegistryError(
                f"{self.kind} {name!r} is declared for {module_name}, whose "
                f"{self.table_name} does not define it"
            )
        return table[name]

    def items(self) -> list[tuple[str, object]]:
        """``(name, entry)`` for every name, sorted; imports every registering module."""
        return [(name, self.get(name)) for name in self.names()]

    def register(self, name: str, entry, *, replace: bool = False) -> None:
        """Adds ``entry`` as ``name`` at run time (code outside primo's own modules).

        Raises:
            RegistryError: ``name`` exists and ``replace`` is false.
        """
        if not replace and name in self:
            raise RegistryError(f"{self.kind} {name!r} is already registered")
        self._added[name] = entry

    def mismatches(self) -> list[str]:
        """Declared-but-undefined and defined-but-undeclared names (empty when consistent)."""
        problems = []
        for module_name, names in self.modules.items():
            table = getattr(importlib.import_module(module_name), self.table_name, None)
            if table is None:
                problems.append(f"{module_name} has no {self.table_name}")
                continue
            for name in sorted(set(names) - set(table)):
                problems.append(f"{module_name} does not define {self.kind} {name!r}")
            for name in sorted(set(table) - set(names)):
                problems.append(f"{module_name} defines undeclared {self.kind} {name!r}")
        return problems
