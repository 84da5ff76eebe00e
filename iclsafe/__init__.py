"""iclsafe: adaptive safety with multiple barrier functions using integral concurrent learning.

Implements Isaly, Patil, Sanfelice and Dixon, "Adaptive Safety with Multiple Barrier
Functions Using Integral Concurrent Learning": an ICL estimator with a computable
error bound (:mod:`iclsafe.estimator`), barrier functions (:mod:`iclsafe.barriers`),
constraint rows for two plant forms (:mod:`iclsafe.dynamics`), a QP safety filter
(:mod:`iclsafe.filter`), MuJoCo plants (:mod:`iclsafe.plants`), the closed loop
(:mod:`iclsafe.simulation`) and Rerun recording (:mod:`iclsafe.recording`).
"""

from . import _numba_blas

_numba_blas.preload()  # before any compiled kernel is loaded (its module docstring says why)

from .exceptions import (  # noqa: E402
    ConfigurationError,
    FaultError,
    IclSafeError,
    ModelError,
    NoSolutionFound,
    StorageError,
    UnsafeInitialStateError,
)

__version__ = "0.1.0"

__all__ = [
    "ConfigurationError",
    "FaultError",
    "IclSafeError",
    "ModelError",
    "NoSolutionFound",
    "StorageError",
    "UnsafeInitialStateError",
    "__version__",
]
