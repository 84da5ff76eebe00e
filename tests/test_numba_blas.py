"""iclsafe loads SciPy's two Cython BLAS/LAPACK modules on their own, so a warm start does not import ``scipy.linalg``
(``iclsafe/_numba_blas.py``), and Numba's linear algebra and a later ``import scipy.linalg`` work as before."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from iclsafe import _numba_blas

# In a fresh interpreter: import iclsafe, compile and call Numba's eigh and solve (LAPACK through the preloaded
# modules), note whether scipy.linalg was imported, then import it and use it.
_CHILD = """
import json, sys
import numpy as np
import iclsafe
from numba import njit
preloaded = sorted(m for m in sys.modules if m.startswith("scipy.linalg"))
@njit(cache=False)
def eigh_solve(a, b):
    values, vectors = np.linalg.eigh(a)
    return values, vectors, np.linalg.solve(a, b)
a = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]])
b = np.array([1.0, -2.0, 0.5])
values, vectors, x = eigh_solve(a, b)
after_lapack = "scipy.linalg" in sys.modules
import scipy.linalg
from scipy.linalg import cython_lapack
out = {
    "preloaded": preloaded,
    "after_lapack": after_lapack,
    "values": values.tolist(),
    "residual": float(np.max(np.abs(a @ x - b))),
    "eig_residual": float(np.max(np.abs(a @ vectors - vectors * values))),
    "scipy_values": scipy.linalg.eigh(a, eigvals_only=True).tolist(),
    "same_module": cython_lapack is sys.modules["scipy.linalg.cython_lapack"],
    "has_function": hasattr(cython_lapack, "__pyx_capi__") and "dsyevd" in cython_lapack.__pyx_capi__,
}
print(json.dumps(out))
"""


def test_a_fresh_import_loads_only_the_two_cython_modules_and_lapack_works_through_them() -> None:
    done = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["preloaded"] == ["scipy.linalg.cython_blas", "scipy.linalg.cython_lapack"]
    assert out["after_lapack"] is False  # Numba's eigh and solve ran without scipy.linalg
    assert out["residual"] < 1e-14 and out["eig_residual"] < 1e-14
    np.testing.assert_allclose(out["values"], out["scipy_values"], rtol=1e-14)
    assert out["same_module"] is True and out["has_function"] is True


def test_preload_after_scipy_linalg_is_imported_changes_nothing() -> None:
    pytest.importorskip("scipy.linalg")
    before = {name: sys.modules.get(f"scipy.linalg.{name}") for name in _numba_blas.MODULES}
    assert _numba_blas.preload() is True
    assert {name: sys.modules.get(f"scipy.linalg.{name}") for name in _numba_blas.MODULES} == before
