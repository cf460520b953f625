"""The house rules import-linter cannot check: no hidden function-local imports, small modules.

import-linter (``make test``, ``[tool.importlinter]`` in pyproject.toml) checks that the layers
point down. A function-local import would still let two modules of one layer lean on each other
through a cycle that only works because one side imports late; so every function-local import of
a primo module either carries a ``# lazy: <reason>`` comment on its line or the line above
(start-up time of a light process, an optional dependency) or sits in one of the modules listed in
:data:`LAZY_MODULES` with the reason.
"""

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("systems", "diagrams", "models", "analysis")

# Modules whose functions import what they run, with the reason.
LAZY_MODULES = {
    "diagrams/cli.py": "each command imports its own modules: `primo --help` / `list` stay light",
    "analysis/bench/runner.py": "each benchmark imports only what it times",
}
MAX_LINES = 600  # a module over this says why in EXCEPTIONS_TO_SIZE
EXCEPTIONS_TO_SIZE: dict[str, str] = {}


def _modules():
    for package in PACKAGES:
        yield from sorted((REPO / package).rglob("*.py"))


def _local_primo_imports(path: Path):
    source = path.read_text()
    lines = source.splitlines()
    tree = ast.parse(source)
    for function in ast.walk(tree):
        if not isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        for node in ast.walk(function):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("primo"):
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("primo")]
            else:
                continue
            said = lines[node.end_lineno - 1] + lines[node.lineno - 2]  # its line or the one above
            if names and "# lazy:" not in said.lower():
                yield node.lineno, names[0]


def test_every_function_local_import_of_primo_says_why():
    """No function-local `from primo… import` without `# lazy: reason` (outside LAZY_MODULES)."""
    offenders = []
    for path in _modules():
        relative = path.relative_to(REPO).as_posix()
        if relative in LAZY_MODULES:
            continue
        offenders += [f"{relative}:{line} {name}" for line, name in _local_primo_imports(path)]
    assert offenders == [], "\n".join(offenders)


@pytest.mark.parametrize("relative", sorted(LAZY_MODULES))
def test_the_listed_lazy_modules_exist(relative):
    """Each exemption names a real module (a rename must carry its exemption along)."""
    assert (REPO / relative).is_file()


def test_no_module_is_over_the_size_limit_without_a_reason():
    """Modules stay under MAX_LINES lines unless EXCEPTIONS_TO_SIZE says why."""
    too_long = []
    for path in _modules():
        relative = path.relative_to(REPO).as_posix()
        lines = len(path.read_text().splitlines())
        if lines > MAX_LINES and relative not in EXCEPTIONS_TO_SIZE:
            too_long.append(f"{relative}: {lines} lines")
    assert too_long == [], "\n".join(too_long)
