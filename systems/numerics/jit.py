"""The numba decorators of primo's kernels, with a compile cache that follows the sources.

numba's ``cache=True`` validates a cached kernel by the timestamp and size of the file that
*defines* it. A kernel that calls (and so inlines) a helper from another module keeps the old
machine code after that helper changes: after ``contact.cone_margin`` (systems/controllers/pidc)
was edited and reverted, the PIDC controller's diagnostics kernel still ran the edited formula
until the ``*.nbi``/``*.nbc`` files were deleted. A result must never depend on what sits in
``__pycache__``.

So every kernel is cached in a folder named after a hash of *all* of ``systems/**/*.py`` (the
kernels and everything they can inline), numba's version and the Python version:
``<base>/primo-<hash>/``, with ``<base>`` = ``$NUMBA_CACHE_DIR`` when set, else
``systems/__pycache__/numba``. An edit anywhere in ``systems/``, or a new numba, starts a
fresh folder (the kernels recompile once, ≈ 1 min, ``python -m primo.diagrams.precompile``); the
same sources always find their own code. Older folders are left to be deleted by hand.

Every module with kernels takes its decorators from here (one place): :data:`njit` (fastmath
reassociation/contraction, numpy error model: the PIDC and forest kernels) and :data:`jit`
(plain ``njit``: the soft-priority objectives' kernels).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

import numba

SOURCES = Path(__file__).resolve().parents[1]  # systems/


def source_hash() -> str:
    """16 hex digits of SHA-256 over systems/**/*.py (paths, bytes), numba and Python versions."""
    digest = hashlib.sha256()
    digest.update(f"numba {numba.__version__} python {sys.version}".encode())
    for path in sorted(SOURCES.rglob("*.py")):
        digest.update(path.relative_to(SOURCES).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder the kernels of these exact sources are cached in (see the module docstring)."""
    base = os.environ.get("NUMBA_CACHE_DIR") or str(SOURCES / "__pycache__" / "numba")
    return Path(base) / f"primo-{source_hash()}"


# numba picks a kernel's cache locator when the decorator runs (``enable_caching``), from
# ``numba.config.CACHE_DIR``: set it before any kernel module below is decorated.
numba.config.CACHE_DIR = str(cache_dir())

njit = numba.njit(cache=True, fastmath={"reassoc", "contract"}, error_model="numpy")
jit = numba.njit(cache=True)
