"""SciPy's two Cython modules that Numba's linear algebra calls, loaded without the rest of ``scipy.linalg``.

Numba's compiled ``np.linalg`` (``eigh``, ``solve``, ...) calls BLAS and LAPACK through the function pointers of
``scipy.linalg.cython_blas`` and ``scipy.linalg.cython_lapack``. Numba imports the first when its array functions
are registered, which happens when the first compiled kernel is loaded, even from the disk cache, and
``import scipy.linalg.cython_blas`` runs ``scipy/linalg/__init__.py`` first. That package imports all of
``scipy.linalg`` and SciPy's array-API layer (NumPy's ``f2py`` included): about 0.45 s of the 1.5-2 s a warm start
takes on a 2-core machine, for two extension modules that import nothing from it.

:func:`preload` loads those two extension modules from the installed SciPy's ``linalg`` folder (the files a normal
import would load) and puts them in ``sys.modules`` under their own names, so Numba's import finds them there and
``scipy.linalg`` itself is imported only if something asks for it. It does nothing when ``scipy.linalg`` is already
imported, when SciPy or either file is missing, or when loading one fails (then Numba's own import runs as
before). Importing ``scipy.linalg`` later works as usual; ``from scipy.linalg import cython_blas`` gives the module
loaded here.

This module imports nothing heavy; the package runs :func:`preload` on import, before any kernel is loaded.
"""

from __future__ import annotations

import sys
from importlib import machinery, util
from pathlib import Path

MODULES = ("cython_blas", "cython_lapack")
"""The extension modules of ``scipy.linalg`` that Numba's linear algebra uses (``cython_lapack`` cimports the first)."""


def preload() -> bool:
    """Load :data:`MODULES` on their own if ``scipy.linalg`` is not imported yet; ``True`` if both are loaded now."""
    if "scipy.linalg" in sys.modules:
        return all(f"scipy.linalg.{name}" in sys.modules for name in MODULES)
    try:
        import scipy
    except ImportError:
        return False
    folder = Path(scipy.__file__).resolve().parent / "linalg"
    for name in MODULES:
        full = f"scipy.linalg.{name}"
        if full in sys.modules:
            continue
        path = next((folder / f"{name}{suffix}" for suffix in machinery.EXTENSION_SUFFIXES
                     if (folder / f"{name}{suffix}").is_file()), None)
        spec = None if path is None else util.spec_from_file_location(full, path)
        if spec is None or spec.loader is None:
            return False
        module = util.module_from_spec(spec)
        sys.modules[full] = module
        try:
            spec.loader.exec_module(module)
        except Exception:  # noqa: BLE001 - any failure: leave it to the normal import
            del sys.modules[full]
            return False
    return True
