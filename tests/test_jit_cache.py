"""numba's compile cache follows every source a kernel inlines (primo.systems.numerics.jit).

A copy of systems/ in a temporary folder: the PIDC diagnostics kernel
(systems/controllers/pidc/kernels.py) inlines
``cone_margin`` from systems/controllers/pidc/contact_forces.py. Run once (compiles, caches), run
again (loads the cache), then edit ``cone_margin`` only: the kernel's result must follow the edit.
Under numba's plain ``cache=True`` the third run returned the old margin (the cache is keyed on
pidc.py).
"""

import shutil
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, sys.argv[1])
    import numpy as np
    from primo.systems.controllers.pidc.kernels import point_diagnostics_kernel

    from primo.systems.numerics import jit
    assert jit.__file__.startswith(sys.argv[1]), jit.__file__
    lam = np.array([1.0, 2.0, -10.0])  # [N] pushing 10 N into a floor with normal +z
    normals = np.array([[0.0, 0.0, 1.0]])
    forces, margin, speed = np.zeros((1, 3)), np.zeros(1), np.zeros(1)
    point_diagnostics_kernel(
        lam, normals, 0.5, np.zeros((3, 2)), np.zeros(2), np.array([0]), forces, margin, speed
    )
    print(repr(float(margin[0])), jit.cache_dir())
    """
)


def _margin(root):
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(root)], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    value, folder = done.stdout.split()
    return float(value), folder


def test_kernel_follows_an_edit_of_an_inlined_helper(tmp_path):
    """0.5·10 − √5 from the cache of the same sources; 2·0.5·10 − √5 after editing cone_margin."""
    from primo import systems

    source = tmp_path / "primo" / "systems"  # a namespace portion of primo ahead of the install
    shutil.copytree(
        systems.__path__[0], source, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
    )
    first, folder = _margin(tmp_path)
    assert first == pytest.approx(5.0 - 5**0.5, rel=1e-12)
    again, folder_again = _margin(tmp_path)  # the same sources: the same cache folder
    assert (again, folder_again) == (first, folder)
    assert list((source / "__pycache__" / "numba").glob("primo-*"))
    contact = source / "controllers" / "pidc" / "contact_forces.py"
    text = contact.read_text()
    old = "return -fn_signed, tangential, mu * -fn_signed - tangential"
    assert old in text
    contact.write_text(text.replace(old, old.replace("mu *", "2.0 * mu *")))
    edited, folder_edited = _margin(tmp_path)
    assert folder_edited != folder
    assert edited == pytest.approx(10.0 - 5**0.5, rel=1e-12)
