"""The machine a number was measured on: CPU model, cores, OpenBLAS kernel, load.

Benchmarks print :func:`machine_description` above their tables; a batch run records
:func:`cpu_model` in its provenance (timings and the last bits of results depend on both).
"""

from __future__ import annotations

import ctypes
import os
import platform


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform`` where that file is missing)."""
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def openblas_kernels() -> dict[str, str]:
    """The OpenBLAS kernel each loaded OpenBLAS runs (``{library file: core name}``).

    numpy and scipy each bundle an OpenBLAS that picks its kernel from the CPU at load time, or
    from ``OPENBLAS_CORETYPE``; the kernel changes timings and the last bits of results, so a
    benchmark names it. Empty where no OpenBLAS is loaded or the maps are unreadable.
    """
    import numpy  # noqa: F401 - loads numpy's OpenBLAS
    import scipy.linalg  # noqa: F401 - loads scipy's OpenBLAS

    kernels = {}
    try:
        with open("/proc/self/maps") as handle:
            paths = sorted({line.split()[-1] for line in handle if "openblas" in line.lower()})
    except OSError:
        return kernels
    for path in paths:
        library = ctypes.CDLL(path)
        for symbol in (
            "scipy_openblas_get_corename64_",
            "scipy_openblas_get_corename",
            "openblas_get_corename64_",
            "openblas_get_corename",
        ):
            function = getattr(library, symbol, None)
            if function is not None:
                function.restype = ctypes.c_char_p
                kernels[os.path.basename(path)] = function().decode()
                break
    return kernels


def machine_description() -> str:
    """CPU model, core count, OpenBLAS kernel(s), 1-min load and Python version of this machine."""
    kernels = sorted(set(openblas_kernels().values())) or ["none loaded"]
    coretype = os.environ.get("OPENBLAS_CORETYPE")
    forced = f" (OPENBLAS_CORETYPE={coretype})" if coretype else ""
    return (
        f"{cpu_model()}, {os.cpu_count()} cores, OpenBLAS kernel {'/'.join(kernels)}{forced}, "
        f"load {os.getloadavg()[0]:.2f}, Python {platform.python_version()}"
    )
