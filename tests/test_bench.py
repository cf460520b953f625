"""What every benchmark prints about its machine (``analysis.bench.machine_description``)."""

import os

from analysis.bench import cpu_model, machine_description, openblas_kernels


def test_machine_description_names_cpu_cores_and_openblas_kernel():
    """The description holds the CPU model, the core count and each loaded OpenBLAS's kernel."""
    description = machine_description()
    assert cpu_model() and cpu_model() in description
    assert f"{os.cpu_count()} cores" in description
    kernels = openblas_kernels()
    assert kernels, "numpy and scipy wheels bundle OpenBLAS: its kernel must be found"
    for kernel in kernels.values():
        assert kernel and "OpenBLAS kernel" in description and kernel in description


def test_cpu_model_matches_proc_cpuinfo():
    """On Linux the model is /proc/cpuinfo's first "model name" line, verbatim."""
    with open("/proc/cpuinfo") as handle:
        names = [line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")]
    assert cpu_model() == names[0]
